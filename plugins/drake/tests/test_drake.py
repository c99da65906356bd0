"""Fast checks of the Drake plugin (the full suite is ``bipedbench check-engine drake``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pydrake")

from bipedbench.app.conformance import HoldProgram, stance_state  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.core.state import NQ, PHI0, PRESCRIBED, Z, foot_kinematics  # noqa: E402
from bipedbench.engines.base import Capability, SimSetup  # noqa: E402
from bipedbench.engines.registry import describe, get_engine  # noqa: E402
from bipedbench.scenarios.driver import simulate  # noqa: E402
from bipedbench.scenarios.gait import JointProgram, initial_state  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario  # noqa: E402

from bipedbench_drake.adapter import DrakeEngine  # noqa: E402

SPEC, CONTACT = BipedSpec(), ContactParams()


def setup(mode: str, dt: float = 1e-4, fixed_hip: bool = False, ground: Ground | None = None):
    return SimSetup(SPEC, ground or Ground(), CONTACT, mode, dt, fixed_hip)  # type: ignore[arg-type]


def test_registered_through_the_entry_point_only():
    info = describe("drake")
    assert info["available"], info["reason"]
    assert info["source"] == "bipedbench-drake"
    assert info["target"] == "bipedbench_drake.adapter:DrakeEngine"
    assert get_engine("drake") is DrakeEngine
    assert {m["parameter"] for m in info["native_contact"]} == {"k", "c", "mu", "v_eps", "restitution", "law"}


@pytest.mark.parametrize("mode", ["shared", "native", "off"])
def test_state_roundtrip_and_feet_match_drake(mode):
    eng = DrakeEngine(setup(mode))
    q = np.array([0.123, 0.987, 0.21, -0.17, 0.004, -0.003, 0.02, -0.015])
    qd = np.array([0.61, -0.05, -0.9, 1.3, 0.01, -0.02, 0.2, -0.1])
    eng.set_state(q, qd)
    q2, qd2 = eng.get_state()
    assert np.array_equal(q2, q) and np.array_equal(qd2, qd)
    pos, vel = eng.foot_state()
    ref_pos, ref_vel = foot_kinematics(q, qd, SPEC.foot_offset)
    np.testing.assert_allclose(pos, ref_pos, atol=1e-14)
    np.testing.assert_allclose(vel, ref_vel, atol=1e-14)
    for i in (0, 1):  # the plant's own foot body is where the state says
        body = eng.plant.GetBodyByName(f"foot{i}")
        p = eng.plant.EvalBodyPoseInWorld(eng._ctx, body).translation()
        v = eng.plant.EvalBodySpatialVelocityInWorld(eng._ctx, body).translational()
        np.testing.assert_allclose(p[[0, 2]], ref_pos[i], atol=1e-12)
        np.testing.assert_allclose(v[[0, 2]], ref_vel[i], atol=1e-12)
        assert abs(p[1]) < 1e-15
    eng.close()


def test_free_fall_is_semi_implicit_euler():
    n = 2000
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z] = 2.0
    sim = simulate(DrakeEngine, setup("off"), HoldProgram(), q0, qd0, n * 1e-4, stop_on_fall=False)
    k = np.arange(n)
    exact = 2.0 - SPEC.gravity * 1e-8 * k * (k + 1) / 2  # v first, then q with the new v
    assert np.max(np.abs(sim.q[:, Z] - exact)) < 1e-12
    assert np.max(np.abs(sim.q[:, 2:])) < 1e-12


def test_fixed_hip_stays_put_and_swings():
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z], q0[PHI0] = 1.5, 0.05
    sim = simulate(DrakeEngine, setup("off", fixed_hip=True), HoldProgram(), q0, qd0, 0.3,
                   stop_on_fall=False)
    assert np.all(sim.q[:, Z] == 1.5) and np.all(sim.qd[:, :2] == 0.0)
    assert sim.q[-1, PHI0] < 0.05 - 1e-3  # it swings back
    with pytest.raises(ValueError):
        DrakeEngine(setup("off", fixed_hip=True)).set_state(q0, np.ones(NQ))


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_stance_carries_body_weight(mode):
    q0, qd0 = stance_state(SPEC, CONTACT)
    sim = simulate(DrakeEngine, setup(mode), HoldProgram(), q0, qd0, 0.5, stop_on_fall=False)
    assert sim.status == "walking", sim.reason
    total = sim.grf[-500:, :, 1].sum(axis=1).mean()
    assert abs(total / SPEC.body_weight - 1) < 5e-3
    # the stance slides carry the leg's share of the load (pushing outward)
    jf = sim.joint_force[-1]
    assert np.all(jf > 0.2 * SPEC.body_weight / 2)


@pytest.mark.parametrize(("name", "mode"), [("slope", "shared"), ("slope", "native")])
def test_prescribed_slides_land_on_target(name, mode):
    scen = load_scenario(name)
    program = JointProgram(scen.gait, scen.body, scen.ground)
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    sim = simulate(DrakeEngine, setup(mode, ground=scen.ground), program, q0, qd0, 0.3)
    assert sim.status == "walking", sim.reason
    target, _ = program.arrays(sim.t)
    assert np.max(np.abs(sim.q[:, list(PRESCRIBED)] - target)) < 1e-6
    assert np.all(np.isfinite(sim.joint_force))


def test_native_contact_is_the_kelvin_voigt_law_on_a_tilted_ground():
    """A foot resting on the slope: the normal force is k·δ along the slope's normal."""
    ground = Ground(slope=0.1)
    q0, qd0 = stance_state(SPEC, CONTACT)
    # tilt the stance: both feet on the slope line, pressed in by BW/(2k) along the normal
    eng = DrakeEngine(setup("native", ground=ground))
    eng.set_state(q0, qd0)
    eng.step(np.zeros(4), np.zeros(4), None)
    nx, nz = ground.normal
    pos, _ = eng.foot_state()
    delta = -(pos @ np.array([nx, nz]))
    grf = eng.foot_grf()
    fn = grf @ np.array([nx, nz])
    for i in (0, 1):
        if delta[i] > 0:
            assert fn[i] == pytest.approx(CONTACT.k * delta[i], rel=0.05)
        else:
            assert fn[i] == 0.0
    assert (delta > 0).any()
    assert Capability.NATIVE_COMPLIANT in DrakeEngine.capabilities


