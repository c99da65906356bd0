"""pymunk-specific checks of the adapter (physics against closed forms, tracking, forces)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymunk")

from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.core.state import NQ, foot_kinematics  # noqa: E402
from bipedbench.engines.base import Capability, SimSetup  # noqa: E402
from bipedbench.engines.pymunk import PymunkEngine  # noqa: E402
from bipedbench.engines.registry import get_engine  # noqa: E402
from bipedbench.scenarios.driver import run, simulate  # noqa: E402
from bipedbench.scenarios.gait import JointProgram, initial_state  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario  # noqa: E402

SPEC = BipedSpec()
CONTACT = ContactParams()


class Hold:
    """Slides held at constant offsets (knee0, knee1, ankle0, ankle1)."""

    def __init__(self, offsets=(0.0, 0.0, 0.0, 0.0)):
        self.pos = np.array(offsets, dtype=float)

    def __call__(self, t):
        return self.pos.copy(), np.zeros(4), np.zeros(4)

    def arrays(self, t):
        n = len(np.atleast_1d(t))
        return np.tile(self.pos, (n, 1)), np.zeros((n, 4))


def _setup(mode="shared", slope=0.0, dt=1e-4, fixed_hip=False):
    return SimSetup(SPEC, Ground(slope), CONTACT, mode, dt, fixed_hip)


def test_registered_and_declared():
    assert get_engine("pymunk") is PymunkEngine
    caps = PymunkEngine.capabilities
    assert Capability.NATIVE_2D in caps and Capability.SHARED_CONTACT in caps
    assert Capability.NATIVE_COMPLIANT not in caps  # pymunk's contact is rigid
    mapped = {m.parameter: m for m in PymunkEngine.native_mapping}
    assert set(mapped) == {"k", "c", "mu", "v_eps", "restitution", "law"}
    assert not mapped["k"].expressed and mapped["mu"].expressed
    assert PymunkEngine.engine_version().startswith("pymunk 7")


@pytest.mark.parametrize("mode", ["shared", "native", "off"])
def test_round_trip_is_exact_and_feet_agree(mode):
    rng = np.random.default_rng(7)
    eng = PymunkEngine(_setup(mode, slope=0.1))
    scale = np.array([3, 3, 0.8, 0.8, 0.05, 0.05, 0.05, 0.05])
    for _ in range(20):
        q, qd = rng.normal(size=NQ) * scale, rng.normal(size=NQ) * 2
        eng.set_state(q, qd)
        q2, qd2 = eng.get_state()
        np.testing.assert_allclose(q2, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd2, qd, rtol=0, atol=1e-12)
        pos, vel = eng.foot_state()
        p_ref, v_ref = foot_kinematics(q, qd, SPEC.foot_offset)
        np.testing.assert_allclose(pos, p_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vel, v_ref, rtol=0, atol=1e-12)
    assert np.all(np.isnan(eng.joint_forces()))  # no step taken yet
    eng.close()


def test_shared_law_is_evaluated_where_the_force_acts():
    """foot_state() after a step gives the foot where the next step's kick finds it."""
    scen = load_scenario("level")
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    eng = PymunkEngine(_setup("shared"))
    eng.set_state(q0, qd0)
    prog = JointProgram(scen.gait, scen.body, scen.ground)
    forces = np.array([[0.0, SPEC.body_weight], [0.0, 0.0]])
    tp, tv = prog.arrays(np.arange(1, 12) * 1e-4)
    eng.step(tp[0], tv[0], forces)
    for n in range(1, 11):
        predicted, _ = eng.foot_state()
        eng.step(tp[n], tv[n], forces)
        q, qd = eng.get_state()
        np.testing.assert_allclose(predicted, foot_kinematics(q, qd, SPEC.foot_offset)[0],
                                   rtol=0, atol=1e-12)
    np.testing.assert_array_equal(eng.foot_grf(), forces)


