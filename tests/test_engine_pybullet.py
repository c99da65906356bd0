"""PyBullet-specific checks: the URDF it loads, its exact discrete dynamics, contact, signs."""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pb = pytest.importorskip("pybullet")

from bipedbench.core.contact import ContactLaw  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.engines.base import SimSetup  # noqa: E402
from bipedbench.engines.pybullet import PybulletEngine  # noqa: E402
from bipedbench.export.urdf import JOINT_NAMES, to_urdf  # noqa: E402
from bipedbench.scenarios.driver import run  # noqa: E402
from bipedbench.scenarios.gait import JointProgram, initial_state  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario  # noqa: E402

SPEC = BipedSpec()
CONTACT = ContactParams()


def make(mode="off", dt=1e-4, slope=0.0, fixed_hip=False, spec=SPEC):
    return PybulletEngine(SimSetup(spec, Ground(slope), CONTACT, mode, dt, fixed_hip))


# --- the URDF ------------------------------------------------------------------------------
def test_urdf_text_carries_the_spec_masses():
    spec = BipedSpec(torso_mass=30.0, leg_mass=8.0, foot_mass=1.5)
    root = ET.fromstring(to_urdf(spec))
    masses = {link.get("name"): float(link.find("inertial/mass").get("value"))
              for link in root.iter("link")}
    assert sum(masses.values()) == pytest.approx(spec.total_mass, abs=1e-12)
    assert masses["torso"] == spec.torso_mass and masses["slide_x"] == 0.0
    assert masses["foot0"] == spec.foot_mass and masses["thigh1"] == spec.leg_mass / 2
    assert [j.get("name") for j in root.iter("joint")] == [
        "root_x", "root_z", "hip0", "knee0", "ankle0", "hip1", "knee1", "ankle1"]
    reg = ET.fromstring(to_urdf(spec, regularize=1e-6))
    total = sum(float(link.find("inertial/mass").get("value")) for link in reg.iter("link"))
    assert total == pytest.approx(spec.total_mass, abs=1e-12)
    with pytest.raises(ValueError):
        to_urdf(spec, regularize=-1.0)


