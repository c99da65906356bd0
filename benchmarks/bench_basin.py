"""Wall time of one engine's basin slice on 1 and 2 local workers and a 2-worker Dask LocalCluster.

    python benchmarks/bench_basin.py [--engine mujoco] [--scenario level] [--contact shared]
                                     [--grid 21] [--steps 10] [--json]

Each slice runs every cell afresh (the cache is bypassed) through the same
``bipedbench.runner.parallel.run_tasks`` that ``bipedbench stability`` uses, one after the other in one
process; the cluster's start-up is timed apart from its slice. Prints the three wall times side
by side with each one's speed-up over 1 worker (the targets: a 21 × 21 slice within
5 min on this 2-core machine, ≥ 1.8× on 2 workers).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from bipedbench.studies.robustness import PHI1D_RANGE, XD_RANGE, Runner, basin_runs, combos


def time_slice(runs: list, out: Path, steps: int, workers: int, executor: str = "local",
               scheduler: str | None = None) -> tuple[float, float]:
    """(wall s, fraction recovered) of one basin slice."""
    runner = Runner(out, steps, workers, 900.0, executor, scheduler, force=True)
    t0 = time.perf_counter()
    rows = runner.batch(runs)
    return time.perf_counter() - t0, sum(r["outcome"] == "recovered" for r in rows) / len(rows)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engine", default="mujoco")
    p.add_argument("--scenario", default="level")
    p.add_argument("--contact", default="shared")
    p.add_argument("--grid", type=int, default=21)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    from distributed import LocalCluster

    [combo] = combos([args.engine], [args.scenario], [args.contact])
    runs = basin_runs(combo, args.grid, XD_RANGE, PHI1D_RANGE)
    result: dict = {"engine": args.engine, "scenario": args.scenario, "contact": args.contact,
                    "cells": len(runs), "cores": len(os.sched_getaffinity(0)),
                    "load_average": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        result["wall_1_s"], result["recovered_1"] = time_slice(runs, out, args.steps, 1)
        result["wall_2_s"], result["recovered_2"] = time_slice(runs, out, args.steps, 2)
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            result["dask_startup_s"] = time.perf_counter() - t0
            result["wall_dask_2_s"], result["recovered_dask_2"] = time_slice(runs, out, args.steps, 2, "dask",
                                                    cluster.scheduler_address)
    result["speedup_2"] = result["wall_1_s"] / result["wall_2_s"]
    result["speedup_dask_2"] = result["wall_1_s"] / result["wall_dask_2_s"]
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{args.engine} {args.scenario} {args.contact}: {args.grid} x {args.grid} basin slice "
          f"({len(runs)} runs of {args.steps + 5} steps; {result['cores']} cores, load "
          f"{result['load_average']:.1f} at the start)")
    print(f"{'':>22}{'wall s':>10}{'speed-up':>10}{'recovered':>11}")
    for label, key, speed in (("1 local worker", "1", 1.0),
                              ("2 local workers", "2", result["speedup_2"]),
                              ("Dask LocalCluster (2)", "dask_2", result["speedup_dask_2"])):
        print(f"{label:>22}{result[f'wall_{key}_s']:>10.2f}{speed:>9.2f}x"
              f"{result[f'recovered_{key}']:>11.0%}")
    print(f"(Dask cluster start-up {result['dask_startup_s']:.2f} s, not in its wall time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
