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

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg

from bipedbench.engines.base import Capability
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.control import NS, NU, Control, augmented, section_dt
from bipedbench.scenarios.driver import RECORD_DT, run
from bipedbench.scenarios.scenario import Scenario, resolve_scenario
from bipedbench.tuning.orbit import solve_orbit
from bipedbench.tuning.stepmap import StepMap

#: finite-difference steps: h, φ0, φ1 (m, rad), ẋ, ż, φ̇0, φ̇1 (m/s, rad/s), inputs (m)
STATE_STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-3])
INPUT_STEP = 2e-4
#: LQR weights: the deviations (per component) and input size that count as "one"
STATE_SCALE = np.array([1e-2, 2e-2, 2e-2, 5e-2, 5e-2, 1e-1, 1e-1])
INPUT_SCALE = 2e-3


@dataclass
class Design:
    """A step-to-step controller for one (scenario, engine, contact)."""

    control: Control
    s_star: np.ndarray
    residual: float  #: max |P(s*) − s*| on the controlled grid
    open_loop: np.ndarray  #: |Floquet multipliers| of ∂P/∂s, largest first
    closed_loop: np.ndarray  #: |eig(A − B K)|, largest first
    dt: float  #: s, the engine step of the controlled run
    seconds: float
    start: tuple[np.ndarray, np.ndarray]  #: (q, qd) of s* at t = 0
    orbit_multipliers: np.ndarray  #: complex Floquet multipliers of the refined orbit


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
            raise RuntimeError(f"the step map fell at a perturbation of column {j} ({h:g})")
        J[:, j] = (plus.s_next - minus.s_next) / (2 * h)
    return J


def lqr(jac: np.ndarray) -> np.ndarray:
    """The discrete LQR gain K (2 × 9) of the augmented system."""
    A, B = augmented(jac)
    Q = np.diag(np.concatenate([1 / STATE_SCALE**2, np.full(NU, 1 / INPUT_SCALE**2)]))
    R = np.eye(NU) / INPUT_SCALE**2
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def design(scenario: Scenario, engine: str, contact: str, workers: int = 2,
           refine: int = 4, fd_scale: float = 1.0, say=print) -> Design:
    """A step-to-step controller about ``scenario``'s stored orbit (its ``[control]`` ignored)."""
    t0 = time.perf_counter()
    scen = replace(scenario, control=Control())
    dt = controlled_dt(scen, engine)
    mp = StepMap(engine, scen, contact, dt=dt)
    q0, qd0 = np.array(scen.initial.q), np.array(scen.initial.qd)
    s0 = mp.section(q0, qd0) if len(q0) else None
    if s0 is None:
        raise ValueError(f"{scen.name}: no stored orbit start to design about")
    if Capability.CONTINUOUS not in get_engine(engine).capabilities:
        mp.calibrate_slides(s0)  # the slides start each step where the walk has them
    orbit = solve_orbit(mp, s0, tol=1e-11, max_iter=refine, workers=workers)
    s_star = orbit.s
    say(f"  fixed point: residual {orbit.residual:.2e} after {orbit.iterations} iterations, "
        f"open-loop max |λ| {orbit.max_multiplier:.3g}")
    J = jacobian(mp, s_star, workers, fd_scale)
    K = lqr(J)
    ctrl = Control(kind="step-to-step", section=tuple(map(float, s_star)),
                   gain=tuple(map(float, K.ravel())), jacobian=tuple(map(float, J.ravel())))
    ol = np.sort(np.abs(np.linalg.eigvals(J[:, :NS])))[::-1]
    return Design(ctrl, s_star, orbit.residual, ol, ctrl.multipliers(), dt,
                  time.perf_counter() - t0, mp.state(s_star), orbit.multipliers)


def walk(scenario: Scenario, engine: str, contact: str, duration: float,
         push: float = 0.0) -> tuple[str, int, float]:
    """(status, touchdowns, s) of a run of ``scenario`` (its control as given)."""
    from bipedbench.reports.metrics import analyze

    rec = run(engine, replace(scenario, push=push), contact, duration=duration)
    metrics, _ = analyze(rec)
    return rec.status, int(metrics.get("steps_total") or 0), float(rec.sim_s)


