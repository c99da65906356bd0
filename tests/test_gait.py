import math

import numpy as np
import pytest

from bipedbench.core.contact import ContactLaw
from bipedbench.core.spec import ContactParams, Ground
from bipedbench.core.state import foot_kinematics
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import load_scenario


@pytest.mark.parametrize("name", ["level", "slope"])
@pytest.mark.parametrize("phi0", [0.0, 0.1])
def test_initial_state_stance_foot_at_origin_and_at_rest(name, phi0):
    s = load_scenario(name, [f"gait.phi0={phi0}", "gait.phi_sw=-0.2"])
    q, qd = initial_state(s.body, s.gait, s.ground, s.contact)
    pos, vel = foot_kinematics(q, qd, s.body.foot_offset)
    delta0 = s.body.total_mass * s.body.gravity / s.contact.k
    nx, nz = s.ground.normal
    np.testing.assert_allclose(pos[0], [-delta0 * nx, -delta0 * nz], atol=1e-15)
    np.testing.assert_allclose(vel[0], [0.0, 0.0], atol=1e-14)
    assert qd[0] == s.gait.v0
    assert vel[1, 0] == pytest.approx(s.gait.v_sw)
    law = ContactLaw(s.contact, s.ground)
    assert law.force(*pos[0], *vel[0])[2] == pytest.approx(s.body.body_weight)


def test_programs_relabel_after_one_step():
    """With ratio 3 the ankle and knee programs of leg 1 at t + T_step equal leg 0's at t."""
    s = load_scenario("slope")
    prog = JointProgram(s.gait, s.body, s.ground)
    T = s.gait.T_step
    for t in np.linspace(0, 2 * T, 7):
        p, v, a = prog(t)
        p2, v2, a2 = prog(t + T)
        np.testing.assert_allclose(p2[[1, 0, 3, 2]], p, atol=1e-14)
        np.testing.assert_allclose(v2[[1, 0, 3, 2]], v, atol=1e-12)


def test_program_derivatives_are_consistent():
    s = load_scenario("slope")
    prog = JointProgram(s.gait, s.body, s.ground)
    h = 1e-6
    for t in (0.1, 0.77):
        p0, v0, a0 = prog(t)
        pp, vp, _ = prog(t + h)
        pm, vm, _ = prog(t - h)
        np.testing.assert_allclose((pp - pm) / (2 * h), v0, atol=1e-7)
        np.testing.assert_allclose((vp - vm) / (2 * h), a0, atol=1e-5)
    pos, vel = prog.arrays(np.array([0.1, 0.77]))
    np.testing.assert_allclose(pos[1], prog(0.77)[0])


def test_knee_amplitude_from_geometry():
    """x = 2 s0 tan θ tan α makes both feet lie on the slope at ±θ (DESIGN §3)."""
    s = load_scenario("slope")
    prog = JointProgram(s.gait, s.body, s.ground)
    x = 2 * prog.knee_amp
    th, al, s0 = s.gait.theta, s.ground.slope, s.body.foot_offset
    L_r, L_f = s0 + x / 2, s0 - x / 2
    assert (L_r - L_f) * math.cos(th) == pytest.approx((L_r + L_f) * math.sin(th) * math.tan(al))


def test_contact_law():
    law = ContactLaw(ContactParams(), Ground())
    assert law.force(0.0, 0.01, 0.0, -1.0) == (0.0, 0.0, 0.0)  # above ground
    fx, fz, fn = law.force(0.0, -0.001, 0.0, 0.0)
    assert (fx, fz, fn) == (0.0, pytest.approx(200.0), pytest.approx(200.0))
    assert law.force(0.0, -0.001, 0.0, 1.0)[2] == 0.0  # leaving fast: never pulls
    fx, _, fn = law.force(0.0, -0.001, 1.0, 0.0)
    assert fx == pytest.approx(-0.9 * fn * math.tanh(100.0))
    slope = ContactLaw(ContactParams(), Ground(slope=0.3))
    nx, nz = Ground(slope=0.3).normal
    fx, fz, fn = slope.force(-0.001 * nx, -0.001 * nz, 0.0, 0.0)
    assert fn == pytest.approx(200.0) and fx == pytest.approx(fn * nx) and fz == pytest.approx(fn * nz)