def test_exported_urdf_loads_in_pybullet_with_spec_masses_and_inertias():
    spec = BipedSpec(leg_inertia=0.9)
    cid = pb.connect(pb.DIRECT)
    try:
        fd, path = tempfile.mkstemp(suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(to_urdf(spec))
        body = pb.loadURDF(path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=cid)
        os.unlink(path)
        info = {pb.getJointInfo(body, j, physicsClientId=cid)[12].decode():
                pb.getDynamicsInfo(body, j, physicsClientId=cid)
                for j in range(pb.getNumJoints(body, physicsClientId=cid))}
        total = sum(d[0] for d in info.values())
        assert total == pytest.approx(spec.total_mass, abs=1e-12)
        seg = {s[0]: s for s in spec.segments()}
        for leg in (0, 1):
            for part in ("thigh", "shank"):
                mass, inertia, com = (info[f"{part}{leg}"][k] for k in (0, 2, 3))
                assert mass == pytest.approx(seg[part][1], abs=1e-12)
                assert inertia[1] == pytest.approx(seg[part][3], rel=1e-12)  # about y
                assert com == pytest.approx((0.0, 0.0, -seg[part][2]), abs=1e-12)
            assert info[f"foot{leg}"][0] == spec.foot_mass
    finally:
        pb.disconnect(physicsClientId=cid)


# --- state and integration -----------------------------------------------------------------
def test_set_get_state_round_trip_is_exact():
    e = make()
    q = np.array([0.123, 1.234, 0.31, -0.27, 0.011, -0.013, 0.021, -0.017])
    qd = np.array([0.5, -0.1, 1.3, -0.7, 0.05, -0.04, 0.2, -0.3])
    e.set_state(q, qd)
    q2, qd2 = e.get_state()
    e.close()
    assert np.abs(q2 - q).max() <= 1e-12 and np.abs(qd2 - qd).max() <= 1e-12


def test_free_fall_is_exact_semi_implicit_euler():
    dt, n, z0 = 1e-4, 2000, 1.3
    e = make(dt=dt)
    q = np.array([0.0, z0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0])
    e.set_state(q, np.zeros(8))
    zero = np.zeros(4)
    for _ in range(n):
        e.step(zero, zero, None)
    qn, _ = e.get_state()
    jf = e.joint_forces()
    e.close()
    g, t = SPEC.gravity, n * dt
    assert qn[1] == pytest.approx(z0 - g * dt * dt * n * (n + 1) / 2, abs=1e-11)
    # the continuous parabola differs by exactly the first-order term ½·g·t·dt
    assert qn[1] - (z0 - 0.5 * g * t * t) == pytest.approx(-0.5 * g * t * dt, abs=1e-11)
    assert np.abs(qn[2:4] - q[2:4]).max() < 1e-12  # no damping, no spurious torque
    assert np.abs(jf).max() < 1e-9  # weightless slides carry nothing


def test_fixed_hip_pendulum_period_and_energy():
    dt = 1e-3
    e = make(dt=dt, fixed_hip=True)
    e.set_state(np.array([0.0, 1.5, 0.05, 0, 0, 0, 0, 0.0]), np.zeros(8))
    I_hip = SPEC.leg_inertia_about_hip
    md = SPEC.leg_mass * SPEC.leg_com + SPEC.foot_mass * SPEC.foot_offset
    T0 = 2 * math.pi * math.sqrt(I_hip / (md * SPEC.gravity))
    n = int(2.2 * T0 / dt)
    phi, w = np.empty(n), np.empty(n)
    zero = np.zeros(4)
    for k in range(n):
        e.step(zero, zero, None)
        q, qd = e.get_state()
        phi[k], w[k] = q[2], qd[2]
    e.close()
    assert abs(q[0]) < 1e-15 and abs(q[1] - 1.5) < 1e-15  # the hip held
    down = np.where((phi[:-1] > 0) & (phi[1:] <= 0))[0]
    tc = (down + 1 + phi[down] / (phi[down] - phi[down + 1])) * dt
    assert np.diff(tc).mean() == pytest.approx(T0, rel=5e-3)
    energy = 0.5 * I_hip * w**2 - md * SPEC.gravity * np.cos(phi)
    # symplectic Euler: the energy oscillates (O(dt)) but does not drift
    assert np.ptp(energy) < 1e-2 * md * SPEC.gravity * (1 - math.cos(0.05))


def test_joint_force_sign_convention_hanging_leg():
    e = make(fixed_hip=True)
    e.set_state(np.array([0.0, 1.5, 0, 0, 0, 0, 0, 0.0]), np.zeros(8))
    for _ in range(5):
        e.step(np.zeros(4), np.zeros(4), None)
    jf = e.joint_forces()
    e.close()
    g, mf, ms = SPEC.gravity, SPEC.foot_mass, SPEC.half_bar_mass
    # the slides pull the hanging outer bodies towards the hip: negative
    assert jf[2:] == pytest.approx([-mf * g] * 2, rel=1e-9)
    assert jf[:2] == pytest.approx([-(mf + ms) * g] * 2, rel=1e-9)


def _hand_step(q, v, tp, dt, F):
    """One semi-implicit Euler step of the walker with exactly landed slides (hip free)."""
    (_, mt, dt0, It), (_, ms, ds0, Is), (_, mf, s0, _) = SPEC.segments()
    M, g = SPEC.total_mass, SPEC.gravity
    a_s = ((tp - q[4:]) / dt - v[4:]) / dt
    A = np.zeros((4, 4))
    b = np.zeros(4)
    A[0, 0] = A[1, 1] = M
    b[1] = -M * g
    for i in (0, 1):
        phi, om = q[2 + i], v[2 + i]
        u = np.array([math.sin(phi), -math.cos(phi)])
        w = np.array([math.cos(phi), math.sin(phi)])
        d = [dt0, ds0 + q[4 + i], s0 + q[4 + i] + q[6 + i]]
        dd = [0.0, v[4 + i], v[4 + i] + v[6 + i]]
        ddd = [0.0, a_s[i], a_s[i] + a_s[2 + i]]
        m, inertia = [mt, ms, mf], [It, Is, 0.0]
        S1 = sum(mm * x for mm, x in zip(m, d, strict=True))
        S2 = sum(mm * x * x + ii for mm, x, ii in zip(m, d, inertia, strict=True))
        P1 = sum(mm * x for mm, x in zip(m, dd, strict=True))
        P2 = sum(mm * x for mm, x in zip(m, ddd, strict=True))
        Q = sum(mm * x * y for mm, x, y in zip(m, d, dd, strict=True))
        A[0:2, 2 + i] = S1 * w
        b[0:2] += F[i] - (P2 - S1 * om**2) * u - 2 * P1 * om * w
        A[2 + i, 0:2] = S1 * w
        A[2 + i, 2 + i] = S2
        b[2 + i] = -2 * Q * om - S1 * g * math.sin(phi) + d[2] * (w @ F[i])
    v = v.copy()
    v[:4] += np.linalg.solve(A, b) * dt
    v[4:] += a_s * dt
    return q + v * dt, v


def test_external_foot_force_matches_hand_written_integrator():
    """A held foot force must act at the foot point: no spurious torque (PyBullet's stale
    link transform would add ~F·|v|·dt of it if the true foot position were passed)."""
    scen = load_scenario("level")
    dt = 1e-4
    e = make("shared", dt=dt)
    q, v = initial_state(SPEC, scen.gait, scen.ground, CONTACT)
    e.set_state(q, v)
    prog = JointProgram(scen.gait, SPEC, scen.ground)
    F = np.array([[30.0, 400.0], [-5.0, 60.0]])
    worst = 0.0
    for k in range(300):
        tp = prog((k + 1) * dt)[0]
        e.step(tp, np.zeros(4), F)
        q, v = _hand_step(q, v, tp, dt, F)
        qe, ve = e.get_state()
        worst = max(worst, np.abs(qe - q).max(), np.abs(ve - v).max() * dt)
    e.close()
    assert worst < 1e-13


# --- driver runs ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["level", "slope"])
@pytest.mark.parametrize("mode", ["shared", "native"])
def test_walk_tracks_the_program(name, mode):
    scen = load_scenario(name)
    rec = run("pybullet", scen, mode, duration=0.4)
    assert rec.status == "walking", rec.reason
    tp, _ = JointProgram(scen.gait, scen.body, scen.ground).arrays(rec.t)
    assert np.abs(rec.q[:, 4:] - tp).max() < 1e-8
    assert np.isfinite(rec.joint_force).all()
    assert rec.grf[:, 0, 1].max() > 0.5 * scen.body.body_weight  # the stance foot carries


def test_runs_are_bit_identical():
    scen = load_scenario("slope")
    a = run("pybullet", scen, "native", duration=0.2)
    b = run("pybullet", scen, "native", duration=0.2)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.grf, b.grf)


