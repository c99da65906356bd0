"""Search for the gait that walks the most continuous steps, and a fast batch evaluator.

Two evaluators of a candidate gait, both counting steps with the metrics' definition
(a touchdown of the other foot ahead of the previous touchdown point, contact = normal GRF
above 1 % BW) and stopping at a fall (hip below 0.6 m, a leg beyond 1.2 rad, a non-finite
state, or no step for 2.5 step periods):

* :class:`BatchWalker` — a vectorized numpy fixed-step RK4 of *the same equations* as the
  reference solver (:mod:`bipedbench.engines.reference`, shared contact law with its clamp)
  over many candidate gaits at once. Per candidate the time step is ``T_step / n_per_step``,
  so every clock phase 0 falls exactly on a step. It agrees with the reference to ~1e-5 in
  the state over one step (checked in ``tests/test_tuning.py``) and is ~50× faster per
  candidate in a batch of a few hundred. It is the search's default and seeds shooting.
* any registered engine through the driver (:func:`engine_steps`), the slow, exact path.

:func:`search` maximizes steps over a box of gait parameters with a tqdm progress bar,
parallel over processes (``concurrent.futures``, default all cores), one batch per task.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bipedbench.contact import normal_terms
from bipedbench.scenarios.gait import Gait, initial_state
from bipedbench.scenarios.scenario import Scenario
from bipedbench.spec import BipedSpec, ContactParams, Ground

CONTACT_THRESHOLD_BW = 0.01
FALL_HIP = 0.6
FALL_LEG = 1.2
STALL_PERIODS = 2.5


class BatchWalker:
    """The reference's equations of motion for N gaits at once (arrays of shape (N,)).

    State y is (8, N): x, z, φ0, φ1, ẋ, ż, φ̇0, φ̇1. The slides follow each gait's
    :class:`~bipedbench.scenarios.gait.JointProgram` analytically.
    """

    def __init__(self, spec: BipedSpec, ground: Ground, contact: ContactParams,
                 gaits: Sequence[Gait]):
        self.spec, self.ground, self.contact = spec, ground, contact
        (_, self.mt, self.dt0, self.It), (_, self.ms, self.ds0, self.Is), (_, self.mf, self.s0, _) = (
            spec.segments()
        )
        self.M, self.g = spec.total_mass, spec.gravity
        self.k, self.c, self.kd = normal_terms(contact)  # either normal law
        self.mu, self.v_eps = contact.mu, contact.v_eps
        self.nx, self.nz = ground.normal
        self.n = len(gaits)
        self.A = np.array([gt.A for gt in gaits], float)
        self.T = np.array([gt.T_step for gt in gaits], float)
        self.omega = 2 * np.pi * np.array([gt.ratio for gt in gaits]) / (2 * self.T)
        self.psi = np.array([gt.psi for gt in gaits], float)
        self.kw = np.pi / self.T
        self.ka = np.array([
            spec.foot_offset * math.tan(gt.theta) * math.tan(ground.slope) if gt.knee else 0.0
            for gt in gaits
        ])
        self.psik = np.array([gt.psi_knee for gt in gaits], float)
        #: per-foot contact switch (1 = the shared law, 0 = no contact for that foot)
        self.mask = np.ones((2, 1))

    def subset(self, idx: np.ndarray) -> BatchWalker:
        out = object.__new__(BatchWalker)
        out.__dict__.update(self.__dict__)
        for name in ("A", "T", "omega", "psi", "kw", "ka", "psik"):
            setattr(out, name, getattr(self, name)[idx])
        out.n = len(idx)
        return out

    # --- programs and dynamics ---------------------------------------------------------
    def slides(self, t: np.ndarray):
        """Knee and ankle (pos, vel, acc), each (2 legs, N)."""
        legs = np.array([[0.0], [np.pi]])
        ph = self.omega * t + self.psi + legs
        c, s = np.cos(ph), np.sin(ph)
        a, ad, add = self.A * c, -self.A * self.omega * s, -self.A * self.omega**2 * c
        kph = self.kw * t + self.psik + legs
        kc, ks = np.cos(kph), np.sin(kph)
        k, kd, kdd = self.ka * ks, self.ka * self.kw * kc, -self.ka * self.kw**2 * ks
        return (k, kd, kdd), (a, ad, add)

    def rhs(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dy/dt (8, N) and the normal contact force per foot (2, N)."""
        (k, kd, kdd), (a, ad, add) = self.slides(t)
        x, z, ph, phd = y[0], y[1], y[2:4], y[6:8]
        xd, zd = y[4], y[5]
        ds, df = self.ds0 + k, self.s0 + k + a
        dfd, dfdd = kd + ad, kdd + add
        S1 = self.mt * self.dt0 + self.ms * ds + self.mf * df
        S2 = self.mt * self.dt0**2 + self.It + self.ms * ds * ds + self.Is + self.mf * df * df
        P1 = self.ms * kd + self.mf * dfd
        P2 = self.ms * kdd + self.mf * dfdd
        Q = self.ms * ds * kd + self.mf * df * dfd
        s, c = np.sin(ph), np.cos(ph)
        nx, nz = self.nx, self.nz
        px, pz = x + df * s, z - df * c
        vx = xd + dfd * s + df * c * phd
        vz = zd - dfd * c + df * s * phd
        delta = -(px * nx + pz * nz)
        vn = vx * nx + vz * nz
        fn = delta * (self.k - self.kd * vn) - self.c * vn
        fn = np.where((delta > 0) & (fn > 0), fn, 0.0) * self.mask
        vt = vx * nz - vz * nx
        ft = -self.mu * fn * np.tanh(vt / self.v_eps)
        fx, fz = fn * nx + ft * nz, fn * nz - ft * nx
        b = -2 * Q * phd - S1 * self.g * s + df * (c * fx + s * fz)
        cu = P2 - S1 * phd * phd
        cw = 2 * P1 * phd
        # u = (s, -c), w = (c, s)
        r = S1 * S1 / S2
        q = S1 * b / S2
        rhs_x = (fx - cu * s - cw * c).sum(0) - (q * c).sum(0)
        rhs_z = -self.M * self.g + (fz + cu * c - cw * s).sum(0) - (q * s).sum(0)
        a11 = self.M - (r * c * c).sum(0)
        a22 = self.M - (r * s * s).sum(0)
        a12 = -(r * c * s).sum(0)
        det = a11 * a22 - a12 * a12
        xdd = (a22 * rhs_x - a12 * rhs_z) / det
        zdd = (a11 * rhs_z - a12 * rhs_x) / det
        phdd = (b - S1 * (c * xdd + s * zdd)) / S2
        out = np.empty_like(y)
        out[0:4] = y[4:8]
        out[4], out[5], out[6:8] = xdd, zdd, phdd
        return out, fn

    def rk4(self, t: np.ndarray, y: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of size h (N,); returns the new state and fn at the step's start."""
        k1, fn = self.rhs(t, y)
        k2, _ = self.rhs(t + h / 2, y + h / 2 * k1)
        k3, _ = self.rhs(t + h / 2, y + h / 2 * k2)
        k4, _ = self.rhs(t + h, y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), fn

    def flow(self, y0: np.ndarray, n_per_step: int = 4000, periods: float = 1.0) -> np.ndarray:
        """The state after ``periods`` clock step periods from t = 0 (8, N)."""
        h = self.T / n_per_step
        y = y0.copy()
        n = int(round(periods * n_per_step))
        for j in range(n):
            y, _ = self.rk4(j * h, y, h)
        return y

    def feet(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot positions along the ground (2, N) and ground-normal hip height (N,)."""
        (k, _, _), (a, _, _) = self.slides(t)
        df = self.s0 + k + a
        px = y[0] + df * np.sin(y[2:4])
        pz = y[1] - df * np.cos(y[2:4])
        tx, tz = self.nz, -self.nx
        return px * tx + pz * tz, y[0] * self.nx + y[1] * self.nz

    def walk(self, y0: np.ndarray, max_steps: int = 12, n_per_step: int = 1000,
             max_periods: float | None = None) -> dict[str, np.ndarray]:
        """Walk every candidate from t = 0 until it falls or takes ``max_steps`` steps.

        Returns ``steps`` (N,) int, ``t_end`` (N,) s and ``fell`` (N,) bool.
        """
        N = y0.shape[1]
        h_all = self.T / n_per_step
        max_periods = max_periods if max_periods is not None else max_steps + 3
        bw = self.M * self.g
        steps = np.zeros(N, int)
        fell = np.zeros(N, bool)
        t_end = np.zeros(N)
        alive = np.arange(N)
        walker = self
        y = y0.copy()
        h = h_all
        along, _ = self.feet(np.zeros(N), y)
        last_foot = np.zeros(N, int)
        last_pos = along[0].copy()
        last_step_t = np.zeros(N)
        prev_contact = np.zeros((2, N), bool)
        _, fn0 = self.rhs(np.zeros(N), y)
        prev_contact = fn0 > CONTACT_THRESHOLD_BW * bw
        n_total = int(round(max_periods * n_per_step))
        for j in range(n_total):
            t = j * h
            y, fn = walker.rk4(t, y, h)
            t1 = t + h
            _, fn1 = walker.rhs(t1, y)
            con = fn1 > CONTACT_THRESHOLD_BW * bw
            rise = con & ~prev_contact
            prev_contact = con
            if rise.any():
                along, _ = walker.feet(t1, y)
                for foot in (0, 1):
                    ok = rise[foot] & (last_foot != foot) & (along[foot] > last_pos)
                    if ok.any():
                        last_foot = np.where(ok, foot, last_foot)
                        last_pos = np.where(ok, along[foot], last_pos)
                        last_step_t = np.where(ok, t1, last_step_t)
                        steps[alive[ok]] += 1
            if j % 20 == 19 or j == n_total - 1:
                _, hip = walker.feet(t1, y)
                bad = (~np.all(np.isfinite(y), axis=0) | (hip < FALL_HIP)
                       | (np.abs(y[2]) > FALL_LEG) | (np.abs(y[3]) > FALL_LEG)
                       | (t1 - last_step_t > STALL_PERIODS * walker.T))
                done = bad | (steps[alive] >= max_steps)
                fell[alive[bad]] = True
                t_end[alive[done]] = t1[done]
                if done.any():
                    keep = ~done
                    alive = alive[keep]
                    if len(alive) == 0:
                        break
                    walker = walker.subset(np.flatnonzero(keep)) if walker is self else \
                        walker.subset(np.flatnonzero(keep))
                    y, h = y[:, keep], h[keep]
                    last_foot, last_pos = last_foot[keep], last_pos[keep]
                    last_step_t, prev_contact = last_step_t[keep], prev_contact[:, keep]
        t_end[alive] = n_total * h if len(alive) else t_end[alive]
        return {"steps": steps, "t_end": t_end, "fell": fell}


def initial_y(spec: BipedSpec, ground: Ground, contact: ContactParams,
              gaits: Sequence[Gait]) -> np.ndarray:
    """The mid-stance initial states of many gaits as a (8, N) array."""
    cols = []
    for gt in gaits:
        q, qd = initial_state(spec, gt, ground, contact)
        cols.append([q[0], q[1], q[2], q[3], qd[0], qd[1], qd[2], qd[3]])
    return np.array(cols, float).T


# --- the search ----------------------------------------------------------------------------
#: default search box per gait field (level ground); slopes add theta and psi_knee
DEFAULT_BOX: dict[str, tuple[float, float]] = {
    "v0": (0.3, 1.2), "v_sw": (0.5, 3.0), "phi_sw": (-0.15, 0.15), "A": (0.005, 0.06),
    "T_step": (0.7, 1.4), "psi": (-math.pi, math.pi),
}


@dataclass
class SearchResult:
    """Best candidates of a search, best first."""

    gaits: list[Gait]
    steps: list[int]
    evaluated: int
    box: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def best(self) -> Gait:
        return self.gaits[0]


def _batch_task(args: tuple[Any, ...]) -> tuple[list[dict[str, float]], np.ndarray]:
    spec, ground, contact, base, rows, max_steps, n_per_step = args
    gaits = [replace(base, **row) for row in rows]
    walker = BatchWalker(spec, ground, contact, gaits)
    out = walker.walk(initial_y(spec, ground, contact, gaits), max_steps, n_per_step)
    return rows, out["steps"]


def engine_steps(engine: str, scenario: Scenario, contact: str = "shared",
                 duration: float | None = None, initial=None) -> int:
    """Steps of ``scenario`` in ``engine`` through the driver and the metrics (exact path)."""
    from bipedbench.reports.metrics import compute_metrics
    from bipedbench.scenarios.driver import run

    rec = run(engine, scenario, contact, duration=duration, initial=initial)
    return int(compute_metrics(rec)["steps_total"])


def search(scenario: Scenario, n_candidates: int = 2000, box: dict | None = None,
           seed: int = 0, max_steps: int = 12, n_per_step: int = 1000,
           workers: int | None = None, batch: int = 100, keep: int = 20,
           progress: bool = True, center: Gait | None = None, scale: float = 1.0) -> SearchResult:
    """Random (Latin-hypercube) search of the gait box maximizing continuous steps.

    Candidates are the scenario's gait with the boxed fields replaced; with ``center`` the
    box is recentred on that gait and shrunk by ``scale``. Evaluated by the batch walker,
    ``batch`` candidates per task, over ``workers`` processes (default: all cores).
    """
    from tqdm.auto import tqdm

    box = dict(box or DEFAULT_BOX)
    if center is not None:
        box = {k: (getattr(center, k) - scale * (hi - lo) / 2, getattr(center, k) + scale * (hi - lo) / 2)
               for k, (lo, hi) in box.items()}
    rng = np.random.default_rng(seed)
    keys = list(box)
    # Latin hypercube
    u = (np.argsort(rng.random((len(keys), n_candidates)), axis=1).T + rng.random(
        (n_candidates, len(keys)))) / n_candidates
    rows = [{k: float(box[k][0] + u[i, j] * (box[k][1] - box[k][0])) for j, k in enumerate(keys)}
            for i in range(n_candidates)]
    base = scenario.gait
    tasks = [(scenario.body, scenario.ground, scenario.contact, base, rows[i:i + batch], max_steps,
              n_per_step) for i in range(0, n_candidates, batch)]
    results: list[tuple[int, dict[str, float]]] = []
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=n_candidates, desc="gait search", unit="gait", disable=not progress)
    best = 0
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for rws, st in pool.map(_batch_task, tasks):
            results += [(int(s), r) for s, r in zip(st, rws, strict=True)]
            best = max(best, int(st.max()))
            bar.update(len(rws))
            bar.set_postfix(best_steps=best)
    bar.close()
    results.sort(key=lambda sr: -sr[0])
    top = results[:keep]
    return SearchResult([replace(base, **r) for _, r in top], [s for s, _ in top], n_candidates, box)


__all__ = ["BatchWalker", "DEFAULT_BOX", "SearchResult", "engine_steps", "initial_y", "search"]
