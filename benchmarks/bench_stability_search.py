"""The tuner's stability search: best max |Floquet multiplier| per engine and mode.

    python benchmarks/bench_stability_search.py [--engines mujoco,reference] [--scenario level]
                                                [--contact shared,native] [--budget 12]
                                                [--free A,T_step,psi] [--workers 2] [--out DIR]
                                                [--verbose]

For each engine × contact mode, starts from the package's stored gait and orbit of that
combination (``resolve_scenario``) and runs :func:`bipedbench.studies.tuning.stability.stability_search`
with at most ``--budget`` candidates (each an orbit solve of up to 8 Levenberg–Marquardt
iterations). Prints one line per combination: the start's and the best max |λ|, candidates
solved and converged, the smooth radius of the best orbit's map along ẋ (m/s) and the wall
time (``--verbose``: every candidate too). ``--out DIR`` also writes each best gait
(``<scenario>-<engine>-<contact>-stable.toml``: ``load_gait`` takes the scenario's name from
before the first dash).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bipedbench.scenarios.scenario import resolve_scenario
from bipedbench.studies.tuning.stability import stability_search, write_stable_gait


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engines", default="mujoco", help="comma-separated engine names")
    p.add_argument("--scenario", default="level")
    p.add_argument("--contact", default="shared", help="comma-separated contact modes")
    p.add_argument("--budget", type=int, default=12, help="candidates (optimizer calls) per search")
    p.add_argument("--free", default="A,T_step,psi", help="comma-separated gait fields")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=None, help="folder for the best gaits (default: none)")
    p.add_argument("--verbose", action="store_true", help="print every candidate")
    args = p.parse_args()
    free = tuple(args.free.split(","))
    print(f"stability search, scenario {args.scenario}, free {', '.join(free)}, "
          f"budget {args.budget}")
    for engine in args.engines.split(","):
        for contact in args.contact.split(","):
            scen = resolve_scenario(args.scenario, [], engine, contact)
            res = stability_search(engine, scen, contact, free, args.budget, args.workers,
                                   say=print if args.verbose else lambda _msg: None)
            if args.out is not None:
                write_stable_gait(res, args.out / f"{args.scenario}-{engine}-{contact}-stable.toml")
            print(f"{engine:10s} {contact:7s} start max|λ| {res.start_max_multiplier:8.4g}  "
                  f"best {res.orbit.max_multiplier:8.4g}  candidates {res.evaluations:3d}  "
                  f"converged {res.converged_count:3d}  smooth radius {res.smooth_radius:7.1g} m/s  "
                  f"{res.seconds:6.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
