"""The compiled reference solver against the readable one: the same trajectory and switches."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bipedbench.engines.base import SimSetup
from bipedbench.engines.reference import ReferenceEngine
from bipedbench.engines.reference_rhs import slides
from bipedbench.scenarios.control import Control, SteppedProgram
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import Scenario, resolve_scenario

TOL_Q = 1e-9  #: m / rad, largest hip-coordinate and leg-angle difference
TOL_T = 1e-9  #: s, largest contact-switch time difference
TOL_REL = 1e-9  #: of the largest value, for rates and forces


def _tuned(name: str, closed_loop: bool = True, **overrides) -> Scenario:
    """The scenario as ``bipedbench run --engine reference`` resolves it (stored gait and orbit
    start, step-to-step feedback where stored), optionally open loop or with overrides."""
    sc = resolve_scenario(name, engine="reference", contact="shared")
    if not closed_loop:
        sc = replace(sc, control=Control())
    return sc.with_overrides(overrides) if overrides else sc


def _run(scen: Scenario, duration: float, compiled: bool):
    """A driver run of the reference with the chosen solver, and its contact switches."""
    made: list[ReferenceEngine] = []

    class Engine(ReferenceEngine):
        def __init__(self, setup: SimSetup):
            super().__init__(setup, compiled=compiled)
            made.append(self)

    rec = run(Engine, scen, "shared", duration=duration, stop_on_fall=False)
    return rec, made[0].contact_switches()


def _close(a: np.ndarray, b: np.ndarray, rel: float = TOL_REL) -> float:
    """Largest difference, asserted within ``rel`` of the largest value."""
    diff = float(np.nanmax(np.abs(a - b), initial=0.0))
    assert diff <= rel * max(1.0, float(np.nanmax(np.abs(b), initial=0.0))), diff
    return diff


def _assert_same_switches(fast, slow) -> None:
    assert [(f, k) for _, f, k, _ in fast] == [(f, k) for _, f, k, _ in slow]
    if slow:
        assert max(abs(a[0] - b[0]) for a, b in zip(fast, slow, strict=True)) <= TOL_T
        _close(np.array([s[3] for s in fast]), np.array([s[3] for s in slow]))


def _assert_same_run(scen: Scenario, duration: float) -> None:
    (a, sa), (b, sb) = _run(scen, duration, True), _run(scen, duration, False)
    assert (a.status, len(a.t)) == (b.status, len(b.t))
    assert np.max(np.abs(a.q[:, :4] - b.q[:, :4])) <= TOL_Q
    _close(a.q, b.q)
    _close(a.qd, b.qd)
    _close(a.grf, b.grf)
    _close(a.joint_force, b.joint_force)
    _assert_same_switches(sa, sb)
    assert any(k == "on" for _, _, k, _ in sb) and any(k == "off" for _, _, k, _ in sb)


def test_the_compiled_solver_is_the_default_for_the_gait_programs_only():
    sc = _tuned("level")
    setup = SimSetup(sc.body, sc.ground, sc.contact, "shared", sc.dt)
    eng = ReferenceEngine(setup)
    stepped = SteppedProgram(sc.gait, sc.body, sc.ground)
    assert eng._kernel_params(JointProgram(sc.gait, sc.body, sc.ground)) is not None
    assert eng._kernel_params(stepped) is not None
    assert eng._kernel_params(lambda t: stepped(t)) is None
    assert ReferenceEngine(setup, compiled=False)._kernel_params(stepped) is None


def test_exported_programs_evaluate_bit_for_bit():
    """The kernel's slides from ``kernel_params`` equal the programs' own, inputs included."""
    sc = _tuned("slope")
    plain = JointProgram(sc.gait, sc.body, sc.ground)
    stepped = SteppedProgram(sc.gait, sc.body, sc.ground)
    for k, u in {-1: (0.002, -0.001), 0: (-0.003, 0.004), 2: (0.001, 0.002)}.items():
        stepped.set_input(k, np.array(u))
    sl = np.empty((3, 4))
    for program in (plain, stepped):
        params = program.kernel_params()
        for t in np.linspace(-0.2, 4.0 * sc.gait.T_step, 997):
            slides(params, float(t), sl)
            np.testing.assert_array_equal(sl, np.array(program(float(t))))


def test_level_gait_matches_the_readable_solver():
    _assert_same_run(_tuned("level", closed_loop=False), 1.5)


def test_slope_hunt_crossley_and_ahead_touchdowns_match_the_readable_solver():
    _assert_same_run(_tuned("slope"), 0.55)
    _assert_same_run(_tuned("level", closed_loop=False, **{"contact.law": "hunt-crossley"}), 0.5)
    _assert_same_run(_tuned("level", closed_loop=False, **{"contact.touchdown": "ahead"}), 0.5)


def test_release_touchdowns_match_the_readable_solver():
    """The release rule: each touchdown lifts the foot behind (an "off" at the same instant)."""
    scen = _tuned("level", closed_loop=False, **{"contact.touchdown": "release"})
    _assert_same_run(scen, 1.2)
    rec, switches = _run(scen, 1.2, True)
    ons = [(t, f) for t, f, k, _ in switches if k == "on"]
    offs = {(t, f) for t, f, k, _ in switches if k == "off"}
    assert any((t, 1 - f) in offs for t, f in ons)  # a touchdown that released the other foot


def test_blended_inputs_and_later_calls_match_the_readable_solver():
    """A step map's program (inputs u_−1, u_0 blended over the step), integrated in two calls:
    the second resumes the first's branch state and pending touchdown peaks."""
    sc = _tuned("level")
    q0, qd0 = initial_state(sc.body, sc.gait, sc.ground, sc.contact)
    program = SteppedProgram(sc.gait, sc.body, sc.ground)
    program.set_input(-1, np.array([0.002, -0.001]))
    program.set_input(0, np.array([-0.003, 0.004]))
    setup = SimSetup(sc.body, sc.ground, sc.contact, "shared", sc.dt)
    out = []
    for compiled in (True, False):
        eng = ReferenceEngine(setup, compiled=compiled)
        eng.set_state(q0, qd0)
        first = eng.integrate(program, np.linspace(0.0, 0.25, 251))
        second = eng.integrate(program, np.linspace(0.25, 0.45, 201))
        out.append((first, second, eng.contact_switches(), eng.get_state()))
    (f1, f2, fs, fstate), (s1, s2, ss, sstate) = out
    for a, b in zip((*f1, *f2, *fstate), (*s1, *s2, *sstate), strict=True):
        _close(a, b)
    _assert_same_switches(fs, ss)
    assert ss


