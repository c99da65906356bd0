"""The slope family: the tuned slope orbit continued in the ground slope α (the paper's Fig. 7).

The paper's claim (§4, Fig. 7): with the prismatic knees taking up the slope, the
kick-and-sink program (amplitude A, m; clock period T_step, s) need not change with α. The
family measures it. From the stored slope orbit (α = 0.2 rad, knees on, reference engine,
shared contact) the branch of periodic orbits is followed in α towards −0.2 rad with T_step
held and A solved under one more equation: the step length along the ground stays the
0.2 rad orbit's. Unknowns z = (s (7,), A (m), α (rad)), equations F(z) = (P(s; A, α) − s,
advance − L) (8,): one free direction, the branch.

Pseudo-arclength continuation (:func:`continue_arclength`, generic in F): in the scaled
variables z / ``SCALE`` the predictor follows the unit null vector of ∂F/∂z (forward
differences, one batch of step-map evaluations, the α column on its own map); the corrector
is Newton on F = 0 plus t·(z − z_pred) = 0, so it passes folds of α, which natural
continuation in α cannot. Folds are located where the tangent's α component changes sign.
Largest |λ|: the eigenvalues of ∂P/∂s, the state block of the same Jacobian.

The family uses the compass gait's touchdown rule ``ahead`` (a foot out of contact touches
down only once it is ahead of the other foot): with the slope scenario's own rule the swing foot
scuffs the ground at mid-swing on lower slopes, a contact event that makes the step map
non-smooth; the stored 0.2 rad orbit is an orbit of both. A is solved at a constant step length
because with A and T_step both held the orbit folds within a few hundredths of a radian, and
with both free the system is underdetermined. The measured family and its fold:
``docs/results.md``.

Regenerate the stored family: ``python -m bipedbench.studies.tuning.family`` (30 s, one process);
``bipedbench sweep slope`` plots it beside the basic motion.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bipedbench.analysis.orbit import forward_jacobian, multipliers, residual_batch
from bipedbench.analysis.stepmap import NS, StepMap
from bipedbench.scenarios.gait_file import gait_path, gaits_dir, load_gait
from bipedbench.scenarios.scenario import Scenario

FREE: tuple[str, ...] = ("A",)  #: gait fields solved for with the orbit (module notes)
ALPHA_RANGE = (-0.2, 0.2)  #: rad, the sweep's span
#: scales of z = (h m, φ0 rad, φ1 rad, ẋ m/s, ż m/s, φ̇0 rad/s, φ̇1 rad/s, A m, α rad) in
#: the arclength norm: A in cm, α in 0.1 rad, the state as it is
SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.01, 0.1])
DS, DS_MIN, DS_MAX = 0.1, 1e-4, 0.25  #: scaled arclength steps: first, smallest, largest
MAX_POINTS = 300  #: points of the branch at most
TOL = 1e-9  #: max|F| of an accepted point
RTOL = 1e-8  #: the reference solver's tolerance in the step map
FAMILY_FILE = "slope-family-reference-shared.json"
#: the swing foot's clearance (module notes): it may touch down only ahead of the stance foot
TOUCHDOWN = "ahead"


@dataclass
class Point:
    """A converged point of a continued branch, in the problem's own variables z (n,)."""

    z: np.ndarray  #: (n,) the solution, the continuation parameter last
    tangent: np.ndarray  #: (n,) unit tangent in the scaled variables z / scale, oriented forward
    jacobian: np.ndarray  #: (n − 1, n) ∂F/∂z at z
    residual: float  #: max-norm of F(z)
    arclength: float  #: scaled arclength from the branch's start
    iterations: int  #: Newton iterations of the corrector


