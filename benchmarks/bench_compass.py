"""Wall time of a cold and a warm `bipedbench validate compass` (the second run reads the cache).

    python benchmarks/bench_compass.py [--engines reference,mujoco,…] [--workers 2] [--out DIR]
                                       [--native] [--json]

Both runs are the CLI in a subprocess on one output folder (a fresh temporary one by default);
the cold run recomputes every piece (``--force``), the warm one reuses them; ``--native`` adds
the engines' own-contact pieces (``validate compass --native``). Prints both wall
times, the machine's cores and its load average before the cold run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def validate(out: Path, engines: str | None, workers: int | None, force: bool,
             native: bool = False) -> float:
    """s of wall time of one `bipedbench validate compass --out out` (its output discarded)."""
    cli = "import sys; from bipedbench.app.cli import main; sys.exit(main())"
    cmd = [sys.executable, "-c", cli, "validate", "compass", "--out", str(out)]
    cmd += (["--engines", engines] if engines else []) + (["--workers", str(workers)] if workers else [])
    cmd += ["--force"] if force else []
    cmd += ["--native"] if native else []
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engines", default=None, help="comma-separated (default: all)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    p.add_argument("--native", action="store_true", help="add the native-contact pieces")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-compass-") as tmp:
        out = args.out or Path(tmp)
        load = os.getloadavg()[0]
        cold = validate(out, args.engines, args.workers, force=True, native=args.native)
        warm = validate(out, args.engines, args.workers, force=False, native=args.native)
    r = {"cold_s": cold, "warm_s": warm, "cores": len(os.sched_getaffinity(0)), "load_average": load,
         "engines": args.engines or "all", "native": args.native}
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        what = f"{r['engines']} engines" + (", native" if args.native else "")
        print(f"validate compass ({what}): cold {cold:.1f} s, warm {warm:.1f} s "
              f"({r['cores']} cores, load {load:.1f} before the cold run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
