"""Periodic orbits of the step map: Levenberg–Marquardt shooting and Floquet multipliers.

The unknowns are the section state s (7,) and optionally some gait fields p ("free", e.g.
``("psi", "T_step")``); the residual is R(s, p) = P(s; p) − s with P the step map of
:mod:`bipedbench.tuning.stepmap` (legs relabelled). Jacobians are forward finite
differences, all columns evaluated in one call (a batch, or a process pool for engines).
Floquet multipliers are the eigenvalues of ∂P/∂s at the solution (7×7, the position along
the ground dropped).

The trivial fixed point: a walker standing still on its stance leg with the legs together
maps onto itself too (the programs are relabelled). Every solve rejects iterates that do
not advance (hip displacement along the ground per step below ``min_advance``) or that fall.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from bipedbench.scenarios.gait import Gait
from bipedbench.tuning.stepmap import NS, StepMap

MIN_ADVANCE = 0.1  #: m per step: less is the standing fixed point (or a stall)


@dataclass
class Orbit:
    """A periodic orbit (or the best iterate of a failed solve)."""

    s: np.ndarray  #: (7,) section state on the orbit
    gait: Gait  #: the gait with the free fields at their solved values
    residual: float  #: max-norm of P(s) − s
    multipliers: np.ndarray  #: complex (7,), by decreasing modulus
    jacobian: np.ndarray  #: (7, 7) ∂P/∂s
    advance: float  #: m, step length along the ground
    converged: bool
    iterations: int
    engine: str
    free: tuple[str, ...] = ()
    history: list[float] = field(default_factory=list)

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers))) if len(self.multipliers) else math.nan

    @property
    def stable(self) -> bool:
        return bool(self.max_multiplier < 1.0)


def _gait_with(gait: Gait, free: Sequence[str], p: np.ndarray) -> Gait:
    return replace(gait, **{k: float(v) for k, v in zip(free, p, strict=True)}) if free else gait


def residual_batch(stepmap: StepMap, Z: np.ndarray, free: Sequence[str],
                   workers: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R for many unknown vectors Z (m, 7 + len(free)): residuals (m, 7), advance, ok."""
    Z = np.atleast_2d(Z)
    gaits = [_gait_with(stepmap.scenario.gait, free, z[NS:]) for z in Z] if free else None
    res = stepmap.evaluate(Z[:, :NS], gaits, workers)
    R = np.array([r.s_next - z[:NS] for r, z in zip(res, Z, strict=True)])
    adv = np.array([r.advance for r in res])
    ok = np.array([r.ok for r in res]) & np.all(np.isfinite(R), axis=1)
    return R, adv, ok


def multipliers(J_R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floquet multipliers from the residual Jacobian's state block: eig(∂P/∂s)."""
    DP = J_R[:, :NS] + np.eye(NS)
    ev = np.linalg.eigvals(DP)
    return ev[np.argsort(-np.abs(ev))], DP


def solve_orbit(stepmap: StepMap, s0: np.ndarray, free: Sequence[str] = (), tol: float = 1e-10,
                max_iter: int = 40, h: float = 1e-6, workers: int | None = None,
                min_advance: float = MIN_ADVANCE, bounds: dict | None = None,
                verbose: bool = False, callback: Callable | None = None,
                advance: float | None = None) -> Orbit:
    """Levenberg–Marquardt shooting for P(s; p) = s from s0 (and the gait's free fields).

    Rejected trial points: non-finite, fallen, or advancing less than ``min_advance`` m per
    step (the standing fixed point). ``bounds`` maps a free field to (lo, hi). ``advance``
    (m): also require that step length along the ground (one more equation, so one free field
    keeps the system square).
    """
    free = tuple(free)
    gait0 = stepmap.scenario.gait
    z = np.concatenate([np.asarray(s0, float), [getattr(gait0, k) for k in free]])
    lo = np.full(len(z), -np.inf)
    hi = np.full(len(z), np.inf)
    for j, k in enumerate(free):
        if bounds and k in bounds:
            lo[NS + j], hi[NS + j] = bounds[k]
    def full(R: np.ndarray, adv: np.ndarray) -> np.ndarray:
        return R if advance is None else np.hstack([R, (adv - advance)[:, None]])

    def jac(z: np.ndarray, r0: np.ndarray) -> np.ndarray:
        hs = h * np.maximum(1.0, np.abs(z))
        Z = np.repeat(z[None, :], len(z), axis=0) + np.diag(hs)
        F = full(*residual_batch(stepmap, Z, free, workers)[:2])
        return (F - r0[None, :]).T / hs[None, :]

    R, adv, ok = residual_batch(stepmap, z[None, :], free, workers)
    r, a = full(R, adv)[0], adv[0]
    if not ok[0] or a < min_advance:
        r = np.full(len(r), np.nan)
    lam = 1e-3
    history: list[float] = []
    J = None
    it = 0
    for it in range(1, max_iter + 1):
        err = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else math.inf
        history.append(err)
        if verbose:
            print(f"  it {it:2d} |R|={err:.3e} lam={lam:.1e} z={np.array2string(z, precision=5)}")
        if callback:
            callback(it, z, err)
        if err < tol or not math.isfinite(err):
            break
        J = jac(z, r)
        # scale columns
        JtJ = J.T @ J
        g = J.T @ r
        improved = False
        for _ in range(12):
            Aug = JtJ + lam * np.diag(np.maximum(np.diag(JtJ), 1e-12))
            try:
                dz = -np.linalg.solve(Aug, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            zt = np.clip(z + dz, lo, hi)
            Rt, at, okt = residual_batch(stepmap, zt[None, :], free, workers)
            rt = full(Rt, at)[0]
            if okt[0] and at[0] >= min_advance and np.linalg.norm(rt) < np.linalg.norm(r):
                z, r, a = zt, rt, at[0]
                lam = max(lam / 5, 1e-12)
                improved = True
                break
            lam *= 8
        if not improved:
            break
    err = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else math.inf
    if J is None or err < tol:
        J = jac(z, r)
    mult, DP = multipliers(J[:NS])
    return Orbit(s=z[:NS].copy(), gait=_gait_with(gait0, free, z[NS:]), residual=err,
                 multipliers=mult, jacobian=DP, advance=float(a), converged=err < tol,
                 iterations=it, engine=stepmap.engine, free=free, history=history)


__all__ = ["MIN_ADVANCE", "Orbit", "multipliers", "residual_batch", "solve_orbit"]
