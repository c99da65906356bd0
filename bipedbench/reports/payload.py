"""The compact per-trial data a report plots: GRF stance curves, time series, stick figures."""

from __future__ import annotations

from typing import Any

import numpy as np

from bipedbench.core.state import ANKLE0, KNEE0, PHI0, X, Z
from bipedbench.reports.metrics import analyze
from bipedbench.reports.steps import SECTION_COLUMNS, contact_intervals
from bipedbench.scenarios.recording import Recording

SERIES_DT = 0.01  #: s, sampling of the overlaid time series
STICK_DT = 0.02  #: s, sampling of the stick-figure animation
GRF_SAMPLES = 101  #: points of a stance resampled to 0–100 %


def stance_curves(rec: Recording, steps, component: str) -> np.ndarray:
    """(k, GRF_SAMPLES) GRF in BW of the steady steps' complete stances, resampled to 0–100 %.

    ``component``: ``x``/``z`` (world) or ``n`` (ground-normal).
    """
    bw = rec.scenario.body.body_weight
    nx, nz = rec.scenario.ground.normal
    f = {"x": rec.grf[:, :, 0], "z": rec.grf[:, :, 1],
         "n": rec.grf[:, :, 0] * nx + rec.grf[:, :, 1] * nz}[component]
    grid = np.linspace(0.0, 1.0, GRF_SAMPLES)
    curves = []
    for _, st in steps[(steps["phase"] == "steady") & np.isfinite(steps["stance_s"])].iterrows():
        t0, dur = st["t_touchdown_s"], st["stance_s"]
        curves.append(np.interp(t0 + grid * dur, rec.t, f[:, int(st["foot"])]) / bw)
    return np.array(curves).reshape(-1, GRF_SAMPLES)


def _r(a: np.ndarray, digits: int = 5) -> list:
    return [None if not np.isfinite(v) else round(float(v), digits) for v in np.ravel(a)]


def plot_payload(rec: Recording) -> dict[str, Any]:
    """JSON-ready arrays for one recorded trial (SI units, GRF in BW)."""
    n = len(rec.t)
    if n == 0:
        return {"grf": {}, "series": {}, "stick": {}, "steps": {}}
    steps = analyze(rec)[1]
    grf = {}
    for comp in ("z", "x"):
        curves = stance_curves(rec, steps, comp)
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
    feet = _feet(rec)[::every]
    L = rec.scenario.body.leg_length
    ends = np.stack([q[:, [X]] + L * np.sin(q[:, PHI0:PHI0 + 2]),
                     q[:, [Z]] - L * np.cos(q[:, PHI0:PHI0 + 2])], axis=-1)
    contact = _in_contact(rec)[::every]
    stick = {
        "t": _r(rec.t[::every], 4), "hip": [_r(q[:, X], 4), _r(q[:, Z], 4)],
        "feet": [[_r(feet[:, i, 0], 4), _r(feet[:, i, 1], 4)] for i in (0, 1)],
        "ends": [[_r(ends[:, i, 0], 4), _r(ends[:, i, 1], 4)] for i in (0, 1)],
        "contact": [[int(c) for c in contact[:, i]] for i in (0, 1)],
    }
    return {"grf": grf, "series": series, "stick": stick, "steps": step_payload(steps)}


def step_payload(steps) -> dict[str, Any]:
    """The step table's touchdown times (s), labels and section states, for the report."""
    cols = [f"s_{n}" for n in SECTION_COLUMNS]
    return {"t_touchdown_s": _r(steps["t_touchdown_s"].to_numpy(), 6),
            "period_s": _r(steps["period_s"].to_numpy(), 6),
            "phase": [str(p) for p in steps["phase"]],
            "section": [_r(row, 9) for row in steps[cols].to_numpy(float)]}


def _feet(rec: Recording) -> np.ndarray:
    """(n, 2, 2) world foot positions from the recorded state, m."""
    q = rec.q
    s = rec.scenario.body.foot_offset + q[:, KNEE0:KNEE0 + 2] + q[:, ANKLE0:ANKLE0 + 2]
    phi = q[:, PHI0:PHI0 + 2]
    return np.stack([q[:, [X]] + s * np.sin(phi), q[:, [Z]] - s * np.cos(phi)], axis=-1)


def _in_contact(rec: Recording) -> np.ndarray:
    """(n, 2) bool: each foot in contact at each sample (the located contact intervals)."""
    out = np.zeros((len(rec.t), 2), bool)
    for foot, intervals in enumerate(contact_intervals(rec)):
        for on, off, _ in intervals:
            out[(rec.t >= on) & (rec.t < off), foot] = True
    return out
