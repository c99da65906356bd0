"""The reference's level orbit continued in θ at touchdown, T_step held, A free: its largest
|Floquet multiplier| against θ (the paper's claim: the most stable walk has θ = 0.32 rad).

    python scripts/theta_stability_scan.py [GAIT_FILE] [--out FILE.json]

GAIT_FILE (default: the stored paper orbit, θ 0.32 rad, T_step 1.035 s) is continued in steps of
0.01 rad up to 0.40 and down until the solve fails (a change of the contact sequence). Each point
takes 2–10 s with the compiled reference.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

from bipedbench.analysis.orbit import solve_orbit
from bipedbench.analysis.stepmap import StepMap
from bipedbench.scenarios.gait_file import gaits_dir, load_gait
from bipedbench.studies.tuning.tuned_gait import stored_orbit

STEP, THETA_MAX, THETA_MIN = 0.01, 0.40, 0.20  #: rad


def scan(path: str) -> list[dict]:
    scen, info = load_gait(path)
    start = stored_orbit(scen, info)
    theta0 = start.theta_td if start.theta_td == start.theta_td else 0.32
    rows = [{"theta": theta0, "A": start.gait.A, "max_multiplier": start.max_multiplier,
             "residual": start.residual, "converged": True}]
    for direction in (+1, -1):
        orbit, k = start, 1
        while THETA_MIN <= (target := round(theta0 + direction * STEP * k, 6)) <= THETA_MAX:
            t0 = time.perf_counter()
            mp = StepMap("reference", replace(scen, gait=orbit.gait), "shared")
            new = solve_orbit(mp, orbit.s, free=("A",), impose={"theta_td": target}, tol=1e-9,
                              max_iter=30, workers=1)
            rows.append({"theta": target, "A": new.gait.A, "max_multiplier": new.max_multiplier,
                         "residual": new.residual, "converged": bool(new.converged)})
            print(f"θ {target:.2f} rad: residual {new.residual:.1e}, A {100 * new.gait.A:.3f} cm, "
                  f"largest |λ| {new.max_multiplier:.2f} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
            if not new.converged:
                break
            orbit, k = new, k + 1
    return sorted(rows, key=lambda r: r["theta"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("gait", nargs="?", default=str(gaits_dir() / "level-paper-reference-shared.toml"))
    parser.add_argument("--out", default=None, help="write the rows as JSON here")
    args = parser.parse_args()
    rows = scan(args.gait)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)
    best = min((r for r in rows if r["converged"]), key=lambda r: r["max_multiplier"])
    print(f"most stable on this branch: θ {best['theta']:.2f} rad, largest |λ| "
          f"{best['max_multiplier']:.2f}")


if __name__ == "__main__":
    main()
