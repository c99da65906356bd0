"""Tuning for stability: the gait whose periodic orbit has the smallest largest |Floquet multiplier|.

:func:`stability_search` minimizes max |λ| of an engine's periodic orbit over some gait fields
p by Nelder–Mead, with the orbit condition P(s; p) = s as a constraint: each
candidate p is a Levenberg–Marquardt shooting solve (:func:`~bipedbench.analysis.orbit.solve_orbit`,
the gait fixed at p) warm-started from the orbit of the nearest converged candidate. A candidate
counts as converged when its orbit residual (max-norm of P(s) − s) is below :data:`CONVERGED`;
an unconverged one scores ``1e3 + log10(residual)``, so it ranks below every converged one and
the simplex still sees which way the residual falls.

:func:`smooth_radius` measures how far from the orbit the step map stays close to its
linearization (along a line of ẋ changes by default): the size of the neighbourhood a
step-to-step controller built on the Jacobian can rely on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from bipedbench.analysis.orbit import Orbit, solve_orbit
from bipedbench.analysis.stepmap import NS, SECTION_NAMES, StepMap, mid_stance_section
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import has_capability
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_toml
from bipedbench.scenarios.scenario import Initial, Scenario
from bipedbench.studies.tuning.tune import gait_from_section

#: gait fields the search may vary, with the initial simplex's step (m, s or rad)
STEPS: dict[str, float] = {"A": 2e-3, "T_step": 2e-2, "psi": 5e-2, "theta": 1e-2, "psi_knee": 5e-2}
#: the Gait field rules of :mod:`bipedbench.scenarios.gait` for those fields (m, s, rad)
BOUNDS: dict[str, tuple[float, float]] = {
    "A": (0.0, 0.2), "T_step": (0.1, 10.0), "psi": (-2 * math.pi, 2 * math.pi),
    "theta": (0.0, 1.0), "psi_knee": (-2 * math.pi, 2 * math.pi),
}
#: orbit residual (max-norm of P(s) − s, section units) below which a candidate counts as an
#: orbit: looser than the solve's 1e-9, since a fixed-step engine's map can stall LM at ~1e-8,
#: and at 1e-7 off the orbit the multipliers are still those of the orbit to ~1e-6
CONVERGED = 1e-7
#: objective of an unconverged candidate: PENALTY + log10(residual) (> any converged max |λ|)
PENALTY = 1e3
#: objective added per initial-simplex step outside BOUNDS (the point is evaluated clipped)
OUTSIDE = 1.0


def objective(residual: float, max_multiplier: float, converged: bool) -> float:
    """The search's objective: max |λ| of a converged orbit, else PENALTY + log10(residual).

    A converged max |λ| is capped just below the best unconverged score (PENALTY +
    log10(CONVERGED) − 1 = 992), so a converged orbit always ranks first.
    """
    if converged:
        return min(max_multiplier, PENALTY + math.log10(CONVERGED) - 1.0)
    return PENALTY + math.log10(min(max(residual, 1e-300), 1e20))


@dataclass
class StabilityResult:
    """What :func:`stability_search` found (the best converged candidate, else the best one)."""

    engine: str
    contact: str
    free: tuple[str, ...]
    scenario: Scenario  #: the best gait, its orbit's start state and dt, open loop
    gait: Gait  #: the best gait
    orbit: Orbit  #: its orbit
    dt: float  #: s, the time step the orbit is a fixed point of
    #: one entry per distinct candidate, in order: (p, residual, max |λ|, converged)
    history: list[tuple[dict[str, float], float, float, bool]] = field(default_factory=list)
    evaluations: int = 0  #: distinct candidates solved (the optimizer's calls include cache hits)
    seconds: float = 0.0  #: wall time of the search and the smoothness measurement
    smooth_radius: float = 0.0  #: largest ẋ perturbation (m/s) the map is smooth within
    smooth_errors: list[tuple[float, float]] = field(default_factory=list)  #: (radius, rel. error)

    @property
    def start_objective(self) -> float:
        return objective(*self.history[0][1:])

    @property
    def best_objective(self) -> float:
        return min(objective(*h[1:]) for h in self.history)

    @property
    def start_max_multiplier(self) -> float:
        return self.history[0][2]

    @property
    def converged_count(self) -> int:
        return sum(h[3] for h in self.history)

    def summary(self) -> str:
        """A few lines: best max |λ| and its parameters against the start's, the search, smoothness."""
        def params(p: dict[str, float]) -> str:
            return ", ".join(f"{k} {v:.6g}" for k, v in p.items())

        p0, r0, m0, c0 = self.history[0]
        best = {k: getattr(self.gait, k) for k in self.free}
        errs = ", ".join(f"{r:g}: {e:.2g}" for r, e in self.smooth_errors)
        return "\n".join([
            f"stability search, {self.engine} {self.contact}, free {', '.join(self.free)}: "
            f"{self.evaluations} candidates in {self.seconds:.0f} s, {self.converged_count} converged",
            f"  start: max|λ| {m0:.4g} at {params(p0)}"
            + ("" if c0 else f" (not converged, residual {r0:.1e})"),
            f"  best:  max|λ| {self.orbit.max_multiplier:.4g} at {params(best)} "
            f"(residual {self.orbit.residual:.1e}{', stable' if self.orbit.stable else ''})",
            f"  smooth radius along {SECTION_NAMES[3]}: {self.smooth_radius:g} m/s "
            f"(relative error from the Jacobian {errs})",
        ])


