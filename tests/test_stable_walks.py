"""The stored gaits walk under their feedback: pushed by 1e-3 m/s on ẋ at t = 0, every combination
with a stored design (see ``tests/test_control.py`` for the ones without, and why) ends walking
with every step steady.

The fast engines walk the full 120 s (≥ 100 steps); the reference and Drake, 5–10× slower, walk
30 s here. Their 120 s check walks are recorded in each gait file's ``[control_design]``, which
``tests/test_control.py`` checks.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from bipedbench.reports.metrics import analyze
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import resolve_scenario
from tests.test_control import COMBINATIONS, NO_DESIGN

SLOW_ENGINES = {"reference": 30.0, "drake": 30.0}  #: s walked by the slower engines


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "engine", "contact"),
                         [c for c in COMBINATIONS if c not in NO_DESIGN])
def test_pushed_walk_holds(scenario, engine, contact):
    duration = SLOW_ENGINES.get(engine, 120.0)
    scen = resolve_scenario(scenario, [f"duration={duration}"], engine, contact)
    assert scen.control.closed_loop, scen.gait_source
    rec = run(engine, replace(scen, push=1e-3), contact)
    metrics, _ = analyze(rec)
    assert rec.status == "walking", rec.reason
    assert metrics["steps_total"] >= int(0.85 * duration / scen.gait.T_step)
    assert metrics["steps_steady"] == metrics["steps_total"]
    if duration >= 120:
        assert metrics["steps_total"] >= 100