def test_free_fall_is_exact():
    """Read as leapfrog, pymunk's step integrates constant gravity exactly."""
    q = np.zeros(NQ)
    q[1], q[2], q[3], q[6] = 2.0, 0.2, -0.1, 0.01
    qd = np.zeros(NQ)
    qd[0] = 0.3
    sim = simulate(PymunkEngine, _setup("off"), Hold((0, 0, 0.01, 0)), q, qd, 0.5,
                   stop_on_fall=False)
    t = sim.t
    assert sim.status == "walking" and len(t) == 5000
    np.testing.assert_allclose(sim.q[:, 1], 2.0 - 0.5 * SPEC.gravity * t**2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim.qd[:, 1], -SPEC.gravity * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim.q[:, 0], 0.3 * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim.q[:, 2:], np.tile(q[2:], (len(t), 1)), rtol=0, atol=1e-9)


def test_fixed_hip_pendulum_period_and_energy():
    dt = 2e-4
    m_d = SPEC.leg_mass * SPEC.leg_com + SPEC.foot_mass * SPEC.foot_offset
    i_hip = SPEC.leg_inertia_about_hip
    period = 2 * math.pi * math.sqrt(i_hip / (m_d * SPEC.gravity))
    q = np.zeros(NQ)
    q[1], q[2] = 2.0, 0.05
    sim = simulate(PymunkEngine, _setup("off", dt=dt, fixed_hip=True), Hold(),
                   q, np.zeros(NQ), 3.2 * period, stop_on_fall=False)
    np.testing.assert_array_equal(sim.q[:, :2], np.tile(q[:2], (len(sim.t), 1)))
    np.testing.assert_array_equal(sim.q[:, 3], 0.0)  # the other leg hangs at rest
    phi = sim.q[:, 2]
    k = np.where((phi[:-1] < 0) & (phi[1:] >= 0))[0]
    crossings = sim.t[k] - phi[k] / (phi[k + 1] - phi[k]) * dt
    measured = np.diff(crossings).mean()
    assert len(crossings) >= 3
    assert abs(measured / period - 1) < 5e-3
    energy = 0.5 * i_hip * sim.qd[:, 2] ** 2 + m_d * SPEC.gravity * (1 - np.cos(phi))
    assert np.abs(energy / energy[0] - 1).max() < 1e-6


def test_hanging_legs_joint_force_signs():
    """Legs hanging at rest: the slides pull shank and foot towards the hip (negative)."""
    q = np.zeros(NQ)
    q[1] = 2.0
    sim = simulate(PymunkEngine, _setup("off", fixed_hip=True), Hold(), q,
                   np.zeros(NQ), 0.01, stop_on_fall=False)
    g = SPEC.gravity
    knee = -(SPEC.half_bar_mass + SPEC.foot_mass) * g
    ankle = -SPEC.foot_mass * g
    np.testing.assert_allclose(sim.joint_force[-1], [knee, knee, ankle, ankle], atol=1e-6)


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_double_stance_carries_body_weight(mode):
    phi = 0.3
    q = np.zeros(NQ)
    q[2], q[3] = phi, -phi
    q[1] = SPEC.foot_offset * math.cos(phi) - SPEC.body_weight / (2 * CONTACT.k)
    sim = simulate(PymunkEngine, _setup(mode), Hold(), q, np.zeros(NQ), 0.5,
                   stop_on_fall=False)
    assert sim.status == "walking"
    fz = sim.grf[-500:, :, 1].sum(axis=1).mean()
    assert abs(fz / SPEC.body_weight - 1) < 5e-3
    # each ankle holds its foot against the ground: statics of the foot body
    grf = sim.grf[-1]
    for i, p in enumerate((phi, -phi)):
        u = np.array([math.sin(p), -math.cos(p)])
        expected = -(grf[i] + SPEC.foot_mass * np.array([0.0, -SPEC.gravity])) @ u
        assert sim.joint_force[-1, 2 + i] > 0.3 * SPEC.body_weight
        assert abs(sim.joint_force[-1, 2 + i] - expected) < 0.5


@pytest.mark.parametrize("name,mode,tol", [
    ("level", "shared", 1e-6), ("slope", "shared", 1e-6), ("slope", "native", 1e-5),
])
def test_prescribed_slides_track_the_program(name, mode, tol):
    scen = load_scenario(name)
    rec = run("pymunk", scen, mode, duration=0.5, record_dt=1e-4)
    assert rec.status == "walking", rec.reason
    pos, _ = JointProgram(scen.gait, scen.body, scen.ground).arrays(rec.t)
    assert np.abs(rec.q[:, 4:] - pos).max() < tol
    if mode == "native":
        assert rec.grf[:, :, 1].max() > 0.5 * SPEC.body_weight  # the stance foot is loaded


