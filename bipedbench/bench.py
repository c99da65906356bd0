"""Speed benchmarks: the harness against a bare engine loop, MuJoCo's batched rollout, worker sweeps.

``bipedbench bench`` (and ``benchmarks/bench_engines.py``) measures, for each engine and
contact mode, side by side in one run:

* **harness**: the real driver path, :func:`bipedbench.scenarios.driver.simulate`, with its
  default recording (a sample every ``RECORD_DT`` = 1 ms) and fall checks off
  (``stop_on_fall=False``), so every run has the same length;
* **bare**: the adapter's optional ``bare_loop`` (see :mod:`bipedbench.engines.base`): the
  same engine, model, dt, initial state and joint targets, the raw engine API in the
  tightest loop (engine step plus, in shared mode, the shared contact law on the engine's
  foot state); no recording, no metrics. "n/a" where an adapter has none.

Both timings cover the same outer work (building the adapter from the spec, ``set_state``,
the joint targets for every step, the loop, ``close``), so their ratio is the cost of the
driver's loop. Repetitions are interleaved (harness, bare, harness, bare, …) and the best of
each is kept, which cancels most of the noise of a shared machine. ``ratio`` =
bare steps/s ÷ harness steps/s (= harness time ÷ bare time): 1.0 means the harness costs
nothing on top of the engine; the aim is ≤ 1.3.

Runs start from the level scenario's mid-stance initial state under its gait program.

When the reference's shared row is measured, :func:`bench_reference` also times its two
solvers side by side on the same run: the compiled one (the default) and the readable scipy
one (``ReferenceEngine.compiled = False``), with the speed-up and the largest difference of
their trajectories.

``--rollout`` adds MuJoCo's C-level batch (``mujoco.rollout``) for native contact; see
:func:`mujoco_rollout_bench` for why it needs a variant model. ``--sweep`` times a sweep of
short trials (``gait.v0`` varied) through :func:`bipedbench.parallel.run_tasks` with 1 and
with N workers and prints the speed-up.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bipedbench.engines.base import Capability, SimSetup, mode_capability
from bipedbench.engines.registry import describe, entries, get_engine
from bipedbench.errors import Unsupported
from bipedbench.scenarios.driver import RECORD_DT, simulate
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import load_scenario, resolve_scenario
from bipedbench.state import Q_NAMES
from bipedbench.trial import run_trial  # imported here, before workers fork (pandas: ~0.3 s)

DEFAULT_STEPS = 20_000  #: engine steps per timed run (2 s of simulated time at dt = 1e-4)
DEFAULT_REPS = 3  #: interleaved repetitions; the best of each is kept
RATIO_AIM = 1.3
SWEEP_DURATION = 3.0  #: simulated s per sweep trial (~0.4 s of wall time each for mujoco)


@dataclass
class Problem:
    """One engine × contact mode on the level scenario, ready to be timed."""

    cls: type
    setup: SimSetup
    program: JointProgram
    q0: np.ndarray
    qd0: np.ndarray
    every: int  #: the driver's default recording interval, in steps


def problem(engine: str, contact: str, scenario: str = "level") -> Problem:
    scen = load_scenario(scenario)
    cls = get_engine(engine)
    spec, ground = scen.body, scen.ground
    q0, qd0 = initial_state(spec, scen.gait, ground, scen.contact)
    setup = SimSetup(spec, ground, scen.contact, contact, scen.dt)  # type: ignore[arg-type]
    every = max(1, int(round(RECORD_DT / scen.dt)))
    return Problem(cls, setup, JointProgram(scen.gait, spec, ground), q0, qd0, every)


def _harness_run(p: Problem, steps: int) -> tuple[float, float, Any]:
    """(wall s, CPU s, the simulation) of ``steps`` steps through ``simulate``."""
    t0, c0 = time.perf_counter(), time.process_time()
    sim = simulate(p.cls, p.setup, p.program, p.q0, p.qd0, steps * p.setup.dt,
                   stop_on_fall=False, record_every=p.every)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if sim.status == "failed":
        raise RuntimeError(f"harness run failed: {sim.reason}")
    return wall, cpu, sim


def time_harness(p: Problem, steps: int) -> tuple[float, float, str]:
    """(wall s, CPU s) for ``steps`` steps through ``simulate``, and the run's status."""
    wall, cpu, sim = _harness_run(p, steps)
    return wall, cpu, sim.status


