"""The reference solver compiled: the same equations, integrator and event location, in numba.

A line-for-line port of :class:`bipedbench.engines.reference.ReferenceEngine` on a program with
exported parameters (:meth:`bipedbench.scenarios.gait.JointProgram.kernel_params`), and of the
parts of scipy's ``solve_ivp(method="DOP853", dense_output=True, events=...)`` it uses: the
initial step selection, the adaptive step with its error norm, the dense output, the event
test on each step and the event location by Brent's method (xtol = rtol = 4·EPS) on the step's
dense output. Every floating-point expression keeps the readable solver's order of operations,
and the small matrix products keep OpenBLAS's summation order (its Haswell kernels: columns in
blocks of four, two fused partial sums), so both solvers agree bit for bit where numpy's BLAS
sums in that order, and to rounding elsewhere. The dense output (three more stages) is built
only for the steps that need it (a sample, an event, the touchdown peak search), which changes
no value.

Units as in the readable solver: state y = (x, z m, φ0, φ1 rad, ẋ, ż m/s, φ̇0, φ̇1 rad/s),
time s, forces N in the world frame.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from scipy.integrate._ivp import dop853_coefficients as coef

from bipedbench.contact import ARMED, DISARMED, IN_CONTACT
from bipedbench.engines.reference import PEAK_POINTS, PEAK_WINDOW_S

# --- DOP853 (scipy's coefficients and constants) --------------------------------------------
N_STAGES = coef.N_STAGES
A = coef.A
B = coef.B
C = coef.C
E3 = coef.E3
E5 = coef.E5
D = coef.D
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1 / (7 + 1)  #: −1/(error estimator order + 1)
EPS = float(np.finfo(float).eps)
BRENT_TOL = 4 * EPS
BRENT_MAXITER = 100
SQRT_N = 8**0.5  #: √(state size), of scipy's RMS norm

#: status of :func:`integrate`
OK, STEP_TOO_SMALL, EVENT_SIGN, EVENT_NO_CONVERGENCE = 0, 1, 2, 3
#: kinds of the switch records: a touchdown, a lift-off, the normal and the vertical force peaks
ON, OFF, PEAK_N, PEAK_Z = 0.0, 1.0, 2.0, 3.0

#: indices of the body and contact parameters in ``ph`` (see :func:`physics`)
(PM, PG, PMT, PDT0, PIT, PMS, PDS0, PIS, PMF, PS0, PK, PC, PKD, PMU, PVEPS, PNX, PNZ) = range(17)


def physics(engine) -> np.ndarray:
    """The body and contact parameters of a ReferenceEngine, in the order of the P* indices."""
    e = engine
    return np.array([e.M, e.g, e.mt, e.dt0, e.It, e.ms, e.ds0, e.Is, e.mf, e.s0, e.k, e.c, e.kd,
                     e.mu, e.v_eps, e.nx, e.nz], dtype=float)


@intrinsic
def _fma(typingctx, a, b, c):
    """a·b + c rounded once (llvm.fma)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f64], ir.FunctionType(f64, [f64] * 3))
        return builder.call(fn, args)

    return sig, codegen


# --- small linear algebra in numpy's (OpenBLAS's) summation order ---------------------------
@njit(cache=True)
def _gemv(K, a, out):
    """out = K[:len(a)].T @ a as OpenBLAS dgemv_n sums it (blocks of 4, 2, 1 columns)."""
    s = len(a)
    for j in range(K.shape[1]):
        acc = 0.0
        c = 0
        while c + 4 <= s:
            t4 = K[c, j] * a[c]
            t5 = K[c + 1, j] * a[c + 1]
            t4 = _fma(K[c + 2, j], a[c + 2], t4)
            t5 = _fma(K[c + 3, j], a[c + 3], t5)
            acc = acc + (t4 + t5)
            c += 4
        if s - c >= 2:
            acc = acc + (K[c, j] * a[c] + K[c + 1, j] * a[c + 1])
            c += 2
        if s - c >= 1:
            acc = acc + K[c, j] * a[c]
        out[j] = acc


@njit(cache=True)
def _norm2(x, scale):
    """‖x/scale‖² summed in order (numpy's ddot of a short vector)."""
    s = 0.0
    for j in range(len(x)):
        v = x[j] / scale[j]
        s += v * v
    return s


@njit(cache=True)
def _copy(src, dst):
    for j in range(len(src)):
        dst[j] = src[j]


