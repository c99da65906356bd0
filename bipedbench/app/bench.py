"""``bipedbench bench``: the speed benchmarks run and printed (a table, or one JSON object).

For each engine and contact mode, the harness against the adapter's bare loop
(:mod:`bipedbench.app.bench_harness`); when the reference's shared row is measured, its compiled and
readable solvers side by side; with ``--rollout``, MuJoCo's batched rollout
(:mod:`bipedbench.app.bench_rollout`); with ``--sweep``, a sweep of short trials with 1 and with N
workers (:mod:`bipedbench.app.bench_sweep`). Rates are engine steps per wall second; ``ratio`` =
harness time ÷ bare time, aimed at ≤ :data:`RATIO_AIM`. A row above the aim is printed with its
reason: its measured breakdown (``breakdown_us``, :func:`~bipedbench.app.bench_harness.breakdown`)
and, where known, what the dominant part comes from (:data:`WHY_ABOVE_AIM`).
"""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Any

from bipedbench.app.bench_harness import (
    DEFAULT_REPS,
    DEFAULT_STEPS,
    RATIO_AIM,
    STAGES,
    above_aim,
    bench_engines,
    bench_reference,
)
from bipedbench.app.bench_rollout import mujoco_rollout_bench
from bipedbench.app.bench_sweep import SWEEP_DURATION, bench_sweep

#: what the measured breakdown of a row above the aim comes from, by (engine, contact): per-call
#: timings of the adapters (µs per step at 1 ms samples, this project's machine)
WHY_ABOVE_AIM: dict[tuple[str, str], str] = {
    ("dart", "native"): "GRF read ~1.8: after every step dartpy copies the world's "
                        "CollisionResult and its Contact list into Python (~0.6) and each "
                        "contact's force vector and collision object (~0.6 a contact, ~1 a step); "
                        "samples ~0.45: get_state's copies and joint_forces' four body wrenches; "
                        "driver ~0.75: the per-step GRF sums, extremes and threshold tests (the "
                        "rigid contact chatters: a crossing every ~6 steps)",
    ("pymunk", "native"): "adapter step ~1.0: after every cpSpaceStep the adapter copies the body "
                          "rows (~0.45: get_state's velocity is the mean of the stored velocities "
                          "before and after the step), walks the cached arbiters (~0.3) and reads "
                          "their impulses (the GRF, ~0.1), which the bare loop skips; samples "
                          "~0.6: get_state and joint_forces rebuild the state in Python; driver ~0.7",
    ("pymunk", "shared"): "the bare step is only ~5 (pymunk's own ~2.5), so the per-sample "
                          "state rebuild (~0.55) and the driver's per-step Python (~0.5) weigh "
                          "~20 %",
}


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
        flag = " (> aim)" if above_aim(r) else ""
        lines.append(f"{r['engine']:<10} {r['contact']:<7} {_fmt(r['harness_steps_per_s']):>16} "
                     f"{_fmt(r['bare_steps_per_s']):>13} {_fmt(r['ratio'], '.2f'):>6} "
                     f"{_fmt(r['ratio_cpu'], '.2f'):>9}{flag}  {r['note'] or ''}")
        if r.get("breakdown_us"):
            lines.append(f"{'':<19}why: {why_above_aim(r)}")
    lines.append(f"ratio = bare steps/s / harness steps/s = harness time / bare time (wall); "
                 f"ratio_cpu = the same in process CPU time (robust to other load); aim ≤ "
                 f"{RATIO_AIM}; best of {{reps}} interleaved repetitions each")
    return "\n".join(lines)


def why_above_aim(row: dict[str, Any]) -> str:
    """The reason for a row above the aim: its measured breakdown and what it comes from."""
    b = row["breakdown_us"]
    parts = ", ".join(f"{name} {b[name]:+.1f}" for name in STAGES)
    why = WHY_ABOVE_AIM.get((row["engine"], row["contact"]))
    return (f"+{b['total']:.1f} µs/step over the bare {b['bare']:.1f} (CPU): {parts}"
            + (f"; {why}" if why else ""))


def format_reference(r: dict[str, Any]) -> str:
    """:func:`~bipedbench.app.bench_harness.bench_reference`'s result as one line."""
    return (f"reference solvers, {r['steps']} steps ({r['simulated_s']:g} s): compiled "
            f"{r['compiled_steps_per_s']:.0f} steps/s (real-time factor {r['compiled_rtf']:.1f}), "
            f"readable {r['readable_steps_per_s']:.0f} steps/s ({r['readable_rtf']:.2f}): "
            f"{r['speedup']:.1f}x; first compiled call {r['compiled_first_call_s']:.2f} s; "
            f"max |q difference| {r['max_dev_hip_angles']:.1e} m/rad")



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