def time_bare(p: Problem, steps: int) -> tuple[float, float]:
    """(wall s, CPU s) for ``steps`` steps of the adapter's ``bare_loop`` (same outer work)."""
    t0, c0 = time.perf_counter(), time.process_time()
    adapter = p.cls(p.setup)
    try:
        adapter.set_state(p.q0, p.qd0)
        targets_pos, targets_vel = p.program.arrays((np.arange(steps) + 1) * p.setup.dt)
        adapter.bare_loop(steps, targets_pos, targets_vel)
    finally:
        adapter.close()
    return time.perf_counter() - t0, time.process_time() - c0


def _rate(steps: int, wall: float | None) -> float | None:
    return None if wall is None else steps / wall


def bench_engines(
    engines: list[str] | None = None, contacts: tuple[str, ...] = ("shared", "native"),
    steps: int = DEFAULT_STEPS, reps: int = DEFAULT_REPS, scenario: str = "level",
) -> list[dict[str, Any]]:
    """One row per engine × contact mode: harness and bare steps/s and their ratio."""
    names = engines if engines else list(entries())
    cases: list[tuple[dict[str, Any], Problem | None]] = []
    for name in names:
        info = describe(name)
        for contact in contacts:
            row: dict[str, Any] = {
                "engine": name, "contact": contact, "version": info.get("version"),
                "steps": steps, "harness_steps_per_s": None, "bare_steps_per_s": None,
                "ratio": None, "ratio_cpu": None, "status": None, "note": None,
            }
            if not info["available"]:
                row["note"] = f"unavailable: {info['reason']}"
                cases.append((row, None))
                continue
            cls = get_engine(name)
            if mode_capability(contact) not in cls.capabilities:
                row["note"] = f"no {contact} contact"
                cases.append((row, None))
                continue
            p = problem(name, contact, scenario)
            row["dt"] = p.setup.dt
            row["record_every"] = p.every
            if Capability.CONTINUOUS in cls.capabilities:
                row["note"] = "continuous solver: steps = simulated time / dt; no bare loop"
            elif not hasattr(cls, "bare_loop"):
                row["note"] = "no bare_loop: bare n/a"
            cases.append((row, p))
    best: dict[int, dict[str, float]] = {}
    for _ in range(max(1, reps)):
        for i, (row, p) in enumerate(cases):
            if p is None:
                continue
            b = best.setdefault(i, dict.fromkeys(("harness", "harness_cpu", "bare", "bare_cpu"),
                                                 math.inf))
            try:
                wall, cpu, status = time_harness(p, steps)
            except Exception as err:  # noqa: BLE001 - a failing engine is a row, not a crash
                row["note"] = f"harness failed: {err}"
                cases[i] = (row, None)
                best.pop(i)
                continue
            row["status"] = status
            b["harness"], b["harness_cpu"] = min(b["harness"], wall), min(b["harness_cpu"], cpu)
            if hasattr(p.cls, "bare_loop") and Capability.CONTINUOUS not in p.cls.capabilities:
                try:
                    wall, cpu = time_bare(p, steps)
                except Unsupported as err:
                    row["note"] = f"bare n/a: {err}"
                    continue
                b["bare"], b["bare_cpu"] = min(b["bare"], wall), min(b["bare_cpu"], cpu)
    for i, (row, _) in enumerate(cases):
        if i not in best:
            continue
        b = {k: (v if math.isfinite(v) else None) for k, v in best[i].items()}
        row["harness_steps_per_s"] = _rate(steps, b["harness"])
        row["bare_steps_per_s"] = _rate(steps, b["bare"])
        if b["harness"] and b["bare"]:
            row["ratio"] = b["harness"] / b["bare"]
        if b["harness_cpu"] and b["bare_cpu"]:
            row["ratio_cpu"] = b["harness_cpu"] / b["bare_cpu"]
    return [row for row, _ in cases]