@njit(cache=True)
def _finite(y):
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
def _contact(ph, y, i, d, dd):
    """Shared-law force (F_x, F_z) N on foot i at distance d (m, rate dd m/s) from the hip."""
    phi, phid = y[2 + i], y[6 + i]
    sp, cp = math.sin(phi), math.cos(phi)
    px, pz = y[0] + d * sp, y[1] - d * cp
    vx = y[4] + dd * sp + d * cp * phid
    vz = y[5] - dd * cp + d * sp * phid
    nx, nz = ph[PNX], ph[PNZ]
    vn = vx * nx + vz * nz
    fn = -(px * nx + pz * nz) * (ph[PK] - ph[PKD] * vn) - ph[PC] * vn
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
def _rhs(t, y, p, ph, on, fixed_hip, sl, legs, out):
    """ẏ (8,) into ``out``."""
    xdd, zdd, pdd0, pdd1 = accel(t, y, p, ph, on, fixed_hip, sl, legs)
    out[0], out[1], out[2], out[3] = y[4], y[5], y[6], y[7]
    out[4], out[5], out[6], out[7] = xdd, zdd, pdd0, pdd1


@njit(cache=True)
def foot(p, ph, i, t, y, sl):
    """Foot i's penetration δ (m), the normal law's argument (N) and its position along the
    ground (m)."""
    slides(p, t, sl)
    d = ph[PS0] + sl[0, i] + sl[0, 2 + i]
    dd = sl[1, i] + sl[1, 2 + i]
    phi, phid = y[2 + i], y[6 + i]
    s, c = math.sin(phi), math.cos(phi)
    px, pz = y[0] + d * s, y[1] - d * c
    vx = y[4] + dd * s + d * c * phid
    vz = y[5] - dd * c + d * s * phid
    nx, nz = ph[PNX], ph[PNZ]
    delta = -(px * nx + pz * nz)
    vn = vx * nx + vz * nz
    fn = delta * (ph[PK] - ph[PKD] * vn) - ph[PC] * vn
    return delta, fn, px * nz - pz * nx


@njit(cache=True)
def _guard(p, ph, i, mode, t, y, sl):
    """Foot i's event function in state ``mode`` (see ReferenceEngine._guards)."""
    if mode == DISARMED:
        return foot(p, ph, i, t, y, sl)[2] - foot(p, ph, 1 - i, t, y, sl)[2]
    delta, fn, _ = foot(p, ph, i, t, y, sl)
    return fn if fn < delta else delta


@njit(cache=True)
def _direction(mode):
    return -1.0 if mode == IN_CONTACT else 1.0


@njit(cache=True)
def foot_force(p, ph, i, t, y, sl):
    """The shared-law force (F_x, F_z) N on foot i, in contact."""
    slides(p, t, sl)
    return _contact(ph, y, i, ph[PS0] + sl[0, i] + sl[0, 2 + i], sl[1, i] + sl[1, 2 + i])


# --- DOP853 ---------------------------------------------------------------------------------
@njit(cache=True)
def _initial_step(t0, y0, f0, t_bound, max_step, rtol, atol, p, ph, on, fixed_hip, sl, legs,
                  f1, tmp):
    """scipy's select_initial_step (direction +1, error estimator order 7); tmp, f1 scratch."""
    interval_length = abs(t_bound - t0)
    if interval_length == 0.0:
        return 0.0
    scale = np.empty(8)
    for j in range(8):
        scale[j] = atol + abs(y0[j]) * rtol
    d0 = math.sqrt(_norm2(y0, scale)) / SQRT_N
    d1 = math.sqrt(_norm2(f0, scale)) / SQRT_N
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    if interval_length < h0:
        h0 = interval_length
    for j in range(8):
        tmp[j] = y0[j] + h0 * 1.0 * f0[j]
    _rhs(t0 + h0 * 1.0, tmp, p, ph, on, fixed_hip, sl, legs, f1)
    for j in range(8):
        tmp[j] = f1[j] - f0[j]
    d2 = math.sqrt(_norm2(tmp, scale)) / SQRT_N / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = h0 * 1e-3 if h0 * 1e-3 > 1e-6 else 1e-6
    else:
        h1 = (0.01 / (d2 if d2 > d1 else d1)) ** (1 / (7 + 1))
    h = 100 * h0
    for v in (h1, interval_length, max_step):
        if v < h:
            h = v
    return h