def test_identical_runs_are_bit_identical():
    scen = load_scenario("level")
    program = JointProgram(scen.gait, scen.body, scen.ground)
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    a = simulate(DrakeEngine, setup("native"), program, q0, qd0, 0.25)
    b = simulate(DrakeEngine, setup("native"), program, q0, qd0, 0.25)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.grf, b.grf)


@pytest.mark.parametrize("d", [50.0, 100.0])
def test_native_hunt_crossley_rebounds_with_the_laws_restitution(d):
    """The walker dropped at 0.2 m/s onto both feet, legs vertical, g ≈ 0: Drake's lagged
    Hunt–Crossley contact gives the free mass's closed-form restitution, as the shared law does."""
    from dataclasses import replace

    from bipedbench.core.contact import hunt_crossley_restitution

    law = ContactParams(law="hunt-crossley", d=d)
    spec = replace(SPEC, gravity=1e-6)
    q, qd = np.zeros(NQ), np.zeros(NQ)
    q[Z], qd[Z] = spec.foot_offset + 1e-5, -0.2
    for mode in ("native", "shared"):
        sim = simulate(DrakeEngine, SimSetup(spec, Ground(), law, mode, 1e-4), HoldProgram(),
                       q, qd, 0.08, stop_on_fall=False)
        assert sim.qd[-1, Z] / 0.2 == pytest.approx(hunt_crossley_restitution(0.2 * d), abs=1e-4)
    assert DrakeEngine._approximation(SimSetup(spec, Ground(), law, "native", 1e-4)) == "lagged"
    assert DrakeEngine._approximation(SimSetup(spec, Ground(), CONTACT, "native", 1e-4)) == "sap"