# --- the reference's two solvers -----------------------------------------------------------

def bench_reference(steps: int = DEFAULT_STEPS, reps: int = DEFAULT_REPS,
                    scenario: str = "level") -> dict[str, Any]:
    """The compiled and the readable reference solver through the harness, interleaved, best
    of ``reps``: steps/s (simulated time / dt per wall s), real-time factor (simulated s per
    wall s), the speed-up, the wall time of a first compiled run before them (run first in a
    process, it includes importing numba and loading the kernel from its cache, or compiling
    it) and the largest difference of the two trajectories' hip coordinates and leg angles
    (m / rad)."""
    from bipedbench.engines.reference import ReferenceEngine

    base = problem("reference", "shared", scenario)
    solvers = {name: Problem(type(f"{name}ReferenceEngine", (ReferenceEngine,),
                                  {"compiled": name == "compiled"}), base.setup, base.program,
                             base.q0, base.qd0, base.every)
               for name in ("compiled", "readable")}
    first = _harness_run(solvers["compiled"], steps)[0]
    best = dict.fromkeys(solvers, math.inf)
    sims = {}
    for _ in range(max(1, reps)):
        for name, p in solvers.items():
            wall, _, sims[name] = _harness_run(p, steps)
            best[name] = min(best[name], wall)
    sim_s = steps * base.setup.dt
    a, b = sims["compiled"].q, sims["readable"].q
    n = min(len(a), len(b))
    return {"scenario": scenario, "steps": steps, "simulated_s": sim_s,
            "compiled_steps_per_s": steps / best["compiled"],
            "readable_steps_per_s": steps / best["readable"],
            "compiled_rtf": sim_s / best["compiled"], "readable_rtf": sim_s / best["readable"],
            "speedup": best["readable"] / best["compiled"], "compiled_first_call_s": first,
            "max_dev_hip_angles": float(np.max(np.abs(a[:n, :4] - b[:n, :4]), initial=0.0))}


def format_reference(r: dict[str, Any]) -> str:
    """:func:`bench_reference`'s result as one line."""
    return (f"reference solvers, {r['steps']} steps ({r['simulated_s']:g} s): compiled "
            f"{r['compiled_steps_per_s']:.0f} steps/s (real-time factor {r['compiled_rtf']:.1f}), "
            f"readable {r['readable_steps_per_s']:.0f} steps/s ({r['readable_rtf']:.2f}): "
            f"{r['speedup']:.1f}x; first compiled call {r['compiled_first_call_s']:.2f} s; "
            f"max |q difference| {r['max_dev_hip_angles']:.1e} m/rad")


# --- MuJoCo's batched C-level path ----------------------------------------------------------

