"""The passive compass gait: the published rigid model, and the same gait in every engine.

Goswami, Thuilot & Espiau (1998) walk a compass — a hip point mass m_H and two rigid,
kneeless legs of length L = a + b with a point mass m at distance b from the hip (a from
the foot) — down a slope φ with no actuation. A step is a swing phase (the stance foot a
frictionless pin, the swing leg a free pendulum from the hip) ended by an instantaneous,
perfectly inelastic heel strike, after which the legs swap roles. The heel strike conserves
the whole walker's angular momentum about the impact point and the trailing leg's about the
hip (the only impulse acts at the landing foot); the old stance foot leaves the ground. The
swing foot's scuffing near mid-stance is ignored. Goswami et al. use a = b = 0.5 m,
m_H = 10 kg, m = 5 kg (μ = m_H/m = 2, β = b/a = 1) and find a stable period-one gait at
φ = 3°.

Conventions here are bipedbench's (:mod:`bipedbench.state`): angles from the downward
vertical, positive with the foot ahead of the hip; the ground slope α is positive uphill
towards +x, so the published 3° downhill walk is α = −3° (walking towards +x). On the
ground line a heel strike happens when both feet are on it: φ_stance + φ_swing = 2α with the
swing foot ahead; the half inter-leg angle at impact is θ = (φ_front − φ_rear)/2.

What this module computes:

* :class:`RigidCompass`: the published hybrid model (swing EOM + impact map), for the paper's
  point masses or for exactly the spec's mass distribution (thigh/shank halves with their own
  inertia, the 1 g point feet), and its period-one limit cycle by Newton shooting on the
  post-impact Poincaré section (:meth:`RigidCompass.limit_cycle`, a :class:`RigidCycle`).
* :class:`EngineCompassMap`: the same gait in any registered engine through the driver with the
  shared contact law (``contact.touchdown = "ahead"``, the scuffing treatment; implicit
  friction, whose explicit form chatters under the heel strike's ~40 BW). Section: the
  instant the landing foot touches the ground (its penetration δ crosses 0), legs relabelled
  (the leg in stance = leg 0), the position along the ground dropped: the 7-vector of
  :mod:`bipedbench.tuning.stepmap` (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1). Each evaluation starts an
  engine at a touchdown (so the impact begins on its time grid), runs one step through
  :func:`bipedbench.scenarios.driver.run` sampled every dt and locates the next touchdown
  between the samples (linearly in a stepped engine, whose end-of-step velocities a cubic
  would bend; by a cubic on the last free-flight samples in the continuous reference): the
  map is then smooth, and :func:`find_engine_cycle` solves P(s) = s by chord Newton with a
  finite-difference Jacobian to a residual of ~1e-11 (its eigenvalues: the Floquet
  multipliers per step). It reports the step period, θ at touchdown, the leg rates just after
  the impact (when the landing foot has stopped) and the impact duration.
* :func:`run_compass_validation` (all engines, the stiffness sweep, a JSON): its independent
  :class:`Piece` s (one engine at one stiffness) run in the isolated workers of
  :func:`bipedbench.parallel.run_tasks` and are cached under ``OUT/compass/`` by the hash of
  everything they depend on; :func:`compass_report_section` (a table for
  ``reports.html.render(extra_sections=...)``); :func:`store_cycle_gaits` (each engine's cycle
  as the gait file ``compass-gait-<engine>-shared.toml`` that ``run --gait auto`` starts on).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from bipedbench.contact import normal_terms
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.scenario import Scenario, load_scenario
from bipedbench.spec import BipedSpec, spec_hash
from bipedbench.state import NQ, PHI0, PHI1, X, Z

SCENARIO = "compass-gait"
SLOPE_DEG = 3.0
ALPHA = -math.radians(SLOPE_DEG)  #: rad, bipedbench's slope (uphill positive): 3° downhill

#: What the literature gives for this walker, and where. No table of the limit cycle's step
#: period or impact angle for a = b = 0.5, μ = 2, φ = 3° could be found in the sources
#: searched (the 1996 INRIA report and the 1998 IJRR paper present them as figures); the
#: published *model* is therefore solved here and its cycle is the published value.
PUBLISHED = {
    "model": "compass gait: hip point mass m_H, point-mass legs, rigid instantaneous inelastic "
             "heel strike conserving angular momentum, scuffing ignored",
    "params": {"m_H": 10.0, "m": 5.0, "a": 0.5, "b": 0.5, "slope_deg": SLOPE_DEG},
    "source": "A. Goswami, B. Thuilot, B. Espiau, 'A study of the passive gait of a "
              "compass-like biped robot: symmetry and chaos', Int. J. Robotics Research "
              "17(12):1282-1301, 1998; and INRIA research report RR-2996 (1996), 'Compass-like "
              "biped robot Part I: Stability and bifurcation of passive gaits'",
    "values_note": "no tabulated step period or impact angle found in the searched sources; "
                   "'published' values below are the published model's limit cycle solved "
                   "here (RigidCompass.published().limit_cycle()); the paper reports that this "
                   "walker has a unique stable period-one (symmetric) gait at 3°, the first "
                   "period doubling occurring at a steeper slope",
}


# =============================================================================================
# The rigid (published) model
# =============================================================================================
@dataclass(frozen=True)
class RigidCycle:
    """A period-one limit cycle of the rigid compass (the post-impact section state x)."""

    x: np.ndarray  #: (3,) post-impact (φ_stance, φ̇_stance, φ̇_swing); φ_swing = 2α − φ_stance
    period: float  #: s, step period
    theta: float  #: rad, half inter-leg angle at impact
    pre: np.ndarray  #: (4,) just before impact: φ_rear, φ_front, φ̇_rear, φ̇_front
    post: np.ndarray  #: (4,) just after impact, same legs: φ_rear, φ_front, φ̇_rear, φ̇_front
    multipliers: np.ndarray  #: complex (3,), eigenvalues of the step map's Jacobian
    residual: float  #: max |P(x) − x|
    step_length: float  #: m, along the ground
    speed: float  #: m/s, along the ground
    iterations: int = 0

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    def as_dict(self) -> dict[str, Any]:
        return {
            "period_s": self.period, "theta_rad": self.theta,
            "x_post": [float(v) for v in self.x],
            "pre_impact": dict(zip(("phi_rear", "phi_front", "phid_rear", "phid_front"),
                                   map(float, self.pre), strict=True)),
            "post_impact": dict(zip(("phi_rear", "phi_front", "phid_rear", "phid_front"),
                                    map(float, self.post), strict=True)),
            "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
            "max_multiplier": self.max_multiplier, "residual": self.residual,
            "step_length_m": self.step_length, "speed_m_s": self.speed,
        }


@dataclass(frozen=True)
class RigidCompass:
    """The hybrid compass model: each leg a set of bodies (mass kg, distance from hip m, own
    inertia kg m²) on a rigid leg whose foot is at ``L`` from the hip; a hip point mass."""

    m_hip: float = 10.0
    L: float = 1.0
    bodies: tuple[tuple[float, float, float], ...] = ((5.0, 0.5, 0.0),)
    alpha: float = ALPHA
    g: float = 9.81

    @classmethod
    def published(cls, alpha: float = ALPHA) -> RigidCompass:
        """Goswami et al.'s walker: m_H = 10, m = 5 at b = 0.5 from the hip, L = 1."""
        return cls(10.0, 1.0, ((5.0, 0.5, 0.0),), alpha)

    @classmethod
    def from_spec(cls, spec: BipedSpec, alpha: float) -> RigidCompass:
        """Exactly the spec's walker made rigid (slides at zero): thigh, shank, foot."""
        return cls(spec.torso_mass, spec.foot_offset,
                   tuple((m, d, inertia) for _, m, d, inertia in spec.segments()),
                   alpha, spec.gravity)

    # --- leg sums ---------------------------------------------------------------------------
    @property
    def _sums(self) -> tuple[float, float, float, float, float]:
        m = sum(b[0] for b in self.bodies)
        s1 = sum(b[0] * b[1] for b in self.bodies)
        s2 = sum(b[0] * b[1] ** 2 + b[2] for b in self.bodies)
        L = self.L
        # stance leg about its foot: Σ m (L−d)² + I
        st = sum(b[0] * (L - b[1]) ** 2 + b[2] for b in self.bodies)
        k_st = sum(b[0] * (L - b[1]) for b in self.bodies)
        return m, s1, s2, st, k_st

    @property
    def total_mass(self) -> float:
        return self.m_hip + 2 * self._sums[0]

    # --- swing phase -------------------------------------------------------------------------
    def rhs(self, t: float, y: np.ndarray) -> list[float]:
        """y = (φs, φw, φ̇s, φ̇w) with the stance foot pinned; d/dt y."""
        ps, pw, ws, ww = y
        m, s1, s2, st, k_st = self._sums
        L, g = self.L, self.g
        d = ps - pw
        cd, sd = math.cos(d), math.sin(d)
        M11 = self.m_hip * L * L + st + m * L * L
        M12 = -L * s1 * cd
        M22 = s2
        K = self.m_hip * L + k_st + m * L
        r1 = L * s1 * sd * ww * ww + g * K * math.sin(ps)
        r2 = -L * s1 * sd * ws * ws - g * s1 * math.sin(pw)
        det = M11 * M22 - M12 * M12
        return [ws, ww, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det]

    def energy(self, y: np.ndarray) -> float:
        """J, swing-phase energy with the stance foot at the origin (conserved)."""
        ps, pw, ws, ww = y
        m, s1, s2, st, k_st = self._sums
        L = self.L
        M11 = self.m_hip * L * L + st + m * L * L
        M12 = -L * s1 * math.cos(ps - pw)
        T = 0.5 * M11 * ws * ws + M12 * ws * ww + 0.5 * s2 * ww * ww
        V = self.g * ((self.m_hip * L + k_st + m * L) * math.cos(ps) - s1 * math.cos(pw))
        return T + V

    def strike_gap(self, y: np.ndarray) -> float:
        """φs + φw − 2α: zero when both feet are on the ground line."""
        return y[0] + y[1] - 2 * self.alpha

    # --- full planar model (hip x, z and both leg angles): impact and momenta ---------------
    def _full_mass(self, phi: tuple[float, float]) -> np.ndarray:
        m, s1, s2, _, _ = self._sums
        M = np.zeros((4, 4))
        M[0, 0] = M[1, 1] = self.total_mass
        for i, p in enumerate(phi):
            w = (math.cos(p), math.sin(p))
            M[0, 2 + i] = M[2 + i, 0] = s1 * w[0]
            M[1, 2 + i] = M[2 + i, 1] = s1 * w[1]
            M[2 + i, 2 + i] = s2
        return M

    def _foot_jac(self, phi: tuple[float, float], leg: int) -> np.ndarray:
        J = np.zeros((2, 4))
        J[0, 0] = J[1, 1] = 1.0
        J[0, 2 + leg] = self.L * math.cos(phi[leg])
        J[1, 2 + leg] = self.L * math.sin(phi[leg])
        return J

    def full_velocity(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hip-coordinate state of a swing-phase y, stance foot at the origin: q (4,), q̇ (4,)."""
        ps, pw, ws, ww = y
        L = self.L
        q = np.array([-L * math.sin(ps), L * math.cos(ps), ps, pw])
        qd = np.array([-L * math.cos(ps) * ws, -L * math.sin(ps) * ws, ws, ww])
        return q, qd

    def impact(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heel strike of the swing (front) leg: velocities before → after, same leg labels.

        Solves M (q̇⁺ − q̇⁻) = Jᵀ Λ, J q̇⁺ = 0 with J the landing foot's Jacobian: an impulse
        at the landing foot only, which stops it. Returns (q̇⁻, q̇⁺) in (x, z, φs, φw).
        """
        q, qd = self.full_velocity(y)
        phi = (q[2], q[3])
        M = self._full_mass(phi)
        J = self._foot_jac(phi, 1)
        K = np.zeros((6, 6))
        K[:4, :4], K[:4, 4:], K[4:, :4] = M, -J.T, J
        sol = np.linalg.solve(K, np.concatenate([M @ qd, np.zeros(2)]))
        return qd, sol[:4]

    def angular_momentum(self, q: np.ndarray, qd: np.ndarray, about: np.ndarray,
                         leg: int | None = None) -> float:
        """kg m²/s, about the point ``about`` (world x, z), of the whole walker or one leg.

        Sign: counter-clockwise in the x–z plane (x forward, z up) is positive."""
        hip, hipd = q[:2], qd[:2]
        parts = []
        if leg is None:
            parts.append((self.m_hip, hip, hipd, 0.0, 0.0))
        legs = (0, 1) if leg is None else (leg,)
        for i in legs:
            p, pd = q[2 + i], qd[2 + i]
            u = np.array([math.sin(p), -math.cos(p)])
            w = np.array([math.cos(p), math.sin(p)])
            for m, d, inertia in self.bodies:
                parts.append((m, hip + d * u, hipd + d * w * pd, inertia, pd))
        h = 0.0
        for m, r, v, inertia, omega in parts:
            rr = r - about
            # the planar cross r × v, plus the body's spin: φ̇ > 0 turns a leg counter-clockwise
            h += m * (rr[0] * v[1] - rr[1] * v[0]) + inertia * omega
        return h

    # --- the step map on the post-impact section ---------------------------------------------
    def swing(self, y0: np.ndarray, t_max: float = 5.0, min_theta: float = 0.02):
        """Integrate one swing phase from y0 to the heel strike (swing foot ahead by 2·min_theta).

        Returns (t_strike, y_pre) or None (no strike: fell or stalled)."""
        def strike(t, y):
            return self.strike_gap(y)
        strike.terminal = True
        strike.direction = -1.0

        def fall(t, y):
            return abs(y[0]) - 1.2
        fall.terminal = True
        t0, y = 0.0, np.asarray(y0, float)
        for _ in range(20):
            sol = solve_ivp(self.rhs, (t0, t_max), y, method="DOP853", rtol=1e-12, atol=1e-12,
                            events=(strike, fall))
            if sol.status != 1 or len(sol.t_events[1]):
                return None
            t0, y = float(sol.t[-1]), sol.y[:, -1]
            # a crossing with the feet close together is the mid-stance scuff: ignored
            if y[1] - self.alpha > min_theta and self.alpha - y[0] > min_theta:
                return t0, y
            # step past the rejected crossing before looking for the next one
            nudge = solve_ivp(self.rhs, (t0, t0 + 1e-6), y, method="DOP853", rtol=1e-12,
                              atol=1e-12)
            t0, y = t0 + 1e-6, nudge.y[:, -1]
        return None

    def step(self, x: np.ndarray):
        """One step from the post-impact state x = (φs, φ̇s, φ̇w): (x_next, T, y_pre, qd⁻, qd⁺).

        None when the walker does not reach a heel strike."""
        ps = float(x[0])
        y0 = np.array([ps, 2 * self.alpha - ps, x[1], x[2]])
        out = self.swing(y0)
        if out is None:
            return None
        T, y_pre = out
        qd_minus, qd_plus = self.impact(y_pre)
        # relabel: the front (swing) leg becomes the stance leg
        x_next = np.array([y_pre[1], qd_plus[3], qd_plus[2]])
        return x_next, T, y_pre, qd_minus, qd_plus

    def limit_cycle(self, x0: np.ndarray | None = None, tol: float = 1e-11,
                    max_iter: int = 30, h: float = 1e-7) -> RigidCycle:
        """Newton shooting for P(x) = x (central-difference Jacobian), from x0 or a seed found
        by iterating the (stable) map from a generic post-impact state."""
        x = np.array([0.2, -1.2, -0.3] if x0 is None else x0, float)
        if x0 is None:
            for _ in range(60):  # the published gait is stable: iterate to the basin
                out = self.step(x)
                if out is None:
                    raise RuntimeError("the rigid compass fell while seeding its limit cycle")
                x = out[0]
        it = 0
        for it in range(1, max_iter + 1):  # noqa: B007 - reported after the loop
            out = self.step(x)
            if out is None:
                raise RuntimeError(f"the rigid compass fell during Newton at x={x}")
            r = out[0] - x
            if np.max(np.abs(r)) < tol:
                break
            DP = self._jac(x, h)
            x = x - np.linalg.solve(DP - np.eye(3), r)
        out = self.step(x)
        assert out is not None
        x_next, T, y_pre, _, qd_plus = out
        DP = self._jac(x, h)
        mult = np.linalg.eigvals(DP)
        mult = mult[np.argsort(-np.abs(mult))]
        L = self.L
        theta = 0.5 * (y_pre[1] - y_pre[0])
        step_len = 2 * L * math.sin(theta)
        pre = np.array([y_pre[0], y_pre[1], y_pre[2], y_pre[3]])
        post = np.array([y_pre[0], y_pre[1], qd_plus[2], qd_plus[3]])
        return RigidCycle(x=x, period=T, theta=theta, pre=pre, post=post, multipliers=mult,
                          residual=float(np.max(np.abs(x_next - x))), step_length=step_len,
                          speed=step_len / T, iterations=it)

    def _jac(self, x: np.ndarray, h: float) -> np.ndarray:
        DP = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            a, b = self.step(x + e), self.step(x - e)
            if a is None or b is None:
                raise RuntimeError("the rigid compass fell inside a finite difference")
            DP[:, j] = (a[0] - b[0]) / (2 * h)
        return DP


def flip_margin(cycle: RigidCycle) -> float:
    """1 + the most negative real Floquet multiplier (+1 when there is none): it crosses zero
    where the period-one gait doubles."""
    real = [m.real for m in cycle.multipliers if abs(m.imag) < 1e-9 and m.real < 0]
    return 1.0 + min(real) if real else 1.0


def period_doubling_slope(lo_deg: float = SLOPE_DEG, hi_deg: float = 6.0, step_deg: float = 0.25,
                          tol_deg: float = 1e-6) -> tuple[float, RigidCycle]:
    """The downhill slope (deg) at which the published rigid walker's period-one gait first
    doubles (a multiplier through −1), and its cycle there: natural continuation in slope from
    ``lo_deg`` in steps of ``step_deg``, then bisection to ``tol_deg``."""
    def cycle(deg: float, x0: np.ndarray | None) -> RigidCycle:
        return RigidCompass.published(-math.radians(deg)).limit_cycle(x0)

    a, ca = lo_deg, cycle(lo_deg, None)
    if flip_margin(ca) <= 0:
        raise ValueError(f"the gait at {lo_deg}° has already doubled")
    while a < hi_deg:
        b = min(a + step_deg, hi_deg)
        cb = cycle(b, ca.x)
        if flip_margin(cb) <= 0:
            break
        a, ca = b, cb
    else:
        raise ValueError(f"no period doubling between {lo_deg}° and {hi_deg}°")
    while b - a > tol_deg:
        m = 0.5 * (a + b)
        cm = cycle(m, ca.x)
        a, ca, b = (m, cm, b) if flip_margin(cm) > 0 else (a, ca, m)
    return 0.5 * (a + b), ca


# =============================================================================================
# The same gait in an engine (shared contact law, touchdown = "ahead")
# =============================================================================================
HORIZON = 0.78  #: s, simulated per step-map evaluation: the step period (0.74 s) and a margin
MAX_HORIZON = 2.0  #: s, the longest simulated when looking for the next touchdown
TOUCH_DEPTH = 1e-10  #: m, the landing foot's penetration where a step of the map starts
#: the impact ends when the landing foot's normal velocity has decayed to this fraction of its
#: value at touchdown
IMPACT_END = 0.02
SECTION = ("h", "phi_stance", "phi_landing", "xd", "zd", "phid_stance", "phid_landing")


def _swap(s: np.ndarray) -> np.ndarray:
    return np.asarray(s, float)[[0, 2, 1, 3, 4, 6, 5]]


@dataclass
class StepOutcome:
    """One evaluation of the engine's step map from a touchdown to the next one."""

    s_next: np.ndarray  #: (7,) section state at the next touchdown, legs relabelled
    ok: bool
    reason: str = ""
    period: float = math.nan  #: s, touchdown to touchdown
    theta: float = math.nan  #: rad, half inter-leg angle at the next touchdown
    advance: float = math.nan  #: m, hip displacement along the ground
    impact_duration: float = math.nan  #: s, touchdown until the landing foot has stopped
    post_rates: tuple[float, float] = (math.nan, math.nan)  #: rad/s (trailing, landing) then
    wall_s: float = 0.0
    liftoff: float = math.nan  #: s, touchdown to the trailing foot's lift-off
    bounces: int = 0  #: re-touchdowns of the landing foot during the step


class EngineCompassMap:
    """The compass gait's step map in one engine (see the module docstring for the section).

    s = (h, φ_stance, φ_landing, ẋ, ż, φ̇_stance, φ̇_landing) at the instant the landing
    foot (leg 1) touches the ground (its δ = 0) while the stance foot (leg 0) carries the
    walker. The map runs one step through the driver (sampled every dt) and locates the
    next touchdown of leg 0 between the samples that bracket it (:meth:`_crossing`).
    """

    def __init__(self, engine: str, scenario: Scenario, horizon: float = HORIZON):
        self.engine, self.scenario = engine, scenario
        self.horizon = horizon  #: s, simulated per evaluation (doubled when the step is longer)
        spec, ground = scenario.body, scenario.ground
        self.s0 = spec.foot_offset
        self.n = np.array(ground.normal)
        self.t = np.array(ground.tangent)
        cls = get_engine(engine)
        self.continuous = Capability.CONTINUOUS in cls.capabilities  #: exact samples, no steps
        #: dt, when the engine's law sees the feet after a step's start (bipedbench.scenarios.driver)
        self.lag = float(getattr(cls, "foot_state_lag", 0.0))

    def state(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full (q, qd) for section state s, the stance foot near along = 0, the walker
        ``TOUCH_DEPTH`` lower than s says: the landing foot's δ = 0 of the section is otherwise
        a rounding error whose sign decides whether the law's first step applies its damping."""
        q, qd = np.zeros(NQ), np.zeros(NQ)
        u0 = np.array([math.sin(s[1]), -math.cos(s[1])])
        along = -self.s0 * float(u0 @ self.t)
        q[X], q[Z] = along * self.t + (s[0] - TOUCH_DEPTH) * self.n
        q[PHI0], q[PHI1] = s[1], s[2]
        qd[X], qd[Z], qd[PHI0], qd[PHI1] = s[3], s[4], s[5], s[6]
        return q, qd

    def section(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.array([float(q[:2] @ self.n), q[PHI0], q[PHI1], qd[X], qd[Z], qd[PHI0],
                         qd[PHI1]])

    def _delta(self, q: np.ndarray, leg: int) -> float:
        s = self.s0 + q[4 + leg] + q[6 + leg]
        p = q[:2] + s * np.array([math.sin(q[PHI0 + leg]), -math.cos(q[PHI0 + leg])])
        return -float(p @ self.n)

    def _foot_vn(self, q: np.ndarray, qd: np.ndarray, leg: int) -> np.ndarray:
        """Normal velocity (m/s, + out of the ground) of a foot at many samples."""
        phi, phid = q[:, PHI0 + leg], qd[:, PHI0 + leg]
        s = self.s0 + q[:, 4 + leg] + q[:, 6 + leg]
        sd = qd[:, 4 + leg] + qd[:, 6 + leg]
        vx = qd[:, X] + sd * np.sin(phi) + s * np.cos(phi) * phid
        vz = qd[:, Z] - sd * np.cos(phi) + s * np.sin(phi) * phid
        return vx * self.n[0] + vz * self.n[1]

    def _law_state(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (q, qd) whose feet the engine's law sees at a sample: ``foot_state_lag`` dt later."""
        return q + self.lag * self.scenario.dt * qd, qd

    def _gap(self, q: np.ndarray, qd: np.ndarray) -> float:
        """m, the swing foot's (leg 0) penetration as the law sees it (> 0: touching)."""
        return self._delta(self._law_state(q, qd)[0], 0)

    def _load(self, q: np.ndarray, qd: np.ndarray) -> float:
        """N, the law's normal force on the trailing foot (leg 0) as it sees it, unclamped
        (< 0: it would pull, and applies none)."""
        k, c, kd = normal_terms(self.scenario.contact)
        ql, qdl = self._law_state(q, qd)
        vn = float(self._foot_vn(ql[None], qdl[None], 0)[0])
        return self._delta(ql, 0) * (k - kd * vn) - c * vn

    def _run(self, q: np.ndarray, qd: np.ndarray, duration: float) -> Any:
        """The driver's recording of ``duration`` s from (q, qd), sampled every dt."""
        from bipedbench.scenarios.driver import run

        return run(self.engine, self.scenario, "shared", initial=(q, qd), duration=duration,
                   stop_on_fall=False, record_dt=self.scenario.dt)

    def _crossing(self, rec: Any, n: int, g: Any, before: bool = False
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """(t s, q, qd) where g(q, qd) changes sign between samples n − 1 and n.

        A stepped engine's samples are joined linearly: its velocities are end-of-step values,
        which a cubic through them would bend by ~a·dt within the step, and a linear join is
        continuous and smooth in the start state wherever the crossing falls. A continuous
        engine's samples are exact: a cubic Hermite, on the samples n − 2 and n − 1 extrapolated
        when ``before`` (sample n is already past a force jump)."""
        dt = self.scenario.dt
        if not self.continuous:
            g0, g1 = g(rec.q[n - 1], rec.qd[n - 1]), g(rec.q[n], rec.qd[n])
            w = min(max(g0 / (g0 - g1), 0.0), 1.0) if g0 != g1 else 1.0
            return (float(rec.t[n - 1] + w * dt), (1 - w) * rec.q[n - 1] + w * rec.q[n],
                    (1 - w) * rec.qd[n - 1] + w * rec.qd[n])
        a = n - 2 if before else n - 1
        seg = (rec.q[a], rec.qd[a], rec.q[a + 1], rec.qd[a + 1], dt)
        lo, hi = (1.0, 2.0) if before else (0.0, 1.0)
        f_lo, f_hi = (g(*hermite(*seg, x)) for x in (lo, hi))
        if f_lo * f_hi > 0:
            tau = lo if abs(f_lo) < abs(f_hi) else hi
        else:
            tau = brentq(lambda x: g(*hermite(*seg, x)), lo, hi, xtol=1e-14)
        return float(rec.t[a] + tau * dt), *hermite(*seg, tau)

    def _liftoff(self, rec: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t s, q, qd) where the trailing foot's normal force returns to zero, or None when it
        stays loaded."""
        fn = rec.grf @ self.n
        off = np.nonzero(fn[1:, 0] <= 0)[0]
        return None if not len(off) else self._crossing(rec, int(off[0]) + 1, self._load)

    def _touchdown(self, rec: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t s, q, qd) where the swing foot (leg 0) reaches the ground (its δ = 0), or None when
        it does not touch down within the recording."""
        fn = rec.grf @ self.n
        free = np.nonzero(fn[:, 0] <= 0)[0]
        if not len(free):
            return None
        on = np.nonzero(fn[free[0]:, 0] > 0)[0]
        n = int(free[0] + on[0]) if len(on) else 0
        if n - 2 < free[0]:
            return None
        return self._crossing(rec, n, self._gap, before=True)

    def _impact_end(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray
                    ) -> tuple[float, tuple[float, float]]:
        """(s, (φ̇ trailing, φ̇ landing) rad/s) when the landing foot's normal velocity has
        decayed to ``IMPACT_END`` of its value at touchdown (samples from the touchdown on)."""
        vn = self._foot_vn(q, qd, 1)
        done = np.nonzero(vn[1:] >= -IMPACT_END * abs(vn[0]))[0]
        i = int(done[0]) + 1 if len(done) else len(t) - 1
        return float(t[i]), (float(qd[i, PHI0]), float(qd[i, PHI1]))

    def step(self, s: np.ndarray, horizon: float | None = None) -> StepOutcome:
        """One step from section state s, simulating ``horizon`` s (default: the map's), twice
        as long when the next touchdown is not within it."""
        s = np.asarray(s, float)
        nan = np.full(7, np.nan)
        q0, qd0 = self.state(s)
        if self._delta(q0, 0) <= 0:
            return StepOutcome(nan, False, "stance foot not in the ground at the section")
        wall = time.perf_counter()
        horizon = horizon or self.horizon
        rec = self._run(q0, qd0, horizon)
        wall = time.perf_counter() - wall
        if rec.status in ("failed", "diverged"):
            return StepOutcome(nan, False, f"{rec.status}: {rec.reason}", wall_s=wall)
        lo, td = self._liftoff(rec), self._touchdown(rec)
        if lo is None:
            return StepOutcome(nan, False, "the trailing foot never lifted off", wall_s=wall)
        if td is None:
            if horizon < MAX_HORIZON:
                return self.step(s, min(2 * horizon, MAX_HORIZON))
            return StepOutcome(nan, False, "no next touchdown within the horizon", wall_s=wall)
        t_td, q1, qd1 = td
        t_imp, post = self._impact_end(rec.t, rec.q, rec.qd)
        fn1 = rec.grf[:, 1] @ self.n
        bounces = int(np.count_nonzero((fn1[1:] > 0) & (fn1[:-1] <= 0)))
        s1 = _swap(self.section(q1, qd1))
        adv = float((q1[:2] - q0[:2]) @ self.t)
        theta = 0.5 * float(q1[PHI0] - q1[PHI1])
        ok = bool(np.all(np.isfinite(s1))) and adv > 0.05 and abs(theta) < 1.2
        return StepOutcome(s1, ok, "" if ok else "no forward step", t_td, theta, adv, t_imp,
                           post, wall, lo[0], bounces)


def hermite(qa: np.ndarray, va: np.ndarray, qb: np.ndarray, vb: np.ndarray, dt: float,
            tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The cubic Hermite interpolant of samples (qa, va) and (qb, vb) dt s apart at the
    fraction tau of the interval (beyond [0, 1]: its extrapolation): (q, qd)."""
    va, vb = va * dt, vb * dt
    t2, t3 = tau * tau, tau * tau * tau
    q = ((2 * t3 - 3 * t2 + 1) * qa + (t3 - 2 * t2 + tau) * va
         + (-2 * t3 + 3 * t2) * qb + (t3 - t2) * vb)
    qd = ((6 * t2 - 6 * tau) * qa + (3 * t2 - 4 * tau + 1) * va
          + (-6 * t2 + 6 * tau) * qb + (3 * t2 - 2 * tau) * vb) / dt
    return q, qd


def seed_section(cycle: RigidCycle, scenario: Scenario) -> np.ndarray:
    """An engine section state from the rigid cycle's pre-impact state: the landing foot on the
    ground (δ = 0), the stance foot pressed in by its share of the body weight."""
    spec, ground = scenario.body, scenario.ground
    alpha, L = ground.slope, spec.foot_offset
    phi_r, phi_f, w_r, w_f = cycle.pre
    h = L * math.cos(phi_f - alpha)
    delta0 = 0.5 * spec.body_weight / scenario.contact.k
    phi_r = alpha - math.acos(min(1.0, (h + delta0) / L))
    hipd = -L * np.array([math.cos(phi_r), math.sin(phi_r)]) * w_r
    return np.array([h, phi_r, phi_f, hipd[0], hipd[1], w_r, w_f])


@dataclass
class EngineCycle:
    """The periodic passive gait found in one engine."""

    engine: str
    k: float
    converged: bool
    residual: float
    s: list[float]
    period: float
    theta: float
    post_rates: tuple[float, float]
    pre_rates: tuple[float, float]
    impact_duration: float
    step_length: float
    multipliers: list[tuple[float, float]]
    max_multiplier: float
    iterations: int
    evaluations: int
    wall_s: float
    reason: str = ""
    history: list[float] = field(default_factory=list)


def reduce_section(s: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The 6 free coordinates of a section state: the landing foot is on the ground (δ = 0)
    by definition, so (h, φ_stance) follow from the stance foot's penetration δ_stance and
    φ_landing. u = (δ_stance, φ_landing, ẋ, ż, φ̇_stance, φ̇_landing)."""
    L, alpha = scenario.body.foot_offset, scenario.ground.slope
    delta = L * math.cos(s[1] - alpha) - s[0]
    return np.array([delta, s[2], s[3], s[4], s[5], s[6]])


def expand_section(u: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The section state s (7,) of reduced coordinates u (6,) (inverse of reduce_section)."""
    L, alpha = scenario.body.foot_offset, scenario.ground.slope
    h = L * math.cos(u[1] - alpha)
    phi_st = alpha - math.acos(min(1.0, (h + u[0]) / L))
    return np.array([h, phi_st, u[1], u[2], u[3], u[4], u[5]])


#: finite-difference half-steps of (δ_stance (fraction of itself), angles rad, velocities m/s
#: or rad/s): the step map is smooth well below them in every engine, and the reference's
#: solver tolerance (~1e-9 at k = 1e7) well below them times the Jacobian's entries
FD_STEPS = (1e-2, 1e-6, 1e-6)
#: a chord iteration that shrinks the residual by less than this factor refreshes the Jacobian
CHORD_RATE = 0.3
#: residual below which the settling iterations hand over to Newton (its Jacobian, and so the
#: multipliers, taken that close to the cycle)
SETTLED = 1e-3
CONVERGED = 1e-8  #: largest |P(s) − s| component (m, rad, m/s, rad/s) of a converged cycle


def _fd_steps(u: np.ndarray, fd: tuple[float, float, float]) -> np.ndarray:
    """Finite-difference steps of the 6 reduced coordinates (m, rad, m/s, m/s, rad/s, rad/s)."""
    return np.array([fd[0] * u[0], fd[1], fd[2], fd[2], fd[2], fd[2]])


def _jacobian(P: Any, u: np.ndarray, pu: np.ndarray, fd: tuple[float, float, float]
              ) -> np.ndarray:
    """∂P/∂u (6, 6) by forward differences from pu = P(u) (6 evaluations of P)."""
    hs = _fd_steps(u, fd)
    return np.column_stack([(P(u + e) - pu) / h for e, h in zip(np.diag(hs), hs, strict=True)])


def find_engine_cycle(engine: str, scenario: Scenario, s0: np.ndarray, tol: float = 1e-10,
                      settle: int = 8, newton: int = 8, horizon: float = HORIZON,
                      fd: tuple[float, float, float] = FD_STEPS, multipliers: bool = True,
                      verbose: bool = False) -> EngineCycle:
    """The periodic gait in ``engine``: up to ``settle`` iterations of the (stable) step map
    (until the residual is below ``SETTLED``), then up to ``newton`` chord-Newton steps on
    the 6 reduced section coordinates: one forward-difference Jacobian (6 evaluations),
    refreshed only when an iteration shrinks the residual by less than ``CHORD_RATE``. The
    Floquet multipliers are the eigenvalues of the last Jacobian (6; the seventh, across the
    section, is 0), when ``multipliers``; ``newton = 0`` iterates the map only."""
    wall0 = time.perf_counter()
    mp = EngineCompassMap(engine, scenario, horizon)
    evals = 0
    history: list[float] = []

    def P(u: np.ndarray) -> np.ndarray:
        nonlocal evals
        evals += 1
        out = mp.step(expand_section(u, scenario))
        if not out.ok:
            raise RuntimeError(f"step map failed: {out.reason}")
        return reduce_section(out.s_next, scenario)

    u = reduce_section(np.asarray(s0, float), scenario)
    reason, it = "", 0
    J: np.ndarray | None = None
    J_at: np.ndarray | None = None  #: where J was computed
    best: tuple[float, np.ndarray, StepOutcome | None, np.ndarray] = (math.inf, u, None, u)
    try:
        for it in range(1, settle + newton + 1):
            evals += 1
            out = mp.step(expand_section(u, scenario))
            if not out.ok:
                reason = out.reason
                break
            un = reduce_section(out.s_next, scenario)
            err = float(np.max(np.abs(un - u)))
            if verbose:
                print(f"  [{engine} k={scenario.contact.k:.0e}] it {it} |R|={err:.3e} "
                      f"T={out.period:.9f} theta={out.theta:.9f}", flush=True)
            stalled = J is None or err > CHORD_RATE * history[-1]
            history.append(err)
            if err < best[0]:
                best = (err, u, out, un)
            if err < tol or it == settle + newton:
                break
            if it <= settle and err > SETTLED:
                u = un
                continue
            if stalled:
                _, u, _, un = best
                if J_at is not None and np.array_equal(J_at, u):
                    break  # a fresh Jacobian at the best point did not help: the map's floor
                J, J_at = _jacobian(P, u, un, fd), u.copy()
            u = u - np.linalg.solve(J - np.eye(6), un - u)
    except (RuntimeError, np.linalg.LinAlgError) as e:
        reason = str(e)
    err, u, out, un_best = best
    mult: list[tuple[float, float]] = []
    maxm = math.nan
    if out is not None and multipliers:
        try:
            ev = np.linalg.eigvals(J if J is not None else _jacobian(P, u, un_best, fd))
            ev = ev[np.argsort(-np.abs(ev))]
            mult = [(float(v.real), float(v.imag)) for v in ev]
            maxm = float(np.max(np.abs(ev)))
        except (RuntimeError, np.linalg.LinAlgError) as e:
            reason = str(e)
    s = expand_section(u, scenario)
    ok = out is not None
    nan = math.nan
    return EngineCycle(
        engine=engine, k=scenario.contact.k, converged=bool(ok and err < CONVERGED),
        residual=err, s=[float(v) for v in s], period=out.period if ok else nan,
        theta=out.theta if ok else nan, post_rates=out.post_rates if ok else (nan, nan),
        pre_rates=(float(s[5]), float(s[6])),
        impact_duration=out.impact_duration if ok else nan,
        step_length=out.advance if ok else nan, multipliers=mult, max_multiplier=maxm,
        iterations=it, evaluations=evals, wall_s=time.perf_counter() - wall0, reason=reason,
        history=history)


# =============================================================================================
# Running it: every engine, the stiffness sweep, the JSON and the report table
# =============================================================================================
ENGINES = ("reference", "mujoco", "pybullet", "dart", "pymunk", "drake")
#: N/m, the stiffness sweep (damping scaled with √k so the damping ratio stays the scenario's)
SWEEP_K = (1e5, 3e5, 1e6, 3e6, 1e7)
TOLERANCE = 0.005  #: relative, on step period and impact angle against the published cycle
POST_TOLERANCE = 0.02  #: relative, on the post-impact leg rates against the spec's rigid model
#: N/m, the stiffest contact at which dt = 1e-4 holds the engine's shared law on this gait
#: (measured: beyond it the periodic gait is lost); the sweep stops there
DT_HOLDS = {"drake": 3e6, "pymunk": 3e6}


def scenario_at(k: float, base: Scenario | None = None) -> Scenario:
    """The compass-gait scenario at stiffness k, damping scaled to keep its damping ratio."""
    base = base or load_scenario(SCENARIO)
    c = base.contact.c * math.sqrt(k / base.contact.k)
    return base.with_overrides({"contact.k": k, "contact.c": c})


#: settling iterations of the step map from the rigid model's seed, then chord-Newton steps
ITERATIONS = (8, 8)
#: relative cost of one step-map evaluation per engine (measured, 1 = MuJoCo): longest first
COST = {"reference": 0.7, "drake": 6.0, "pymunk": 3.5, "pybullet": 1.7, "dart": 1.3}
#: the step map's definition (section, event location), part of every cached piece's key
MAP_VERSION = 2
CACHE_DIR = "compass"  #: under the --out folder: one JSON per piece, named by its key


@dataclass(frozen=True)
class Piece:
    """One independent piece of the validation: one engine's periodic gait and multipliers at
    one stiffness k (N/m), of kind "cycle" (the scenario's k) or "sweep" (another one)."""

    engine: str
    k: float
    kind: str

    def key(self, version: str) -> str:
        """The hash of everything the piece's result depends on (``version``: the engine's)."""
        import bipedbench

        solver = {"iterations": ITERATIONS, "horizon": HORIZON, "fd": FD_STEPS, "map": MAP_VERSION}
        return spec_hash(scenario_at(self.k), self.engine, version, self.kind, solver,
                         bipedbench.__version__)

    def path(self, out_dir: Path, version: str) -> Path:
        return out_dir / CACHE_DIR / f"{self.engine}-{self.kind}-k{self.k:.0e}-{self.key(version)}.json"


def _task(piece: Piece) -> dict[str, Any]:
    """One piece, in a worker process: its result row (an engine fault is a row too)."""
    scen = scenario_at(piece.k)
    s0 = seed_section(RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle(), scen)
    settle, newton = ITERATIONS
    try:
        cyc = find_engine_cycle(piece.engine, scen, s0, settle=settle, newton=newton)
        row = asdict(cyc)
        row["status"] = "ok" if cyc.converged else "not converged"
    except Exception as err:  # noqa: BLE001 - an engine fault is a result
        row = {"engine": piece.engine, "k": piece.k, "converged": False, "status": "failed",
               "reason": f"{type(err).__name__}: {err}"}
    row["c"] = scen.contact.c
    row["kind"] = piece.kind
    return row


def _load_piece(path: Path, piece: Piece) -> dict[str, Any] | None:
    """The cached row of ``piece`` at ``path``, or None to compute it."""
    from bipedbench.cache import read_json

    row = read_json(path)
    ok = (isinstance(row, dict) and row.get("engine") == piece.engine and row.get("k") == piece.k
          and row.get("kind") == piece.kind and isinstance(row.get("status"), str))
    return row if ok else None


def _store_piece(path: Path, row: dict[str, Any]) -> None:
    """Cache a row (not one that failed of a transient cause); a full disk only warns."""
    from bipedbench.cache import transient
    from bipedbench.io import atomic_write

    if transient(row):
        return
    try:
        atomic_write(path, lambda p: p.write_text(json.dumps(row, default=float)))
    except OSError as err:
        print(f"bipedbench: warning: not cached: {path}: {err.strerror or err}", file=sys.stderr)


def run_pieces(pieces: list[Piece], out_dir: Path, versions: dict[str, str], bar: Any,
               workers: int | None = None, force: bool = False) -> list[dict[str, Any]]:
    """Each piece's row, from its cache file or computed by the isolated-worker runner (longest
    first) and cached; in the order of ``pieces``."""
    from bipedbench.parallel import run_tasks

    rows: list[dict[str, Any] | None] = [None] * len(pieces)
    paths = [p.path(out_dir, versions[p.engine]) for p in pieces]
    for i, (piece, path) in enumerate(zip(pieces, paths, strict=True)):
        rows[i] = None if force else _load_piece(path, piece)
        if rows[i] is not None:
            rows[i] = {**rows[i], "cached": True}
            bar.update()
    todo = sorted((i for i, r in enumerate(rows) if r is None),
                  key=lambda i: -COST.get(pieces[i].engine, 1.0))
    for j, status, value in run_tasks(_task, [(pieces[i],) for i in todo], workers):
        i = todo[j]
        if status == "ok":
            _store_piece(paths[i], value)
            rows[i] = {**value, "cached": False}
        else:  # the worker crashed or hung: the fault is the result (not cached)
            p = pieces[i]
            rows[i] = {"engine": p.engine, "k": p.k, "kind": p.kind, "converged": False,
                       "status": status, "reason": value, "cached": False}
        bar.update()
    return [r for r in rows if r is not None]


def multiplier_gap(row: dict[str, Any], rigid: RigidCycle) -> float | None:
    """The largest distance between the rigid model's Floquet multipliers and an engine's
    largest ones (each list ordered by modulus, then imaginary part), or None without them."""
    ms = [complex(*m) for m in row.get("multipliers") or []]
    if len(ms) < len(rigid.multipliers):
        return None

    def order(vs):
        return sorted(vs, key=lambda v: (-round(abs(v), 9), v.imag))

    ours = order(order(ms)[:len(rigid.multipliers)])
    return float(max(abs(a - b) for a, b in zip(ours, order(rigid.multipliers), strict=True)))


def _judge(row: dict[str, Any], published: RigidCycle, rigid: RigidCycle) -> dict[str, Any]:
    """``row`` with its differences from the published cycle (period, θ: relative), from the
    spec's rigid model (post-impact rates: relative; multipliers: absolute) and ``pass``."""
    for key, ref in (("period", published.period), ("theta", published.theta)):
        v = row.get(key)
        row[f"{key}_rel"] = (v / ref - 1) if isinstance(v, float) and math.isfinite(v) else None
    post = row.get("post_rates") or (math.nan, math.nan)
    rels = [v / r - 1 for v, r in zip(post, rigid.post[2:], strict=True)]
    row["post_rates_rel"] = [x if math.isfinite(x) else None for x in rels]
    row["multiplier_gap"] = multiplier_gap(row, rigid)
    within = [row.get("period_rel"), row.get("theta_rel")]
    row["pass"] = (bool(row.get("converged"))
                   and all(r is not None and abs(r) <= TOLERANCE for r in within)
                   and all(r is not None and abs(r) <= POST_TOLERANCE for r in row["post_rates_rel"]))
    return row


def available_engines(engines=ENGINES) -> list[str]:
    out = []
    for name in engines:
        try:
            get_engine(name)
            out.append(name)
        except Exception:  # noqa: BLE001 - unavailable engines are skipped (and reported)
            pass
    return out


def run_compass_validation(engines=ENGINES, out_dir: str | Path = "reports",
                           sweep_k=SWEEP_K, sweep_engines=None, workers: int | None = None,
                           force: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """The periodic passive gait in every engine at the scenario's stiffness (with
    multipliers) and the stiffness sweep; writes
    ``out_dir/compass.json``; returns the rows. Every piece is cached under
    ``out_dir/compass/`` by its key; ``force`` recomputes them.

    Rows: one per (engine, k, kind) with ``kind`` "cycle" (the scenario's k) or "sweep" (up to
    the engine's ``DT_HOLDS``), judged by :func:`_judge`."""
    from tqdm.auto import tqdm

    engines = list(engines)
    usable = available_engines(engines)
    versions = {e: get_engine(e).engine_version() for e in usable}
    base = load_scenario(SCENARIO)
    published = RigidCompass.published(base.ground.slope).limit_cycle()
    rigid_spec = RigidCompass.from_spec(base.body, base.ground.slope).limit_cycle()
    k0 = base.contact.k
    swept = usable if sweep_engines is None else [x for x in sweep_engines if x in usable]
    ks = [k for k in sweep_k if k != k0]
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    pieces = [Piece(e, k0, "cycle") for e in usable]
    pieces += [Piece(e, k, "sweep") for e in swept for k in ks if k <= DT_HOLDS.get(e, math.inf)]
    with tqdm(total=len(pieces), desc="validate compass", unit="piece",
              disable=not progress) as bar:
        rows = run_pieces(pieces, out_dir, versions, bar, workers, force)
    rows = [_judge(r, published, rigid_spec) for r in rows]
    rows += [{"engine": e, "k": k0, "kind": "cycle", "status": "unavailable",
              "converged": False, "pass": False} for e in engines if e not in usable]
    doubling_deg, doubling = period_doubling_slope()
    out = {
        "scenario": SCENARIO, "published": PUBLISHED, "published_cycle": published.as_dict(),
        "rigid_spec_cycle": rigid_spec.as_dict(),
        "period_doubling": {"slope_deg": doubling_deg, "cycle": doubling.as_dict()},
        "contact": asdict(base.contact), "dt": base.dt, "tolerance": TOLERANCE,
        "rows": rows, "wall_s": time.perf_counter() - t0,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "compass.json").write_text(json.dumps(out, indent=1, default=float))
    return rows


#: steps of a continuous run from an engine's cycle before a stored gait's start, and the steps
#: after it whose mean period is the gait's clock: a run's touchdowns fall between the engine's
#: time steps, so its period is its own (~dt/2 longer than the step map's, measured)
GAIT_SETTLE, GAIT_AVERAGE = 4, 24
GAIT_COMMAND = "bipedbench validate compass --out reports && python -m bipedbench.validation.compass reports"


def touchdown_times(rec: Any, normal: np.ndarray) -> list[tuple[float, int]]:
    """(t s, foot) of every sample where a foot's normal force becomes positive, in order."""
    fn = rec.grf @ normal
    return sorted((float(rec.t[i]), leg) for leg in (0, 1)
                  for i in np.nonzero((fn[1:, leg] > 0) & (fn[:-1, leg] <= 0))[0] + 1)


def walk_start(engine: str, scen: Scenario, s: np.ndarray, period: float,
               steps: int = GAIT_SETTLE, average: int = GAIT_AVERAGE
               ) -> tuple[float, np.ndarray, np.ndarray]:
    """Where a run on an engine's cycle starts: a continuous run from the cycle's section state
    s (``period`` s per step), ``steps`` steps in, at mid-swing after a touchdown of leg 1 (a
    point of the engine's time grid). Returns the run's mean step period over the ``average``
    steps after it (s) and that (q, qd)."""
    from bipedbench.scenarios.driver import run

    mp = EngineCompassMap(engine, scen)
    rec = run(engine, scen, "shared", initial=mp.state(s),
              duration=(steps + average + 3) * period, stop_on_fall=False, record_dt=scen.dt)
    tds = touchdown_times(rec, mp.n)
    start = steps + 1 - steps % 2  # leg 1's touchdowns are the odd ones (t = 0's is not listed)
    if len(tds) <= start + average:
        raise RuntimeError(f"{engine} left its compass-gait cycle: {rec.status} {rec.reason}")
    mean = (tds[start + average][0] - tds[start][0]) / average
    i = int(np.searchsorted(rec.t, tds[start][0] + 0.5 * mean))
    return mean, rec.q[i], rec.qd[i]


def cycle_gait_tables(row: dict[str, Any], scen: Scenario | None = None,
                      steps: tuple[int, int] = (GAIT_SETTLE, GAIT_AVERAGE)) -> dict[str, dict[str, Any]]:
    """A gait file's tables (``bipedbench tune``'s format) for one engine's cycle row: the
    scenario's passive gait with T_step = the engine's step period (the clock of the per-step
    table's section: the legs' lengths do not move), its contact law and ground, and an [orbit]
    that starts at mid-swing on the cycle (:func:`walk_start` with ``steps``);
    ``touchdown_section`` is the cycle's section state of :class:`EngineCompassMap`."""
    scen = scen or scenario_at(row["k"])
    period, q0, qd0 = walk_start(row["engine"], scen, np.array(row["s"]), row["period"], *steps)
    nx, nz = scen.ground.normal
    mult = [complex(*m) for m in row.get("multipliers") or []]
    orbit = {
        "engine": row["engine"], "contact": "shared", "dt": scen.dt,
        "residual": row["residual"], "converged": bool(row["converged"]),
        "multipliers_re": [m.real for m in mult], "multipliers_im": [m.imag for m in mult],
        "max_multiplier": row["max_multiplier"], "stable": bool(row["max_multiplier"] < 1),
        "period_s": period, "theta_rad": row["theta"], "advance_m": row["step_length"],
        "section_names": ["h", "phi0", "phi1", "xd", "zd", "phi0d", "phi1d"],
        "section": [float(q0[X] * nx + q0[Z] * nz), *map(float, q0[[PHI0, PHI1]]),
                    *map(float, qd0[[X, Z, PHI0, PHI1]])],
        "touchdown_section_names": list(SECTION), "touchdown_section": [float(v) for v in row["s"]],
        "q0": [float(v) for v in q0], "qd0": [float(v) for v in qd0], "command": GAIT_COMMAND,
    }
    return {"gait": {**asdict(scen.gait), "T_step": period}, "contact": asdict(scen.contact),
            "ground": {"slope": scen.ground.slope}, "orbit": orbit}


def store_cycle_gaits(rows: list[dict[str, Any]], folder: Path | None = None,
                      steps: tuple[int, int] = (GAIT_SETTLE, GAIT_AVERAGE)) -> list[Path]:
    """Write ``compass-gait-<engine>-shared.toml`` for every converged cycle row at the
    scenario's stiffness (into the package's gait folder by default; ``steps`` as in
    :func:`cycle_gait_tables`); returns the paths."""
    from bipedbench.tuning.tune import gait_toml, gaits_dir

    base = load_scenario(SCENARIO)
    folder = folder or gaits_dir()
    paths = []
    for row in rows:
        if row.get("kind") != "cycle" or not row.get("converged") or row.get("k") != base.contact.k:
            continue
        path = folder / f"{SCENARIO}-{row['engine']}-shared.toml"
        comments = [f"passive compass-gait cycle: engine {row['engine']}, shared contact "
                    f"(touchdown section; bipedbench.validation.compass)", f"regenerate: {GAIT_COMMAND}"]
        path.write_text(gait_toml(cycle_gait_tables(row, base, steps), comments), encoding="utf-8")
        paths.append(path)
    return paths


def _fmt(v: Any, spec: str = ".4f") -> str:
    if isinstance(v, (int, float)) and math.isfinite(v):
        return format(v, spec)
    return "—"


def _pct(v: Any) -> str:
    return f"{100 * v:+.2f} %" if isinstance(v, (int, float)) and math.isfinite(v) else "—"


def _mults(row: dict[str, Any], n: int = 3) -> str:
    ms = row.get("multipliers") or []
    return ", ".join(f"{complex(*m):.3f}".strip("()") for m in ms[:n]) or "—"


def compass_report_section(results: list[dict[str, Any]] | str | Path | None = None
                           ) -> dict[str, Any]:
    """The report table (``{"id", "title", "note", "header", "rows"}``) for
    ``reports.html.render(extra_sections=[...])``: the published model's cycle and each
    engine's periodic gait beside it, then the stiffness sweep. ``results`` is the list from
    :func:`run_compass_validation` or the path of its ``compass.json``."""
    if results is None or isinstance(results, (str, Path)):
        path = Path(results or "reports/compass.json")
        results = json.loads(path.read_text())["rows"]
    base = load_scenario(SCENARIO)
    pub = RigidCompass.published(base.ground.slope).limit_cycle()
    spec_rigid = RigidCompass.from_spec(base.body, base.ground.slope).limit_cycle()
    header = ["engine", "k (N/m)", "step period (s)", "Δ period", "θ at impact (rad)", "Δ θ",
              "φ̇ trailing / landing after impact (rad/s)", "Δ φ̇ (rigid)", "impact (ms)",
              "Floquet multipliers (largest)", "max |λ|", "Δ λ (rigid)", "orbit residual",
              "result"]

    def rigid_row(name: str, c: RigidCycle, what: str) -> list[str]:
        return [name, "rigid", _fmt(c.period), _pct(c.period / pub.period - 1), _fmt(c.theta),
                _pct(c.theta / pub.theta - 1), f"{c.post[2]:.3f} / {c.post[3]:.3f}", "—", "0",
                ", ".join(f"{m:.3f}".strip("()") for m in c.multipliers),
                _fmt(c.max_multiplier, ".3f"), "—", _fmt(c.residual, ".1e"), what]

    def result(r: dict[str, Any]) -> str:
        if r.get("status") in ("unavailable", "failed"):
            return str(r["status"]) + (f": {r['reason']}" if r.get("reason") else "")
        if not r.get("converged"):
            return f"no periodic gait (residual > {CONVERGED:g})"
        return "within the tolerances" if r.get("pass") else "off by more than a tolerance"

    rows = [rigid_row("published model (Goswami et al. 1998)", pub, "the yardstick"),
            rigid_row("rigid, exactly this spec", spec_rigid, "rigid model, no engine")]
    unique = {(r.get("kind") != "cycle", str(r.get("engine")), float(r.get("k") or 0)): r
              for r in results if r.get("kind") in ("cycle", "sweep")}
    for _, r in sorted(unique.items(), key=lambda item: item[0]):
        post = r.get("post_rates") or (math.nan, math.nan)
        post_rel = r.get("post_rates_rel") or (None, None)
        rows.append([
            r.get("engine", "?") + ("" if r.get("kind") == "cycle" else " (sweep)"),
            _fmt(r.get("k"), ".0e"), _fmt(r.get("period")), _pct(r.get("period_rel")),
            _fmt(r.get("theta")), _pct(r.get("theta_rel")),
            f"{_fmt(post[0], '.3f')} / {_fmt(post[1], '.3f')}",
            f"{_pct(post_rel[0])} / {_pct(post_rel[1])}",
            _fmt(1e3 * r["impact_duration"], ".1f") if r.get("impact_duration") else "—",
            _mults(r), _fmt(r.get("max_multiplier"), ".3f"), _fmt(r.get("multiplier_gap"), ".3f"),
            _fmt(r.get("residual"), ".1e"), result(r),
        ])
    note = (f"Passive compass gait, {SLOPE_DEG:g}° downhill, m_H = 10 kg, m = 5 kg, a = b = 0.5 m. "
            f"Published values: {PUBLISHED['values_note']}. Source: {PUBLISHED['source']}. "
            "Engines: shared contact law (stiff, restitution ≈ 0, a foot may touch down only "
            "ahead of the other: the scuffing treatment), dt = 1e-4 s; periodic gait by "
            "shooting on the touchdown section; θ = half inter-leg angle at touchdown; rates "
            "after impact taken when the landing foot has stopped; Δ period and Δ θ relative to "
            "the published model, Δ φ̇ relative and Δ λ (the largest distance between the three "
            "largest multipliers) absolute against the rigid model of exactly this spec; "
            f"result: within the tolerances when |Δ period|, |Δ θ| ≤ {100 * TOLERANCE:g} % and "
            f"|Δ φ̇| ≤ {100 * POST_TOLERANCE:g} % on an orbit of residual ≤ {CONVERGED:g} (the "
            "largest component of the section state's return error). Sweep rows: the same gait "
            "at other stiffnesses (damping ∝ √k), up to the stiffest one at which dt = 1e-4 "
            "holds the engine.")
    return {"id": "compass-gait", "title": "Validation: the passive compass gait (published)",
            "note": note, "header": header, "rows": rows}


if __name__ == "__main__":  # store the cycles of a finished `bipedbench validate compass --out DIR`
    for written in store_cycle_gaits(json.loads((Path(sys.argv[1]) / "compass.json").read_text())["rows"]):
        print(f"wrote {written}")
