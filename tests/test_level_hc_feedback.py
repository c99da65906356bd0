"""The controlled Hunt–Crossley level scenario (``level-hc-feedback``): one orbit, every engine.

Under d = 30 s/m the orbit is unstable open loop (max |λ| ≈ 13) and each engine's stored gait
carries a step-to-step design (``bipedbench control --engine E --scenario level-hc-feedback
--write``). The law is continuous at touchdown, so every stepped engine's step map is smooth:
its orbit lies on the reference's time grid and its feedback holds the same pushes
(docs/hunt-crossley.md, docs/stability.md).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from bipedbench.scenarios.gait_file import gait_path
from bipedbench.scenarios.scenario import load_scenario, read_gait_file, resolve_scenario
from bipedbench.studies.robustness import run_one

from .conftest import engine_params

SCENARIO = "level-hc-feedback"
ENGINES = ("reference", "mujoco", "pybullet", "dart", "pymunk", "drake", "box2d")
STEPS = 10  #: steps within which a pushed walk must be back on its orbit


def _params() -> list:
    return [p for p in engine_params() if p.values[0] in ENGINES]


def _recovers(engine: str, push: float) -> bool:
    scen = resolve_scenario(SCENARIO, [], engine, "shared")
    duration = (STEPS + 5) * scen.gait.T_step
    return run_one(engine, replace(scen, push=push), "shared", duration, None, STEPS)[
        "outcome"] == "recovered"


def test_the_scenario_is_hunt_crossley_with_a_loaded_landing():
    scen = load_scenario(SCENARIO)
    assert scen.contact.law == "hunt-crossley" and scen.contact.d == 30.0
    assert scen.native_contact is False


@pytest.mark.parametrize("engine", _params())
def test_every_engine_has_the_reference_orbit_and_a_design(engine):
    """The same orbit (T_step to 1e-6 s, step length to 5e-5 m), open-loop unstable, held by a
    closed loop inside the unit circle."""
    ref, own = (read_gait_file(gait_path(SCENARIO, e, "shared")) for e in ("reference", engine))
    assert own["gait"]["T_step"] == pytest.approx(ref["gait"]["T_step"], abs=1e-6)
    assert own["orbit"]["advance_m"] == pytest.approx(ref["orbit"]["advance_m"], abs=5e-5)
    assert own["orbit"]["max_multiplier"] > 10
    assert own["control"]["kind"] == "step-to-step"
    assert own["control_design"]["closed_loop_max"] < 0.35


@pytest.mark.parametrize("engine", ["reference", "mujoco"])
def test_feedback_recovers_from_a_push_either_way(engine):
    """±1e-3 m/s on ẋ at the section: back on the orbit within 10 steps (open loop it falls)."""
    assert _recovers(engine, 1e-3) and _recovers(engine, -1e-3)


@pytest.mark.slow
def test_mujoco_holds_the_reference_s_largest_push_to_5_percent():
    """The largest recoverable forward push, bisected to 1 % in each engine, agrees to 5 %."""
    def largest(engine: str) -> float:
        lo, hi = 1e-3, 6e-3
        while hi - lo > 0.01 * lo:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _recovers(engine, mid) else (lo, mid)
        return lo

    ref, mj = largest("reference"), largest("mujoco")
    assert mj == pytest.approx(ref, rel=0.05)