def _rollout_model_xml(xml: str) -> str:
    """The native MJCF with each slide's equality target driven by a control.

    ``mujoco.rollout`` takes per-step *controls* (``mjSTATE_CTRL``, ``MOCAP_POS``, applied
    forces, ``EQ_ACTIVE``), not model parameters: the adapter's slide targets live in
    ``model.eq_data`` and cannot change inside a rollout. The variant adds, per slide, a
    massive driver body on a world slide ``drv_<slide>`` (no collision, no gravity effect on
    the walker), a ``position`` actuator on it (ctrl = target) and turns the slide's equality
    into the coupling ``slide = drv_<slide>``. The walker's equality row and the contact rows
    are unchanged; the driver lands on its control to within ~m_drv/(kp·h²) of the step's
    change, so the slide does too, and the servo gain enters the integrator's metric only on
    the driver's own DOF (its body is a child of the world, so the walker's rows and the foot's
    ``invweight0`` do not see it).
    """
    import re

    from bipedbench.export.mjcf import SLIDES

    drivers = []
    acts = []
    for i, joint in enumerate(SLIDES):
        drivers.append(
            f'    <body name="drv_{joint}" pos="{3.0 + i} 5 0">'
            f'<joint name="drv_{joint}" type="slide" axis="1 0 0"/>'
            f'<inertial pos="0 0 0" mass="{DRIVER_MASS!r}" diaginertia="1 1 1"/></body>'
        )
        acts.append(f'    <position name="act_{joint}" joint="drv_{joint}" kp="{DRIVER_KP!r}" '
                    f'kv="0" ctrllimited="false"/>')
    xml = xml.replace("  </worldbody>", "\n".join(drivers) + "\n  </worldbody>", 1)
    for joint in SLIDES:
        xml, n = re.subn(rf'(<joint name="eq_{joint}" joint1="{joint}")',
                         rf'\1 joint2="drv_{joint}"', xml)
        assert n == 1, joint
    xml = xml.replace('polycoef="0 0 0 0 0"', 'polycoef="0 1 0 0 0"')
    return xml.replace("  <sensor>", "  <actuator>\n" + "\n".join(acts) + "\n  </actuator>\n"
                       "  <sensor>", 1)


DRIVER_MASS = 1.0e3  #: kg, each rollout driver body (separate from the walker)
DRIVER_KP = 1.0e14  #: N/m, its position servo (kp·h²/m = 1e3 at h = 1e-4: lands on ctrl)