def _start_section(mp: StepMap, scenario: Scenario) -> np.ndarray:
    """The stored orbit's section state, else the gait law's mid-stance one."""
    if scenario.initial.q:
        return mp.section(np.array(scenario.initial.q), np.array(scenario.initial.qd))
    return mid_stance_section(scenario)


def stability_search(engine: str, scenario: Scenario, contact: str = "shared",
                     free: tuple[str, ...] = ("A", "T_step", "psi"), budget: int = 30,
                     workers: int = 2, say: Callable[[str], object] = print) -> StabilityResult:
    """Minimize max |Floquet multiplier| of ``engine``'s orbit over the gait fields ``free``.

    Nelder–Mead with at most ``budget`` objective calls, starting at ``scenario``'s gait (and,
    when it has one, its stored orbit start); each candidate's orbit is solved with
    ``solve_orbit(..., tol=1e-9, max_iter=8, workers=workers)`` on a map whose slides start
    where the engine has them in a walk (:meth:`~StepMap.calibrate_slides`, stepped engines
    only, as :func:`~bipedbench.studies.tuning.tune.tune` does). ``ratio`` cannot be free: the
    step map needs it an odd integer. Ends with :func:`smooth_radius` at the best orbit.
    """
    free = tuple(free)
    bad = [k for k in free if k not in STEPS]
    if bad or not free or len(set(free)) != len(free):
        why = ("ratio must stay an odd integer (the step map relabels the legs after one step), "
               "so it is not a continuous variable; " if "ratio" in bad else "")
        raise ValueError(f"free gait fields {free!r}: {why}each must be one of {', '.join(STEPS)}, "
                         f"at least one, no repeats (refused: {', '.join(bad) or 'none'})")
    t0 = time.time()
    lo = np.array([BOUNDS[k][0] for k in free])
    hi = np.array([BOUNDS[k][1] for k in free])
    scale = np.array([STEPS[k] for k in free])
    x0 = np.array([getattr(scenario.gait, k) for k in free], float)
    s_start = _start_section(StepMap(engine, scenario, contact), scenario)
    cache: dict[tuple[float, ...], tuple[float, Orbit, StepMap]] = {}
    converged: list[tuple[np.ndarray, np.ndarray]] = []  # (x, s) of converged candidates
    history: list[tuple[dict[str, float], float, float, bool]] = []

    def solve(x: np.ndarray) -> tuple[float, Orbit, StepMap]:
        p = {k: float(v) for k, v in zip(free, x, strict=True)}
        mp = StepMap(engine, replace(scenario, gait=replace(scenario.gait, **p)), contact)
        s_warm = s_start if not converged else \
            min(converged, key=lambda c: float(np.linalg.norm((c[0] - x) / scale)))[1]
        if engine != "batch" and not has_capability(engine, Capability.CONTINUOUS):
            # a stepped engine's slides where the walk has them (as tune's)
            mp.calibrate_slides(s_warm)
        o = solve_orbit(mp, s_warm, tol=1e-9, max_iter=8, workers=workers)
        ok = o.residual < CONVERGED
        history.append((p, o.residual, o.max_multiplier, ok))
        if ok:
            converged.append((x.copy(), o.s.copy()))
        f = objective(o.residual, o.max_multiplier, ok)
        say(f"  [{len(history):2d}] {', '.join(f'{k} {v:.6g}' for k, v in p.items())}: "
            f"residual {o.residual:.1e}, max|λ| {o.max_multiplier:.4g}, objective {f:.4g}")
        return f, o, mp

    def fun(x: np.ndarray) -> float:
        xc = np.clip(x, lo, hi)
        key = tuple(float(v) for v in np.round(xc, 12))
        if key not in cache:
            cache[key] = solve(xc)
        return cache[key][0] + OUTSIDE * float(np.sum(np.abs(x - xc) / scale))

    simplex = np.vstack([x0, x0 + np.diag(scale)])
    say(f"stability search: {engine} {contact}, free {', '.join(free)}, budget {budget}")
    opt = minimize(fun, x0, method="Nelder-Mead",
                   options={"maxfev": budget, "initial_simplex": simplex})
    _, orbit, mp = min(cache.values(), key=lambda v: v[0])
    radius, errors = smooth_radius(mp, orbit.s, orbit.jacobian, workers=workers)
    q0, qd0 = mp.state(orbit.s)
    best = replace(mp.scenario, dt=mp.dt, initial=Initial(tuple(map(float, q0)),
                                                          tuple(map(float, qd0))))
    res = StabilityResult(engine, contact, free, best, best.gait, orbit, mp.dt, history,
                          len(history), time.time() - t0, radius, errors)
    say(f"{res.summary()}\n  ({opt.nfev} optimizer calls: {opt.message})")
    return res


