"""MuJoCo-specific checks of the adapter and of the MJCF export (fast: a few seconds)."""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from bipedbench.core.contact import ContactLaw  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.engines.base import Capability, SimSetup  # noqa: E402
from bipedbench.engines.mujoco import MujocoEngine  # noqa: E402
from bipedbench.export.mjcf import foot_inv_weight, native_contact_params, to_mjcf  # noqa: E402
from bipedbench.scenarios.driver import run  # noqa: E402
from bipedbench.scenarios.gait import JointProgram  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario  # noqa: E402

SPEC = BipedSpec()
CP = ContactParams()
BW = SPEC.body_weight
ZERO4 = np.zeros(4)


def engine(mode: str = "shared", dt: float = 1e-4, slope: float = 0.0, fixed: bool = False):
    return MujocoEngine(SimSetup(SPEC, Ground(slope), CP, mode, dt, fixed_hip=fixed))


@pytest.mark.parametrize("mode", ["shared", "native", "off"])
@pytest.mark.parametrize("fixed", [False, True])
def test_export_loads_with_the_spec_masses_and_inertias(mode, fixed):
    m = mujoco.MjModel.from_xml_string(to_mjcf(SPEC, Ground(0.1), mode, 1e-4, fixed))
    d = mujoco.MjData(m)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    assert m.nq == (6 if fixed else 8) and m.neq == 4 and m.nu == 0
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert m.npair == (2 if mode == "native" else 0)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)
    assert np.all(m.dof_frictionloss == 0) and np.all(m.jnt_stiffness == 0)
    assert math.isclose(m.body_subtreemass[0], SPEC.total_mass, rel_tol=1e-12)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    phi0 = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "phi0")]
    # one leg with its foot about the hip (compound pendulum inertia); point-mass eps 1e-11
    assert math.isclose(M[phi0, phi0], SPEC.leg_inertia_about_hip, rel_tol=1e-10)
    if not fixed:
        assert math.isclose(M[0, 0], SPEC.total_mass, rel_tol=1e-12)
        assert math.isclose(M[1, 1], SPEC.total_mass, rel_tol=1e-12)


def test_kinematics_signs_match_the_conventions():
    """φ > 0 puts the foot ahead; slides are positive outward; foot body COM = foot point."""
    eng = engine()
    m, d = eng.model, eng.data
    q = np.array([0.1, 1.2, 0.3, -0.2, 0.02, -0.01, 0.03, 0.01])
    eng.set_state(q, np.zeros(8))
    pos, _ = eng.foot_state()
    for i in (0, 1):
        s = SPEC.foot_offset + q[4 + i] + q[6 + i]
        want = (q[0] + s * math.sin(q[2 + i]), q[1] - s * math.cos(q[2 + i]))
        assert np.allclose(pos[i], want, atol=1e-14)
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"foot{i}")
        assert np.allclose(d.xipos[body][[0, 2]], want, atol=1e-12)
    assert pos[0, 0] > q[0] > pos[1, 0]


def test_round_trip_is_exact_in_every_mode():
    rng = np.random.default_rng(7)
    for mode in ("shared", "native", "off"):
        for fixed in (False, True):
            eng = engine(mode, slope=0.1, fixed=fixed)
            for _ in range(5):
                q, qd = rng.normal(size=8), rng.normal(size=8)
                if fixed:
                    qd[:2] = 0.0
                eng.set_state(q, qd)
                q2, qd2 = eng.get_state()
                assert np.array_equal(q2, q) and np.array_equal(qd2, qd)
    with pytest.raises(ValueError):
        engine(fixed=True).set_state(np.zeros(8), np.ones(8))


