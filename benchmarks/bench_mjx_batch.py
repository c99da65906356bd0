"""Throughput of a basin slice as one batched MJX rollout against sequential MuJoCo-adapter runs.

    python benchmarks/bench_mjx_batch.py [--grid 21] [--duration 0.5] [--scenario level]
                                         [--contact shared] [--json]

Both run the same cells in this one process, one after the other: the grid × grid basin starts
of the mjx combination (``bipedbench.studies.robustness.basin_runs`` / ``basin_initial``: the stored
orbit start with ẋ and φ̇1 offset) of the same resolved scenario, each ``--duration`` s of
simulated time (a stability run's full length is (steps + 5)·T_step, ~15.5 s on level: pass
it to measure that; the default keeps the script within a few minutes on 2 cores).

* MJX: ``bipedbench_mjx.batch.run_batch`` on all cells at once (``jax.vmap`` over the runs,
  ``lax.scan`` over the steps) on JAX's default device; its compile (a first call on the same
  batch shape, one sample long) is timed apart.
* MuJoCo: ``bipedbench.scenarios.driver.run("mujoco", …)`` per cell, in sequence.

Prints engine steps per second of each, counting for both the steps each run needs (up to its
fall, where the driver stops it; the batch keeps stepping a fallen run until every run has
ended, work not counted), their ratio, and the largest |Δ hip| between the MJX and MuJoCo
recordings of the same cell.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
from bipedbench_mjx.batch import run_batch

from bipedbench.scenarios.driver import RECORD_DT, run
from bipedbench.studies.robustness import (
    PHI1D_RANGE,
    XD_RANGE,
    basin_initial,
    basin_runs,
    combos,
    duration_for,
)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", type=int, default=21, help="cells per axis (default: %(default)s)")
    p.add_argument("--duration", type=float, default=0.5,
                   help="s of simulated time per run (default: %(default)s)")
    p.add_argument("--scenario", default="level")
    p.add_argument("--contact", default="shared")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    [combo] = combos(["mjx"], [args.scenario], [args.contact])
    scen = combo.scenario
    cells = basin_runs(combo, args.grid, XD_RANGE, PHI1D_RANGE)
    starts = [basin_initial(combo, c.dxd, c.dphi1d) for c in cells]
    n = len(starts)

    t0 = time.perf_counter()
    run_batch(scen, args.contact, RECORD_DT, starts)  # compile for this batch shape: one sample
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    batch = run_batch(scen, args.contact, args.duration, starts)
    mjx_s = time.perf_counter() - t0
    mjx_steps = sum(len(r.t) * round(r.dt / r.engine_dt) for r in batch)

    t0 = time.perf_counter()
    single = [run("mujoco", scen, args.contact, duration=args.duration, initial=s) for s in starts]
    mujoco_s = time.perf_counter() - t0
    mujoco_steps = sum(len(r.t) * round(r.dt / r.engine_dt) for r in single)

    dev = max(float(np.max(np.abs(a.q[:m, :2] - b.q[:m, :2])))
              for a, b in zip(batch, single, strict=True) if (m := min(len(a.t), len(b.t))))
    res = {
        "cells": n, "duration_s": args.duration, "scenario": scen.name, "contact": args.contact,
        "gait": scen.gait_source, "engine_dt_s": batch[0].engine_dt,
        "jax_backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()],
        "mjx_compile_s": compile_s, "mjx_wall_s": mjx_s, "mjx_steps": mjx_steps,
        "mjx_steps_per_s": mjx_steps / mjx_s,
        "mujoco_wall_s": mujoco_s, "mujoco_steps": mujoco_steps,
        "mujoco_steps_per_s": mujoco_steps / mujoco_s,
        "speedup": (mjx_steps / mjx_s) / (mujoco_steps / mujoco_s),
        "outcomes_mjx": sorted({r.status for r in batch}),
        "max_hip_dev_mjx_vs_mujoco_m": dev,
    }
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"basin slice {args.grid}x{args.grid} = {n} runs of {scen.name} ({scen.gait_source}), "
          f"{args.contact} contact, {args.duration:g} s simulated each at dt = "
          f"{res['engine_dt_s']:g} s (a stability run's full length, 10 + 5 steps, is "
          f"{duration_for(scen, 10):.1f} s: pass --duration)")
    print(f"JAX backend {res['jax_backend']} ({', '.join(res['devices'])}), float64")
    print(f"MJX batched (vmap over {n} runs): compile {compile_s:.1f} s, rollout {mjx_s:.1f} s, "
          f"{mjx_steps:.3g} steps = {res['mjx_steps_per_s']:.3g} steps/s")
    print(f"MuJoCo sequential ({n} runs):     {mujoco_s:.1f} s, {mujoco_steps:.3g} steps = "
          f"{res['mujoco_steps_per_s']:.3g} steps/s")
    print(f"MJX batched / MuJoCo sequential: {res['speedup']:.2f}x; "
          f"max |hip MJX − MuJoCo| over the cells {dev:.2e} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
