"""DART-specific checks of the dartpy adapter (fast; the shared conformance suite is elsewhere)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("dartpy")

from bipedbench.core.contact import ContactLaw  # noqa: E402
from bipedbench.core.errors import EngineUnavailable  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.core.state import foot_kinematics  # noqa: E402
from bipedbench.engines.base import SimSetup  # noqa: E402
from bipedbench.engines.dart import DartEngine  # noqa: E402
from bipedbench.scenarios.driver import run  # noqa: E402
from bipedbench.scenarios.gait import JointProgram  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario  # noqa: E402

SPEC = BipedSpec()
Z4 = np.zeros(4)


def engine(mode: str = "shared", dt: float = 1e-4, slope: float = 0.0, fixed_hip: bool = False):
    return DartEngine(SimSetup(SPEC, Ground(slope=slope), ContactParams(), mode, dt, fixed_hip))


@pytest.mark.parametrize("mode", ["shared", "native", "off"])
def test_state_round_trip_and_foot_frames(mode):
    """set/get are exact; our 8-vector, angle signs and x–z plane map onto DART's model."""
    rng = np.random.default_rng(3)
    e = engine(mode)
    for _ in range(5):
        q, qd = rng.normal(size=8) * 0.4, rng.normal(size=8)
        e.set_state(q, qd)
        q2, qd2 = e.get_state()
        assert np.array_equal(q2, q) and np.array_equal(qd2, qd)
        pos, vel = e.foot_state()
        ref_pos, ref_vel = foot_kinematics(q, qd, SPEC.foot_offset)
        np.testing.assert_allclose(pos, ref_pos, atol=1e-14)
        np.testing.assert_allclose(vel, ref_vel, atol=1e-14)
        for i, foot in enumerate(e._feet):  # DART's own foot body (DART x–y = our x–z)
            np.testing.assert_allclose(foot.getWorldTransform().translation()[:2], pos[i],
                                       atol=1e-12)
            np.testing.assert_allclose(foot.getLinearVelocity()[:2], vel[i], atol=1e-12)


def test_free_fall_is_semi_implicit_euler():
    """The hip falls (a TranslationalJoint2D outside DART's x–y plane would not), exactly as
    semi-implicit Euler: z_n = z0 − g dt² n(n+1)/2, legs and x untouched."""
    dt, n = 1e-4, 2000
    e = engine("off", dt)
    q = np.zeros(8)
    q[1], q[2], q[3] = 2.0, 0.2, -0.1
    e.set_state(q, np.zeros(8))
    for _ in range(n):
        e.step(Z4, Z4, None)
    q1, qd1 = e.get_state()
    g = SPEC.gravity
    assert q1[1] == pytest.approx(2.0 - g * dt * dt * n * (n + 1) / 2, abs=1e-11)
    assert qd1[1] == pytest.approx(-g * dt * n, abs=1e-11)
    t = n * dt
    assert abs(q1[1] - (2.0 - 0.5 * g * t * t)) < 0.5 * g * dt * t * 1.01  # first order in dt
    np.testing.assert_allclose(q1[[0, 2, 3]], q[[0, 2, 3]], atol=1e-14)


def test_foot_force_acts_at_the_foot_point():
    """One step of a horizontal foot force on a vertical leg at rest, hip pinned: the leg's
    angular acceleration is s0·F / I_hip (checks the force point, the hinge sign and the
    leg inertia including the foot's point-mass compensation)."""
    dt, f = 1e-4, 10.0
    e = engine("shared", dt, fixed_hip=True)
    q = np.zeros(8)
    q[1] = 1.5
    e.set_state(q, np.zeros(8))
    e.step(Z4, Z4, np.array([[f, 0.0], [0.0, 0.0]]))
    q1, qd1 = e.get_state()
    alpha = SPEC.foot_offset * f / SPEC.leg_inertia_about_hip
    assert qd1[2] == pytest.approx(alpha * dt, rel=1e-9)
    assert qd1[3] == 0.0 and q1[0] == 0.0 and q1[1] == 1.5
    np.testing.assert_array_equal(e.foot_grf(), [[f, 0.0], [0.0, 0.0]])