def write_control(source: Path, path: Path, d: Design, engine: str, contact: str,
                  command: str, walks: list[tuple[float, str, int]]) -> None:
    """Write ``source`` (a stored gait file) to ``path`` with the design's ``[control]`` table
    and its refined fixed point as the ``[orbit]`` start; ``[control_design]`` notes how it was
    made (``command`` regenerates it) and the check ``walks`` (push m/s, status, steps)."""
    import tomllib

    from bipedbench.io import atomic_write
    from bipedbench.tuning.tune import gait_toml

    text = source.read_text(encoding="utf-8")
    comments = [ln[2:] for ln in text.splitlines() if ln.startswith("# ")]
    data = tomllib.loads(text)
    orbit = dict(data.get("orbit", {}))
    if source != path:  # the open-loop walks measured from the other file's orbit
        for key in ("steps_before_fall", "steps_walked", "push_mps", "push_steps"):
            orbit.pop(key, None)
    m = d.orbit_multipliers
    orbit.update({
        "engine": engine, "contact": contact, "dt": d.dt, "residual": d.residual,
        "converged": d.residual < 1e-9, "multipliers_re": [float(x.real) for x in m],
        "multipliers_im": [float(x.imag) for x in m], "max_multiplier": float(np.max(np.abs(m))),
        "stable": bool(np.max(np.abs(m)) < 1), "section": [float(x) for x in d.s_star],
        "q0": [float(x) for x in d.start[0]], "qd0": [float(x) for x in d.start[1]],
    })
    if source != path:
        orbit["refined_from"] = source.name
    data["orbit"] = orbit
    c = d.control
    data["control"] = {"kind": c.kind, "limit": c.limit, "section": list(c.section),
                       "gain": list(c.gain), "jacobian": list(c.jacobian)}
    data["control_design"] = {
        "dt": d.dt, "residual": d.residual, "open_loop_max": float(d.open_loop[0]),
        "closed_loop_max": float(d.closed_loop[0]), "walks": [list(w) for w in walks],
        "command": command,
    }
    comments = [x for x in comments if not x.startswith("control:")]
    text = gait_toml(data, [*comments, f"control: {command}"])
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def design_and_check(scenario: str, engine: str, contact: str = "shared",
                     duration: float = 120.0, push: float = 1e-3, write: bool = False,
                     say=print) -> tuple[Design, list[tuple[float, str, int]]]:
    """Design feedback for the stored gait of (scenario, engine, contact), walk it ``duration``
    s without and with a push of ẋ (m/s), and with ``write`` store it in the gait file when
    the closed loop is inside the unit circle and both walks end walking.

    Returns the design and the walks (push, status, steps)."""
    from bipedbench.errors import SpecError
    from bipedbench.scenarios.scenario import _stored_gait_for, load_scenario
    from bipedbench.tuning.tune import gait_path

    scen = resolve_scenario(scenario, [], engine, contact)
    path, why = _stored_gait_for(load_scenario(scenario), engine, contact)
    if path is None:
        raise SpecError("--scenario", scenario, f"has no stored gait to design about: {why}")
    say(f"{scenario} {engine} {contact}: {path.name}")
    d = design(scen, engine, contact, say=say)
    say(f"  open loop |λ| {np.array2string(d.open_loop[:3], precision=3)}; closed loop "
        f"{np.array2string(d.closed_loop[:3], precision=3)} ({d.seconds:.0f} s)")
    controlled = replace(scen, control=d.control)
    walks = []
    for dv in (0.0, push):
        status, steps, sim = walk(controlled, engine, contact, duration, dv)
        walks.append((dv, status, steps))
        say(f"  walk {duration:g} s, push {dv:g} m/s: {status}, {steps} steps, {sim:.1f} s")
    if write:
        if d.closed_loop[0] >= 1 or any(st != "walking" for _, st, _ in walks):
            say("  not written: the closed loop does not hold")
        else:
            own = gait_path(scenario, engine, contact)
            write_control(path, own, d, engine, contact, f"bipedbench control --engine {engine} "
                          f"--scenario {scenario} --contact {contact} --write", walks)
            say(f"  wrote [control] to {own}")
    return d, walks


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bipedbench.tuning.control",
                                 description="design step-to-step feedback for a stored gait")
    ap.add_argument("scenario")
    ap.add_argument("engine")
    ap.add_argument("--contact", default="shared", choices=("shared", "native"))
    ap.add_argument("--duration", type=float, default=120.0, help="s, length of the check walks")
    ap.add_argument("--push", type=float, default=1e-3, help="m/s, push of the second check walk")
    ap.add_argument("--write", action="store_true", help="store [control] in the gait file")
    a = ap.parse_args(argv)
    _, walks = design_and_check(a.scenario, a.engine, a.contact, a.duration, a.push, a.write)
    return 0 if all(st == "walking" for _, st, _ in walks) else 1


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["Design", "controlled_dt", "design", "design_and_check", "jacobian", "lqr", "walk",
           "write_control"]
