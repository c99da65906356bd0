"""Batched rollouts of many scenarios: the capability an engine offers to run a whole sweep as
one rollout (``bipedbench sweep NAME --batch``).

An engine adapter class with :class:`BatchScenarios` runs N (scenario, duration, start) members
at once; each member's :class:`~bipedbench.scenarios.driver.Recording` is what
:func:`~bipedbench.scenarios.driver.run` gives for it. The members of a sweep differ in gait
(and the engine step T_step / N that feedback control sets from it); an engine refuses members
it cannot put in one rollout with :class:`~bipedbench.core.errors.Unsupported`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from bipedbench.core.errors import EngineUnavailable
from bipedbench.scenarios.driver import RECORD_DT
from bipedbench.scenarios.recording import Recording
from bipedbench.scenarios.scenario import Scenario


@runtime_checkable
class BatchScenarios(Protocol):
    """An engine adapter class that runs many scenarios as one batched rollout.

    ``run_batch_scenarios(scenarios, contact, durations, initials, record_dt, stop_on_fall)``
    returns one :class:`Recording` per member, as :func:`~bipedbench.scenarios.driver.run`
    ``(name, scenarios[i], contact, duration=durations[i], initial=initials[i],
    record_dt=record_dt, stop_on_fall=stop_on_fall)`` gives it (``initials`` None: each
    scenario's own start); raises :class:`~bipedbench.core.errors.Unsupported` for members that
    cannot share one rollout.
    """

    @classmethod
    def run_batch_scenarios(
        cls, scenarios: list[Scenario], contact: str, durations: list[float],
        initials: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
        record_dt: float = RECORD_DT, stop_on_fall: bool = True,
    ) -> list[Recording]: ...


def batch_unavailable(engine: str) -> str | None:
    """Why ``engine`` cannot run scenarios as one batched rollout, or None when it can."""
    from bipedbench.engines.registry import get_engine

    try:
        cls = get_engine(engine)
    except EngineUnavailable as err:
        return f"engine '{engine}' is unavailable ({err})"
    if not isinstance(cls, BatchScenarios):
        return f"engine '{engine}' has no batched rollout of many scenarios (run_batch_scenarios)"
    return None


__all__ = ["BatchScenarios", "batch_unavailable"]