@njit(cache=True)
def _rk_step(t, y, h, K, y_new, p, ph, on, fixed_hip, sl, legs, dot, tmp):
    """One DOP853 step from (t, y) with K[0] = f(t, y); y_new and K[1:13] (K[12] = f(t+h))."""
    for s in range(1, N_STAGES):
        _gemv(K, A[s, :s], dot)
        for j in range(8):
            tmp[j] = y[j] + dot[j] * h
        _rhs(t + C[s] * h, tmp, p, ph, on, fixed_hip, sl, legs, K[s])
    _gemv(K, B, dot)
    for j in range(8):
        y_new[j] = y[j] + h * dot[j]
    _rhs(t + h, y_new, p, ph, on, fixed_hip, sl, legs, K[N_STAGES])


@njit(cache=True)
def _error_norm(K, h, y, y_new, rtol, atol, dot, scale):
    """DOP853's error norm of the step (scipy's _estimate_error_norm)."""
    for j in range(8):
        a, b = abs(y[j]), abs(y_new[j])
        scale[j] = atol + (a if a >= b else b) * rtol
    _gemv(K, E5, dot)
    n5 = math.sqrt(_norm2(dot, scale))
    _gemv(K, E3, dot)
    n3 = math.sqrt(_norm2(dot, scale))
    e5, e3 = n5 * n5, n3 * n3
    if e5 == 0 and e3 == 0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * 8)


@njit(cache=True)
def _step(t, y, h_abs, t_bound, max_step, rtol, atol, K, y_new, p, ph, on, fixed_hip, sl,
          legs, dot, tmp):
    """scipy's RungeKutta._step_impl: (ok, t_new, h, next h_abs); y_new, K filled."""
    min_step = 10 * abs(np.nextafter(t, np.inf) - t)
    if h_abs > max_step:
        h_abs = max_step
    elif h_abs < min_step:
        h_abs = min_step
    rejected = False
    while True:
        if h_abs < min_step:
            return False, t, 0.0, h_abs
        h = h_abs * 1.0
        t_new = t + h
        if t_new - t_bound > 0:
            t_new = t_bound
        h = t_new - t
        h_abs = abs(h)
        _rk_step(t, y, h, K, y_new, p, ph, on, fixed_hip, sl, legs, dot, tmp)
        err = _error_norm(K, h, y, y_new, rtol, atol, dot, tmp)
        if err < 1:
            if err == 0:
                factor = MAX_FACTOR
            else:
                factor = SAFETY * err**ERROR_EXPONENT
                if not factor < MAX_FACTOR:
                    factor = MAX_FACTOR
            if rejected and not factor < 1:
                factor = 1.0
            return True, t_new, h, h_abs * factor
        factor = SAFETY * err**ERROR_EXPONENT
        h_abs *= factor if factor > MIN_FACTOR else MIN_FACTOR
        rejected = True


#: a step's dense output as one row: t_old, h, the step's end (s), y_old (8), F (7 × 8)
D_TOLD, D_H, D_END, D_Y, D_F, D_LEN = 0, 1, 2, 3, 11, 67


@njit(cache=True)
def _dense(t_old, h, t_end, y_old, y_new, K, out, p, ph, on, fixed_hip, sl, legs, dot, tmp):
    """The step's dense output into the row ``out`` (D_* layout; K[13:16] computed here)."""
    for s in range(N_STAGES + 1, 16):
        _gemv(K, A[s, :s], dot)
        for j in range(8):
            tmp[j] = y_old[j] + dot[j] * h
        _rhs(t_old + C[s] * h, tmp, p, ph, on, fixed_hip, sl, legs, K[s])
    out[D_TOLD], out[D_H], out[D_END] = t_old, h, t_end
    for j in range(8):
        dy = y_new[j] - y_old[j]
        out[D_Y + j] = y_old[j]
        out[D_F + j] = dy
        out[D_F + 8 + j] = h * K[0, j] - dy
        out[D_F + 16 + j] = 2 * dy - h * (K[N_STAGES, j] + K[0, j])
    for r in range(4):
        for j in range(8):
            acc = 0.0
            for s in range(16):
                acc = _fma(D[r, s], K[s, j], acc)
            out[D_F + 8 * (3 + r) + j] = h * acc


@njit(cache=True)
def _eval(d, t, out):
    """The dense output ``d`` (a D_* row) at t into ``out``."""
    x = (t - d[D_TOLD]) / d[D_H]
    for j in range(8):
        v = 0.0
        for i in range(7):
            v += d[D_F + 8 * (6 - i) + j]
            v *= x if i % 2 == 0 else 1 - x
        out[j] = v + d[D_Y + j]


