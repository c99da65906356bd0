"""The reference solver's equations compiled (numba): the gait program, the right-hand side, the
shared-law foot forces and the outputs at the samples.

Ports of :class:`bipedbench.engines.reference_dynamics.WalkerDynamics`' ``accel``, ``rhs``,
``foot``, ``foot_force`` and ``outputs`` on a program with exported parameters ``p``
(:meth:`bipedbench.scenarios.gait.JointProgram.kernel_params`) and the body and contact
parameters ``ph`` (:func:`physics`), keeping the readable solver's order of operations.

Units: state y = (x, z m, φ0, φ1 rad, ẋ, ż m/s, φ̇0, φ̇1 rad/s), time s, slides m, forces N in
the world frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: indices of the body and contact parameters in ``ph`` (see :func:`physics`); PNX, PNZ the
#: ground's nominal normal, PTERRAIN the start of its pieces (:meth:`Terrain.flat_table`)
(PM, PG, PMT, PDT0, PIT, PMS, PDS0, PIS, PMF, PS0, PK, PC, PKD, PMU, PVEPS, PNX, PNZ,
 PTERRAIN) = range(18)


def physics(engine) -> np.ndarray:
    """The body, contact and ground parameters of a WalkerDynamics, in the order of the P*
    indices."""
    e = engine
    return np.array([e.M, e.g, *e.body, e.k, e.c, e.kd, e.mu, e.v_eps, e.nx, e.nz,
                     *e.terrain_table], dtype=float)


@njit(cache=True)
def finite(y):
    for v in y:
        if not math.isfinite(v):
            return False
    return True


# --- the gait program -------------------------------------------------------------------------
@njit(cache=True)
def _input(p, k, n):
    """Step k's input (Δa_c, Δa_s) m from the program's table, zero outside it."""
    j = k - int(p[8])
    if 0 <= j < n:
        return p[9 + 2 * j], p[10 + 2 * j]
    return 0.0, 0.0


@njit(cache=True)
def _add_inputs(p, t, n, sl):
    """Add the step inputs' ankle changes (SteppedProgram) to the slides ``sl``."""
    w, T = p[0], p[6]
    k = int(math.floor(t / T + 1e-9))
    tau = min(max(t / T - k, 0.0), 1.0)
    un0, un1 = _input(p, k, n)
    up0, up1 = _input(p, k - 1, n)
    t2 = tau * tau
    b = t2 * tau * (10 - 15 * tau + 6 * t2)
    b1 = 30 * t2 * (1 - 2 * tau + t2)
    b2 = 60 * tau * (1 - 3 * tau + 2 * t2)
    j0, j1 = un0 - up0, un1 - up1
    dc, ds = up0 + j0 * b, up1 + j1 * b
    q1, q2 = b1 / T, b2 / T**2
    dc1, ds1, dc2, ds2 = j0 * q1, j1 * q1, j0 * q2, j1 * q2
    for i in range(2):
        ph = w * t + i * math.pi
        c, s = math.cos(ph), math.sin(ph)
        sl[0, 2 + i] += dc * c - ds * s
        sl[1, 2 + i] += dc1 * c - ds1 * s - w * (dc * s + ds * c)
        sl[2, 2 + i] += dc2 * c - ds2 * s - 2 * w * (dc1 * s + ds1 * c) - w * w * (dc * c - ds * s)


@njit(cache=True)
def slides(p, t, sl):
    """Knee and ankle slides (m, m/s, m/s²) of the program ``p`` at t (s) into ``sl`` (3, 4)."""
    w, psi, amp, kw, kpsi, ka = p[0], p[1], p[2], p[3], p[4], p[5]
    for i in range(2):
        ph = w * t + psi + i * math.pi
        c, s = math.cos(ph), math.sin(ph)
        sl[0, 2 + i] = amp * c
        sl[1, 2 + i] = -amp * w * s
        sl[2, 2 + i] = -amp * w * w * c
        kph = kw * t + kpsi + i * math.pi
        kc, ks = math.cos(kph), math.sin(kph)
        sl[0, i] = ka * ks
        sl[1, i] = ka * kw * kc
        sl[2, i] = -ka * kw * kw * ks
    n = int(p[7])
    if n > 0:
        _add_inputs(p, t, n, sl)


