"""The reference solver compiled: :func:`integrate`, the same integration, event location and
contact switches as :class:`bipedbench.engines.reference.ReferenceEngine`, in numba.

One segment is one ``solve_ivp`` call of the readable solver: DOP853 steps
(:mod:`bipedbench.engines.reference_dop853`) on the right-hand side of the feet's current
branch (:mod:`bipedbench.engines.reference_rhs`) up to the first terminal contact event
(:mod:`bipedbench.engines.reference_events`), the samples taken from the steps' dense outputs,
then the feet switched and the next segment started. The dense output (three more stages) is
built only for the steps that need it (a sample, an event, the touchdown peak search), which
changes no value. The contact switches and the force peaks after touchdowns are returned as
records (t s, foot, kind, F_x N, F_z N, peak sample index).

Units as in the readable solver: state y = (x, z m, φ0, φ1 rad, ẋ, ż m/s, φ̇0, φ̇1 rad/s),
time s, forces N in the world frame.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bipedbench.core.contact import DISARMED, IN_CONTACT
from bipedbench.engines.reference import PEAK_POINTS, PEAK_WINDOW_S
from bipedbench.engines.reference_dop853 import (
    D_END,
    D_LEN,
    N_STAGES,
    OK,
    STEP_TOO_SMALL,
    adaptive_step,
    dense,
    dense_eval,
    initial_step,
)
from bipedbench.engines.reference_events import any_active, crossed, first_event, guard, switch
from bipedbench.engines.reference_rhs import PNX, PNZ, finite, foot, foot_force, rhs

#: kinds of the switch records: a touchdown, a lift-off, the normal and the vertical force peaks
ON, OFF, PEAK_N, PEAK_Z = 0.0, 1.0, 2.0, 3.0


@njit(cache=True)
def _copy(src, dst):
    for j in range(len(src)):
        dst[j] = src[j]


# --- the switch records ---------------------------------------------------------------------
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
        dense_eval(steps[seg], tp[k], yp[k])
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


# --- one stretch of the solution between restarts (one solve_ivp call) -----------------------
#: rows of the scratch vectors ``vec`` (8, 8)
V_F, V_Y, V_YNEW, V_YOLD, V_DOT, V_TMP, V_AUX = range(7)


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
    rhs(t0, y, p, ph, on, fixed_hip, sl, legs, f)
    h_abs = initial_step(t0, y, f, t_end, max_step, rtol, atol, p, ph, on, fixed_hip, sl, legs,
                          aux, tmp)
    g = np.zeros(2)
    if contact_on:
        for i in range(2):
            g[i] = guard(p, ph, i, modes[i], t0, y, sl)
    want_peaks = peaks[0] or peaks[1]
    steps = np.empty((64 if want_peaks else 1, D_LEN))  # dense outputs kept for the peaks
    nsteps = 0
    scratch = np.empty(D_LEN)  # the dense output of a step not kept
    n = len(ts)
    t = t0
    while True:
        for j in range(8):
            K[0, j] = f[j]
        ok, t_new, h, h_abs = adaptive_step(t, y, h_abs, t_end, max_step, rtol, atol, K, y_new, p,
                                            ph, on, fixed_hip, sl, legs, dot, tmp)
        if not ok:
            return STEP_TOO_SMALL, t0, -1, t, idx, recs
        _copy(y, y_old)
        t_old, t_eff, event = t, t_new, -1
        keep = want_peaks and (nsteps == 0 or t_old < t0 + PEAK_WINDOW_S)
        if (keep or (idx < n and ts[idx] <= t_new)
                or (contact_on and any_active(p, ph, modes, g, t_new, y_new, sl))):
            if keep:
                steps = _grown(steps, nsteps)
            d = steps[nsteps] if keep else scratch
            dense(t_old, h, t_new, y_old, y_new, K, d, p, ph, on, fixed_hip, sl, legs, dot, tmp)
            if contact_on:
                status, event, root = first_event(p, ph, modes, g, t_new, y_new, d, sl, aux)
                if status != OK:
                    return status, t0, -1, t_old, idx, recs
                if event >= 0:
                    t_eff = root
                    d[D_END] = root
            while idx < n and ts[idx] <= t_eff:
                dense_eval(d, ts[idx], ys[idx])
                on_at[idx, 0], on_at[idx, 1] = on[0], on[1]
                idx += 1
            if event >= 0:
                dense_eval(d, t_eff, y)
            nsteps += keep
        elif contact_on:
            for i in range(2):
                g[i] = guard(p, ph, i, modes[i], t_new, y_new, sl)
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
def _switches(p, ph, event, modes, peaks, rule, t_prev, y_prev, t, y, sl, recs, count):
    """Move the feet whose guards fired to their next states and log the contact changes;
    ``rule``: the touchdown rule, 0 anywhere, 1 ahead, 2 release (ContactLaw, released)."""
    before0, before1 = modes[0], modes[1]
    for i in range(2):
        if i == event or crossed(p, ph, i, modes[i], t_prev, y_prev, t, y, sl):
            was_on = modes[i] == IN_CONTACT
            switch(p, ph, i, modes, rule > 0, t, y, sl)
            now_on = modes[i] == IN_CONTACT
            if now_on != was_on:
                fx, fz = foot_force(p, ph, i, t, y, sl) if now_on else (0.0, 0.0)
                recs = _push(recs, count, t, i, ON if now_on else OFF, fx, fz, -1.0)
                if now_on:
                    peaks[i] = 1
    if rule == 2 and modes[0] == IN_CONTACT and modes[1] == IN_CONTACT:
        along0, along1 = foot(p, ph, 0, t, y, sl)[2], foot(p, ph, 1, t, y, sl)[2]
        behind = -1
        if along0 >= along1 and before0 != IN_CONTACT:
            behind = 1
        elif along1 >= along0 and before1 != IN_CONTACT:
            behind = 0
        if behind >= 0:
            modes[behind] = DISARMED
            recs = _push(recs, count, t, behind, OFF, 0.0, 0.0, -1.0)
    return recs


@njit(cache=True)
def integrate(t, y, modes, peaks, ts, p, ph, contact_on, rule, fixed_hip, rtol, atol, max_step):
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
            recs = _switches(p, ph, event, modes, peaks, rule, t_prev, vec[V_YOLD], t, y, sl,
                             recs, count)
        if not finite(y):
            for r in range(idx, n):
                for j in range(8):
                    ys[r, j] = np.nan
            break
    if status == OK and finite(y):  # samples within rounding after the last stop: its state
        for r in range(idx, n):
            _copy(y, ys[r])
            on_at[r, 0], on_at[r, 1] = modes[0] == IN_CONTACT, modes[1] == IN_CONTACT
    return status, t, ys, on_at, recs[:count[0]]
