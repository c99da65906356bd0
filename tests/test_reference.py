"""The reference solver against known answers and its own convergence."""

import numpy as np
import pytest

from bipedbench.core.state import PHI0, PHI1, X, Z
from bipedbench.engines.reference import ReferenceEngine
from bipedbench.reports.metrics import compute_metrics
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import load_scenario


class Tighter(ReferenceEngine):
    def __init__(self, setup):
        super().__init__(setup, rtol=1e-11, atol=1e-13)


def test_tightening_tolerance_tenfold_changes_hip_by_less_than_1e_5_m():
    scen = load_scenario("level")
    a = run("reference", scen, "shared", duration=1.0, record_dt=1e-4)
    b = run(Tighter, scen, "shared", duration=1.0, record_dt=1e-4)
    assert a.status == b.status
    n = min(len(a.t), len(b.t))
    assert n == 10000
    diff = np.max(np.abs(a.q[:n, [X, Z]] - b.q[:n, [X, Z]]))
    assert diff < 1e-5
    assert np.max(np.abs(a.q[:n, [PHI0, PHI1]] - b.q[:n, [PHI0, PHI1]])) < 1e-5
    # the walk makes contact switches in that second, so the events were exercised
    assert (np.diff((a.grf[:, 1, 1] > 0).astype(int)) != 0).sum() >= 1


def test_slope_knee_run_and_metrics_are_finite_or_null():
    rec = run("reference", load_scenario("slope"), "shared", duration=0.6)
    m = compute_metrics(rec)
    assert rec.status in ("walking", "fell")
    for key, value in m.items():
        if isinstance(value, float):
            assert np.isfinite(value), key


def test_joint_forces_hold_the_legs_up_in_stance():
    """At mid-stance the stance ankle carries about the body weight minus the foot's own."""
    scen = load_scenario("level")
    rec = run("reference", scen, "shared", duration=0.01)
    spec = scen.body
    f_ankle0 = rec.joint_force[0, 2]
    # the ankle pushes the resting foot away from the hip (+) with about GRF − m_f g
    assert f_ankle0 == pytest.approx(spec.body_weight - spec.foot_mass * spec.gravity, rel=0.02)


def test_hanging_leg_slides_pull_with_the_weight_below_them():
    """Fixed hip, legs hanging at rest: ankle = −m_f g, knee = −(m_shank + m_f) g (pulling)."""
    from bipedbench.app.conformance import HoldProgram
    from bipedbench.core.spec import BipedSpec, ContactParams, Ground
    from bipedbench.engines.base import SimSetup
    from bipedbench.scenarios.driver import simulate

    spec = BipedSpec()
    q0, qd0 = np.zeros(8), np.zeros(8)
    q0[1] = 2.0
    sim = simulate(ReferenceEngine, SimSetup(spec, Ground(), ContactParams(), "off", 1e-3, True),
                   HoldProgram(), q0, qd0, 0.01)
    g = spec.gravity
    np.testing.assert_allclose(sim.joint_force[-1, 2:], -spec.foot_mass * g, rtol=1e-9)
    np.testing.assert_allclose(sim.joint_force[-1, :2], -(spec.half_bar_mass + spec.foot_mass) * g,
                               rtol=1e-9)


def test_solution_does_not_depend_on_the_sampling_step():
    """Sampling is dense output; a brief touch-and-go must not slip between integrator steps."""
    scen = load_scenario("level")
    a = run("reference", scen, "shared", dt=1e-4, duration=1.0, record_dt=1e-4)
    b = run("reference", scen, "shared", dt=2.5e-5, duration=1.0, record_dt=2.5e-5)
    assert np.max(np.abs(a.q[:, :4] - b.q[::4][: len(a.t), :4])) < 1e-8
