"""Fast checks of the Box2D plugin (the full suite is ``bipedbench check-engine box2d``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("Box2D")

from bipedbench.app.conformance import HoldProgram, stance_state  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.core.state import NQ, PHI0, PRESCRIBED, Z, foot_kinematics  # noqa: E402
from bipedbench.engines.base import SimSetup  # noqa: E402
from bipedbench.engines.registry import describe, get_engine  # noqa: E402
from bipedbench.scenarios.driver import simulate  # noqa: E402
from bipedbench.scenarios.gait import JointProgram, initial_state  # noqa: E402
from bipedbench.scenarios.gait_file import engine_gaits_dir, gait_path  # noqa: E402
from bipedbench.scenarios.scenario import load_scenario, resolve_scenario  # noqa: E402

from bipedbench_box2d.adapter import Box2dEngine  # noqa: E402

SPEC, CONTACT = BipedSpec(), ContactParams()


def setup(mode: str, dt: float = 1e-4, fixed_hip: bool = False, ground: Ground | None = None):
    return SimSetup(SPEC, ground or Ground(), CONTACT, mode, dt, fixed_hip)  # type: ignore[arg-type]


def test_registered_through_the_entry_point_only():
    info = describe("box2d")
    assert info["available"], info["reason"]
    assert info["source"] == "bipedbench-box2d"
    assert info["target"] == "bipedbench_box2d.adapter:Box2dEngine"
    assert get_engine("box2d") is Box2dEngine
    assert {m["parameter"] for m in info["native_contact"]} == {"k", "c", "mu", "v_eps", "restitution", "law"}


def test_the_plugin_ships_its_own_gaits():
    """Its gait files are the plugin's package data; a run on level finds box2d's own gait."""
    folder = engine_gaits_dir("box2d")
    assert folder.name == "gaits" and folder.parent.name == "bipedbench_box2d"
    assert gait_path("level", "box2d", "shared").parent == folder
    assert gait_path("level", "mujoco", "shared").parent != folder
    scen = resolve_scenario("level", engine="box2d", contact="shared")
    assert scen.gait_source == "level-box2d-shared.toml" and not scen.gait_warning


def test_a_borrowed_gait_is_announced(capfd, monkeypatch, tmp_path):
    """Without box2d gaits (an empty gait folder) a level run borrows the reference's and says
    so, once, on stderr and in the scenario (the result row's ``gait_warning``)."""
    import bipedbench.scenarios.gait_file as gait_file

    core = gait_file.engine_gaits_dir
    monkeypatch.setattr(gait_file, "engine_gaits_dir", lambda e: tmp_path if e == "box2d" else core(e))
    scen = resolve_scenario("level", engine="box2d", contact="shared")
    assert scen.gait_source == "level-reference-shared.toml"
    assert "box2d has no tuned gait for level (shared contact)" in scen.gait_warning
    assert "reference's level-reference-shared.toml" in scen.gait_warning
    assert not scen.control.closed_loop  # the reference's feedback is not box2d's
    resolve_scenario("level", engine="box2d", contact="shared")
    err = capfd.readouterr().err
    assert err.count("bipedbench: warning: box2d has no tuned gait for level") == 1
    assert not resolve_scenario("level", engine="reference").gait_warning


@pytest.mark.parametrize("mode", ["shared", "native", "off"])
def test_state_roundtrip_and_feet_match_box2d(mode):
    eng = Box2dEngine(setup(mode))
    q = np.array([0.123, 0.987, 0.21, -0.17, 0.004, -0.003, 0.02, -0.015])
    qd = np.array([0.61, -0.05, -0.9, 1.3, 0.01, -0.02, 0.2, -0.1])
    eng.set_state(q, qd)
    q2, qd2 = eng.get_state()
    assert np.array_equal(q2, q) and np.array_equal(qd2, qd)
    pos, vel = eng.foot_state()
    ref_pos, ref_vel = foot_kinematics(q, qd, SPEC.foot_offset)
    np.testing.assert_allclose(pos, ref_pos, atol=1e-14)
    np.testing.assert_allclose(vel, ref_vel, atol=1e-14)
    # one step at rest targets: the state re-read from the bodies is consistent again
    eng.step(q[4:], qd[4:], np.zeros((2, 2)) if mode == "shared" else None)
    q3, _ = eng.get_state()
    assert np.max(np.abs(q3 - q)) < 1e-3
    eng.close()


def test_free_fall_is_semi_implicit_euler_in_float64():
    """Box2D's float32 would be 5.7e-5 m off; the co-moving float64 bookkeeping keeps 1e-8."""
    n = 2000
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z] = 2.0
    sim = simulate(Box2dEngine, setup("off"), HoldProgram(), q0, qd0, n * 1e-4, stop_on_fall=False)
    k = np.round(sim.t / 1e-4)
    exact = 2.0 - SPEC.gravity * 1e-8 * k * (k + 1) / 2  # v first, then q with the new v
    assert np.max(np.abs(sim.q[:, Z] - exact)) < 1e-8
    assert np.max(np.abs(sim.q[:, 2:])) < 1e-12