@njit(cache=True)
def _event_value(p, ph, i, mode, t, d, sl, ybuf):
    _eval(d, t, ybuf)
    return _guard(p, ph, i, mode, t, ybuf, sl)


@njit(cache=True)
def _brentq(p, ph, i, mode, xa, xb, d, sl, ybuf):
    """scipy's brentq (its C code) on foot i's event along the dense output: (status, root)."""
    xtol = rtol = BRENT_TOL
    xpre, xcur = xa, xb
    xblk = fblk = spre = scur = 0.0
    fpre = _event_value(p, ph, i, mode, xpre, d, sl, ybuf)
    fcur = _event_value(p, ph, i, mode, xcur, d, sl, ybuf)
    if fpre * fcur > 0:
        return EVENT_SIGN, 0.0
    if fpre == 0:
        return OK, xpre
    if fcur == 0:
        return OK, xcur
    for _ in range(BRENT_MAXITER):
        if fpre != 0 and fcur != 0 and (np.signbit(fpre) != np.signbit(fcur)):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return OK, xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = _event_value(p, ph, i, mode, xcur, d, sl, ybuf)
    return EVENT_NO_CONVERGENCE, xcur


# --- one stretch of the solution between restarts (one solve_ivp call) -----------------------
#: rows of the scratch vectors ``vec`` (8, 8)
V_F, V_Y, V_YNEW, V_YOLD, V_DOT, V_TMP, V_AUX = range(7)


@njit(cache=True)
def _grown(buf, n):
    """``buf`` (rows, m) with room for row n: itself, or a copy of twice the rows."""
    if n < buf.shape[0]:
        return buf
    out = np.empty((2 * buf.shape[0], buf.shape[1]))
    for r in range(buf.shape[0]):
        for j in range(buf.shape[1]):
            out[r, j] = buf[r, j]
    return out


@njit(cache=True)
def _push(recs, count, t, foot_, kind, fx, fz, k):
    """Append a switch record (t s, foot, kind, F_x N, F_z N, peak sample index) as row
    count[0] (incremented); returns the buffer, which may have grown."""
    n = count[0]
    recs = _grown(recs, n)
    recs[n, 0], recs[n, 1], recs[n, 2] = t, foot_, kind
    recs[n, 3], recs[n, 4], recs[n, 5] = fx, fz, k
    count[0] = n + 1
    return recs


@njit(cache=True)
def _argmax(v):
    """np.argmax: the first largest, or the first NaN."""
    k = 0
    for j in range(len(v)):
        if np.isnan(v[j]):
            return j
        if v[j] > v[k]:
            k = j
    return k


@njit(cache=True)
def _log_peaks(p, ph, peaks, t0, t1, steps, nsteps, recs, count, sl):
    """ReferenceEngine._log_peaks: the force peaks of each touched foot in the window after t0,
    from the dense outputs ``steps`` of the segment's first steps."""
    stop = t1 if t1 < t0 + PEAK_WINDOW_S else t0 + PEAK_WINDOW_S
    div = PEAK_POINTS - 1
    step = (stop - t0) / div
    tp = np.empty(PEAK_POINTS)
    for k in range(PEAK_POINTS):
        tp[k] = (k * step if step != 0 else k / div * (stop - t0)) + t0
    tp[div] = stop
    yp = np.empty((PEAK_POINTS, 8))
    seg = 0
    for k in range(PEAK_POINTS):
        while seg < nsteps - 1 and tp[k] > steps[seg, D_END]:
            seg += 1
        _eval(steps[seg], tp[k], yp[k])
    fxs, fzs, fns = np.empty(PEAK_POINTS), np.empty(PEAK_POINTS), np.empty(PEAK_POINTS)
    for i in range(2):
        if not peaks[i]:
            continue
        for k in range(PEAK_POINTS):
            fxs[k], fzs[k] = foot_force(p, ph, i, tp[k], yp[k], sl)
            fns[k] = fxs[k] * ph[PNX] + fzs[k] * ph[PNZ]
        kn, kz = _argmax(fns), _argmax(fzs)
        recs = _push(recs, count, tp[kn], i, PEAK_N, fxs[kn], fzs[kn], float(kn))
        recs = _push(recs, count, tp[kz], i, PEAK_Z, fxs[kz], fzs[kz], float(kz))
        peaks[i] = 0
    return recs


