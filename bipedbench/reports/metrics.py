"""Metrics over a recorded run (DESIGN §4): one definition for every engine.

* contact: a foot is in contact while its ground-normal GRF exceeds 1 % BW;
* a step: a touchdown of the other foot, landing ahead (along the ground) of the previous
  touchdown point (the initial stance foot's point counts as the first);
* a fall: the driver's hip-height / leg-angle / non-finite checks, or no step for 2.5 step
  periods (stalled).

Every metric a run cannot give is ``None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from bipedbench.scenarios.driver import Recording
from bipedbench.state import ANKLE0, KNEE0, PHI0, PHI1, X, Z

CONTACT_THRESHOLD_BW = 0.01
STALL_STEP_PERIODS = 2.5
GRF_SAMPLES = 101  #: points of a stance resampled to 0–100 %


@dataclass
class Events:
    """Contact events of a run, in sample indices."""

    contact: np.ndarray  #: (n, 2) bool
    steps: list[tuple[int, int, float]]  #: (sample, foot, position along the ground m)


def foot_positions(rec: Recording) -> np.ndarray:
    """(n, 2, 2) world foot positions from the recorded state."""
    q = rec.q
    s = rec.scenario.body.foot_offset + q[:, KNEE0:KNEE0 + 2] + q[:, ANKLE0:ANKLE0 + 2]
    phi = q[:, PHI0:PHI1 + 1]
    out = np.empty((len(q), 2, 2))
    out[:, :, 0] = q[:, [X]] + s * np.sin(phi)
    out[:, :, 1] = q[:, [Z]] - s * np.cos(phi)
    return out


def normal_grf(rec: Recording) -> np.ndarray:
    """(n, 2) ground-normal GRF per foot, N."""
    nx, nz = rec.scenario.ground.normal
    return rec.grf[:, :, 0] * nx + rec.grf[:, :, 1] * nz


def find_events(rec: Recording) -> Events:
    bw = rec.scenario.body.body_weight
    contact = normal_grf(rec) > CONTACT_THRESHOLD_BW * bw
    tx, tz = rec.scenario.ground.tangent
    feet = foot_positions(rec)
    along = feet[:, :, 0] * tx + feet[:, :, 1] * tz
    steps: list[tuple[int, int, float]] = []
    last_foot, last_pos = 0, float(along[0, 0]) if len(along) else 0.0
    if len(contact) > 1:
        rises = np.argwhere(contact[1:] & ~contact[:-1])  # (k, 2): sample-1, foot
        for n1, foot in sorted((int(n) + 1, int(f)) for n, f in rises):
            pos = float(along[n1, foot])
            if foot != last_foot and pos > last_pos:
                steps.append((n1, foot, pos))
                last_foot, last_pos = foot, pos
    return Events(contact, steps)


def _mean_or_none(values: list[float]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def stance_curves(rec: Recording, ev: Events, component: str = "z") -> np.ndarray:
    """Complete stances resampled to 0–100 %: (k, GRF_SAMPLES) GRF in BW.

    ``component`` is ``x``/``z`` (world) or ``n``/``t`` (ground normal/tangential).
    """
    bw = rec.scenario.body.body_weight
    if component in ("x", "z"):
        f = rec.grf[:, :, 0 if component == "x" else 1]
    else:
        nx, nz = rec.scenario.ground.normal
        tx, tz = rec.scenario.ground.tangent
        f = (rec.grf[:, :, 0] * (nx if component == "n" else tx)
             + rec.grf[:, :, 1] * (nz if component == "n" else tz))
    curves = []
    for k, (n0, foot, _) in enumerate(ev.steps):
        nxt = next((s[0] for s in ev.steps[k + 1:] if s[1] == foot), len(rec.t))
        c = ev.contact[n0:nxt, foot]
        off = np.flatnonzero(c)
        if len(off) == 0 or n0 + off[-1] + 1 >= min(nxt, len(rec.t)):
            continue  # the stance did not end inside the recording
        n1 = n0 + off[-1] + 1
        seg = f[n0:n1, foot] / bw
        x = np.linspace(0.0, 1.0, len(seg))
        curves.append(np.interp(np.linspace(0.0, 1.0, GRF_SAMPLES), x, seg))
    return np.array(curves).reshape(-1, GRF_SAMPLES)


def grf_features(mean_curve: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(first peak, mid-stance valley, second peak) of a mean stance curve, in BW."""
    if mean_curve.size == 0:
        return None, None, None
    half = GRF_SAMPLES // 2
    i1 = int(np.argmax(mean_curve[:half]))
    i2 = half + int(np.argmax(mean_curve[half:]))
    valley = float(np.min(mean_curve[i1:i2 + 1]))
    return float(mean_curve[i1]), valley, float(mean_curve[i2])


