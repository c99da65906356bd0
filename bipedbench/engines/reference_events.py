"""The reference solver's contact events compiled (numba): each foot's guard, the event test on
an integrator step and the event location by scipy's Brent method on the step's dense output, and
a foot's next contact state after its event.

Ports of :class:`bipedbench.engines.reference.ReferenceEngine`'s ``_guards``, ``_crossed`` and
``_switch`` and of the event handling of ``solve_ivp(events=...)`` (``find_active_events``,
``brentq`` with xtol = rtol = 4·EPS). A foot's mode is ``DISARMED``, ``ARMED`` or
``IN_CONTACT`` (:mod:`bipedbench.core.contact`). Units: time s, lengths m, forces N.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bipedbench.core.contact import ARMED, DISARMED, IN_CONTACT
from bipedbench.engines.reference_dop853 import (
    D_TOLD,
    EPS,
    EVENT_NO_CONVERGENCE,
    EVENT_SIGN,
    OK,
    dense_eval,
)
from bipedbench.engines.reference_rhs import foot

BRENT_TOL = 4 * EPS
BRENT_MAXITER = 100


@njit(cache=True)
def guard(p, ph, i, mode, t, y, sl):
    """Foot i's event function in state ``mode`` (see ReferenceEngine._guards)."""
    if mode == DISARMED:
        return foot(p, ph, i, t, y, sl)[2] - foot(p, ph, 1 - i, t, y, sl)[2]
    delta, fn, _ = foot(p, ph, i, t, y, sl)
    return fn if fn < delta else delta


@njit(cache=True)
def _direction(mode):
    return -1.0 if mode == IN_CONTACT else 1.0


@njit(cache=True)
def _event_value(p, ph, i, mode, t, d, sl, ybuf):
    dense_eval(d, t, ybuf)
    return guard(p, ph, i, mode, t, ybuf, sl)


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


@njit(cache=True)
def _active(g, g_new, direction):
    """scipy's find_active_events for one event."""
    if direction > 0:
        return g <= 0 and g_new >= 0
    return g >= 0 and g_new <= 0


@njit(cache=True)
def first_event(p, ph, modes, g, t_new, y_new, d, sl, ybuf):
    """The step's first terminal event: (status, foot or −1, root t s); g updated to t_new."""
    event, root = -1, 0.0
    for i in range(2):
        g_new = guard(p, ph, i, modes[i], t_new, y_new, sl)
        if _active(g[i], g_new, _direction(modes[i])):
            status, r = _brentq(p, ph, i, modes[i], d[D_TOLD], t_new, d, sl, ybuf)
            if status != OK:
                return status, -1, 0.0
            if event < 0 or r < root:
                event, root = i, r
        g[i] = g_new
    return OK, event, root


@njit(cache=True)
def any_active(p, ph, modes, g, t_new, y_new, sl):
    for i in range(2):
        if _active(g[i], guard(p, ph, i, modes[i], t_new, y_new, sl), _direction(modes[i])):
            return True
    return False


@njit(cache=True)
def crossed(p, ph, i, mode, t_prev, y_prev, t, y, sl):
    """Whether foot i's guard went from its near side at t_prev to zero or beyond at t."""
    d = _direction(mode)
    return (guard(p, ph, i, mode, t_prev, y_prev, sl) * d < 0.0
            and guard(p, ph, i, mode, t, y, sl) * d >= 0.0)


@njit(cache=True)
def switch(p, ph, i, modes, gated, t, y, sl):
    """Foot i's state after its event at t (ReferenceEngine._switch)."""
    delta, fn, along = foot(p, ph, i, t, y, sl)
    if modes[i] == IN_CONTACT:
        other = foot(p, ph, 1 - i, t, y, sl)[2]
        modes[i] = ARMED if (not gated or along >= other) else DISARMED
    elif modes[i] == ARMED:
        modes[i] = IN_CONTACT
    else:
        modes[i] = IN_CONTACT if (fn if fn < delta else delta) > 0 else ARMED
