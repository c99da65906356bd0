"""The walker's equations of motion under the shared contact law, on fixed contact branches: the
readable definition the reference solver integrates (:mod:`bipedbench.engines.reference`).

Generalized coordinates h = (x, z) (hip, m) and φ0, φ1 (rad); the knee and ankle slides are
prescribed functions of time (rheonomic). Each leg is a set of bodies j (thigh, shank, foot)
at distance d_j(t) from the hip along u(φ) = (sin φ, −cos φ), with w = du/dφ = (cos φ, sin φ).
Newton–Euler on the whole walker and moments about the hip for each leg give

    M ḧ + Σ_i [S1_i φ̈_i w_i + (P2_i − S1_i φ̇_i²) u_i + 2 P1_i φ̇_i w_i] = M g + Σ_i F_i
    S1_i w_i·ḧ + S2_i φ̈_i = −2 Q_i φ̇_i − S1_i g sin φ_i + d_foot,i w_i·F_i

with S1 = Σ m d, S2 = Σ (m d² + I), P1 = Σ m ḋ, P2 = Σ m d̈, Q = Σ m d ḋ and F_i the shared
contact force on foot i (:mod:`bipedbench.core.contact`), applied on the branch where foot i is in
contact and zero on the others (no clamp inside a branch).

Units: lengths m, angles rad, time s, forces N in the world frame; the integrated state is
y = (x, z, φ0, φ1, ẋ, ż, φ̇0, φ̇1).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from bipedbench.core.contact import ARMED, IN_CONTACT, normal_terms
from bipedbench.core.state import NQ
from bipedbench.engines.base import SimSetup

#: s -> (knee0, knee1, ankle0, ankle1) positions, velocities, accelerations
Slides = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def foot_motion(y, i: int, d: float, dd: float) -> tuple[float, float, float, float]:
    """Foot i's position (p_x, p_z) m and velocity (v_x, v_z) m/s in the state y, the foot at
    distance d (m, rate dd m/s) from the hip along the leg."""
    phi, phid = y[2 + i], y[6 + i]
    s, c = math.sin(phi), math.cos(phi)
    return y[0] + d * s, y[1] - d * c, y[4] + dd * s + d * c * phid, y[5] - dd * c + d * s * phid


def segment_terms(spec) -> tuple[float, ...]:
    """(m_t kg, d_t m, I_t kg m², m_s, d_s0, I_s, m_f, s0) of one leg's thigh, shank and foot
    (mass, distance from the hip with the slides at zero, inertia about its centre): the
    constants of :func:`leg_terms`."""
    (_, mt, dt0, It), (_, ms, ds0, Is), (_, mf, s0, _) = spec.segments()
    return mt, dt0, It, ms, ds0, Is, mf, s0


def leg_terms(body: tuple[float, ...], k, kd, kdd, a, ad, add):
    """One leg's distances and mass sums from its knee slide (k, k̇, k̈) and ankle slide
    (a, ȧ, ä) (m, m/s, m/s²): (d_s, d_f, ḋ_f, d̈_f, S1, S2, P1, P2, Q) of the module notes.
    Arithmetic only, so scalars and numpy arrays (many walkers at once) alike."""
    mt, dt0, It, ms, ds0, Is, mf, s0 = body
    ds, df = ds0 + k, s0 + k + a
    dfd, dfdd = kd + ad, kdd + add
    S1 = mt * dt0 + ms * ds + mf * df
    S2 = mt * dt0**2 + It + ms * ds * ds + Is + mf * df * df
    P1 = ms * kd + mf * dfd
    P2 = ms * kdd + mf * dfdd
    Q = ms * ds * kd + mf * df * dfd
    return ds, df, dfd, dfdd, S1, S2, P1, P2, Q


def leg_loads(S1, P1, P2, Q, df, phid, s, c, fx, fz, g):
    """The leg equation's right side b (S1 w·ḧ + S2 φ̈ = b, N m) and the leg's inertial
    loads on the hip along u and w (cu, cw, N), for sin φ = s, cos φ = c and the foot force
    (fx, fz) N. Scalars or arrays."""
    b = -2 * Q * phid - S1 * g * s + df * (c * fx + s * fz)
    return b, P2 - S1 * phid * phid, 2 * P1 * phid


def accelerations(M: float, g: float, legs, fixed_hip: bool = False):
    """(ẍ, z̈ m/s², [φ̈0, φ̈1] rad/s²) from both legs' (S1, S2, b, w_x, w_z, u_x, u_z, F_x, F_z,
    …, cu, cw): the translation equation with the legs' equations eliminated (its Schur
    complement, (M I − Σ S1²/S2 w wᵀ) ḧ = M g + Σ (F − cu u − cw w) − Σ S1 b/S2 w), then each
    leg's φ̈. Scalars or arrays."""
    rhs_x, rhs_z = 0.0, -M * g
    for _, _, _, wx, wz, ux, uz, fx, fz, *_, cu, cw in legs:
        rhs_x += fx - cu * ux - cw * wx
        rhs_z += fz - cu * uz - cw * wz
    if fixed_hip:
        xdd = zdd = 0.0
    else:
        a11 = a22 = M
        a12 = 0.0
        for S1, S2, b, wx, wz, *_ in legs:
            r = S1 * S1 / S2
            a11 -= r * wx * wx
            a22 -= r * wz * wz
            a12 -= r * wx * wz
            rhs_x -= S1 * b / S2 * wx
            rhs_z -= S1 * b / S2 * wz
        det = a11 * a22 - a12 * a12
        xdd = (a22 * rhs_x - a12 * rhs_z) / det
        zdd = (a11 * rhs_z - a12 * rhs_x) / det
    phidd = [(b - S1 * (wx * xdd + wz * zdd)) / S2 for S1, S2, b, wx, wz, *_ in legs]
    return xdd, zdd, phidd