def test_runs_are_bit_identical_and_set_state_resets():
    scen = load_scenario("slope")
    a = run("pymunk", scen, "native", duration=0.1)
    b = run("pymunk", scen, "native", duration=0.1)
    for f in ("q", "qd", "grf", "joint_force"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    # one adapter, restarted from the same state, repeats itself exactly
    eng = PymunkEngine(_setup("native", slope=0.2))
    prog = JointProgram(scen.gait, scen.body, scen.ground)
    outs = []
    for _ in range(2):
        eng.set_state(a.q[0], a.qd[0])
        for n in range(200):
            tp, tv, _ = prog((n + 1) * 1e-4)
            eng.step(tp, tv, None)
        outs.append(np.concatenate(eng.get_state()))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_agrees_with_reference_solver():
    try:
        get_engine("reference")
    except Exception:  # noqa: BLE001 - the reference is optional here
        pytest.skip("reference solver unavailable")
    scen = load_scenario("level")
    ref = run("reference", scen, "shared", duration=0.3, record_dt=1e-4)
    pm = run("pymunk", scen, "shared", duration=0.3, record_dt=1e-4)
    n = min(len(ref.t), len(pm.t))
    assert n == 3000
    d = np.abs(ref.q[:n] - pm.q[:n])
    assert d[:, :2].max() < 1e-4  # m (measured 3.8e-5)
    assert d[:, 2:4].max() < 4e-4  # rad (measured 1.8e-4)


# --- the compass-gait spec: needle-like leg halves (I = 2.5e-5 kg m² at 0.5 m), a 1 g foot ---
def test_solver_iterations_follow_the_leg_halves_conditioning():
    from bipedbench.engines.pymunk_model import ITERATIONS, solver_iterations

    assert solver_iterations(SPEC, ITERATIONS) == ITERATIONS  # the paper's biped: unchanged
    assert solver_iterations(load_scenario("compass-gait").body, ITERATIONS) >= 900


def test_compass_spec_stands_still():
    """Regression: with 20 Gauss–Seidel iterations this double stance (legs vertical on the
    3° slope) blew up within 1 ms ("fell: leg 1 at 1.500 rad" after 9 steps). Now it follows
    the reference's slow tip-over to 1e-6. Both feet carry load (``touchdown = "ahead"``: the
    scenario's ``release`` would lift one at the start)."""
    scen = load_scenario("compass-gait").with_overrides({"contact.touchdown": "ahead"})
    rec = run("pymunk", scen, "shared", duration=0.2, record_dt=1e-3)
    ref = run("reference", scen, "shared", duration=0.2, record_dt=1e-3)
    assert rec.status == "walking", rec.reason
    assert np.all(np.isfinite(rec.q))
    assert np.max(np.abs(rec.q[:, 2:4])) < 5e-4
    assert np.max(np.abs(rec.q[:, :4] - ref.q[:, :4])) < 1e-6


def test_compass_step_matches_reference():
    """One passive compass step from the published cycle's touchdown: pymunk vs the
    engine-free reference (MuJoCo differs from it by 2e-3 s and 0.06 rad/s here)."""
    from bipedbench.studies.validation.compass_map import EngineCompassMap, seed_section
    from bipedbench.studies.validation.rigid_compass import RigidCompass

    scen = load_scenario("compass-gait")
    s = seed_section(RigidCompass.published().limit_cycle(), scen)
    ref = EngineCompassMap("reference", scen).step(s)
    out = EngineCompassMap("pymunk", scen).step(s)
    assert ref.ok and out.ok, out.reason
    assert out.period == pytest.approx(ref.period, abs=3e-3)
    assert out.theta == pytest.approx(ref.theta, abs=2e-3)
    d = np.abs(out.s_next - ref.s_next)
    assert np.max(d[:3]) < 2e-3  # h, angles
    assert np.max(d[3:]) < 0.1  # rates


def test_close_empties_the_space():
    eng = PymunkEngine(_setup())
    eng.step(np.zeros(4), np.zeros(4), np.zeros((2, 2)))
    space = eng.space
    eng.close()
    assert not space.bodies and not space.constraints
