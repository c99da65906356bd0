"""The slope family: the tuned slope orbit continued in the ground slope α (the paper's Fig. 7).

The paper's claim (§4, Fig. 7): with the prismatic knees taking up the slope, the
kick-and-sink program (amplitude A, m; clock period T_step, s) need not change with α. The
family measures it. Starting from the stored slope orbit (α = 0.2 rad, knees on),
natural-parameter continuation steps α towards each end of [−0.2, 0.2] rad; at every α the
periodic orbit is re-solved by Levenberg–Marquardt shooting on the reference's step map
(rtol 1e-8), started from a linear extrapolation of the last two orbits, with T_step held
and A free under one more equation: the step length stays the 0.2 rad orbit's (a square
system, so an isolated orbit and a well-defined A(α)). A failed solve halves the α step (down
to ``MIN_STEP``); the branch ends there and the failure is recorded.

The swing foot's clearance: below α ≈ 0.119 rad the swing foot of this law scuffs the ground
at mid-swing (at 0.114 it touches at 35–55 % of the step), a new contact event that makes the
step map non-smooth (largest |λ| ~1e7) and ended the family there. The family therefore uses
the compass gait's touchdown rule ``ahead`` (the published walkers ignore mid-swing scuffing
the same way: a foot out of contact touches down only once it is ahead of the other foot).
Where no scuff happens it changes nothing: the stored 0.2 rad orbit is an orbit of both.

Measured (``touchdown = "ahead"``): the family runs from 0.2 down to 0.097 rad, A rising
1.28 → 3.08 cm; there dA/dα → 0 (3.04, 3.08, then 3.10 cm at the failed 0.092), a fold: at
this step length and T_step no orbit continues to lower slopes by natural continuation
(a pseudo-arclength continuation would follow the turn; it is not built).

Why A is solved at a constant step length: with A and T_step both held, the orbit folds at
α ≈ 0.18 rad (measured: its step shrinks from 0.356 m at 0.2 to 0.292 m at 0.1875, and there
is no orbit at 0.178), so one program does not walk every slope; with both free the system is
underdetermined and the solver drifts along a set of orbits (A jumped 2.0 → 1.3 cm over
0.0125 rad), so "tuned A against α" would be arbitrary.

Regenerate the stored family: ``python -m bipedbench.tuning.family`` (about 15 minutes on
2 cores); ``bipedbench sweep slope`` plots it beside the basic motion.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bipedbench.tuning.orbit import Orbit, solve_orbit
from bipedbench.tuning.stepmap import NS, StepMap
from bipedbench.tuning.tune import gait_path, gaits_dir, load_gait, stored_orbit

FREE: tuple[str, ...] = ("A",)  #: gait fields solved for with the orbit (module notes)
ALPHA_RANGE = (-0.2, 0.2)  #: rad, the sweep's span
STEP = 0.025  #: rad, the initial continuation step
MIN_STEP = 0.003  #: rad: a solve that fails at this step ends the branch
FAMILY_FILE = "slope-family-reference-shared.json"
#: the swing foot's clearance (module notes): it may touch down only ahead of the stance foot
TOUCHDOWN = "ahead"


def family_path() -> Path:
    return gaits_dir() / FAMILY_FILE


def _row(alpha: float, orbit: Orbit) -> dict[str, Any]:
    return {"slope": alpha, "A": orbit.gait.A, "T_step": orbit.gait.T_step,
            "residual": orbit.residual, "converged": orbit.converged,
            "max_multiplier": orbit.max_multiplier, "advance_m": orbit.advance,
            "speed_mps": orbit.advance / orbit.gait.T_step, "v0": float(orbit.s[3]),
            "section": orbit.s.tolist()}


def _branch(scen, orbit: Orbit, alpha0: float, stop: float, tol: float, say,
            step_length: float) -> list[dict]:
    """Continue from (alpha0, orbit) towards ``stop``; the converged rows (and a last failure)."""
    direction = np.sign(stop - alpha0)
    rows: list[dict] = []
    hist = [(alpha0, np.concatenate([orbit.s, [getattr(orbit.gait, k) for k in FREE]]))]
    step = STEP
    alpha = alpha0
    while direction * (stop - alpha) > 1e-12:
        nxt = alpha + direction * min(step, abs(stop - alpha))
        if len(hist) >= 2:  # linear predictor from the last two orbits
            (a1, z1), (a2, z2) = hist[-2], hist[-1]
            z = z2 + (z2 - z1) * (nxt - a2) / (a2 - a1)
        else:
            z = hist[-1][1]
        gait = replace(scen.gait, **{k: float(v) for k, v in zip(FREE, z[NS:], strict=True)})
        sc = replace(scen, gait=gait, ground=replace(scen.ground, slope=float(nxt)))
        o = solve_orbit(StepMap("reference", sc, "shared", rtol=1e-8), z[:NS], free=FREE,
                        tol=tol, max_iter=30, advance=step_length)
        say(f"  slope {nxt:+.4f}: residual {o.residual:.1e}, step {o.advance:.3f} m, "
            f"A {o.gait.A * 100:.3f} cm, T_step {o.gait.T_step:.4f} s, max|λ| "
            f"{o.max_multiplier:.2f}")
        if o.converged:
            rows.append(_row(float(nxt), o))
            hist.append((float(nxt), np.concatenate([o.s, [getattr(o.gait, k) for k in FREE]])))
            alpha = nxt
            step = min(step * 1.5, STEP)
        elif step / 2 >= MIN_STEP:
            step /= 2
        else:
            rows.append(_row(float(nxt), o))  # the failure that ends the branch
            break
    return rows


def slope_family(tol: float = 1e-9, verbose: bool = True) -> dict[str, Any]:
    """The family from the stored slope orbit over ALPHA_RANGE (rows sorted by slope)."""
    def say(msg: str) -> None:
        if verbose:
            print(msg, flush=True)

    t0 = time.time()
    scen, info = load_gait(gait_path("slope", "reference", "shared"))
    scen = replace(scen, contact=replace(scen.contact, touchdown=TOUCHDOWN))
    start = replace(stored_orbit(scen, info), free=FREE)
    alpha0 = scen.ground.slope
    rows = [_row(alpha0, start)]
    for stop in (ALPHA_RANGE[0], ALPHA_RANGE[1]):
        say(f"continuing from slope {alpha0:+.3f} towards {stop:+.3f}")
        rows += _branch(scen, start, alpha0, stop, tol, say, start.advance)
    rows.sort(key=lambda r: r["slope"])
    return {"free": list(FREE), "step_length_m": start.advance, "tol": tol,
            "engine": "reference", "contact": "shared",
            "knee": scen.gait.knee, "theta": scen.gait.theta, "v_eps": scen.contact.v_eps,
            "c": scen.contact.c, "touchdown": scen.contact.touchdown, "wall_s": time.time() - t0,
            "command": "python -m bipedbench.tuning.family", "rows": rows}


def stored_family() -> dict[str, Any] | None:
    p = family_path()
    return json.loads(p.read_text()) if p.exists() else None


def main() -> None:
    from bipedbench.io import atomic_write

    fam = slope_family()
    atomic_write(family_path(), lambda p: p.write_text(json.dumps(fam, indent=1)))
    print(f"wrote {family_path()} ({fam['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