class WalkerDynamics:
    """The body and contact parameters of one :class:`SimSetup`'s walker and its equations."""

    def __init__(self, setup: SimSetup) -> None:
        spec = setup.spec
        self.fixed_hip = setup.fixed_hip
        self.M = spec.total_mass
        self.g = spec.gravity
        self.body = segment_terms(spec)
        self.ms, self.mf, self.s0 = self.body[3], self.body[6], self.body[7]
        p = setup.contact
        self.k, self.c, self.kd = normal_terms(p)
        self.mu, self.v_eps = p.mu, p.v_eps
        self.nx, self.nz = setup.ground.normal
        self.terrain_table = setup.ground.flat_table()
        self.piece = setup.ground.frame_lookup()  #: px m -> the piece under it, (x0, z0, nx, nz)

    def contact(self, i: int, y, d, dd, on: bool) -> tuple[float, float]:
        """Shared-law force on foot i on the branch ``on`` (no clamp inside a branch)."""
        if not on:
            return 0.0, 0.0
        px, pz, vx, vz = foot_motion(y, i, d, dd)
        x0, z0, nx, nz = self.piece(px)
        vn = vx * nx + vz * nz
        fn = -((px - x0) * nx + (pz - z0) * nz) * (self.k - self.kd * vn) - self.c * vn
        vt = vx * nz - vz * nx
        ft = -self.mu * fn * math.tanh(vt / self.v_eps)
        return fn * nx + ft * nz, fn * nz - ft * nx

    def accel(self, t: float, y, slides: Slides, modes):
        """Accelerations (ẍ, z̈, φ̈0, φ̈1), contact forces and per-leg slide data."""
        sp4, sv4, sa4 = slides(t)
        legs = []
        for i in (0, 1):
            k, kd, kdd = sp4[i], sv4[i], sa4[i]
            ds, df, dfd, dfdd, S1, S2, P1, P2, Q = leg_terms(
                self.body, k, kd, kdd, sp4[2 + i], sv4[2 + i], sa4[2 + i])
            phi, phid = y[2 + i], y[6 + i]
            s, c = math.sin(phi), math.cos(phi)
            fx, fz = self.contact(i, y, df, dfd, modes[i] == IN_CONTACT)
            b, cu, cw = leg_loads(S1, P1, P2, Q, df, phid, s, c, fx, fz, self.g)
            # u = (s, −c), w = (c, s)
            legs.append((S1, S2, b, c, s, s, -c, fx, fz, ds, df, dfdd, kdd, phid, cu, cw))
        xdd, zdd, phidd = accelerations(self.M, self.g, legs, self.fixed_hip)
        return xdd, zdd, phidd, legs

    def rhs(self, slides: Slides, modes):
        """ẏ(t, y) on the branch ``modes`` (per foot), for ``solve_ivp``."""
        def f(t, y):
            xdd, zdd, phidd, _ = self.accel(t, y, slides, modes)
            return [y[4], y[5], y[6], y[7], xdd, zdd, phidd[0], phidd[1]]
        return f

    def foot(self, i: int, t: float, y, slides: Slides) -> tuple[float, float, float]:
        """Foot i's penetration δ (m), the normal law's argument (N: k·δ − c·v_n, or k·δ·(1 + d·δ̇))
        and its position along the ground (m)."""
        sp4, sv4, _ = slides(t)
        px, pz, vx, vz = foot_motion(y, i, self.s0 + sp4[i] + sp4[2 + i], sv4[i] + sv4[2 + i])
        x0, z0, nx, nz = self.piece(px)
        delta = -((px - x0) * nx + (pz - z0) * nz)
        vn = vx * nx + vz * nz
        fn = delta * (self.k - self.kd * vn) - self.c * vn
        return delta, fn, px * self.nz - pz * self.nx

    def foot_force(self, i: int, t: float, y, slides: Slides) -> tuple[float, float]:
        """The shared-law force (F_x, F_z) N on foot i, in contact."""
        sp4, sv4, _ = slides(t)
        fx, fz = self.contact(i, y, self.s0 + sp4[i] + sp4[2 + i], sv4[i] + sv4[2 + i], True)
        return float(fx), float(fz)

    def outputs(self, slides, t_samples, ys, modes_at):
        """q, qd (n, NQ), grf (n, 2, 2) N and joint forces (n, 4) N at the samples ``ys`` (n, 8)
        on the branches ``modes_at`` (n, 2: foot in contact)."""
        n = len(t_samples)
        q = np.empty((n, NQ))
        qd = np.empty((n, NQ))
        grf = np.zeros((n, 2, 2))
        jf = np.zeros((n, 4))
        g = self.g
        for r in range(n):
            y = ys[r]
            t = float(t_samples[r])
            sp4, sv4, sa4 = slides(t)
            q[r, :4], qd[r, :4] = y[:4], y[4:]
            q[r, 4:], qd[r, 4:] = sp4, sv4
            if not np.all(np.isfinite(y)):
                grf[r] = np.nan
                jf[r] = np.nan
                continue
            xdd, zdd, phidd, legs = self.accel(t, y, slides,
                                                [IN_CONTACT if m else ARMED for m in modes_at[r]])
            for i in (0, 1):
                S1, S2, b, wx, wz, ux, uz, fx, fz, ds, df, dfdd, kdd, phid, *_ = legs[i]
                grf[r, i] = fx, fz
                hu = xdd * ux + zdd * uz  # ḧ·u
                gu = g * uz  # −g_vec·u = −(0, −g)·u = g·u_z
                fu = fx * ux + fz * uz
                foot_u = hu + dfdd - df * phid * phid
                shank_u = hu + kdd - ds * phid * phid
                jf[r, 2 + i] = self.mf * (foot_u + gu) - fu
                jf[r, i] = self.ms * (shank_u + gu) + self.mf * (foot_u + gu) - fu
        return q, qd, grf, jf