# --- static double stance ------------------------------------------------------------------
def _stance(mode, slope, settle=0.5, dt=1e-4, phi=0.3):
    ground = Ground(slope)
    e = make(mode, dt=dt, slope=slope)
    law = ContactLaw(CONTACT, ground)
    delta = SPEC.body_weight / (2 * CONTACT.k)
    nx, nz = ground.normal
    p = (phi + slope, -phi + slope)  # both feet equally far from the ground line
    hn = -delta + SPEC.foot_offset * (nx * -math.sin(p[0]) + nz * math.cos(p[0]))
    e.set_state(np.array([hn * nx, hn * nz, p[0], p[1], 0, 0, 0, 0]), np.zeros(8))
    F = np.zeros((2, 2))
    zero = np.zeros(4)
    n = int(round(settle / dt))
    total = np.zeros(2)
    for k in range(n):
        if mode == "shared":
            pos, vel = e.foot_state()
            for i in (0, 1):
                F[i, 0], F[i, 1], _ = law.force(pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1])
            e.step(zero, zero, F)
        else:
            e.step(zero, zero, None)
        if k >= n - 500:
            total += e.foot_grf().sum(axis=0) / 500
    pen = [law.penetration(*pt) for pt in e.foot_state()[0]]
    e.close()
    return total, pen


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_double_stance_carries_body_weight(mode):
    total, pen = _stance(mode, 0.0)
    bw = SPEC.body_weight
    assert total[1] == pytest.approx(bw, rel=5e-3)
    assert abs(total[0]) < 1e-3 * bw
    if mode == "native":  # contactStiffness is a true N/m law: δ = (BW/2)/k
        assert pen == pytest.approx([bw / (2 * CONTACT.k)] * 2, rel=1e-6)


def test_native_friction_holds_on_a_slope_with_the_right_sign():
    total, _ = _stance("native", 0.2)
    bw = SPEC.body_weight
    assert total[1] == pytest.approx(bw, rel=5e-3)
    assert abs(total[0]) < 5e-3 * bw  # friction cancels the downhill pull


def test_declared_mapping_covers_every_parameter():
    params = {m.parameter for m in PybulletEngine.native_mapping}
    assert params == {"k", "c", "mu", "v_eps", "restitution", "law"}
    assert PybulletEngine.engine_version().startswith("pybullet ")
    assert len(JOINT_NAMES) == 8