def compute_metrics(rec: Recording) -> dict[str, Any]:
    """Every DESIGN §4 metric of a recorded run; None where the run cannot give it."""
    scen = rec.scenario
    dt = rec.dt
    ev = find_events(rec)
    status, reason = rec.status, rec.reason
    # stall: no forward step for 2.5 step periods
    t_steps = [rec.t[s[0]] for s in ev.steps]
    period_guess = float(np.mean(np.diff(t_steps))) if len(t_steps) >= 2 else scen.gait.T_step
    stall_gap = STALL_STEP_PERIODS * period_guess
    last = 0.0
    stall_at = None
    for ts in [*t_steps, rec.sim_s]:
        if ts - last > stall_gap:
            stall_at = last + stall_gap
            break
        last = ts
    if stall_at is not None and status == "walking":
        status, reason = "fell", f"stalled: no forward step for {stall_gap:.2f} s after t = {last:.3f} s"
    if stall_at is not None:
        ev.steps = [s for s in ev.steps if rec.t[s[0]] <= stall_at]
        t_steps = [rec.t[s[0]] for s in ev.steps]
    n_steps = len(ev.steps)
    fell = status in ("fell", "diverged")
    out: dict[str, Any] = {
        "status": status, "reason": reason, "steps": n_steps,
        "steps_before_fall": n_steps if fell else None,
    }
    period = float(np.mean(np.diff(t_steps))) if n_steps >= 2 else None
    positions = [float(foot_positions(rec)[0, 0] @ np.array(scen.ground.tangent))] if len(rec.t) else []
    positions += [s[2] for s in ev.steps]
    length = float(np.mean(np.diff(positions))) if n_steps >= 1 else None
    speed = None
    tx, tz = scen.ground.tangent
    if n_steps >= 2:
        a, b = ev.steps[0][0], ev.steps[-1][0]
        hip_a = rec.q[a, X] * tx + rec.q[a, Z] * tz
        hip_b = rec.q[b, X] * tx + rec.q[b, Z] * tz
        speed = float((hip_b - hip_a) / (rec.t[b] - rec.t[a]))
    theta = _mean_or_none([abs(rec.q[s[0], PHI0] - rec.q[s[0], PHI1]) / 2 for s in ev.steps])
    # duty factor: contact time of a foot between two of its consecutive step touchdowns
    duty: dict[int, list[float]] = {0: [], 1: []}
    for foot in (0, 1):
        tds = [s[0] for s in ev.steps if s[1] == foot]
        for a, b in zip(tds, tds[1:], strict=False):
            duty[foot].append(float(ev.contact[a:b, foot].mean()))
    double = None
    if n_steps >= 3:
        a, b = ev.steps[0][0], ev.steps[-1][0]
        double = float((ev.contact[a:b, 0] & ev.contact[a:b, 1]).mean())
    curves = stance_curves(rec, ev, "z")
    mean_curve = curves.mean(axis=0) if len(curves) else np.empty(0)
    p1, valley, p2 = grf_features(mean_curve)
    # work of the prescribed slides and cost of transport
    work_pos = work_net = cot = None
    jf = rec.joint_force
    if len(jf) and np.all(np.isfinite(jf)):
        power = (jf * rec.qd[:, KNEE0:ANKLE0 + 2]).sum(axis=1)
        work_pos = float(np.clip(power, 0, None).sum() * dt)
        work_net = float(power.sum() * dt)
        hip_along = rec.q[:, X] * tx + rec.q[:, Z] * tz
        dist = float(hip_along[-1] - hip_along[0])
        if dist > 0:
            cot = work_pos / (scen.body.body_weight * dist)
    out.update(
        step_period_s=period, step_length_m=length, speed_mps=speed, theta_td_rad=theta,
        duty_factor=_mean_or_none(duty[0] + duty[1]),
        duty_factor_0=_mean_or_none(duty[0]), duty_factor_1=_mean_or_none(duty[1]),
        double_support_fraction=double,
        grf_peak1_bw=p1, grf_valley_bw=valley, grf_peak2_bw=p2,
        grf_stances=len(curves),
        grf_spread_bw=float(curves.std(axis=0).mean()) if len(curves) > 1 else None,
        work_positive_j=work_pos, work_net_j=work_net, cost_of_transport=cot,
        sim_s=rec.sim_s, wall_s=rec.wall_s,
        rtf=rec.sim_s / rec.wall_s if rec.wall_s > 0 else None,
    )
    return out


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
    return pd.DataFrame(data)