def test_free_fall_is_semi_implicit_euler_exactly():
    """z_n = z0 − g·t_n·(t_n + h)/2: MuJoCo's integrator, exactly; O(g·h·t/2) from the ODE."""
    dt = 1e-4
    eng = engine("off", dt)
    q = np.zeros(8)
    q[1] = 2.0
    eng.set_state(q, np.zeros(8))
    n = 2000
    for _ in range(n):
        eng.step(ZERO4, ZERO4, None)
    t = n * dt
    z = eng.get_state()[0][1]
    assert abs(z - (2.0 - 0.5 * SPEC.gravity * t * (t + dt))) < 1e-12
    assert abs(z - (2.0 - 0.5 * SPEC.gravity * t * t)) < 0.5 * SPEC.gravity * dt * t * 1.001


def test_shared_force_acts_at_the_foot_point():
    """Hip fixed, leg vertical: a forward force F at the foot gives dφ/dt = h·F·s0/I_hip."""
    dt, F = 1e-4, 10.0
    eng = engine("shared", dt, fixed=True)
    q = np.zeros(8)
    q[1] = 2.0
    eng.set_state(q, np.zeros(8))
    eng.step(ZERO4, ZERO4, np.array([[F, 0.0], [0.0, 0.0]]))
    qd = eng.get_state()[1]
    want = dt * F * SPEC.foot_offset / SPEC.leg_inertia_about_hip
    assert math.isclose(qd[2], want, rel_tol=1e-6)
    assert abs(qd[3]) < 1e-15
    assert np.array_equal(eng.foot_grf(), [[F, 0.0], [0.0, 0.0]])


def _stance(mode: str, T: float = 0.5, dt: float = 1e-4):
    """Double stance at ±0.3 rad, each foot pressed in by BW/(2k), at rest, for T."""
    eng = engine(mode, dt)
    law = ContactLaw(CP, Ground())
    q = np.zeros(8)
    q[2], q[3] = 0.3, -0.3
    q[1] = SPEC.foot_offset * math.cos(0.3) - BW / (2 * CP.k)
    eng.set_state(q, np.zeros(8))
    ff = np.zeros((2, 2))
    n, tail = int(round(T / dt)), int(round(0.05 / dt))
    grf = np.empty((n, 2, 2))
    jf = np.empty((n, 4))
    for i in range(n):
        if mode == "shared":
            pos, vel = eng.foot_state()
            for j in (0, 1):
                ff[j] = law.force(pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1])[:2]
            eng.step(ZERO4, ZERO4, ff)
        else:
            eng.step(ZERO4, ZERO4, None)
        grf[i], jf[i] = eng.foot_grf(), eng.joint_forces()
    return eng, grf[-tail:].mean(axis=0), jf[-tail:].mean(axis=0)


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_double_stance_carries_body_weight(mode):
    eng, grf, jf = _stance(mode)
    assert abs(grf[:, 1].sum() / BW - 1) < 1e-3
    assert abs(grf[:, 0].sum()) < 1e-3 * BW
    # native k is in N/m: the same static penetration as the shared law
    pos, _ = eng.foot_state()
    assert np.allclose(pos[:, 1], -BW / (2 * CP.k), rtol=2e-3)
    # the slides carry the load: ankle = −GRF·u − m_f g cos φ, knee adds the shank
    q = eng.get_state()[0]
    for i in (0, 1):
        u = np.array([math.sin(q[2 + i]), -math.cos(q[2 + i])])
        c = math.cos(q[2 + i])
        ankle = -grf[i] @ u - SPEC.foot_mass * SPEC.gravity * c
        knee = ankle - SPEC.half_bar_mass * SPEC.gravity * c
        assert math.isclose(jf[2 + i], ankle, rel_tol=2e-3)
        assert math.isclose(jf[i], knee, rel_tol=2e-3)


def test_native_friction_is_the_mapped_viscous_slope():
    """Sliding slower than the cone limit: F_t = −c_t·v at the contact point (end of step)."""
    eng = engine("native")
    q = np.zeros(8)
    q[1] = SPEC.foot_offset - BW / (2 * CP.k)
    qd = np.zeros(8)
    qd[0] = 1e-3
    eng.set_state(q, qd)
    eng.step(ZERO4, ZERO4, None)
    grf = eng.foot_grf()
    q, qd = eng.get_state()
    v_contact = qd[0] + (SPEC.foot_offset + SPEC.foot_radius) * qd[2]  # sphere rolls with leg
    assert math.isclose(-grf[0, 0] / v_contact, eng.native.c_friction, rel_tol=1e-3)
    assert math.isclose(eng.native.c_friction, CP.mu * BW / CP.v_eps)