def smooth_radius(mp: StepMap, s: np.ndarray, J: np.ndarray,
                  radii: Sequence[float] = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2), component: int = 3,
                  tol: float = 0.1, workers: int | None = None
                  ) -> tuple[float, list[tuple[float, float]]]:
    """How far along section component ``component`` (ẋ, m/s, by default) the map is linear.

    For each radius r: max over ± of |P(s ± r e) − P(s) ∓ J r e| / |J r e| (Euclidean norms;
    inf where a step fails). Returns (the largest r such that every radius up to it has an error
    below ``tol``, else 0.0; the (r, error) pairs, by increasing r). ``J`` = ∂P/∂s (7, 7).
    """
    s = np.asarray(s, float)
    radii = sorted(float(r) for r in radii)
    e = np.zeros(NS)
    e[component] = 1.0
    S = np.vstack([s] + [s + sign * r * e for r in radii for sign in (1.0, -1.0)])
    out = mp.many(S, workers)
    P = np.array([o.s_next if o.ok else np.full(NS, np.nan) for o in out])
    lin = np.asarray(J, float)[:, component]
    errors = []
    for i, r in enumerate(radii):
        errs = []
        for j, sign in enumerate((1.0, -1.0)):
            err = np.linalg.norm(P[1 + 2 * i + j] - P[0] - sign * r * lin) / (r * np.linalg.norm(lin))
            errs.append(float(err) if np.isfinite(err) else math.inf)
        errors.append((r, max(errs)))
    radius = 0.0
    for r, err in errors:
        if not err < tol:
            break
        radius = r
    return radius, errors


def write_stable_gait(res: StabilityResult, path: str | Path) -> Path:
    """Write the best gait as a gait file (tune.py's tables, plus ``[search]``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sc, o = res.scenario, res.orbit
    mp = StepMap(res.engine, sc, res.contact, dt=res.dt)
    q0, qd0 = sc.initial.q, sc.initial.qd  # the search map's state(s): its slide calibration
    orbit = {
        "engine": res.engine, "contact": res.contact, "dt": res.dt,
        "residual": o.residual, "converged": o.residual < CONVERGED,
        "multipliers_re": [float(m.real) for m in o.multipliers],
        "multipliers_im": [float(m.imag) for m in o.multipliers],
        "max_multiplier": o.max_multiplier, "stable": o.stable, "advance_m": o.advance,
        "section_names": list(SECTION_NAMES), "section": [float(x) for x in o.s],
        "q0": [float(x) for x in q0], "qd0": [float(x) for x in qd0],
    }
    search = {"objective": "stability", "free": list(res.free), "evaluations": res.evaluations,
              "seconds": res.seconds, "start_max_multiplier": res.start_max_multiplier,
              "smooth_radius": res.smooth_radius,
              "smooth_radii": [r for r, _ in res.smooth_errors],
              "smooth_errors": [e for _, e in res.smooth_errors]}
    tables = {"gait": asdict(gait_from_section(mp, o.s, res.gait)), "contact": asdict(sc.contact),
              "ground": {"slope": sc.ground.slope}, "orbit": orbit, "search": search}
    comments = [f"stability-tuned gait: scenario {sc.name}, engine {res.engine}, "
                f"{res.contact} contact, free {', '.join(res.free)}",
                f"max|λ| {o.max_multiplier:.4g} (start {res.start_max_multiplier:.4g})"]
    path.write_text(gait_toml(tables, comments), encoding="utf-8")
    return path


__all__ = ["BOUNDS", "CONVERGED", "PENALTY", "STEPS", "StabilityResult", "objective",
           "smooth_radius", "stability_search", "write_stable_gait"]