def mujoco_rollout_bench(steps: int = DEFAULT_STEPS, batch: int = 16, reps: int = DEFAULT_REPS,
                         threads: int | None = None) -> dict[str, Any]:
    """MuJoCo native contact: the Python step loop vs ``mujoco.rollout`` on a driver variant.

    Measures, side by side: the adapter's ``bare_loop`` (equality targets set from Python,
    one ``mj_step`` per call), the same loop on the rollout variant (ctrl set from Python),
    one ``rollout`` of that variant (the whole open-loop program in C), and a batch of
    ``batch`` rollouts (different ``gait.v0``) on ``threads`` threads. Also reports how far
    the variant's trajectory is from the adapter's (it is a different model: see
    :func:`_rollout_model_xml`).

    What it showed (README, Performance): the variant follows the adapter to ~1e-7 over a 2 s
    walk, but one rollout is only ~1.1x faster than a Python ``mj_step`` loop on the same
    variant, and slower than the adapter's own bare loop: in native mode the Python cost of a
    step (setting four targets) is ~1 µs of ~6, less than what the variant's four extra DOFs
    and actuators add to ``mj_step``. Its batch on several threads scales with the cores,
    which the worker processes of ``compare``/sweeps already give. The simpler variant,
    ``position`` actuators straight on the slides (no equalities), is not the same physics:
    the servo's implicit gain enters the discrete integrator's metric and with it the native
    contact's regulariser (2.4 cm of hip deviation after 2 s at kp = 1e9, slides 2.3e-5 m off).
    """
    import mujoco
    from mujoco import rollout

    from bipedbench.export.mjcf import SLIDES

    p = problem("mujoco", "native")
    adapter = p.cls(p.setup)
    xml = _rollout_model_xml(adapter.xml)
    adapter.close()
    dt = p.setup.dt
    targets_pos, targets_vel = p.program.arrays((np.arange(steps) + 1) * dt)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)

    def qposadr(name: str) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])

    walker_qadr = np.array([qposadr(n) for n in Q_NAMES])  # the MJCF joints are named so
    drv_qadr = np.array([qposadr(f"drv_{n}") for n in SLIDES])
    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "foot0")
    spec_dim = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def initial(q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        data.qpos[walker_qadr] = q0
        data.qvel[walker_qadr] = qd0
        data.qpos[drv_qadr] = q0[4:]
        data.qvel[drv_qadr] = qd0[4:]
        state = np.empty(mujoco.mj_stateSize(model, spec_dim))
        mujoco.mj_getState(model, data, state, spec_dim)
        return state

    ctrl = np.ascontiguousarray(targets_pos)  # actuator order = SLIDES = state order
    state0 = initial(p.q0, p.qd0)

    def python_variant() -> float:
        mujoco.mj_setState(model, data, state0, spec_dim)
        c = data.ctrl
        t0 = time.perf_counter()
        for n in range(steps):
            c[:] = ctrl[n]
            mujoco.mj_step(model, data)
        return time.perf_counter() - t0

    nthread = threads or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else (os.cpu_count() or 1))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    v0s = np.linspace(0.4, 0.6, batch)
    scen = load_scenario("level")
    init_batch = []
    for v0 in v0s:
        g = scen.with_overrides({"gait.v0": float(v0)})
        init_batch.append(initial(*initial_state(g.body, g.gait, g.ground, g.contact)))
    init_batch = np.array(init_batch)

    def one_rollout() -> tuple[float, np.ndarray]:
        t0 = time.perf_counter()
        state, _ = rollout.rollout(model, datas[0], state0[None], ctrl[None])
        return time.perf_counter() - t0, state

    def batch_rollout() -> float:
        t0 = time.perf_counter()
        rollout.rollout(model, datas, init_batch, ctrl[None])
        return time.perf_counter() - t0

    best = {"bare": math.inf, "python_variant": math.inf, "rollout": math.inf,
            "rollout_batch": math.inf}
    state = None
    for _ in range(max(1, reps)):
        best["bare"] = min(best["bare"], time_bare(p, steps)[0])
        best["python_variant"] = min(best["python_variant"], python_variant())
        wall, state = one_rollout()
        best["rollout"] = min(best["rollout"], wall)
        best["rollout_batch"] = min(best["rollout_batch"], batch_rollout())
    # the variant's trajectory against the adapter's (bare loop, same targets)
    ref = p.cls(p.setup)
    ref.set_state(p.q0, p.qd0)
    check_every = max(1, steps // 200)
    dev_q = 0.0
    dev_slide = 0.0
    nq_off = 1  # the FULLPHYSICS state starts with time
    for n in range(steps):
        ref._target[:] = targets_pos[n]
        mujoco.mj_step(ref.model, ref.data)
        if (n + 1) % check_every == 0 or n == steps - 1:
            q_ref = ref.get_state()[0]
            q_var = state[0, n, nq_off:nq_off + model.nq][walker_qadr]
            dev_q = max(dev_q, float(np.max(np.abs(q_var[:4] - q_ref[:4]))))
            dev_slide = max(dev_slide, float(np.max(np.abs(q_var[4:] - targets_pos[n]))))
    ref.close()
    return {
        "engine": "mujoco", "contact": "native", "steps": steps, "batch": batch,
        "threads": nthread,
        "bare_steps_per_s": steps / best["bare"],
        "python_variant_steps_per_s": steps / best["python_variant"],
        "rollout_steps_per_s": steps / best["rollout"],
        "rollout_batch_steps_per_s": batch * steps / best["rollout_batch"],
        "rollout_gain": best["bare"] / best["rollout"],
        "rollout_batch_gain": best["bare"] * batch / best["rollout_batch"],
        "variant_max_dev_hip_angles": dev_q,
        "variant_max_slide_error_m": dev_slide,
        "variant_foot_invweight0": float(model.body_invweight0[foot, 0]),
    }


# --- worker sweeps -------------------------------------------------------------------------

def sweep_trial(engine: str, v_scale: float, duration: float) -> dict[str, Any]:
    """One level trial of ``engine``'s tuned gait with its hip speed v0 scaled by ``v_scale``.

    A worker task (picklable, top level). Near the tuned orbit every trial walks the whole
    ``duration`` (s), so the tasks are of equal length, as in a sweep around a working gait.
    """
    tuned = resolve_scenario("level", engine=engine, contact="shared")
    scen = tuned.with_overrides({"gait.v0": tuned.gait.v0 * v_scale})
    row, _ = run_trial(engine, scen, "shared", duration=duration)
    return {"v_scale": v_scale, **row}


def sweep_tasks(n_trials: int = 16, engine: str = "mujoco",
                duration: float = SWEEP_DURATION) -> list[tuple[str, float, float]]:
    """v0 from 98 % to 102 % of the tuned gait's, ``duration`` s each."""
    return [(engine, float(v), duration) for v in np.linspace(0.98, 1.02, n_trials)]


def time_sweep(tasks: list[tuple], workers: int, executor: str = "local",
               scheduler: str | None = None) -> tuple[float, list[Any]]:
    """Wall time of the tasks through ``run_tasks`` with ``workers``, and the results in order."""
    from bipedbench.parallel import run_tasks

    t0 = time.perf_counter()
    out: list[Any] = [None] * len(tasks)
    for index, status, value in run_tasks(sweep_trial, tasks, workers, None, executor, scheduler):
        if status != "ok":
            raise RuntimeError(f"sweep task {index} {status}: {value}")
        out[index] = value
    return time.perf_counter() - t0, out


def burn(seconds: float) -> float:
    """Pure-Python CPU work of about ``seconds`` on an idle core (the calibration task)."""
    n = int(seconds * 2.0e7)
    total = 0
    for i in range(n):
        total += i
    return float(total)


def _time_tasks(fn, tasks: list[tuple], workers: int) -> float:
    from bipedbench.parallel import run_tasks

    t0 = time.perf_counter()
    for index, status, value in run_tasks(fn, tasks, workers):
        if status != "ok":
            raise RuntimeError(f"task {index} {status}: {value}")
    return time.perf_counter() - t0


def bench_sweep(n_trials: int = 16, engine: str = "mujoco", duration: float = SWEEP_DURATION,
                workers: int = 2, reps: int = 2) -> dict[str, Any]:
    """The sweep's wall time with 1 and with ``workers`` workers, interleaved, best of ``reps``.

    Alongside, the same number of pure-CPU tasks of about the trials' length through the same
    runner (``calibration_speedup``): what the machine gives two processes at that moment. On
    an idle 2-core machine it is ~2; when other work holds the cores it drops, and so does the
    sweep's speed-up (``efficiency`` = speedup / calibration_speedup separates the two).
    """
    get_engine(engine)  # imported before the workers fork: each task pays no import
    tasks = sweep_tasks(n_trials, engine, duration)
    per_task = time_sweep(tasks[:2], 1)[0] / 2  # also warms up
    burns = [(per_task,)] * n_trials
    best = {k: math.inf for k in ("s1", "sn", "c1", "cn")}
    for _ in range(max(1, reps)):
        best["s1"] = min(best["s1"], time_sweep(tasks, 1)[0])
        best["sn"] = min(best["sn"], time_sweep(tasks, workers)[0])
        best["c1"] = min(best["c1"], _time_tasks(burn, burns, 1))
        best["cn"] = min(best["cn"], _time_tasks(burn, burns, workers))
    speedup, calib = best["s1"] / best["sn"], best["c1"] / best["cn"]
    return {"engine": engine, "trials": n_trials, "duration_s": duration, "workers": workers,
            "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else os.cpu_count(), "load_average": os.getloadavg()[0],
            "wall_1_worker_s": best["s1"], f"wall_{workers}_workers_s": best["sn"],
            "speedup": speedup, "calibration_speedup": calib, "efficiency": speedup / calib}


# --- output --------------------------------------------------------------------------------

def machine() -> dict[str, Any]:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else os.cpu_count()}