@njit(cache=True)
def _active(g, g_new, direction):
    """scipy's find_active_events for one event."""
    if direction > 0:
        return g <= 0 and g_new >= 0
    return g >= 0 and g_new <= 0


@njit(cache=True)
def _events(p, ph, modes, g, t_new, y_new, d, sl, ybuf):
    """The step's first terminal event: (status, foot or −1, root t s); g updated to t_new."""
    event, root = -1, 0.0
    for i in range(2):
        g_new = _guard(p, ph, i, modes[i], t_new, y_new, sl)
        if _active(g[i], g_new, _direction(modes[i])):
            status, r = _brentq(p, ph, i, modes[i], d[D_TOLD], t_new, d, sl, ybuf)
            if status != OK:
                return status, -1, 0.0
            if event < 0 or r < root:
                event, root = i, r
        g[i] = g_new
    return OK, event, root


@njit(cache=True)
def _any_active(p, ph, modes, g, t_new, y_new, sl):
    for i in range(2):
        if _active(g[i], _guard(p, ph, i, modes[i], t_new, y_new, sl), _direction(modes[i])):
            return True
    return False


@njit(cache=True)
def _segment(t0, t_end, modes, peaks, ts, idx, ys, on_at, p, ph, contact_on, fixed_hip, rtol,
             atol, max_step, K, sl, legs, vec, recs, count):
    """solve_ivp from (t0, vec[V_Y]) to t_end with each foot's event on the branch ``modes``,
    terminal; samples ts[idx:] up to the stop into ys. Returns (status, t_stop, event foot or
    −1, t_old of the last step, idx, recs); the state at the stop in vec[V_Y] and the last
    step's start in vec[V_YOLD]."""
    on = np.empty(2, np.bool_)
    for i in range(2):
        on[i] = modes[i] == IN_CONTACT
    y, y_new, y_old = vec[V_Y], vec[V_YNEW], vec[V_YOLD]
    f, dot, tmp, aux = vec[V_F], vec[V_DOT], vec[V_TMP], vec[V_AUX]
    _rhs(t0, y, p, ph, on, fixed_hip, sl, legs, f)
    h_abs = _initial_step(t0, y, f, t_end, max_step, rtol, atol, p, ph, on, fixed_hip, sl, legs,
                          aux, tmp)
    g = np.zeros(2)
    if contact_on:
        for i in range(2):
            g[i] = _guard(p, ph, i, modes[i], t0, y, sl)
    want_peaks = peaks[0] or peaks[1]
    steps = np.empty((64 if want_peaks else 1, D_LEN))  # dense outputs kept for the peaks
    nsteps = 0
    scratch = np.empty(D_LEN)  # the dense output of a step not kept
    n = len(ts)
    t = t0
    while True:
        for j in range(8):
            K[0, j] = f[j]
        ok, t_new, h, h_abs = _step(t, y, h_abs, t_end, max_step, rtol, atol, K, y_new, p, ph, on,
                                    fixed_hip, sl, legs, dot, tmp)
        if not ok:
            return STEP_TOO_SMALL, t0, -1, t, idx, recs
        _copy(y, y_old)
        t_old, t_eff, event = t, t_new, -1
        keep = want_peaks and (nsteps == 0 or t_old < t0 + PEAK_WINDOW_S)
        if (keep or (idx < n and ts[idx] <= t_new)
                or (contact_on and _any_active(p, ph, modes, g, t_new, y_new, sl))):
            if keep:
                steps = _grown(steps, nsteps)
            d = steps[nsteps] if keep else scratch
            _dense(t_old, h, t_new, y_old, y_new, K, d, p, ph, on, fixed_hip, sl, legs, dot, tmp)
            if contact_on:
                status, event, root = _events(p, ph, modes, g, t_new, y_new, d, sl, aux)
                if status != OK:
                    return status, t0, -1, t_old, idx, recs
                if event >= 0:
                    t_eff = root
                    d[D_END] = root
            while idx < n and ts[idx] <= t_eff:
                _eval(d, ts[idx], ys[idx])
                on_at[idx, 0], on_at[idx, 1] = on[0], on[1]
                idx += 1
            if event >= 0:
                _eval(d, t_eff, y)
            nsteps += keep
        elif contact_on:
            for i in range(2):
                g[i] = _guard(p, ph, i, modes[i], t_new, y_new, sl)
        if event < 0:
            _copy(y_new, y)
            for j in range(8):
                f[j] = K[N_STAGES, j]
        t = t_new
        if event >= 0 or t_new - t_end >= 0:
            break
    if want_peaks:
        recs = _log_peaks(p, ph, peaks, t0, t_eff, steps, nsteps, recs, count, sl)
    return OK, t_eff, event, t_old, idx, recs


