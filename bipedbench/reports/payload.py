"""The compact per-trial data a report plots: GRF stance curves, time series, stick figures."""

from __future__ import annotations

from typing import Any

import numpy as np

from bipedbench.reports.metrics import GRF_SAMPLES, find_events, foot_positions, stance_curves
from bipedbench.scenarios.driver import Recording
from bipedbench.state import ANKLE0, KNEE0, PHI0, X, Z

SERIES_DT = 0.01  #: s, sampling of the overlaid time series
STICK_DT = 0.02  #: s, sampling of the stick-figure animation


def _r(a: np.ndarray, digits: int = 5) -> list:
    return [None if not np.isfinite(v) else round(float(v), digits) for v in np.ravel(a)]


def plot_payload(rec: Recording) -> dict[str, Any]:
    """JSON-ready arrays for one recorded trial (SI units, GRF in BW)."""
    n = len(rec.t)
    if n == 0:
        return {"grf": {}, "series": {}, "stick": {}}
    ev = find_events(rec)
    grf = {}
    for comp in ("z", "x"):
        curves = stance_curves(rec, ev, comp)
        grf[comp] = {
            "mean": _r(curves.mean(axis=0)) if len(curves) else [],
            "std": _r(curves.std(axis=0)) if len(curves) > 1 else [],
            "stances": len(curves),
        }
    grf["pct"] = _r(np.linspace(0, 100, GRF_SAMPLES), 2)
    every = max(1, int(round(SERIES_DT / rec.dt)))
    s0 = rec.scenario.body.foot_offset
    q = rec.q[::every]
    series = {
        "t": _r(rec.t[::every], 4), "x": _r(q[:, X]), "z": _r(q[:, Z]),
        "phi0": _r(q[:, PHI0]), "phi1": _r(q[:, PHI0 + 1]),
        "len0": _r(s0 + q[:, KNEE0] + q[:, ANKLE0]),
        "len1": _r(s0 + q[:, KNEE0 + 1] + q[:, ANKLE0 + 1]),
    }
    every = max(1, int(round(STICK_DT / rec.dt)))
    q = rec.q[::every]
    feet = foot_positions(rec)[::every]
    L = rec.scenario.body.leg_length
    ends = np.stack([q[:, [X]] + L * np.sin(q[:, PHI0:PHI0 + 2]),
                     q[:, [Z]] - L * np.cos(q[:, PHI0:PHI0 + 2])], axis=-1)
    contact = ev.contact[::every]
    stick = {
        "t": _r(rec.t[::every], 4), "hip": [_r(q[:, X], 4), _r(q[:, Z], 4)],
        "feet": [[_r(feet[:, i, 0], 4), _r(feet[:, i, 1], 4)] for i in (0, 1)],
        "ends": [[_r(ends[:, i, 0], 4), _r(ends[:, i, 1], 4)] for i in (0, 1)],
        "contact": [[int(c) for c in contact[:, i]] for i in (0, 1)],
    }
    return {"grf": grf, "series": series, "stick": stick}