def _fmt(v: float | None, spec: str = ".0f") -> str:
    return "n/a" if v is None else format(v, spec)


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'engine':<10} {'contact':<7} {'harness steps/s':>16} {'bare steps/s':>13} "
             f"{'ratio':>6} {'ratio_cpu':>9}  note"]
    for r in rows:
        flag = " (> aim)" if r["ratio_cpu"] is not None and r["ratio_cpu"] > RATIO_AIM else ""
        lines.append(f"{r['engine']:<10} {r['contact']:<7} {_fmt(r['harness_steps_per_s']):>16} "
                     f"{_fmt(r['bare_steps_per_s']):>13} {_fmt(r['ratio'], '.2f'):>6} "
                     f"{_fmt(r['ratio_cpu'], '.2f'):>9}{flag}  {r['note'] or ''}")
    lines.append(f"ratio = bare steps/s / harness steps/s = harness time / bare time (wall); "
                 f"ratio_cpu = the same in process CPU time (robust to other load); aim ≤ "
                 f"{RATIO_AIM}; best of {{reps}} interleaved repetitions each")
    return "\n".join(lines)


def run_bench(engines: str | None = None, contacts: str = "shared,native",
              steps: int = DEFAULT_STEPS, reps: int = DEFAULT_REPS, as_json: bool = False,
              rollout: bool = False, sweep: bool = False, sweep_trials: int = 16,
              sweep_engine: str = "mujoco", sweep_duration: float = SWEEP_DURATION,
              workers: int = 2) -> int:
    """What ``bipedbench bench`` does; prints a table or one JSON object."""
    names = [e for e in engines.split(",") if e] if engines else None
    modes = tuple(c for c in contacts.split(",") if c)
    out: dict[str, Any] = {"machine": machine(), "steps": steps, "reps": reps,
                           "ratio_aim": RATIO_AIM}
    t0 = time.perf_counter()
    if (names is None or "reference" in names) and "shared" in modes:  # first: its first call
        out["reference_solvers"] = bench_reference(steps, reps)
    out["engines"] = bench_engines(names, modes, steps, reps)
    if rollout:
        try:
            out["rollout"] = mujoco_rollout_bench(steps, reps=reps)
        except Exception as err:  # noqa: BLE001 - reported, the rest stands
            out["rollout"] = {"error": f"{type(err).__name__}: {err}"}
    if sweep:
        out["sweep"] = bench_sweep(sweep_trials, sweep_engine, sweep_duration, workers)
    out["wall_s"] = time.perf_counter() - t0
    if as_json:
        print(json.dumps(out, indent=2))
        return 0
    print(format_table(out["engines"]).replace("{reps}", str(reps)))
    if "reference_solvers" in out:
        print(format_reference(out["reference_solvers"]))
    if "rollout" in out:
        r = out["rollout"]
        if "error" in r:
            print(f"mujoco rollout: {r['error']}")
        else:
            print(f"mujoco native, {r['steps']} steps: bare loop {r['bare_steps_per_s']:.0f} steps/s; "
                  f"rollout variant: Python loop {r['python_variant_steps_per_s']:.0f}, one rollout "
                  f"{r['rollout_steps_per_s']:.0f} ({r['rollout_gain']:.2f}x bare), batch of "
                  f"{r['batch']} on {r['threads']} threads {r['rollout_batch_steps_per_s']:.0f} "
                  f"({r['rollout_batch_gain']:.2f}x); variant vs adapter: hip/angles "
                  f"{r['variant_max_dev_hip_angles']:.2e}, slides off target "
                  f"{r['variant_max_slide_error_m']:.2e} m")
    if "sweep" in out:
        s = out["sweep"]
        w = s["workers"]
        print(f"sweep of {s['trials']} {s['engine']} trials ({s['duration_s']:g} s each): "
              f"1 worker {s['wall_1_worker_s']:.2f} s, {w} workers {s[f'wall_{w}_workers_s']:.2f} s, "
              f"speed-up {s['speedup']:.2f}x on {s['cores']} cores (pure-CPU calibration "
              f"{s['calibration_speedup']:.2f}x at load {s['load_average']:.1f})")
    print(f"bench wall time: {out['wall_s']:.1f} s")
    return 0