def test_native_ground_is_tilted_and_shifted_by_the_radius():
    slope, delta = 0.2, 1e-3
    eng = engine("native", slope=slope)
    n = np.array(Ground(slope).normal)
    q = np.zeros(8)
    s = SPEC.foot_offset
    q[0], q[1] = -delta * n[0], -delta * n[1] + s  # foot 0 (vertical leg) at −δ·n
    q[3] = 1.0  # leg 1 swung clear
    eng.set_state(q, np.zeros(8))
    d = eng.data
    assert d.ncon == 1
    assert math.isclose(d.contact.dist[0], -delta, rel_tol=1e-9)
    assert np.allclose(d.contact.frame[0, :3], [n[0], 0.0, n[1]], atol=1e-12)


def test_native_mapping_uses_the_compiled_inverse_weight():
    inv = foot_inv_weight(SPEC)
    eng = engine("native")
    foot = mujoco.mj_name2id(eng.model, mujoco.mjtObj.mjOBJ_BODY, "foot0")
    assert inv == eng.model.body_invweight0[foot, 0] == eng.native.inv_weight
    nat = native_contact_params(CP, BW, inv, 1e-4)
    assert np.allclose(eng.model.pair_solref, [nat.solref, nat.solref])
    assert {m.parameter for m in MujocoEngine.native_mapping} == {
        "k", "c", "mu", "v_eps", "restitution", "law"}


def test_pendulum_period_with_fixed_hip():
    dt, th0 = 1e-3, 0.05
    eng = engine("off", dt, fixed=True)
    q = np.zeros(8)
    q[1], q[2] = 2.0, th0
    eng.set_state(q, np.zeros(8))
    md = SPEC.leg_mass * SPEC.leg_com + SPEC.foot_mass * SPEC.foot_offset
    T0 = 2 * math.pi * math.sqrt(SPEC.leg_inertia_about_hip / (md * SPEC.gravity))
    phi = [th0]
    for _ in range(int(2.2 * T0 / dt)):
        eng.step(ZERO4, ZERO4, None)
        phi.append(eng.get_state()[0][2])
    phi = np.array(phi)
    i = np.where((phi[:-1] > 0) & (phi[1:] <= 0))[0]
    tc = (i + phi[i] / (phi[i] - phi[i + 1])) * dt
    T = np.diff(tc).mean()
    assert abs(T / (T0 * (1 + th0**2 / 16)) - 1) < 1e-3


@pytest.mark.parametrize("scen", ["level", "slope"])
@pytest.mark.parametrize("mode", ["shared", "native"])
def test_walk_tracks_the_program_and_is_deterministic(scen, mode):
    sc = load_scenario(scen)
    a = run("mujoco", sc, mode, duration=0.3)
    b = run("mujoco", sc, mode, duration=0.3)
    assert a.status == "walking", a.reason
    tp, _ = JointProgram(sc.gait, sc.body, sc.ground).arrays(a.t)
    assert np.abs(a.q[:, 4:8] - tp).max() < 1e-7
    for f in ("q", "qd", "grf", "joint_force"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert np.all(np.isfinite(a.joint_force))


def test_declared_capabilities():
    caps = MujocoEngine.capabilities
    for c in (Capability.SHARED_CONTACT, Capability.NATIVE_CONTACT, Capability.NO_CONTACT,
              Capability.FIXED_HIP, Capability.JOINT_FORCES, Capability.DETERMINISTIC):
        assert c in caps
    assert Capability.CONTINUOUS not in caps and Capability.NATIVE_2D not in caps
    assert MujocoEngine.engine_version() == f"mujoco {mujoco.__version__}"