@pytest.mark.slow
@pytest.mark.parametrize("case", ["level closed loop", "level open loop", "slope",
                                  "level hunt-crossley", "level ahead"])
def test_long_runs_match_the_readable_solver(case):
    """10 s of the level gait open and closed loop (an unstable orbit amplifies any difference
    ~6× per step open loop); 3 s of the other variants, which the default suite also covers."""
    scen = {
        "level closed loop": lambda: _tuned("level"),
        "level open loop": lambda: _tuned("level", closed_loop=False),
        "slope": lambda: _tuned("slope"),
        "level hunt-crossley": lambda: _tuned("level", closed_loop=False,
                                              **{"contact.law": "hunt-crossley"}),
        "level ahead": lambda: _tuned("level", closed_loop=False,
                                      **{"contact.touchdown": "ahead"}),
    }[case]()
    _assert_same_run(scen, 10.0 if case in ("level closed loop", "level open loop") else 3.0)


def test_a_non_finite_start_raises_as_the_readable_solver_does():
    sc = _tuned("level")
    q0, qd0 = initial_state(sc.body, sc.gait, sc.ground, sc.contact)
    q0[0] = np.nan
    setup = SimSetup(sc.body, sc.ground, sc.contact, "shared", sc.dt)
    program = JointProgram(sc.gait, sc.body, sc.ground)
    for compiled in (True, False):
        eng = ReferenceEngine(setup, compiled=compiled)
        eng.set_state(q0, qd0)
        with pytest.raises(ValueError, match="must be finite"):
            eng.integrate(program, np.array([0.0, 0.01]))