def test_fixed_hip_stays_put_and_swings():
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z], q0[PHI0] = 1.5, 0.05
    sim = simulate(Box2dEngine, setup("off", fixed_hip=True), HoldProgram(), q0, qd0, 0.3,
                   stop_on_fall=False)
    assert np.all(sim.q[:, Z] == 1.5) and np.all(sim.qd[:, :2] == 0.0)
    assert sim.q[-1, PHI0] < 0.05 - 1e-3  # it swings back
    with pytest.raises(ValueError):
        Box2dEngine(setup("off", fixed_hip=True)).set_state(q0, np.ones(NQ))


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_static_stance_carries_body_weight(mode):
    q0, qd0 = stance_state(SPEC, CONTACT)
    sim = simulate(Box2dEngine, setup(mode), HoldProgram(), q0, qd0, 0.5, stop_on_fall=False)
    assert sim.status == "walking", sim.reason
    total = sim.grf[-500:, :, 1].sum(axis=1).mean()
    assert abs(total / SPEC.body_weight - 1) < 5e-3
    # the stance slides carry the leg's share of the load (pushing outward)
    jf = sim.joint_force[-1]
    assert np.all(jf > 0.2 * SPEC.body_weight / 2)


@pytest.mark.parametrize("mode", ["shared", "native"])
def test_prescribed_slides_land_on_target(mode):
    scen = load_scenario("slope")
    program = JointProgram(scen.gait, scen.body, scen.ground)
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    sim = simulate(Box2dEngine, setup(mode, ground=scen.ground), program, q0, qd0, 0.3)
    assert sim.status == "walking", sim.reason
    target, _ = program.arrays(sim.t)
    assert np.max(np.abs(sim.q[:, list(PRESCRIBED)] - target)) < 1e-5
    assert np.all(np.isfinite(sim.joint_force))


def test_native_contact_holds_the_stance_on_a_tilted_ground():
    """Both feet on a 0.1 rad slope, slides held: the rigid contact carries the body weight,
    each foot's force inside the friction cone of the slope's normal."""
    ground = Ground(slope=0.1)
    nx, nz = ground.normal
    h = SPEC.foot_offset * np.cos(0.3)
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[:4] = h * nx, h * nz, ground.slope + 0.3, ground.slope - 0.3
    sim = simulate(Box2dEngine, setup("native", ground=ground), HoldProgram(), q0, qd0, 0.5,
                   stop_on_fall=False)
    assert sim.status == "walking", sim.reason
    grf = sim.grf[-100:].mean(axis=0)  # the last 0.1 s, (foot, x/z)
    np.testing.assert_allclose(grf.sum(axis=0), [0.0, SPEC.body_weight], atol=5e-3 * SPEC.body_weight)
    fn, ft = grf @ np.array([nx, nz]), grf @ np.array([nz, -nx])
    assert np.all(fn > 0.3 * SPEC.body_weight) and np.all(np.abs(ft) <= CONTACT.mu * fn)


def test_identical_runs_are_bit_identical():
    scen = load_scenario("level")
    program = JointProgram(scen.gait, scen.body, scen.ground)
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    a = simulate(Box2dEngine, setup("native"), program, q0, qd0, 0.25)
    b = simulate(Box2dEngine, setup("native"), program, q0, qd0, 0.25)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.grf, b.grf)
