"""Sweep speed-up from 1 to N workers: 16 level trials walking the tuned gait (v0 ×0.98…1.02).

    python benchmarks/bench_sweep.py [--trials 16] [--engine mujoco] [--duration 3.0]
                                     [--workers 2] [--reps 2] [--json]

The 1-worker and N-worker sweeps run interleaved in one process (best of ``--reps`` each),
through the same ``bipedbench.runner.parallel.run_tasks`` that ``compare`` uses; prints both wall
times and the speed-up (the target: ≥ 1.8 with 2 workers on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json

from bipedbench.app.bench_sweep import SWEEP_DURATION, bench_sweep


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=16)
    p.add_argument("--engine", default="mujoco")
    p.add_argument("--duration", type=float, default=SWEEP_DURATION, help="s of simulated time per trial")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    r = bench_sweep(args.trials, args.engine, args.duration, args.workers, args.reps)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        w = r["workers"]
        print(f"{r['trials']} {r['engine']} trials of {r['duration_s']:g} s: 1 worker "
              f"{r['wall_1_worker_s']:.2f} s, {w} workers {r[f'wall_{w}_workers_s']:.2f} s, "
              f"speed-up {r['speedup']:.2f}x ({r['cores']} cores; pure-CPU calibration "
              f"{r['calibration_speedup']:.2f}x at load {r['load_average']:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
