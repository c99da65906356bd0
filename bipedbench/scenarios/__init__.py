"""Scenarios: the shipped scenario files (``data/``), the gait programs, the driver."""

#: the default comparison's scenarios (one with ``native_contact = false`` runs shared only)
DEFAULT_SCENARIOS = "level,slope,level-hc"
