"""Design of step-to-step feedback: the step map's Jacobian about a fixed point, and a discrete LQR.

For a gait stored for (scenario, engine, contact): the fixed point s* is the stored orbit's
section state, refined by a few shooting iterations on the controlled run's time grid (a
section on a recorded sample); the Jacobian [∂P/∂s | ∂P/∂u_prev | ∂P/∂u] is central
differences of the engine's own step map (the inputs of
:mod:`bipedbench.scenarios.control`), with steps large enough to average over the small jumps a
fixed-step contact gives the map; K solves the discrete algebraic Riccati equation of the
augmented system x = (s − s*, u_prev). The design is then checked by walking: the controlled
run from the orbit start, with and without a push, counted in steps.

    bipedbench control --engine mujoco --scenario level [--contact native] [--write]
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg

from bipedbench.analysis.orbit import solve_orbit
from bipedbench.analysis.stepmap import StepMap
from bipedbench.core.errors import NoDesign
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.control import (
    NS,
    NU,
    Control,
    augmented,
    section_dt,
    section_state,
    swap,
)
from bipedbench.scenarios.driver import RECORD_DT, run
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.scenario import Initial, Scenario, resolve_scenario

#: finite-difference steps: h, φ0, φ1 (m, rad), ẋ, ż, φ̇0, φ̇1 (m/s, rad/s), inputs (m)
STATE_STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-3])
INPUT_STEP = 2e-4
#: LQR weights: the deviations (per component) and input size that count as "one"
STATE_SCALE = np.array([1e-2, 2e-2, 2e-2, 5e-2, 5e-2, 1e-1, 1e-1])
INPUT_SCALE = 2e-3
#: a fixed point no better than this is moved to where the controlled walk settles, this often
SETTLE_RESIDUAL = 1e-6
SETTLE_ROUNDS = 3
SETTLE_STEPS = 40  #: steps walked to find where the controlled walk settles


@dataclass
class Design:
    """A step-to-step controller for one (scenario, engine, contact)."""

    control: Control
    residual: float  #: max |P(s*) − s*| on the controlled grid
    open_loop: np.ndarray  #: |Floquet multipliers| of ∂P/∂s, largest first
    closed_loop: np.ndarray  #: |eig(A − B K)|, largest first
    dt: float  #: s, the engine step of the controlled run
    seconds: float
    input_scale: float  #: m, the LQR's input weight (see :func:`lqr`)
    start: tuple[np.ndarray, np.ndarray]  #: (q, qd) of s* at t = 0
    orbit_multipliers: np.ndarray  #: complex Floquet multipliers of the refined orbit
    gait: Gait  #: the gait designed about (A and ψ freed or moved where the walk settled)
    fd_scale: float = 1.0  #: the factor on the difference steps (see :func:`jacobian`)


def controlled_dt(scenario: Scenario, engine: str) -> float:
    """The engine step of a controlled run of ``scenario`` (the driver's choice)."""
    every = max(1, int(round(RECORD_DT / scenario.dt)))
    continuous = Capability.CONTINUOUS in get_engine(engine).capabilities
    return section_dt(scenario.gait.T_step, scenario.dt, every, continuous)


def _map_task(args):
    mp, s, u = args
    return mp.step(s, u)


def jacobian(mp: StepMap, s: np.ndarray, workers: int = 2, scale: float = 1.0) -> np.ndarray:
    """[∂P/∂s | ∂P/∂u_prev | ∂P/∂u] (7 × 11) by central differences (the steps times ``scale``)."""
    steps = scale * np.concatenate([STATE_STEPS, np.full(2 * NU, INPUT_STEP)])
    tasks = []
    for j, h in enumerate(steps):
        for sign in (1.0, -1.0):
            z = np.zeros(NS + 2 * NU)
            z[j] = sign * h
            tasks.append((mp, s + z[:NS], z[NS:]))
    with ProcessPoolExecutor(max_workers=workers) as pool:
        res = list(pool.map(_map_task, tasks))
    J = np.empty((NS, NS + 2 * NU))
    for j, h in enumerate(steps):
        plus, minus = res[2 * j], res[2 * j + 1]
        if not (plus.ok and minus.ok):
            raise NoDesign(f"the step map fell at a perturbation of column {j} ({h:g})")
        J[:, j] = (plus.s_next - minus.s_next) / (2 * h)
    return J


def lqr(jac: np.ndarray, input_scale: float = INPUT_SCALE) -> np.ndarray:
    """The discrete LQR gain K (2 × 9) of the augmented system; ``input_scale`` (m) is the
    input that costs as much as a deviation of ``STATE_SCALE``."""
    A, B = augmented(jac)
    Q = np.diag(np.concatenate([1 / STATE_SCALE**2, np.full(NU, 1 / input_scale**2)]))
    R = np.eye(NU) / input_scale**2
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def _design_once(scen: Scenario, engine: str, contact: str, workers: int, refine: int,
                 fd_scale: float, input_scale: float, say) -> Design:
    """One design about ``scen``'s orbit start (its gait as given)."""
    t0 = time.perf_counter()
    dt = controlled_dt(scen, engine)
    mp = StepMap(engine, scen, contact, dt=dt)
    q0, qd0 = np.array(scen.initial.q), np.array(scen.initial.qd)
    if not len(q0):
        raise NoDesign(f"{scen.name}: no stored orbit start to design about")
    s0 = mp.section(q0, qd0)
    if Capability.CONTINUOUS not in get_engine(engine).capabilities:
        mp.calibrate_slides(s0)  # the slides start each step where the walk has them
    orbit = solve_orbit(mp, s0, tol=1e-11, max_iter=refine, workers=workers)
    s_star = orbit.s
    say(f"  fixed point: residual {orbit.residual:.2e} after {orbit.iterations} iterations, "
        f"open-loop max |λ| {orbit.max_multiplier:.3g}")
    if not math.isfinite(orbit.residual):
        raise NoDesign(f"no fixed point: the step map falls from the start (A {scen.gait.A:.6g} m, "
                       f"psi {scen.gait.psi:.4g} rad)")
    J = jacobian(mp, s_star, workers, fd_scale)
    K = lqr(J, input_scale)
    ctrl = Control(kind="step-to-step", section=tuple(map(float, s_star)),
                   gain=tuple(map(float, K.ravel())), jacobian=tuple(map(float, J.ravel())))
    ol = np.sort(np.abs(np.linalg.eigvals(J[:, :NS])))[::-1]
    return Design(ctrl, orbit.residual, ol, ctrl.multipliers(), dt,
                  time.perf_counter() - t0, input_scale, mp.state(s_star), orbit.multipliers,
                  scen.gait, fd_scale)


def _folded(gait: Gait, u: np.ndarray) -> Gait:
    """``gait`` with a constant input u = (Δa_c, Δa_s) folded into its A and ψ."""
    a_c, a_s = gait.A * math.cos(gait.psi) + u[0], gait.A * math.sin(gait.psi) + u[1]
    return replace(gait, A=math.hypot(a_c, a_s), psi=math.atan2(a_s, a_c))


def _free_inputs(scen: Scenario, engine: str, contact: str, iterations: int, fd_scale: float,
                 input_scale: float, workers: int, say) -> Scenario:
    """``scen`` moved toward a fixed point by Newton steps on P(s; A, ψ) = s with the ankle
    coefficients free: each step the least-norm one (deviations in ``STATE_SCALE``, inputs in
    ``input_scale``) of the central-difference Jacobian, halved until the residual drops."""
    dt = controlled_dt(scen, engine)
    stepped = Capability.CONTINUOUS not in get_engine(engine).capabilities

    def step_map(gait: Gait, s: np.ndarray) -> StepMap:
        mp = StepMap(engine, replace(scen, gait=gait), contact, dt=dt)
        return mp.calibrate_slides(s) if stepped else mp

    gait = scen.gait
    probe = StepMap(engine, scen, contact, dt=dt)
    s = probe.section(np.array(scen.initial.q), np.array(scen.initial.qd))
    mp = step_map(gait, s)
    first = mp.step(s)
    if not first.ok:
        raise NoDesign("no fixed point: the step map falls from the start")
    r = first.s_next - s
    weights = np.concatenate([STATE_SCALE, np.full(NU, input_scale)])
    for _ in range(iterations):
        J = jacobian(mp, s, workers, fd_scale)
        M = np.hstack([J[:, :NS] - np.eye(NS), J[:, NS:NS + NU] + J[:, NS + NU:]])
        dx = -weights * np.linalg.lstsq(M * weights, r, rcond=None)[0]
        for lam in 0.5 ** np.arange(5):
            s_new, gait_new = s + lam * dx[:NS], _folded(gait, lam * dx[NS:])
            mp_new = step_map(gait_new, s_new)
            res = mp_new.step(s_new)
            if res.ok and np.max(np.abs(res.s_next - s_new)) < np.max(np.abs(r)):
                break
        else:
            say("  inputs free: no step lowers the residual")
            break
        s, gait, mp, r = s_new, gait_new, mp_new, res.s_next - s_new
        say(f"  inputs free: residual {np.max(np.abs(r)):.2e}, A {gait.A:.6g} m, "
            f"psi {gait.psi:.4g} rad")
    q0, qd0 = mp.state(s)
    return replace(scen, gait=gait, initial=Initial(tuple(map(float, q0)), tuple(map(float, qd0))))


def _settled(scen: Scenario, d: Design, engine: str, contact: str) -> Scenario:
    """``scen`` moved to where its controlled walk settles: after ``SETTLE_STEPS`` steps, the
    section state as the orbit start and the mean of the last inputs folded into A and ψ."""
    rec = run(engine, replace(scen, control=d.control, duration=SETTLE_STEPS * scen.gait.T_step),
              contact, dt=d.dt, record_dt=d.dt)  # every engine step recorded: the sections too
    log = rec.settings["control"]["inputs"]
    k = log[-1][0]
    n = int(round(k * scen.gait.T_step / rec.dt))
    s = section_state(rec.q[n], rec.qd[n], scen.ground)
    s = swap(s) if k % 2 else s
    u = np.mean([row[2:] for row in log[-5:]], axis=0)
    g = scen.gait
    gait = _folded(g, u)
    q0, qd0 = StepMap(engine, replace(scen, gait=gait), contact, dt=d.dt).state(s)
    return replace(scen, gait=gait, initial=Initial(tuple(map(float, q0)), tuple(map(float, qd0))))


def design(scenario: Scenario, engine: str, contact: str, workers: int = 2,
           refine: int = 4, fd_scale: float = 1.0, input_scale: float = INPUT_SCALE,
           free_inputs: int = 0, say=print) -> Design:
    """A step-to-step controller about ``scenario``'s stored orbit (its ``[control]`` ignored);
    ``fd_scale`` scales the difference steps, ``input_scale`` is :func:`lqr`'s. With
    ``free_inputs`` the orbit start is first moved by that many Newton steps with A and ψ free
    (:func:`_free_inputs`).

    Where shooting leaves the orbit start short of a fixed point (residual above
    ``SETTLE_RESIDUAL``, a rough or noisy map), the design is repeated ``SETTLE_ROUNDS`` times
    about the point where the controlled walk settles (:func:`_settled`); the gait's A and ψ
    then include the inputs it settled with. Of the rounds' designs whose closed loop is
    inside the unit circle, the one with the smallest residual is returned.
    """
    scen = replace(scenario, control=Control())
    if free_inputs:
        scen = _free_inputs(scen, engine, contact, free_inputs, fd_scale, input_scale, workers,
                            say)
    d = best = _design_once(scen, engine, contact, workers, refine, fd_scale, input_scale, say)
    for _ in range(SETTLE_ROUNDS):
        if d.residual <= SETTLE_RESIDUAL or d.closed_loop[0] >= 1:
            break
        scen = _settled(scen, d, engine, contact)
        say(f"  settled: A {scen.gait.A:.6g} m, psi {scen.gait.psi:.4g} rad")
        try:
            d = _design_once(scen, engine, contact, workers, refine, fd_scale, input_scale, say)
        except NoDesign as err:
            say(f"  settling stopped ({err})")
            break
        if d.closed_loop[0] < 1 and d.residual < best.residual:
            best = d
    if best is not d:
        say(f"  the design with the smallest residual stands ({best.residual:.2e})")
    return best


def walk(scenario: Scenario, engine: str, contact: str, duration: float,
         push: float = 0.0) -> tuple[str, int, int]:
    """(status, steps, steady steps) of a ``duration`` s run of ``scenario`` (its control as
    given) with ẋ pushed by ``push`` m/s at t = 0."""
    from bipedbench.reports.metrics import analyze

    rec = run(engine, replace(scenario, push=push), contact, duration=duration)
    metrics, _ = analyze(rec)
    return metrics["status"], int(metrics["steps_total"]), int(metrics["steps_steady"])


def write_control(source: Path, path: Path, d: Design, engine: str, contact: str,
                  command: str, walks: list[tuple[float, str, int, int]]) -> None:
    """Write ``source`` (a stored gait file) to ``path`` with the design's ``[control]`` table
    and its refined fixed point as the ``[orbit]`` start; ``[control_design]`` notes how it was
    made (``command`` regenerates it) and the check ``walks`` (push m/s, status, steps, steady
    steps)."""
    import tomllib

    from bipedbench.core.io import atomic_write
    from bipedbench.scenarios.gait_file import gait_toml

    text = source.read_text(encoding="utf-8")
    comments = [ln[2:] for ln in text.splitlines() if ln.startswith("# ")]
    data = tomllib.loads(text)
    orbit = dict(data.get("orbit", {}))
    if source != path or d.gait != Gait(**data["gait"]):  # walks measured from another orbit
        for key in ("steps_before_fall", "steps_walked", "push_mps", "push_steps"):
            orbit.pop(key, None)
    m = d.orbit_multipliers
    orbit.update({
        "engine": engine, "contact": contact, "dt": d.dt, "residual": d.residual,
        "converged": d.residual < 1e-9, "multipliers_re": [float(x.real) for x in m],
        "multipliers_im": [float(x.imag) for x in m], "max_multiplier": float(np.max(np.abs(m))),
        "stable": bool(np.max(np.abs(m)) < 1), "section": list(d.control.section),
        "q0": [float(x) for x in d.start[0]], "qd0": [float(x) for x in d.start[1]],
    })
    if source != path:
        orbit["refined_from"] = source.name
    data["orbit"] = orbit
    if d.gait != Gait(**data["gait"]):  # A and ψ freed or moved to where the walk settled
        data["gait"].update(A=d.gait.A, psi=d.gait.psi)
        orbit["settled"] = True
    c = d.control
    data["control"] = {"kind": c.kind, "limit": c.limit, "section": list(c.section),
                       "gain": list(c.gain), "jacobian": list(c.jacobian)}
    data["control_design"] = {
        "dt": d.dt, "residual": d.residual, "open_loop_max": float(d.open_loop[0]),
        "closed_loop_max": float(d.closed_loop[0]), "input_scale": d.input_scale,
        **({} if d.fd_scale == 1.0 else {"fd_scale": d.fd_scale}),
        "walks": [list(w) for w in walks],
        "command": command,
    }
    comments = [x for x in comments if not x.startswith("control:")]
    text = gait_toml(data, [*comments, f"control: {command}"])
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def design_and_check(scenario: str, engine: str, contact: str = "shared",
                     duration: float = 120.0, push: float = 1e-3, write: bool = False,
                     input_scale: float | None = None, fd_scale: float = 1.0,
                     free_inputs: int = 0, workers: int = 2, say=print
                     ) -> tuple[Design, list[tuple[float, str, int, int]]]:
    """Design feedback for the stored gait of (scenario, engine, contact), walk it ``duration``
    s without and with a push of ẋ (m/s), and with ``write`` store it in the gait file when
    the closed loop is inside the unit circle and both walks end walking with every step
    steady (on the orbit). ``fd_scale`` and ``free_inputs`` are :func:`design`'s; ``workers``
    are the design's processes.

    Returns the design and the walks (push, status, steps, steady steps)."""
    from bipedbench.core.errors import SpecError

    input_scale = input_scale or INPUT_SCALE
    from bipedbench.scenarios.gait_file import gait_path
    from bipedbench.scenarios.scenario import _stored_gait_for, load_scenario

    scen = resolve_scenario(scenario, [], engine, contact)
    path, why = _stored_gait_for(load_scenario(scenario), engine, contact)
    if path is None:
        raise SpecError("--scenario", scenario, f"has no stored gait to design about: {why}")
    say(f"{scenario} {engine} {contact}: {path.name}")
    d = design(scen, engine, contact, workers, fd_scale=fd_scale, input_scale=input_scale,
               free_inputs=free_inputs, say=say)
    say(f"  open loop |λ| {np.array2string(d.open_loop[:3], precision=3)}; closed loop "
        f"{np.array2string(d.closed_loop[:3], precision=3)} ({d.seconds:.0f} s)")
    controlled = replace(scen, gait=d.gait, control=d.control,
                         initial=Initial(tuple(map(float, d.start[0])), tuple(map(float, d.start[1]))))
    walks = []
    for dv in (0.0, push):
        status, steps, steady = walk(controlled, engine, contact, duration, dv)
        walks.append((dv, status, steps, steady))
        say(f"  walk {duration:g} s, push {dv:g} m/s: {status}, {steps} steps, {steady} steady")
    if write:
        if d.closed_loop[0] >= 1 or any(w[1] != "walking" or w[3] < w[2] for w in walks):
            say("  not written: the closed loop does not hold")
        else:
            own = gait_path(scenario, engine, contact)
            scale = "" if input_scale == INPUT_SCALE else f" --input-scale {input_scale:g}"
            scale += "" if fd_scale == 1.0 else f" --fd-scale {fd_scale:g}"
            scale += f" --free-inputs {free_inputs}" if free_inputs else ""
            write_control(path, own, d, engine, contact, f"bipedbench control --engine {engine} "
                          f"--scenario {scenario} --contact {contact}{scale} --write", walks)
            say(f"  wrote [control] to {own}")
    return d, walks


__all__ = ["Design", "controlled_dt", "design", "design_and_check", "jacobian", "lqr", "walk",
           "write_control"]
