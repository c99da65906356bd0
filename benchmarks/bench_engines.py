"""Harness vs bare-engine steps/s per engine and contact mode (a thin wrapper of ``bipedbench bench``).

    python benchmarks/bench_engines.py [--engines mujoco,dart] [--contact shared,native]
                                       [--steps 20000] [--reps 3] [--rollout] [--json]

Prints, measured side by side in one run (interleaved repetitions, best of each), the
driver's steps/s, the adapter's bare loop's steps/s and their ratio (aim ≤ 1.3), and for a row
above the aim the reason: where its µs per step beyond the bare loop go. See
:mod:`bipedbench.app.bench`.
"""

from __future__ import annotations

import sys

from bipedbench.app.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
