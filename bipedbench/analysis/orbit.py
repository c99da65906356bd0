"""Periodic orbits of the step map: Levenberg–Marquardt shooting and Floquet multipliers.

The unknowns are the section state s (7,: the hip's height h above the ground line m, the leg
angles φ0 φ1 rad, the hip's world velocity ẋ ż m/s, the leg rates rad/s) and optionally some
gait fields p ("free", e.g. ``("psi", "T_step")``, in the gait's units); the residual is
R(s, p) = P(s; p) − s with P the step map of
:mod:`bipedbench.analysis.stepmap` (legs relabelled). Jacobians are forward finite
differences, all columns evaluated in one call (a batch, or a process pool for engines).
Floquet multipliers are the eigenvalues of ∂P/∂s at the solution (7×7, the position along
the ground dropped).

Imposed conditions (``impose``, :data:`IMPOSABLE`): quantities of one step required to take
given values, each one more equation q(s, p) − target = 0 (so each needs one more free field
to keep the system square): the step length ``advance`` (m, the hip's displacement along the
ground over the step) and ``theta_td`` (rad, half the inter-leg angle at the other foot's
touchdown inside the step, :mod:`bipedbench.analysis.stepmap`). A gait field held at a value
(e.g. T_step) is not an equation: it is a field left out of ``free``.

The trivial fixed point: a walker standing still on its stance leg with the legs together
maps onto itself too (the programs are relabelled). Every solve rejects iterates that do
not advance (hip displacement along the ground per step below ``min_advance``) or that fall.

A second solver for any map P: R^n → R^n given as a plain callable (:func:`chord_newton`):
plain iterations of P while the residual is large, then chord Newton on P(u) = u with a
forward-difference Jacobian (:func:`forward_jacobian`, the one helper both solvers use)
refreshed only when an iteration stalls. It knows no coordinates: u and P(u) are in whatever
units the caller's coordinates have, and the residual is the max-norm of P(u) − u in them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from bipedbench.analysis.stepmap import NS, StepMap
from bipedbench.scenarios.gait import Gait

MIN_ADVANCE = 0.1  #: m per step: less is the standing fixed point (or a stall)
#: the quantities of one step an orbit solve can impose (name: unit and meaning)
IMPOSABLE: dict[str, str] = {
    "advance": "m, the hip's displacement along the ground over the step (step length)",
    "theta_td": "rad, half the inter-leg angle at the other foot's touchdown inside the step",
}


@dataclass
class Orbit:
    """A periodic orbit (or the best iterate of a failed solve)."""

    s: np.ndarray  #: (7,) section state on the orbit
    gait: Gait  #: the gait with the free fields at their solved values
    residual: float  #: max-norm of P(s) − s and of the imposed conditions' errors
    multipliers: np.ndarray  #: complex (7,), by decreasing modulus
    jacobian: np.ndarray  #: (7, 7) ∂P/∂s
    advance: float  #: m, step length along the ground
    converged: bool
    iterations: int
    engine: str
    free: tuple[str, ...] = ()
    history: list[float] = field(default_factory=list)
    theta_td: float = math.nan  #: rad, θ at the other foot's touchdown (nan: not measured)
    imposed: dict[str, float] = field(default_factory=dict)  #: name -> target (IMPOSABLE)

    def quantity(self, name: str) -> float:
        """The orbit's value of an imposable quantity (:data:`IMPOSABLE`)."""
        return {"advance": self.advance, "theta_td": self.theta_td}[name]

    def achieved(self) -> dict[str, float]:
        """Each imposed quantity's value on the orbit."""
        return {k: self.quantity(k) for k in self.imposed}

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers))) if len(self.multipliers) else math.nan

    @property
    def stable(self) -> bool:
        return bool(self.max_multiplier < 1.0)


def _gait_with(gait: Gait, free: Sequence[str], p: np.ndarray) -> Gait:
    return replace(gait, **{k: float(v) for k, v in zip(free, p, strict=True)}) if free else gait


def check_imposed(impose: Mapping[str, float], free: Sequence[str]) -> None:
    """Refuse an unknown imposed quantity, or more conditions than free fields (ValueError)."""
    for name in impose:
        if name not in IMPOSABLE:
            raise ValueError(f"cannot impose '{name}': one of {', '.join(IMPOSABLE)}")
    if len(impose) > len(free):
        raise ValueError(f"{len(impose)} imposed condition(s) need at least as many free gait "
                         f"fields (free: {', '.join(free) or 'none'})")


