"""Headline metrics of a recorded run: one definition for every engine.

Every headline metric is the median over the run's *steady* steps of a column of its step
table (:mod:`bipedbench.reports.steps`), and ``<metric>_spread`` the interquartile range over
the same steps; the transient after a start off the orbit and the steps of a fall never enter
them. ``steps_total``, ``steps_steady``, ``steps_before_fall`` and the fall (time, reason) are
reported beside them, and how the gait was driven: ``control`` (open loop, or step-to-step
feedback with its closed-loop ``closed_loop_max`` |multiplier| and the median and largest
change of the ankle coefficients it applied, m). Every metric a run cannot give is ``None``, with
``metrics_null_reason`` saying why.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from bipedbench.core.state import ANKLE0, KNEE0, PHI0, PHI1, X, Z
from bipedbench.reports.steps import find_steps, step_table
from bipedbench.reports.tolerances import METRICS
from bipedbench.scenarios.recording import Recording

#: headline metric -> the step-table column it is the steady median of (from the one registry)
HEADLINE: dict[str, str] = {m.name: m.column for m in METRICS.values() if m.column is not None}


def _median_spread(values: pd.Series) -> tuple[float | None, float | None]:
    v = values.to_numpy(float)
    v = v[np.isfinite(v)]
    if not len(v):
        return None, None
    q25, q50, q75 = np.percentile(v, [25, 50, 75])
    return float(q50), float(q75 - q25)


def analyze(rec: Recording) -> tuple[dict[str, Any], pd.DataFrame]:
    """(headline metrics, step table) of a recorded run; see the module docstring."""
    steps, stall = find_steps(rec)
    status, reason = rec.status, rec.reason
    if stall is not None and status == "walking":
        status, reason = "fell", stall
    fell = status in ("fell", "diverged")
    table = step_table(rec, fell, steps)
    steady = table[table["phase"] == "steady"]
    counts = table["phase"].value_counts()
    out: dict[str, Any] = {
        "status": status, "reason": reason, **control_summary(rec),
        "steps_total": len(table), "steps_steady": int(counts.get("steady", 0)),
        "steps_transient": int(counts.get("transient", 0)), "steps_fall": int(counts.get("fall", 0)),
        "steps_before_fall": len(table) if fell else None,
        "fall_time_s": float(rec.t[-1]) if fell and len(rec.t) else None,
        "metrics_null_reason": None,
    }
    for metric, column in HEADLINE.items():
        out[metric], out[f"{metric}_spread"] = _median_spread(steady[column])
    if steady.empty:
        out["metrics_null_reason"] = (
            f"no steady step: {len(table)} steps, "
            + (f"{out['steps_fall']} of them falling" if fell else "none settled onto the gait"))
    out.update(sim_s=rec.sim_s, wall_s=rec.wall_s,
               rtf=rec.sim_s / rec.wall_s if rec.wall_s > 0 else None)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in out.items()}, table


def control_summary(rec: Recording) -> dict[str, Any]:
    """How the run's gait was driven: open loop, or step-to-step feedback and its inputs."""
    ctrl = rec.scenario.control
    if not ctrl.closed_loop:
        return {"control": "open loop", "closed_loop_max": None, "control_input_median_m": None,
                "control_input_max_m": None}
    log = np.array(rec.settings.get("control", {}).get("inputs", []), float).reshape(-1, 4)
    size = np.max(np.abs(log[:, 2:]), axis=1) if len(log) else np.array([np.nan])
    mult = ctrl.multipliers()
    return {"control": ctrl.kind, "closed_loop_max": float(mult[0]) if len(mult) else None,
            "control_input_median_m": float(np.median(size)),
            "control_input_max_m": float(np.max(size))}


def compute_metrics(rec: Recording) -> dict[str, Any]:
    """The headline metrics of a recorded run (see :func:`analyze`)."""
    return analyze(rec)[0]


def trajectory_frame(rec: Recording) -> pd.DataFrame:
    """The recording as a tidy table (SI units, world frame)."""
    q, qd = rec.q, rec.qd
    s0 = rec.scenario.body.foot_offset
    data = {
        "t": rec.t, "x": q[:, X], "z": q[:, Z], "phi0": q[:, PHI0], "phi1": q[:, PHI1],
        "len0": s0 + q[:, KNEE0] + q[:, ANKLE0], "len1": s0 + q[:, KNEE0 + 1] + q[:, ANKLE0 + 1],
        "grf0_x": rec.grf[:, 0, 0], "grf0_z": rec.grf[:, 0, 1],
        "grf1_x": rec.grf[:, 1, 0], "grf1_z": rec.grf[:, 1, 1],
        "xd": qd[:, X], "zd": qd[:, Z], "phi0d": qd[:, PHI0], "phi1d": qd[:, PHI1],
        "knee0": q[:, KNEE0], "knee1": q[:, KNEE0 + 1],
        "ankle0": q[:, ANKLE0], "ankle1": q[:, ANKLE0 + 1],
        "f_knee0": rec.joint_force[:, 0], "f_knee1": rec.joint_force[:, 1],
        "f_ankle0": rec.joint_force[:, 2], "f_ankle1": rec.joint_force[:, 3],
    }
    if rec.detail is not None:  # the GRF extremes over each sample's engine steps
        for name in ("n_max", "n_min", "z_max", "z_min"):
            arr = getattr(rec.detail, name)
            data[f"grf0_{name}"], data[f"grf1_{name}"] = arr[:, 0], arr[:, 1]
    return pd.DataFrame(data)
