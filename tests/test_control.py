"""Step-to-step feedback: the blended program, the driver's section hook, the stored designs."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from bipedbench.core.errors import SpecError
from bipedbench.scenarios.control import (
    NS,
    NU,
    NX,
    Control,
    SteppedProgram,
    closed_loop_multipliers,
    swap,
)
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait import JointProgram
from bipedbench.scenarios.gait_file import DESIGN_GAPS, design_gaps, engine_gaits_dir, gaits_dir
from bipedbench.scenarios.scenario import load_scenario, resolve_scenario

ENGINES = ("reference", "mujoco", "pybullet", "dart", "pymunk", "drake", "box2d")
COMBINATIONS = [(s, e, c) for s in ("level", "slope") for e in ENGINES
                for c in ("shared", "native") if not (e == "reference" and c == "native")]
COMBINATIONS += [("level-hc-feedback", e, "shared") for e in ENGINES]
#: the default comparison's combinations without a design that holds, and the measurement why:
#: each gait folder's list (docs/control.md), the one the report shows beside their runs
NO_DESIGN = {combo: why for folder in {gaits_dir(), *(engine_gaits_dir(e) for e in ENGINES)}
             for combo, why in design_gaps(folder).items()}


def _program(inputs: dict[int, tuple[float, float]]) -> SteppedProgram:
    sc = load_scenario("slope")
    p = SteppedProgram(sc.gait, sc.body, sc.ground)
    for k, u in inputs.items():
        p.set_input(k, np.array(u))
    return p


def test_no_inputs_is_the_open_loop_program():
    sc = load_scenario("slope")
    p, q = SteppedProgram(sc.gait, sc.body, sc.ground), JointProgram(sc.gait, sc.body, sc.ground)
    t = np.linspace(0, 3.1, 311)
    for a, b in zip(p.arrays(t), q.arrays(t), strict=True):
        np.testing.assert_array_equal(a, b)


def test_inputs_blend_continuously_across_sections():
    """Position, velocity and acceleration continuous at every section; the input reached at
    the step's end; velocity and acceleration the derivatives of position and velocity."""
    p = _program({0: (2e-3, -1e-3), 1: (-3e-3, 4e-3), 2: (0.0, 0.0)})
    T = p.period
    for k in (1, 2, 3):
        before, after = p(k * T - 1e-9), p(k * T + 1e-9)
        for a, b, tol in zip(before, after, (1e-9, 1e-6, 1e-3), strict=True):
            np.testing.assert_allclose(a, b, atol=tol)
    base = JointProgram(p.gait, load_scenario("slope").body, load_scenario("slope").ground)
    # at t = T the ankles are the open-loop program with step 0's input fully applied
    w = p.omega
    ph = w * T + np.array([0.0, np.pi])
    expect = base(T)[0][2:] + 2e-3 * np.cos(ph) + 1e-3 * np.sin(ph)
    np.testing.assert_allclose(p(T)[0][2:], expect, atol=1e-12)
    h = 1e-6
    for t in (0.3 * T, 1.5 * T, 2.9 * T):
        pos_p, vel_p, _ = p(t + h)
        pos_m, vel_m, _ = p(t - h)
        _, vel, acc = p(t)
        np.testing.assert_allclose(vel, (pos_p - pos_m) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(acc, (vel_p - vel_m) / (2 * h), atol=1e-5)
    pos, vel = p.arrays(np.array([0.3 * T, 1.5 * T]))
    np.testing.assert_allclose(pos[1], p(1.5 * T)[0], atol=1e-15)
    np.testing.assert_allclose(vel[0], p(0.3 * T)[1], atol=1e-15)


def test_control_table_rules():
    with pytest.raises(SpecError, match="section"):
        Control(kind="step-to-step")
    with pytest.raises(SpecError, match="must be one of"):
        resolve_scenario("level", ["control.kind=feedback"])


def _gait_files():
    """Every stored gait file: the core folder's and each plugin engine's own."""
    folders = {gaits_dir(), *(engine_gaits_dir(e) for e in ENGINES)}
    return sorted(p for folder in folders for p in folder.glob("*.toml") if p.name != DESIGN_GAPS)


def _stored_controls():
    out = []
    for path in _gait_files():
        data = tomllib.loads(path.read_text())
        if "control" in data:
            out.append((path.name, data))
    return out


def test_every_combination_without_a_design_says_why_and_how_to_measure_it():
    """Each listed combination is one of the default comparison's, with a reason and the
    ``bipedbench control`` command that measures it again."""
    assert NO_DESIGN
    for folder in {gaits_dir(), *(engine_gaits_dir(e) for e in ENGINES)}:
        path = folder / DESIGN_GAPS
        for stem, entry in (tomllib.loads(path.read_text()) if path.is_file() else {}).items():
            scenario, engine, contact = stem.rsplit("-", 2)
            assert (scenario, engine, contact) in COMBINATIONS, stem
            assert entry["reason"] and "\n" not in entry["reason"], stem
            assert entry["command"].startswith(f"bipedbench control --engine {engine} "
                                               f"--scenario {scenario} --contact {contact}"), stem


def test_every_default_combination_has_a_stable_gait():
    """Each engine × scenario × contact of the default comparison, except the listed ones,
    resolves to its own stored gait with step-to-step feedback; the listed ones resolve to none
    (so the list is kept true)."""
    for combo in COMBINATIONS:
        sc = resolve_scenario(combo[0], [], *combo[1:])
        assert sc.control.closed_loop is (combo not in NO_DESIGN), (combo, sc.gait_source)


def test_stored_closed_loops_are_inside_the_unit_circle():
    """Every stored design's closed loop, recomputed from its stored Jacobian and gain, is
    inside the unit circle (as recorded), about an open-loop unstable orbit; both its check
    walks ended walking (every step steady, where the steady count is recorded); every stored
    open-loop stable orbit's multipliers are inside too."""
    stored = _stored_controls()
    assert len(stored) == len(COMBINATIONS) - len(NO_DESIGN)
    for name, data in stored:
        c, design = data["control"], data["control_design"]
        J = np.array(c["jacobian"]).reshape(NS, NX + NU)
        K = np.array(c["gain"]).reshape(NU, NX)
        mult = closed_loop_multipliers(J, K)
        assert mult[0] < 1.0, (name, mult)
        assert design["closed_loop_max"] == pytest.approx(mult[0], rel=1e-9), name
        assert np.max(np.abs(np.linalg.eigvals(J[:, :NS]))) > 1.0, name
        assert [w[1] for w in design["walks"]] == ["walking", "walking"], name
        assert min(w[2] for w in design["walks"]) >= 100, name
        assert all(w[3] == w[2] for w in design["walks"] if len(w) > 3), name  # all steady
    for path in _gait_files():
        orbit = tomllib.loads(path.read_text()).get("orbit", {})
        if orbit.get("stable"):
            m = np.hypot(orbit["multipliers_re"], orbit["multipliers_im"])
            assert np.max(m) < 1.0 and orbit["max_multiplier"] < 1.0, path.name


def test_feedback_holds_a_push_the_open_loop_walk_falls_from():
    """MuJoCo, level, shared contact: from the stored orbit with ẋ pushed by 1e-3 m/s the
    open-loop walk falls within 16 s; with the stored feedback it walks, its section state kept
    within 2e-3 of the orbit (the Kelvin–Voigt touchdown's map jumps keep it from settling
    closer than ~1e-4)."""
    sc = resolve_scenario("level", ["duration=16"], "mujoco", "shared")
    open_loop = run("mujoco", replace(sc, control=Control(), push=1e-3))
    assert open_loop.status == "fell"
    rec = run("mujoco", replace(sc, push=1e-3))
    assert rec.status == "walking"
    log = rec.settings["control"]["inputs"]
    assert [k for k, *_ in log] == list(range(len(log))) and len(log) >= 14
    assert log[0][1] == pytest.approx(1e-3, rel=1e-6)  # |s − s*| at the first section: the push
    assert max(dev for _, dev, *_ in log[-5:]) < 2e-3


def test_reference_is_told_each_section():
    """A continuous engine is advanced section to section, and the program sees each section's
    state: started on the reference's stored orbit, every section is on it (to 1e-6)."""
    sc = resolve_scenario("level", ["duration=2.2"], "reference", "shared")
    s_star = np.array(tomllib.loads((gaits_dir() / "level-reference-shared.toml").read_text())
                      ["orbit"]["section"])
    ctrl = Control(kind="step-to-step", section=tuple(s_star), gain=(0.0,) * (NU * NX))
    rec = run("reference", replace(sc, control=ctrl))
    assert rec.status == "walking"
    log = rec.settings["control"]["inputs"]
    assert [k for k, *_ in log] == [0, 1, 2]
    assert max(dev for _, dev, *_ in log) < 1e-6


def test_the_design_map_is_the_walk():
    """Two steps of a controlled MuJoCo walk are two steps of the step map with the inputs the
    controller chose: the first exactly (the slides started where the blended program has
    them), the second to the slides' tracking lag, which the map does not carry over."""
    from bipedbench.analysis.stepmap import StepMap

    sc = resolve_scenario("slope", [], "mujoco", "shared")
    s_star = np.array(sc.control.section)
    mp = StepMap("mujoco", sc, "shared", dt=sc.dt)
    q0, qd0 = mp.state(s_star + np.array([0, 0, 0, 2e-3, 0, 0, 0]))
    walk = run("mujoco", replace(sc, duration=2 * sc.gait.T_step + sc.dt), initial=(q0, qd0),
               record_dt=sc.dt)
    log = walk.settings["control"]["inputs"]
    u0, u1 = np.array(log[0][2:]), np.array(log[1][2:])
    assert np.max(np.abs(u0)) > 1e-5
    one = mp.step(mp.section(q0, qd0), np.concatenate([np.zeros(2), u0]))
    two = mp.step(one.s_next, np.concatenate([u0, u1]))
    n = int(round(sc.gait.T_step / walk.dt))
    np.testing.assert_allclose(one.s_next, swap(mp.section(walk.q[n], walk.qd[n])), atol=1e-9)
    np.testing.assert_allclose(two.s_next, mp.section(walk.q[2 * n], walk.qd[2 * n]), atol=2e-5)


def test_a_design_the_step_map_cannot_give_is_one_line_not_a_traceback(monkeypatch, capsys):
    from bipedbench.app.cli import main
    from bipedbench.core.errors import NoDesign
    from bipedbench.studies.tuning import control

    def falls(*args, **kwargs):
        raise NoDesign("the step map fell at a perturbation of column 0 (0.0001)")

    monkeypatch.setattr(control, "design_and_check", falls)
    assert main(["control", "--engine", "mujoco", "--scenario", "slope", "--contact",
                 "native"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bipedbench: control: no design for slope, mujoco, native contact: the step "
                   "map fell at a perturbation of column 0 (0.0001)"]


def test_the_control_command_passes_the_difference_steps_and_free_inputs(monkeypatch):
    from bipedbench.app.cli import main
    from bipedbench.studies.tuning import control

    seen = {}

    def record(*args, **kwargs):
        seen["args"] = args
        return None, [(0.0, "walking", 172, 172), (1e-3, "walking", 172, 172)]

    monkeypatch.setattr(control, "design_and_check", record)
    assert main(["control", "--engine", "drake", "--scenario", "slope", "--contact", "native",
                 "--input-scale", "1e-2", "--fd-scale", "3", "--free-inputs", "6"]) == 0
    assert seen["args"][-3:] == (0.01, 3.0, 6)
    assert main(["control", "--engine", "mujoco", "--scenario", "level"]) == 0
    assert seen["args"][-3:] == (None, 1.0, 0)  # the defaults: the designs as before