def residual_batch(stepmap: StepMap, Z: np.ndarray, free: Sequence[str],
                   workers: int | None = None, impose: Mapping[str, float] | None = None
                   ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The residual for many unknown vectors Z (m, 7 + len(free)).

    Returns F (m, 7 + len(impose)): P(s) − s, then each imposed quantity minus its target;
    the step's quantities by name (:data:`IMPOSABLE`, each (m,); ``theta_td`` nan unless the
    map measures it); and ok (m,): finite, not fallen.
    """
    Z = np.atleast_2d(Z)
    impose = impose or {}
    gaits = [_gait_with(stepmap.scenario.gait, free, z[NS:]) for z in Z] if free else None
    res = stepmap.evaluate(Z[:, :NS], gaits, workers)
    qty = {"advance": np.array([r.advance for r in res]),
           "theta_td": np.array([r.theta_td for r in res])}
    F = np.array([r.s_next - z[:NS] for r, z in zip(res, Z, strict=True)])
    if impose:
        F = np.hstack([F, np.column_stack([qty[k] - v for k, v in impose.items()])])
    ok = np.array([r.ok for r in res]) & np.all(np.isfinite(F), axis=1)
    return F, qty, ok


def multipliers(J_R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floquet multipliers from the residual Jacobian's state block: eig(∂P/∂s)."""
    DP = J_R[:, :NS] + np.eye(NS)
    if not np.all(np.isfinite(DP)):  # a difference column from a failed step: not measured
        return np.full(NS, complex(math.nan, math.nan)), DP
    ev = np.linalg.eigvals(DP)
    return ev[np.argsort(-np.abs(ev))], DP


def forward_jacobian(F: Callable[[np.ndarray], np.ndarray], z: np.ndarray, f0: np.ndarray,
                     steps: np.ndarray) -> np.ndarray:
    """∂F/∂z (len(f0), len(z)) by forward differences from f0 = F(z): column j is
    (F(z + steps[j]·e_j) − f0) / steps[j]. ``F`` maps a batch of points (m, len(z)) to their
    values (m, len(f0)), rows in order (one call: a batch or a pool may evaluate them together)."""
    steps = np.asarray(steps, float)
    return (np.asarray(F(z[None, :] + np.diag(steps))) - f0[None, :]).T / steps[None, :]


def central_jacobian(P: Callable[[np.ndarray], np.ndarray], u: np.ndarray,
                     steps: np.ndarray) -> np.ndarray:
    """∂P/∂u (len(P(u)), len(u)) by central differences: column j is
    (P(u + steps[j]·e_j) − P(u − steps[j]·e_j)) / (2·steps[j]), one point at a time (2n calls)."""
    cols = []
    for j, h in enumerate(steps):
        e = np.zeros(len(u))
        e[j] = h
        cols.append((P(u + e) - P(u - e)) / (2 * h))
    return np.column_stack(cols)


@dataclass
class ChordResult:
    """The outcome of :func:`chord_newton`: its best iterate and how it got there."""

    u: np.ndarray  #: the iterate of smallest residual (u0 when none was evaluated)
    pu: np.ndarray | None  #: P(u) there (None: no iterate was evaluated)
    residual: float  #: max |P(u) − u| at u (inf: none evaluated)
    history: list[float]  #: the residual of every iterate, in order
    jacobian: np.ndarray | None  #: the last ∂P/∂u (None: no Newton step was taken)
    jacobian_at: np.ndarray | None  #: the iterate it was taken at
    iterations: int  #: iterates tried (the last may have failed)
    evaluations: int  #: calls of P, the Jacobians' included
    best_iteration: int = 0  #: the iteration (1-based) of ``u`` (0: none)
    reason: str = ""  #: why it stopped early (a failed map or a singular system), else ""