def test_compound_pendulum_period():
    dt, phi0 = 1e-3, 0.05
    e = engine("off", dt, fixed_hip=True)
    q = np.zeros(8)
    q[1], q[2] = 1.5, phi0
    e.set_state(q, np.zeros(8))
    inertia = SPEC.leg_inertia_about_hip
    md = SPEC.leg_mass * SPEC.leg_com + SPEC.foot_mass * SPEC.foot_offset
    period = 2 * math.pi * math.sqrt(inertia / (md * SPEC.gravity))
    n = int(4.2 * period / dt)
    phi = np.empty(n)
    for k in range(n):
        e.step(Z4, Z4, None)
        phi[k] = e.get_state()[0][2]
    i = np.where((phi[:-1] > 0) & (phi[1:] <= 0))[0]
    tc = (i + 1 + phi[i] / (phi[i] - phi[i + 1])) * dt
    assert np.diff(tc).mean() == pytest.approx(period, rel=5e-3)
    qf = e.get_state()[0]
    assert qf[0] == 0.0 and qf[1] == 1.5 and qf[3] == 0.0  # hip pinned, other leg at rest


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_double_stance_carries_body_weight(mode):
    dt, th = 1e-4, 0.3
    e = engine(mode, dt)
    law = ContactLaw(ContactParams(), Ground())
    bw = SPEC.body_weight
    q = np.zeros(8)
    q[2], q[3] = th, -th
    q[1] = SPEC.foot_offset * math.cos(th) - bw / (2 * ContactParams().k)
    e.set_state(q, np.zeros(8))
    forces = np.zeros((2, 2))
    grf, jf = [], []
    for _ in range(8000):
        if mode == "shared":
            pos, vel = e.foot_state()
            for i in (0, 1):
                forces[i] = law.force(pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1])[:2]
        e.step(Z4, Z4, forces if mode == "shared" else None)
        grf.append(e.foot_grf())
        jf.append(e.joint_forces())
    grf, jf = np.mean(grf[-1000:], axis=0), np.mean(jf[-1000:], axis=0)
    assert grf[:, 1].sum() == pytest.approx(bw, rel=5e-3)
    # at rest the ankle holds its foot against the ground force F and the foot's weight,
    # the knee the shank too: slide force = −(F + m g)·u along the leg axis u
    g = SPEC.gravity
    for i in (0, 1):
        phi = e.get_state()[0][2 + i]
        u = np.array([math.sin(phi), -math.cos(phi)])
        ankle = -(grf[i] + [0.0, -SPEC.foot_mass * g]) @ u
        knee = ankle - SPEC.half_bar_mass * g * math.cos(phi)
        assert ankle > 150.0
        assert jf[2 + i] == pytest.approx(ankle, rel=1e-3)
        assert jf[i] == pytest.approx(knee, rel=1e-3)


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_prescribed_slides_land_on_target_and_runs_are_deterministic(mode):
    scen = load_scenario("slope")  # knees move too
    a = run("dart", scen, mode, duration=0.4, stop_on_fall=False)
    b = run("dart", scen, mode, duration=0.4, stop_on_fall=False)
    assert a.status == "walking", a.reason
    target, _ = JointProgram(scen.gait, scen.body, scen.ground).arrays(a.t)
    assert np.abs(a.q[1:, 4:] - target[1:]).max() < 1e-12
    assert np.ptp(a.q[:, 4]) > 1e-3  # the knee program really moved
    for field in ("q", "qd", "grf", "joint_force"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert np.all(np.isfinite(a.joint_force))


def test_native_grf_is_on_the_right_foot_and_upward():
    """Stance on leg 0 only: the native contact force is reported on foot 0, pointing up."""
    e = engine("native")
    q = np.zeros(8)
    q[1], q[3] = SPEC.foot_offset, -0.4
    e.set_state(q, np.zeros(8))
    for _ in range(200):
        e.step(Z4, Z4, None)
    grf = e.foot_grf()
    assert grf[0, 1] > 100.0 and np.all(grf[1] == 0.0)


def test_shared_mode_agrees_with_the_reference():
    scen = load_scenario("level")
    try:
        ref = run("reference", scen, "shared", duration=0.5)
    except EngineUnavailable:
        pytest.skip("no reference solver")
    rec = run("dart", scen, "shared", duration=0.5)
    assert ref.status == rec.status == "walking"
    d = np.abs(rec.q[:, :4] - ref.q[:, :4]).max(axis=0)
    assert d[0] < 1e-3 and d[1] < 1e-3  # hip, m
    assert d[2] < 1e-3 and d[3] < 1e-3  # legs, rad


def test_declared_contract():
    assert DartEngine.name == "dart"
    assert DartEngine.engine_version().startswith("dartpy ")
    assert {m.parameter for m in DartEngine.native_mapping} == {"k", "c", "mu", "v_eps",
                                                                "restitution", "law"}
    assert not dict((m.parameter, m.expressed) for m in DartEngine.native_mapping)["k"]
