"""scipy's DOP853 (``solve_ivp(method="DOP853", dense_output=True)``) compiled (numba) for the
reference solver's right-hand side (:func:`bipedbench.engines.reference_rhs.rhs`).

The parts it uses: the initial step selection, the adaptive step with its error norm and the
dense output. Every floating-point expression keeps scipy's order of operations, and the small
matrix products keep OpenBLAS's summation order (its Haswell kernels: columns in blocks of four,
two fused partial sums), so the compiled and the readable solver agree bit for bit where numpy's
BLAS sums in that order, and to rounding elsewhere.

Units: time s; the state as in :mod:`bipedbench.engines.reference_rhs`.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from scipy.integrate._ivp import dop853_coefficients as coef

from bipedbench.engines.reference_rhs import rhs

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
SQRT_N = 8**0.5  #: √(state size), of scipy's RMS norm

#: status of :func:`bipedbench.engines.reference_kernel.integrate`
OK, STEP_TOO_SMALL, EVENT_SIGN, EVENT_NO_CONVERGENCE = 0, 1, 2, 3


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


# --- the steps ------------------------------------------------------------------------------
@njit(cache=True)
def initial_step(t0, y0, f0, t_bound, max_step, rtol, atol, p, ph, on, fixed_hip, sl, legs,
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
    rhs(t0 + h0 * 1.0, tmp, p, ph, on, fixed_hip, sl, legs, f1)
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
        rhs(t + C[s] * h, tmp, p, ph, on, fixed_hip, sl, legs, K[s])
    _gemv(K, B, dot)
    for j in range(8):
        y_new[j] = y[j] + h * dot[j]
    rhs(t + h, y_new, p, ph, on, fixed_hip, sl, legs, K[N_STAGES])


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
def adaptive_step(t, y, h_abs, t_bound, max_step, rtol, atol, K, y_new, p, ph, on, fixed_hip,
                  sl, legs, dot, tmp):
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
def dense(t_old, h, t_end, y_old, y_new, K, out, p, ph, on, fixed_hip, sl, legs, dot, tmp):
    """The step's dense output into the row ``out`` (D_* layout; K[13:16] computed here)."""
    for s in range(N_STAGES + 1, 16):
        _gemv(K, A[s, :s], dot)
        for j in range(8):
            tmp[j] = y_old[j] + dot[j] * h
        rhs(t_old + C[s] * h, tmp, p, ph, on, fixed_hip, sl, legs, K[s])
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
def dense_eval(d, t, out):
    """The dense output ``d`` (a D_* row) at t into ``out``."""
    x = (t - d[D_TOLD]) / d[D_H]
    for j in range(8):
        v = 0.0
        for i in range(7):
            v += d[D_F + 8 * (6 - i) + j]
            v *= x if i % 2 == 0 else 1 - x
        out[j] = v + d[D_Y + j]