# --- switches between segments ---------------------------------------------------------------
@njit(cache=True)
def _crossed(p, ph, i, mode, t_prev, y_prev, t, y, sl):
    """Whether foot i's guard went from its near side at t_prev to zero or beyond at t."""
    d = _direction(mode)
    return (_guard(p, ph, i, mode, t_prev, y_prev, sl) * d < 0.0
            and _guard(p, ph, i, mode, t, y, sl) * d >= 0.0)


@njit(cache=True)
def _switch(p, ph, i, modes, gated, t, y, sl):
    """Foot i's state after its event at t (ReferenceEngine._switch)."""
    delta, fn, along = foot(p, ph, i, t, y, sl)
    if modes[i] == IN_CONTACT:
        other = foot(p, ph, 1 - i, t, y, sl)[2]
        modes[i] = ARMED if (not gated or along >= other) else DISARMED
    elif modes[i] == ARMED:
        modes[i] = IN_CONTACT
    else:
        modes[i] = IN_CONTACT if (fn if fn < delta else delta) > 0 else ARMED


@njit(cache=True)
def _switches(p, ph, event, modes, peaks, gated, t_prev, y_prev, t, y, sl, recs, count):
    """Move the feet whose guards fired to their next states and log the contact changes."""
    for i in range(2):
        if i == event or _crossed(p, ph, i, modes[i], t_prev, y_prev, t, y, sl):
            was_on = modes[i] == IN_CONTACT
            _switch(p, ph, i, modes, gated, t, y, sl)
            now_on = modes[i] == IN_CONTACT
            if now_on != was_on:
                fx, fz = foot_force(p, ph, i, t, y, sl) if now_on else (0.0, 0.0)
                recs = _push(recs, count, t, i, ON if now_on else OFF, fx, fz, -1.0)
                if now_on:
                    peaks[i] = 1
    return recs


@njit(cache=True)
def integrate(t, y, modes, peaks, ts, p, ph, contact_on, gated, fixed_hip, rtol, atol, max_step):
    """ReferenceEngine.integrate from (t s, y) on the program ``p``: (status, t, ys, on_at,
    records). ``y``, ``modes`` (per foot) and ``peaks`` (feet awaiting their touchdown peak
    search) are updated in place; records are (t s, foot, kind, F_x N, F_z N, peak index)."""
    n = len(ts)
    ys = np.empty((n, 8))
    on_at = np.zeros((n, 2), np.bool_)
    recs, count = np.empty((16, 6)), np.zeros(1, np.int64)
    K, sl, legs, vec = np.empty((16, 8)), np.empty((3, 4)), np.empty((2, 11)), np.empty((7, 8))
    t_end = ts[n - 1]
    idx = 0
    while idx < n and ts[idx] <= t + 1e-15:
        _copy(y, ys[idx])
        on_at[idx, 0], on_at[idx, 1] = modes[0] == IN_CONTACT, modes[1] == IN_CONTACT
        idx += 1
    status = OK
    while t < t_end - 1e-15:
        _copy(y, vec[V_Y])
        status, t_stop, event, t_prev, idx, recs = _segment(
            t, t_end, modes, peaks, ts, idx, ys, on_at, p, ph, contact_on, fixed_hip, rtol, atol,
            max_step, K, sl, legs, vec, recs, count)
        if status != OK:
            break
        t = t_stop
        _copy(vec[V_Y], y)
        if event >= 0:
            recs = _switches(p, ph, event, modes, peaks, gated, t_prev, vec[V_YOLD], t, y, sl,
                             recs, count)
        if not _finite(y):
            for r in range(idx, n):
                for j in range(8):
                    ys[r, j] = np.nan
            break
    if status == OK and _finite(y):  # samples within rounding after the last stop: its state
        for r in range(idx, n):
            _copy(y, ys[r])
            on_at[r, 0], on_at[r, 1] = modes[0] == IN_CONTACT, modes[1] == IN_CONTACT
    return status, t, ys, on_at, recs[:count[0]]


@njit(cache=True)
def outputs(ts, ys, on_at, p, ph, fixed_hip):
    """ReferenceEngine._outputs: q, qd (n, 8), grf (n, 2, 2) N and joint forces (n, 4) N."""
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
        if not _finite(y):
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