# --- dynamics -------------------------------------------------------------------------------
@njit(cache=True)
def _foot_motion(y, i, d, dd):
    """Foot i's position (p_x, p_z) m and velocity (v_x, v_z) m/s at distance d (m, rate dd m/s)
    from the hip."""
    phi, phid = y[2 + i], y[6 + i]
    s, c = math.sin(phi), math.cos(phi)
    return y[0] + d * s, y[1] - d * c, y[4] + dd * s + d * c * phid, y[5] - dd * c + d * s * phid


@njit(cache=True)
def _piece(ph, px):
    """(x0, z0 m, nx, nz) of the ground piece under world x ``px``."""
    j = PTERRAIN + 1
    for k in range(int(ph[PTERRAIN]) - 1, 0, -1):
        if px >= ph[PTERRAIN + 1 + 5 * k]:
            j = PTERRAIN + 1 + 5 * k
            break
    return ph[j + 1], ph[j + 2], ph[j + 3], ph[j + 4]


@njit(cache=True)
def _contact(ph, y, i, d, dd):
    """Shared-law force (F_x, F_z) N on foot i at distance d (m, rate dd m/s) from the hip."""
    px, pz, vx, vz = _foot_motion(y, i, d, dd)
    x0, z0, nx, nz = _piece(ph, px)
    vn = vx * nx + vz * nz
    fn = -((px - x0) * nx + (pz - z0) * nz) * (ph[PK] - ph[PKD] * vn) - ph[PC] * vn
    vt = vx * nz - vz * nx
    ft = -ph[PMU] * fn * math.tanh(vt / ph[PVEPS])
    return fn * nx + ft * nz, fn * nz - ft * nx


@njit(cache=True)
def accel(t, y, p, ph, on, fixed_hip, sl, legs):
    """(ẍ, z̈ m/s², φ̈0, φ̈1 rad/s²) with feet ``on`` in contact; per leg into ``legs`` (2, 11):
    F_x, F_z, d_shank, d_foot, d̈_foot, k̈nee, sin φ, cos φ, S1, S2, b."""
    slides(p, t, sl)
    M, g = ph[PM], ph[PG]
    mt, dt0, It, ms, ds0, Is, mf, s0 = (ph[PMT], ph[PDT0], ph[PIT], ph[PMS], ph[PDS0], ph[PIS],
                                        ph[PMF], ph[PS0])
    rhs_x, rhs_z = 0.0, -M * g
    for i in range(2):
        k, kd, kdd = sl[0, i], sl[1, i], sl[2, i]
        a, ad, add = sl[0, 2 + i], sl[1, 2 + i], sl[2, 2 + i]
        ds, df = ds0 + k, s0 + k + a
        dfd, dfdd = kd + ad, kdd + add
        S1 = mt * dt0 + ms * ds + mf * df
        S2 = (mt * dt0**2 + It + ms * ds * ds + Is + mf * df * df)
        P1 = ms * kd + mf * dfd
        P2 = ms * kdd + mf * dfdd
        Q = ms * ds * kd + mf * df * dfd
        phid = y[6 + i]
        s, c = math.sin(y[2 + i]), math.cos(y[2 + i])
        fx, fz = _contact(ph, y, i, df, dfd) if on[i] else (0.0, 0.0)
        b = -2 * Q * phid - S1 * g * s + df * (c * fx + s * fz)
        cu = P2 - S1 * phid * phid
        cw = 2 * P1 * phid
        rhs_x += fx - cu * s - cw * c
        rhs_z += fz - cu * -c - cw * s
        leg = legs[i]
        leg[0], leg[1], leg[2], leg[3], leg[4], leg[5] = fx, fz, ds, df, dfdd, kdd
        leg[6], leg[7], leg[8], leg[9], leg[10] = s, c, S1, S2, b
    if fixed_hip:
        xdd = zdd = 0.0
    else:
        a11 = a22 = M
        a12 = 0.0
        for i in range(2):
            s, c, S1, S2, b = legs[i, 6], legs[i, 7], legs[i, 8], legs[i, 9], legs[i, 10]
            r = S1 * S1 / S2
            a11 -= r * c * c
            a22 -= r * s * s
            a12 -= r * c * s
            rhs_x -= S1 * b / S2 * c
            rhs_z -= S1 * b / S2 * s
        det = a11 * a22 - a12 * a12
        xdd = (a22 * rhs_x - a12 * rhs_z) / det
        zdd = (a11 * rhs_z - a12 * rhs_x) / det
    pdd0 = (legs[0, 10] - legs[0, 8] * (legs[0, 7] * xdd + legs[0, 6] * zdd)) / legs[0, 9]
    pdd1 = (legs[1, 10] - legs[1, 8] * (legs[1, 7] * xdd + legs[1, 6] * zdd)) / legs[1, 9]
    return xdd, zdd, pdd0, pdd1


