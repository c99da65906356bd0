"""The published rigid compass: its hybrid model, its period-one limit cycle, its first doubling.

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

Conventions are bipedbench's (:mod:`bipedbench.core.state`): angles from the downward vertical,
positive with the foot ahead of the hip; the ground slope α is positive uphill towards +x, so
the published 3° downhill walk is α = −3° (walking towards +x). On the ground line a heel
strike happens when both feet are on it: φ_stance + φ_swing = 2α with the swing foot ahead;
the half inter-leg angle at impact is θ = (φ_front − φ_rear)/2.

:class:`RigidCompass` is the model, for the paper's point masses or for exactly the spec's
mass distribution (thigh/shank halves with their own inertia, the 1 g point feet); its
periodic gaits come from Newton shooting on the post-impact Poincaré section
(:meth:`RigidCompass.limit_cycle`, a :class:`RigidCycle`), and :func:`period_doubling_slope`
continues the period-one gait in slope to its first flip.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from bipedbench.core.spec import BipedSpec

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


@dataclass(frozen=True)
class RigidCycle:
    """A limit cycle of the rigid compass (the post-impact section state x) of period one or
    more steps; the one-step fields are the first step's."""

    x: np.ndarray  #: (3,) post-impact (φ_stance, φ̇_stance, φ̇_swing); φ_swing = 2α − φ_stance
    period: float  #: s, step period
    theta: float  #: rad, half inter-leg angle at impact
    pre: np.ndarray  #: (4,) just before impact: φ_rear, φ_front, φ̇_rear, φ̇_front
    post: np.ndarray  #: (4,) just after impact, same legs: φ_rear, φ_front, φ̇_rear, φ̇_front
    multipliers: np.ndarray  #: complex (3,), eigenvalues of the cycle's return map's Jacobian
    residual: float  #: max |P(x) − x| of the return map (P composed over the cycle's steps)
    step_length: float  #: m, along the ground
    speed: float  #: m/s, along the ground
    iterations: int = 0
    thetas: tuple[float, ...] = ()  #: rad, θ at each impact of the cycle, in order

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
            "thetas_rad": [float(v) for v in self.thetas],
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

    def swing_back(self, y: np.ndarray, t: float) -> np.ndarray:
        """The swing-phase state (φs, φw, φ̇s, φ̇w) ``t`` s before ``y``: the flow run backward."""
        sol = solve_ivp(self.rhs, (t, 0.0), np.asarray(y, float), method="DOP853", rtol=1e-12,
                        atol=1e-12)
        return sol.y[:, -1]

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

    def walk(self, x: np.ndarray, n: int) -> list[tuple] | None:
        """``n`` steps from the post-impact state x: each step's :meth:`step` tuple, or None
        when the walker does not reach one of the heel strikes."""
        outs = []
        for _ in range(n):
            out = self.step(x)
            if out is None:
                return None
            outs.append(out)
            x = out[0]
        return outs

    def limit_cycle(self, x0: np.ndarray | None = None, tol: float = 1e-11,
                    max_iter: int = 30, h: float = 1e-7, steps: int = 1) -> RigidCycle:
        """Newton shooting for P^steps(x) = x (central-difference Jacobian), from x0 or a seed
        found by iterating the (stable) map from a generic post-impact state."""
        x = np.array([0.2, -1.2, -0.3] if x0 is None else x0, float)
        if x0 is None:
            for _ in range(60):  # the published gait is stable: iterate to the basin
                out = self.step(x)
                if out is None:
                    raise RuntimeError("the rigid compass fell while seeding its limit cycle")
                x = out[0]
        it = 0
        for it in range(1, max_iter + 1):  # noqa: B007 - reported after the loop
            outs = self.walk(x, steps)
            if outs is None:
                raise RuntimeError(f"the rigid compass fell during Newton at x={x}")
            r = outs[-1][0] - x
            if np.max(np.abs(r)) < tol:
                break
            DP = self.jacobian(x, h, steps)
            x = x - np.linalg.solve(DP - np.eye(3), r)
        outs = self.walk(x, steps)
        assert outs is not None
        _, T, y_pre, _, qd_plus = outs[0]
        x_next = outs[-1][0]
        thetas = tuple(0.5 * float(o[2][1] - o[2][0]) for o in outs)
        DP = self.jacobian(x, h, steps)
        mult = np.linalg.eigvals(DP)
        mult = mult[np.argsort(-np.abs(mult))]
        L = self.L
        theta = 0.5 * (y_pre[1] - y_pre[0])
        step_len = 2 * L * math.sin(theta)
        pre = np.array([y_pre[0], y_pre[1], y_pre[2], y_pre[3]])
        post = np.array([y_pre[0], y_pre[1], qd_plus[2], qd_plus[3]])
        return RigidCycle(x=x, period=T, theta=theta, pre=pre, post=post, multipliers=mult,
                          residual=float(np.max(np.abs(x_next - x))), step_length=step_len,
                          speed=step_len / T, iterations=it, thetas=thetas)

    def jacobian(self, x: np.ndarray, h: float = 1e-7, steps: int = 1) -> np.ndarray:
        """∂P^steps/∂x (3, 3) at the post-impact state x by central differences of half-step h."""
        DP = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            a, b = self.walk(x + e, steps), self.walk(x - e, steps)
            if a is None or b is None:
                raise RuntimeError("the rigid compass fell inside a finite difference")
            DP[:, j] = (a[-1][0] - b[-1][0]) / (2 * h)
        return DP


def flip_margin(multipliers: Iterable[complex]) -> float:
    """1 + the most negative real Floquet multiplier (+1 when there is none): it crosses zero
    where the period-one gait doubles."""
    real = [m.real for m in multipliers if abs(m.imag) < 1e-9 and m.real < 0]
    return 1.0 + min(real) if real else 1.0


def period_doubling_slope(lo_deg: float = SLOPE_DEG, hi_deg: float = 6.0, step_deg: float = 0.25,
                          tol_deg: float = 1e-6,
                          model: Callable[[float], RigidCompass] = RigidCompass.published
                          ) -> tuple[float, RigidCycle]:
    """The downhill slope (deg) at which a rigid walker's period-one gait first doubles (a
    multiplier through −1), and its cycle there: natural continuation in slope from ``lo_deg``
    in steps of ``step_deg``, then bisection to ``tol_deg``. ``model`` makes the walker of a
    slope α (rad, bipedbench's sign); by default the published one."""
    def cycle(deg: float, x0: np.ndarray | None) -> RigidCycle:
        return model(-math.radians(deg)).limit_cycle(x0)

    a, ca = lo_deg, cycle(lo_deg, None)
    if flip_margin(ca.multipliers) <= 0:
        raise ValueError(f"the gait at {lo_deg}° has already doubled")
    while a < hi_deg:
        b = min(a + step_deg, hi_deg)
        cb = cycle(b, ca.x)
        if flip_margin(cb.multipliers) <= 0:
            break
        a, ca = b, cb
    else:
        raise ValueError(f"no period doubling between {lo_deg}° and {hi_deg}°")
    while b - a > tol_deg:
        m = 0.5 * (a + b)
        cm = cycle(m, ca.x)
        a, ca, b = (m, cm, b) if flip_margin(cm.multipliers) > 0 else (a, ca, m)
    return 0.5 * (a + b), ca