def chord_newton(P: Callable[[np.ndarray], np.ndarray], u0: np.ndarray,
                 fd_steps: Callable[[np.ndarray], np.ndarray], tol: float, settle: int,
                 newton: int, settled: float, rate: float,
                 on_iterate: Callable[[int, np.ndarray, np.ndarray, float], None] | None = None
                 ) -> ChordResult:
    """A fixed point of P: R^n → R^n from u0 (P raises RuntimeError where it fails).

    Up to ``settle`` + ``newton`` iterates u_k, each evaluated (P(u_k), residual
    max |P(u_k) − u_k|). While k ≤ ``settle`` and the residual exceeds ``settled`` the next
    iterate is P(u_k); afterwards chord-Newton steps u ← u − (J − I)⁻¹(P(u) − u), J = ∂P/∂u
    by :func:`forward_jacobian` (``fd_steps(u)``: the n steps, n more evaluations), computed
    at the best iterate so far whenever an iterate shrank the residual by less than ``rate``
    (or there is no J yet) and kept otherwise. It stops at a residual below ``tol``, after the
    last iterate, when P fails or the system is singular (``reason``), or when a fresh
    Jacobian at the best iterate was already taken there (the map's noise floor).
    ``on_iterate(k, u_k, P(u_k), residual)`` is called after each evaluated iterate."""
    evals = 0

    def counted(u: np.ndarray) -> np.ndarray:
        nonlocal evals
        evals += 1
        return P(u)

    def batch(U: np.ndarray) -> np.ndarray:
        return np.array([counted(u) for u in U])

    u = np.asarray(u0, float)
    eye = np.eye(len(u))
    history: list[float] = []
    J: np.ndarray | None = None
    J_at: np.ndarray | None = None  #: where J was computed
    best: tuple[float, np.ndarray, np.ndarray | None, int] = (math.inf, u, None, 0)
    reason, it = "", 0
    try:
        for it in range(1, settle + newton + 1):
            pu = counted(u)
            err = float(np.max(np.abs(pu - u)))
            if on_iterate is not None:
                on_iterate(it, u, pu, err)
            stalled = J is None or err > rate * history[-1]
            history.append(err)
            if err < best[0]:
                best = (err, u, pu, it)
            if err < tol or it == settle + newton:
                break
            if it <= settle and err > settled:
                u = pu
                continue
            if stalled:
                _, u, pu, _ = best
                if J_at is not None and np.array_equal(J_at, u):
                    break  # a fresh Jacobian at the best point did not help: the map's floor
                J, J_at = forward_jacobian(batch, u, pu, fd_steps(u)), u.copy()
            u = u - np.linalg.solve(J - eye, pu - u)
    except (RuntimeError, np.linalg.LinAlgError) as e:
        reason = str(e)
    err, u, pu, at = best
    return ChordResult(u=u, pu=pu, residual=err, history=history, jacobian=J, jacobian_at=J_at,
                       iterations=it, evaluations=evals, best_iteration=at, reason=reason)


def solve_orbit(stepmap: StepMap, s0: np.ndarray, free: Sequence[str] = (), tol: float = 1e-10,
                max_iter: int = 40, h: float = 1e-6, workers: int | None = None,
                min_advance: float = MIN_ADVANCE, bounds: dict | None = None,
                verbose: bool = False, callback: Callable | None = None,
                impose: Mapping[str, float] | None = None) -> Orbit:
    """Levenberg–Marquardt shooting for P(s; p) = s from s0 (and the gait's free fields).

    Rejected trial points: non-finite, fallen, or advancing less than ``min_advance`` m per
    step (the standing fixed point). ``bounds`` maps a free field to (lo, hi). ``impose``
    maps quantities of the step (:data:`IMPOSABLE`) to required values, one more equation
    each (module notes); θ at touchdown makes the map measure it
    (:meth:`~bipedbench.analysis.stepmap.StepMap.with_touchdown`).
    """
    free = tuple(free)
    impose = dict(impose or {})
    check_imposed(impose, free)
    if "theta_td" in impose and not stepmap.touchdown:
        stepmap = stepmap.with_touchdown()
    gait0 = stepmap.scenario.gait
    z = np.concatenate([np.asarray(s0, float), [getattr(gait0, k) for k in free]])
    lo = np.full(len(z), -np.inf)
    hi = np.full(len(z), np.inf)
    for j, k in enumerate(free):
        if bounds and k in bounds:
            lo[NS + j], hi[NS + j] = bounds[k]

    def evaluate(Z: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        F, qty, ok = residual_batch(stepmap, Z, free, workers, impose)
        return F, qty, ok & (qty["advance"] >= min_advance)

    def jac(z: np.ndarray, r0: np.ndarray) -> np.ndarray:
        return forward_jacobian(lambda Z: evaluate(Z)[0], z, r0, h * np.maximum(1.0, np.abs(z)))

    def point(F, qty, ok, i: int = 0) -> tuple[np.ndarray, dict[str, float]]:
        return (F[i] if ok[i] else np.full(F.shape[1], np.nan)), {k: float(v[i]) for k, v in
                                                                   qty.items()}

    r, q = point(*evaluate(z[None, :]))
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
            if not np.all(np.isfinite(dz)):  # a difference column from a failed step
                break
            zt = np.clip(z + dz, lo, hi)
            Ft, qt, okt = evaluate(zt[None, :])
            if okt[0] and np.linalg.norm(Ft[0]) < np.linalg.norm(r):
                z, (r, q) = zt, point(Ft, qt, okt)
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
                 multipliers=mult, jacobian=DP, advance=q["advance"], converged=err < tol,
                 iterations=it, engine=stepmap.engine, free=free, history=history,
                 theta_td=q["theta_td"], imposed=impose)


__all__ = ["IMPOSABLE", "MIN_ADVANCE", "ChordResult", "Orbit", "central_jacobian", "check_imposed",
           "chord_newton", "forward_jacobian", "multipliers", "residual_batch", "solve_orbit"]
