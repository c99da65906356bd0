"""Speed of the harness against a bare engine loop, and of the reference's two solvers.

For each engine and contact mode, side by side in one run:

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
nothing on top of the engine.

Runs start from the level scenario's mid-stance initial state under its gait program. Times
are wall (and process CPU) seconds; rates are engine steps per wall second.

A row whose wall or CPU ratio is above :data:`RATIO_AIM` gets the reason measured
(:func:`breakdown`, ``breakdown_us``): its harness time beyond the bare loop, in µs per step,
split by interleaved CPU timings of the adapter driven through its contract the way the driver
calls it, stage by stage (:func:`time_stages`; best of :data:`BREAKDOWN_REPS` runs of
:data:`BREAKDOWN_STEPS` steps each): **adapter step** (the steps, in shared mode with the feet read and
the law evaluated, against the bare loop: the adapter's own per-step bookkeeping, e.g. state
it reads back for the recording), **GRF read** (``foot_grf`` after every native step),
**samples** (``get_state`` and ``joint_forces`` per recorded sample) and **driver** (the rest:
the driver's loop, force extremes, contact events, GRF sums, records).

:func:`bench_reference` times the reference's two solvers on the same run: the compiled one
(the default) and the readable scipy one (``ReferenceEngine.compiled = False``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bipedbench.core.contact import ContactLaw
from bipedbench.core.errors import Unsupported
from bipedbench.engines.base import BareLoop, Capability, FlatFeet, FlatStep, SimSetup, mode_capability
from bipedbench.engines.registry import describe, entries, get_engine
from bipedbench.scenarios.driver import RECORD_DT, simulate
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import load_scenario

DEFAULT_STEPS = 20_000  #: engine steps per timed run (2 s of simulated time at dt = 1e-4)
DEFAULT_REPS = 3  #: interleaved repetitions; the best of each is kept
RATIO_AIM = 1.3  #: harness time / bare time aimed at; a row above it gets its breakdown
STAGES = ("adapter step", "GRF read", "samples", "driver")  #: the parts of ``breakdown_us``
#: a breakdown's timed runs: short and many (its parts are differences of minima, which the
#: quiet moments of a shared machine give)
BREAKDOWN_STEPS = 3000
BREAKDOWN_REPS = 25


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


def time_stages(p: Problem, steps: int) -> tuple[float, float, float]:
    """CPU s of ``steps`` steps of the adapter driven through its contract as the driver calls
    it (same outer work as :func:`time_bare`), cumulatively: the steps (in shared mode with the
    feet read and the law evaluated before each); + ``foot_grf`` after each native step; +
    ``get_state`` (and the law's ``update_state``) and ``joint_forces`` per recorded sample."""
    out = []
    shared = p.setup.mode == "shared"
    for stage in (1, 2, 3):
        c0 = time.process_time()
        adapter = p.cls(p.setup)
        try:
            adapter.set_state(p.q0, p.qd0)
            targets_pos, targets_vel = p.program.arrays((np.arange(steps) + 1) * p.setup.dt)
            _drive_stage(adapter, p, shared, stage, steps, targets_pos, targets_vel)
        finally:
            adapter.close()
        out.append(time.process_time() - c0)
    return out[0], out[1], out[2]


def _drive_stage(adapter, p: Problem, shared: bool, stage: int, steps: int,
                 targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
    """The loop of :func:`time_stages` up to ``stage`` (1: steps, 2: + GRF, 3: + samples)."""
    setup, every = p.setup, p.every
    law = ContactLaw(setup.contact, setup.ground, setup.dt, setup.spec) if shared else None
    flat_step = isinstance(adapter, FlatStep)
    if flat_step:
        targets_pos, targets_vel = targets_pos.tolist(), targets_vel.tolist()
        step, grf = adapter.step_flat, adapter.foot_grf_flat
    else:
        step, grf = adapter.step, adapter.foot_grf
    feet = adapter.foot_state_flat if isinstance(adapter, FlatFeet) else None
    gated = law is not None and law.gated
    forces = np.zeros((2, 2))
    jf = stage == 3 and Capability.JOINT_FORCES in adapter.capabilities
    for n in range(steps):
        sample = stage == 3 and n % every == 0
        if sample:
            q, _ = adapter.get_state()
            if law is not None:
                law.update_state(q)
        if law is None:
            step(targets_pos[n], targets_vel[n], None)
            if stage >= 2:
                grf()
        else:
            if feet is not None and not gated:
                p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z = feet()
                f0x, f0z, _ = law.force(p0x, p0z, v0x, v0z, 0)
                f1x, f1z, _ = law.force(p1x, p1z, v1x, v1z, 1)
            else:
                law.feet(*adapter.foot_state(), forces)
                (f0x, f0z), (f1x, f1z) = forces.tolist()
            if flat_step:
                step(targets_pos[n], targets_vel[n], (f0x, f0z, f1x, f1z))
            else:
                forces[0, 0], forces[0, 1], forces[1, 0], forces[1, 1] = f0x, f0z, f1x, f1z
                step(targets_pos[n], targets_vel[n], forces)
        if sample and jf:
            adapter.joint_forces()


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
            elif not issubclass(cls, BareLoop):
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
            if issubclass(p.cls, BareLoop) and Capability.CONTINUOUS not in p.cls.capabilities:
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
        if above_aim(row):
            row["breakdown_us"] = breakdown(cases[i][1])  # type: ignore[arg-type]
    return [row for row, _ in cases]


def above_aim(row: dict[str, Any]) -> bool:
    """Whether a row's wall or CPU ratio is above :data:`RATIO_AIM`."""
    return any(r is not None and r > RATIO_AIM for r in (row["ratio"], row["ratio_cpu"]))


def breakdown(p: Problem, steps: int = BREAKDOWN_STEPS, reps: int = BREAKDOWN_REPS
              ) -> dict[str, float]:
    """µs per step of the harness beyond the bare loop, by :data:`STAGES` (and ``bare``, the
    bare loop's µs per step, and ``total``): interleaved CPU timings of ``steps`` steps of the
    bare loop, :func:`time_stages` and the harness, best of ``reps`` each."""
    best = [math.inf] * 5  # bare, the three stages, harness
    for _ in range(max(1, reps)):
        times = (time_bare(p, steps)[1], *time_stages(p, steps), _harness_run(p, steps)[1])
        best = [min(a, b) for a, b in zip(best, times, strict=True)]
    us = [t / steps * 1e6 for t in best]
    out = {name: us[k + 1] - us[k] for k, name in enumerate(STAGES)}
    out["total"] = us[4] - us[0]
    out["bare"] = us[0]
    return out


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
