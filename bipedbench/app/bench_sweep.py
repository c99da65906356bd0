"""A sweep of short trials through the worker pool: its wall time with 1 and with N workers.

:func:`bench_sweep` runs level trials of an engine's tuned gait (``gait.v0`` varied around the
tuned orbit) through :func:`bipedbench.runner.parallel.run_tasks`, beside a pure-CPU calibration of
what the machine gives N processes at that moment. Times are wall seconds.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np

from bipedbench.engines.registry import get_engine
from bipedbench.runner.trial import run_trial  # imported here, before workers fork (pandas: ~0.3 s)
from bipedbench.scenarios.scenario import resolve_scenario

SWEEP_DURATION = 3.0  #: simulated s per sweep trial (~0.4 s of wall time each for mujoco)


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
    from bipedbench.runner.parallel import run_tasks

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
    from bipedbench.runner.parallel import run_tasks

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