@njit(cache=True)
def rhs(t, y, p, ph, on, fixed_hip, sl, legs, out):
    """ẏ (8,) into ``out``."""
    xdd, zdd, pdd0, pdd1 = accel(t, y, p, ph, on, fixed_hip, sl, legs)
    out[0], out[1], out[2], out[3] = y[4], y[5], y[6], y[7]
    out[4], out[5], out[6], out[7] = xdd, zdd, pdd0, pdd1


@njit(cache=True)
def foot(p, ph, i, t, y, sl):
    """Foot i's penetration δ (m), the normal law's argument (N) and its position along the
    ground (m)."""
    slides(p, t, sl)
    px, pz, vx, vz = _foot_motion(y, i, ph[PS0] + sl[0, i] + sl[0, 2 + i], sl[1, i] + sl[1, 2 + i])
    x0, z0, nx, nz = _piece(ph, px)
    delta = -((px - x0) * nx + (pz - z0) * nz)
    vn = vx * nx + vz * nz
    fn = delta * (ph[PK] - ph[PKD] * vn) - ph[PC] * vn
    return delta, fn, px * ph[PNZ] - pz * ph[PNX]


@njit(cache=True)
def foot_force(p, ph, i, t, y, sl):
    """The shared-law force (F_x, F_z) N on foot i, in contact."""
    slides(p, t, sl)
    return _contact(ph, y, i, ph[PS0] + sl[0, i] + sl[0, 2 + i], sl[1, i] + sl[1, 2 + i])


@njit(cache=True)
def outputs(ts, ys, on_at, p, ph, fixed_hip):
    """WalkerDynamics.outputs: q, qd (n, 8), grf (n, 2, 2) N and joint forces (n, 4) N."""
    n = len(ts)
    q, qd = np.empty((n, 8)), np.empty((n, 8))
    grf, jf = np.zeros((n, 2, 2)), np.zeros((n, 4))
    sl, legs = np.empty((3, 4)), np.empty((2, 11))
    g, ms, mf = ph[PG], ph[PMS], ph[PMF]
    for r in range(n):
        y = ys[r]
        slides(p, ts[r], sl)
        for j in range(4):
            q[r, j], qd[r, j] = y[j], y[4 + j]
            q[r, 4 + j], qd[r, 4 + j] = sl[0, j], sl[1, j]
        if not finite(y):
            for i in range(2):
                grf[r, i, 0] = grf[r, i, 1] = jf[r, i] = jf[r, 2 + i] = np.nan
            continue
        xdd, zdd, _, _ = accel(ts[r], y, p, ph, on_at[r], fixed_hip, sl, legs)
        for i in range(2):
            fx, fz, ds, df, dfdd, kdd = (legs[i, 0], legs[i, 1], legs[i, 2], legs[i, 3],
                                          legs[i, 4], legs[i, 5])
            ux, uz = legs[i, 6], -legs[i, 7]
            phid = y[6 + i]
            grf[r, i, 0], grf[r, i, 1] = fx, fz
            hu = xdd * ux + zdd * uz
            gu = g * uz
            fu = fx * ux + fz * uz
            foot_u = hu + dfdd - df * phid * phid
            shank_u = hu + kdd - ds * phid * phid
            jf[r, 2 + i] = mf * (foot_u + gu) - fu
            jf[r, i] = ms * (shank_u + gu) + mf * (foot_u + gu) - fu
    return q, qd, grf, jf
