"""Issue 4's walking checks, run as a user runs them: each engine on its own stored gait.

``bipedbench run --engine E --scenario S --contact C`` starts E on its tuned orbit
(``--gait auto``); the paper reports 11 continuous steps, so every engine must walk at least
that on level ground and on the 0.2 rad slope (knee program on) in shared contact, and in
native contact wherever the engine's contact is compliant (it takes a stiffness). A rigid
native contact (DART, pymunk) is reported with its reason and the best found instead: its
step map jumps under perturbations far below the orbit's precision (see test_rigid_native_*).
"""

from __future__ import annotations

import numpy as np
import pytest

from bipedbench.analysis.stepmap import StepMap
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import describe, get_engine
from bipedbench.reports.metrics import compute_metrics
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait_file import gait_path, load_gait
from bipedbench.scenarios.scenario import resolve_scenario

from .conftest import engine_params

PAPER_STEPS = 11


def _walk(engine: str, scenario: str, contact: str) -> dict:
    scen = resolve_scenario(scenario, engine=engine, contact=contact)
    assert scen.gait_source == gait_path(scenario, engine, contact).name, scen.gait_source
    duration = (PAPER_STEPS + 2) * scen.gait.T_step
    return compute_metrics(run(engine, scen.with_overrides({"duration": duration}), contact))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["level", "slope"])
@pytest.mark.parametrize("engine", engine_params())
def test_shared_contact_gait_walks_the_papers_11_steps(engine, scenario):
    m = _walk(engine, scenario, "shared")
    assert m["steps_total"] >= PAPER_STEPS, (m["status"], m["reason"], m["steps_total"])


def _compliant(engine: str) -> bool:
    return Capability.NATIVE_COMPLIANT in get_engine(engine).capabilities


@pytest.mark.slow
@pytest.mark.parametrize("engine", engine_params())
def test_native_contact_gait_walks_11_steps_where_the_contact_is_compliant(engine):
    if engine == "reference":
        pytest.skip("the reference has only the shared law")
    if not _compliant(engine):
        pytest.skip(f"{engine}'s native contact is rigid: reported, see test_rigid_native_*")
    m = _walk(engine, "level", "native")
    assert m["steps_total"] >= PAPER_STEPS, (m["status"], m["reason"], m["steps_total"])


@pytest.mark.parametrize("engine", [p for p in engine_params() if p.values[0] in ("dart", "pymunk")])
def test_rigid_native_contact_is_reported_with_its_reason_and_best_found(engine):
    """The stored native record of a rigid engine: not converged, its steps, and why.

    Why: the rigid step map is not smooth at the scale an unstable orbit needs. From the
    stored start, a 1e-10 m/s change of ẋ moves the next section by ~6e-10 (smooth), but
    1e-9 moves it by ~3e-4: a jump (the touchdown impulse lands on another time step).
    """
    assert not _compliant(engine)
    mapping = {m["parameter"]: m for m in describe(engine)["native_contact"]}
    assert mapping["k"]["expressed"] is False  # the reason shown by `bipedbench engines`
    scen, orbit = load_gait(gait_path("level", engine, "native"))
    assert orbit["converged"] is False and orbit["steps_walked"] >= 1
    mp = StepMap(engine, scen, "native", dt=orbit["dt"])
    s = np.array(orbit["section"])
    base = mp.step(s).s_next
    jumps = []
    for dv in (1e-9, 1e-8, 1e-7):
        ds = np.zeros_like(s)
        ds[3] = dv
        jumps.append(np.abs(mp.step(s + ds).s_next - base).max() / dv)
    assert max(jumps) > 1e4, jumps  # a gain no smooth map of this walker has (|λ| ~ 6)
