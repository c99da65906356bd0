"""The stored gaits walk: 120 s, at least 100 steps, after a push of ẋ by 1e-3 m/s at t = 0.

One test per engine × scenario × contact that has a stored step-to-step design (see
``tests/test_control.py`` for the combinations that have none, and why).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from bipedbench.reports.metrics import analyze
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import resolve_scenario
from tests.test_control import COMBINATIONS, NO_DESIGN


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "engine", "contact"),
                         [c for c in COMBINATIONS if c not in NO_DESIGN])
def test_pushed_walk_holds_for_120_s(scenario, engine, contact):
    scen = resolve_scenario(scenario, ["duration=120"], engine, contact)
    assert scen.control.closed_loop, scen.gait_source
    rec = run(engine, replace(scen, push=1e-3), contact)
    metrics, _ = analyze(rec)
    assert rec.status == "walking", rec.reason
    assert metrics["steps_total"] >= 100
    assert metrics["steps_steady"] >= 90