def null_tangent(J: np.ndarray, scale: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """The unit null vector of J·diag(scale) (the branch's tangent in z / scale), oriented
    along ``previous`` (or towards a falling last component, the parameter, if none)."""
    t = np.linalg.svd(J * scale[None, :])[2][-1]
    ref = previous if previous is not None else -np.eye(len(t))[-1]
    return t if t @ ref >= 0 else -t


def correct(F: Callable[[np.ndarray], np.ndarray], z: np.ndarray, c: np.ndarray, target: float,
            scale: np.ndarray, tol: float, max_iter: int = 8, h: float = 1e-6
            ) -> tuple[np.ndarray, float, int, np.ndarray | None]:
    """Newton on F(z) = 0 with one linear condition c·(z / scale) = target, from z.

    With c the tangent and target c·(z_pred / scale) this is the pseudo-arclength corrector;
    with c a unit vector it fixes that variable. Steps are halved until max|F| falls (or the
    point fails: a NaN row). Returns (z, max|F|, iterations, ∂F/∂z at z or None).
    """
    r = F(z[None, :])[0]
    err = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else math.inf
    for it in range(1, max_iter + 1):
        if not math.isfinite(err):
            return z, err, it, None
        J = forward_jacobian(F, z, r, h * np.maximum(1.0, np.abs(z)))
        if err < tol:
            return z, err, it - 1, J
        G = np.vstack([J, c / scale])
        g = np.append(r, c @ (z / scale) - target)
        try:
            dz = -np.linalg.solve(G, g)
        except np.linalg.LinAlgError:
            return z, err, it, None
        for _ in range(6):
            rt = F((z + dz)[None, :])[0]
            et = float(np.max(np.abs(rt))) if np.all(np.isfinite(rt)) else math.inf
            if et < err:
                break
            dz = dz / 2
        else:
            return z, err, it, None
        z, r, err = z + dz, rt, et
    J = forward_jacobian(F, z, r, h * np.maximum(1.0, np.abs(z))) if err < tol else None
    return z, err, max_iter, J


def continue_arclength(F: Callable[[np.ndarray], np.ndarray], z0: np.ndarray,
                       scale: np.ndarray, ds: float, ds_min: float, ds_max: float,
                       stop: Callable[[np.ndarray], bool], tol: float, max_points: int = 200,
                       max_iter: int = 8, h: float = 1e-6,
                       bounds: tuple[float, float] | None = None, max_turn: float = 0.3,
                       say: Callable[[str], None] = lambda _: None
                       ) -> tuple[list[Point], str]:
    """Pseudo-arclength continuation of F(z) = 0, F: (m, n) -> (m, n − 1), from a solution z0.

    The last component of z is the parameter; the branch starts with it falling. In the
    scaled variables u = z / scale: predictor u + ds·t with t the null vector of ∂F/∂u
    (:func:`null_tangent`, oriented like the previous one); corrector :func:`correct` on
    t·(u − u_pred) = 0. Step control: ds ×1.5 after a corrector of ≤ 3 iterations (to
    ``ds_max``), ÷2 after a failure; a point further than 2·ds away, or whose tangent turns
    by more than ``max_turn`` rad from the last, counts as one (a jump to another branch, or
    a corner of a non-smooth F, which no step small enough passes); the branch ends below
    ``ds_min``, when ``stop(z)``, after ``max_points`` or, with ``bounds`` (lo, hi), where
    the parameter leaves them (the last point solved with the parameter fixed on the bound).
    Returns the points and why the branch ended.
    """
    r0 = F(z0[None, :])[0]
    J0 = forward_jacobian(F, z0, r0, h * np.maximum(1.0, np.abs(z0)))
    t = null_tangent(J0, scale, None)
    pts = [Point(z0, t, J0, float(np.max(np.abs(r0))), 0.0, 0)]
    n = len(z0)
    e_p = np.eye(n)[-1]
    while len(pts) < max_points:
        p = pts[-1]
        u = p.z / scale
        u_pred = u + ds * p.tangent
        z_pred = u_pred * scale
        crossed = [b for b in bounds or () if (z_pred[-1] - b) * (p.z[-1] - b) < 0]
        last = bool(crossed)
        if last:  # the step crosses a bound: land on it
            end = crossed[0]
            z_pred = (u + ds * p.tangent * (end - p.z[-1]) / (z_pred[-1] - p.z[-1])) * scale
            c, target = e_p * scale[-1], end
        else:
            c, target = p.tangent, float(p.tangent @ u_pred)
        z, err, its, J = correct(F, z_pred, c, target, scale, tol, max_iter, h)
        moved = float(np.linalg.norm(z / scale - u))
        ok = J is not None and err < tol and moved < 2 * ds
        t = null_tangent(J, scale, p.tangent) if ok else p.tangent
        turn = math.acos(min(1.0, float(t @ p.tangent)))
        ok = ok and turn <= max_turn
        say(f"  ds {ds:.4f}: slope {z[-1]:+.5f}, |F| {err:.1e}, {its} it, turn {turn:.2f}"
            f"{'' if ok else ', rejected'}")
        if not ok:
            ds /= 2
            if ds < ds_min:
                return pts, (f"no step ≥ {ds_min} accepted from slope {p.z[-1]:+.5f} (last "
                             f"try: |F| {err:.1e}, turn {turn:.2f} rad at slope {z[-1]:+.5f})")
            continue
        pts.append(Point(z, t, J, err, p.arclength + moved, its))
        if last:
            return pts, f"reached the bound {end:+.3f}"
        if stop(z):
            return pts, "stopped"
        if its <= 3:
            ds = min(ds * 1.5, ds_max)
    return pts, f"{max_points} points"


def folds(points: list[Point], scale: np.ndarray) -> list[dict[str, Any]]:
    """The folds (turning points of the parameter) between consecutive points.

    A fold is where the tangent's parameter component changes sign; it is located on the
    cubic Hermite interpolant of the branch in arclength (values and unit tangents at both
    ends), at the zero of dz_param/dσ. Returns for each: arclength, z there.
    """
    out = []
    for a, b in zip(points, points[1:], strict=False):
        if a.tangent[-1] * b.tangent[-1] >= 0:
            continue
        L = b.arclength - a.arclength
        ua, ub = a.z / scale, b.z / scale
        ta, tb = a.tangent * L, b.tangent * L

        def herm(x: float, ua=ua, ub=ub, ta=ta, tb=tb) -> np.ndarray:
            h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x
            h01, h11 = -2 * x**3 + 3 * x**2, x**3 - x**2
            return h00 * ua + h10 * ta + h01 * ub + h11 * tb

        # d/dx of the parameter component: a quadratic in x
        pa, pb, ma, mb = ua[-1], ub[-1], ta[-1], tb[-1]
        c2 = 6 * pa + 3 * ma - 6 * pb + 3 * mb
        c1 = -6 * pa - 4 * ma + 6 * pb - 2 * mb
        roots = [x.real for x in np.roots([c2, c1, ma]) if abs(x.imag) < 1e-12 and 0 <= x.real <= 1]
        x = roots[0] if roots else 0.5
        out.append({"arclength": a.arclength + x * L, "z": herm(x) * scale})
    return out


def family_path() -> Path:
    return gaits_dir() / FAMILY_FILE


def family_scenario() -> tuple[Scenario, dict]:
    """The stored 0.2 rad slope orbit's scenario under the family's touchdown rule, and its
    [orbit] table."""
    scen, info = load_gait(gait_path("slope", "reference", "shared"))
    return replace(scen, contact=replace(scen.contact, touchdown=TOUCHDOWN)), info


def slope_residual(scen: Scenario, step_length: float) -> Callable[[np.ndarray], np.ndarray]:
    """F(Z) for rows Z (m, 9) = (s, A m, α rad): (P(s) − s, advance − step_length m) (m, 8),
    NaN rows where the step fails; one step map per distinct α, evaluated in this process."""
    maps: dict[float, StepMap] = {}

    def F(Z: np.ndarray) -> np.ndarray:
        Z = np.atleast_2d(Z)
        out = np.full((len(Z), NS + 1), np.nan)
        for alpha in np.unique(Z[:, -1]):
            a = float(alpha)
            if a not in maps:
                sc = replace(scen, ground=replace(scen.ground, slope=a))
                maps[a] = StepMap("reference", sc, "shared", rtol=RTOL)
            idx = np.flatnonzero(Z[:, -1] == alpha)
            R, _, ok = residual_batch(maps[a], Z[idx, :-1], FREE, workers=1,
                                      impose={"advance": step_length})
            out[idx[ok]] = R[ok]
        return out

    return F


def swing_contacts(scen: Scenario, z: np.ndarray) -> list[float]:
    """Times (s from the section) at which the swing foot (leg 1) comes into contact over one
    step from the point z = (s, A, α): one entry is a clean landing; more, a scuff first."""
    from bipedbench.engines.base import SimSetup
    from bipedbench.engines.reference import ReferenceEngine

    sc = replace(scen, gait=replace(scen.gait, A=float(z[NS])),
                 ground=replace(scen.ground, slope=float(z[-1])))
    sm = StepMap("reference", sc, "shared", rtol=RTOL)
    eng = ReferenceEngine(SimSetup(sc.body, sc.ground, sc.contact, "shared", sm.dt),
                          rtol=RTOL, atol=RTOL * 1e-2)
    eng.set_state(*sm.state(z[:NS]))
    eng.integrate(sm.program, np.array([0.0, sm.T]))
    return [t for t, i, kind, _ in eng.contact_switches() if i == 1 and kind == "on"]


def _row(scen: Scenario, p: Point, step_length: float) -> dict[str, Any]:
    """One point of the branch as a stored row (SI units; ``section`` as in stepmap; the
    step length is the imposed one to within ``residual``)."""
    s = p.z[:NS]
    mult, _ = multipliers(p.jacobian[:NS])
    T = scen.gait.T_step
    return {"slope": float(p.z[-1]), "A": float(p.z[NS]), "T_step": T,
            "residual": p.residual, "converged": True,
            "max_multiplier": float(np.max(np.abs(mult))), "advance_m": step_length,
            "speed_mps": step_length / T, "v0": float(s[3]), "arclength": p.arclength,
            "dslope_dsigma": float(p.tangent[-1] * SCALE[-1]),
            "swing_contacts_s": swing_contacts(scen, p.z), "section": s.tolist()}


def slope_family(verbose: bool = True) -> dict[str, Any]:
    """The branch from the stored 0.2 rad orbit, α falling first, until it leaves
    ALPHA_RANGE or ends; rows in arclength order, folds located (:func:`folds`)."""
    def say(msg: str) -> None:
        if verbose:
            print(msg, flush=True)

    t0 = time.time()
    scen, info = family_scenario()
    L = float(info["advance_m"])
    z0 = np.concatenate([info["section"], [scen.gait.A, scen.ground.slope]])
    pts, why = continue_arclength(slope_residual(scen, L), z0, SCALE, DS, DS_MIN, DS_MAX,
                                  tol=TOL, bounds=ALPHA_RANGE, say=say, max_points=MAX_POINTS,
                                  stop=lambda z: not 0.0 < z[NS] < 0.2)
    say(f"branch ended: {why}")
    fold_rows = [{"slope": float(f["z"][-1]), "A": float(f["z"][NS]), "arclength": f["arclength"]}
                 for f in folds(pts, SCALE)]
    return {"free": [*FREE, "slope"], "method": "pseudo-arclength", "scale": SCALE.tolist(),
            "step_length_m": L, "T_step": scen.gait.T_step, "tol": TOL, "rtol": RTOL,
            "engine": "reference", "contact": "shared", "knee": scen.gait.knee,
            "theta": scen.gait.theta, "v_eps": scen.contact.v_eps, "c": scen.contact.c,
            "touchdown": scen.contact.touchdown, "end": why, "folds": fold_rows,
            "wall_s": time.time() - t0, "command": "python -m bipedbench.studies.tuning.family",
            "rows": [_row(scen, p, L) for p in pts]}


def stored_family() -> dict[str, Any] | None:
    p = family_path()
    return json.loads(p.read_text()) if p.exists() else None


def main(argv: list[str] | None = None) -> None:
    """``python -m bipedbench.studies.tuning.family``: compute the family and store it."""
    import argparse

    from bipedbench.core.io import atomic_write

    argparse.ArgumentParser(
        prog="python -m bipedbench.studies.tuning.family",
        description=f"Continue the stored slope orbit in the slope and write {family_path().name} "
                    "into the package's gait folder (about 30 s).").parse_args(argv)
    fam = slope_family()
    atomic_write(family_path(), lambda p: p.write_text(json.dumps(fam, indent=1)))
    print(f"wrote {family_path()} ({fam['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
