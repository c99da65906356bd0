"""The per-step table of a recorded run: one row per step, each labelled steady, transient or fall.

Definitions (one for every engine; docs/metrics.md explains them):

* contact: a foot is in contact while its ground-normal GRF exceeds 1 % BW; touchdown and
  lift-off are the crossings, located within the engine step by the driver
  (:class:`bipedbench.scenarios.driver.GrfDetail`);
* a stance: a foot's contacts merged across gaps shorter than ``BOUNCE_GAP_S`` (a
  touch-and-go is a bounce of the stance it belongs to, not a stance of its own);
* a step: a stance of the other foot starting ahead (along the ground) of the previous step's
  touchdown point (the initial stance foot's point counts as the first); step k's period,
  length and speed run from touchdown k − 1 to touchdown k;
* the section state of step k: s = (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1) at the first clock section
  t = j·T_step after its touchdown, legs relabelled so that the stance leg is leg 0; its
  distance from the orbit is the largest absolute component of s − s*, with s* the section
  state of the trial's start when the trial started on a stored periodic orbit;
* the labels: a step is *on the gait* when its section state is within ``ORBIT_TOL`` of the
  orbit (orbit starts), else when its period and length are within ``PERIOD_TOL`` of the median
  of the three steps before it. The steps before the first step on the gait are ``transient``;
  when the run fell, the steps after the last step on the gait are ``fall``; every other step
  off the gait is ``transient``; the rest are ``steady``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from bipedbench.core.state import ANKLE0, KNEE0, PHI0, PHI1, X, Z
from bipedbench.scenarios.recording import Recording

BOUNCE_GAP_S = 0.05  #: s, contacts of one foot closer than this are one stance
ORBIT_TOL = 1e-2  #: largest |s − s*| component (m, rad, m/s, rad/s) of a step on its orbit
PERIOD_TOL = 1e-2  #: relative tolerance of period and length of a step on the gait (no orbit)
STALL_STEP_PERIODS = 2.5  #: no forward step for this many step periods is a fall (stalled)
DIVERGENCE_TOL = 1e-3  #: largest |s − s_ref| component at which two runs of one gait part ways
#: the fractions of stance that bound each GRF feature (gait analysis)
GRF_WINDOWS = {"impact": (0.0, 0.10), "loading": (0.10, 0.40), "valley": (0.35, 0.65),
               "pushoff": (0.60, 0.90)}
SECTION_COLUMNS = ("h", "phi0", "phi1", "xd", "zd", "phi0d", "phi1d")


@dataclass
class Stance:
    """One foot's contacts merged across bounces, in s."""

    foot: int
    t_on: float
    t_off: float  #: s; the recording's end while ``closed`` is False
    closed: bool  #: the stance ended inside the recording
    contact_s: float  #: time actually in contact (the bounce gaps excluded)
    gaps: list[tuple[float, float]]  #: the bounce gaps (start, end) inside the stance


def contact_intervals(rec: Recording) -> list[list[tuple[float, float, bool]]]:
    """Per foot: (t_on, t_off, closed) of every contact, from the located events."""
    d = rec.detail
    end = rec.sim_s
    out: list[list[tuple[float, float, bool]]] = [[], []]
    for foot in (0, 1):
        on = bool(len(rec.t)) and _normal(rec)[0, foot] > d.threshold
        start = 0.0
        for t, f, sign in d.events:
            if int(f) != foot:
                continue
            if sign > 0 and not on:
                start, on = float(t), True
            elif sign < 0 and on:
                out[foot].append((start, float(t), True))
                on = False
        if on:
            out[foot].append((start, end, False))
    return out


def stances(intervals: list[tuple[float, float, bool]], foot: int) -> list[Stance]:
    """One foot's contacts merged across gaps shorter than ``BOUNCE_GAP_S``."""
    out: list[Stance] = []
    for on, off, closed in intervals:
        if out and on - out[-1].t_off < BOUNCE_GAP_S:
            s = out[-1]
            s.gaps.append((s.t_off, on))
            s.t_off, s.closed, s.contact_s = off, closed, s.contact_s + off - on
        else:
            out.append(Stance(foot, on, off, closed, off - on, []))
    return out


def _normal(rec: Recording) -> np.ndarray:
    nx, nz = rec.scenario.ground.normal
    return rec.grf[:, :, 0] * nx + rec.grf[:, :, 1] * nz


def _interp(rec: Recording, t: float, column: np.ndarray) -> float:
    return float(np.interp(t, rec.t, column)) if len(rec.t) else float("nan")


def foot_along(rec: Recording, foot: int) -> np.ndarray:
    """(n,) m, a foot's position along the ground at each sample."""
    q = rec.q
    s = rec.scenario.body.foot_offset + q[:, KNEE0 + foot] + q[:, ANKLE0 + foot]
    tx, tz = rec.scenario.ground.tangent
    phi = q[:, PHI0 + foot]
    return (q[:, X] + s * np.sin(phi)) * tx + (q[:, Z] - s * np.cos(phi)) * tz


def section_state(rec: Recording, t: float, relabel: bool) -> np.ndarray:
    """(7,) the section state at time t (linear between samples), legs swapped if ``relabel``."""
    nx, nz = rec.scenario.ground.normal
    q = [np.interp(t, rec.t, rec.q[:, i]) for i in (X, Z, PHI0, PHI1)]
    qd = [np.interp(t, rec.t, rec.qd[:, i]) for i in (X, Z, PHI0, PHI1)]
    s = np.array([q[0] * nx + q[1] * nz, q[2], q[3], qd[0], qd[1], qd[2], qd[3]])
    return s[[0, 2, 1, 3, 4, 6, 5]] if relabel else s


def orbit_section(rec: Recording) -> np.ndarray | None:
    """(7,) the section state the trial started from, when it started on a stored orbit."""
    ini = rec.scenario.initial
    if not ini.q:
        return None
    nx, nz = rec.scenario.ground.normal
    q, qd = ini.q, ini.qd
    return np.array([q[X] * nx + q[Z] * nz, q[PHI0], q[PHI1], qd[X], qd[Z], qd[PHI0], qd[PHI1]])


def _grf_features(rec: Recording, st: Stance) -> dict[str, float]:
    """The stance's GRF features in BW (vertical and ground-normal), from the per-step extremes."""
    bw = rec.scenario.body.body_weight
    out = {f"grf_{k}{c}_bw": float("nan") for k in GRF_WINDOWS for c in ("", "_n")}
    d = rec.detail
    if not st.closed or st.t_off <= st.t_on or not len(rec.t):
        return out
    dt = rec.dt
    r0, r1 = int(st.t_on // dt), min(int(st.t_off // dt), len(rec.t) - 1)
    idx = np.arange(r0, r1 + 1)
    u = (np.maximum(rec.t[idx], st.t_on) - st.t_on) / (st.t_off - st.t_on)
    for key, (lo, hi) in GRF_WINDOWS.items():
        sel = idx[(u >= lo) & (u <= hi)]
        if not len(sel):
            continue
        for suffix, mx, mn in (("", d.z_max, d.z_min), ("_n", d.n_max, d.n_min)):
            vals = mn[sel, st.foot] if key == "valley" else mx[sel, st.foot]
            out[f"grf_{key}{suffix}_bw"] = float((vals.min() if key == "valley" else vals.max()) / bw)
    return out


def _overlap(intervals: list[tuple[float, float, bool]], a: float, b: float) -> float:
    return sum(max(0.0, min(off, b) - max(on, a)) for on, off, _ in intervals)


def _both(iv0, iv1, a: float, b: float) -> float:
    """s, time in [a, b) during which both feet are in contact."""
    total = 0.0
    for on0, off0, _ in iv0:
        for on1, off1, _ in iv1:
            total += max(0.0, min(off0, off1, b) - max(on0, on1, a))
    return total


def find_steps(rec: Recording) -> tuple[list[Stance], str | None]:
    """The stances that are steps, in time order, and the stall reason if the walker stalled."""
    iv = contact_intervals(rec)
    along = [foot_along(rec, f) for f in (0, 1)]
    candidates = sorted(stances(iv[0], 0) + stances(iv[1], 1), key=lambda s: s.t_on)
    steps: list[Stance] = []
    last_foot = 0
    last_pos = float(along[0][0]) if len(rec.t) else 0.0
    for st in candidates:
        pos = _interp(rec, st.t_on, along[st.foot])
        if st.foot != last_foot and pos > last_pos:
            steps.append(st)
            last_foot, last_pos = st.foot, pos
    times = [s.t_on for s in steps]
    period = float(np.median(np.diff(times))) if len(times) >= 2 else rec.scenario.gait.T_step
    gap = STALL_STEP_PERIODS * period
    last = 0.0
    for ts in [*times, rec.sim_s]:
        if ts - last > gap:
            return [s for s in steps if s.t_on <= last + gap], (
                f"stalled: no forward step for {gap:.2f} s after t = {last:.3f} s")
        last = ts
    return steps, None


#: the step table's columns, in order (see docs/metrics.md)
STEP_COLUMNS = [
    "step", "foot", "t_touchdown_s", "period_s", "length_m", "theta_td_rad", "speed_mps",
    "stance_s", "double_support_s", "double_support_fraction", "duty_factor", "bounces_per_step",
    "bounce_s", *[f"grf_{k}{c}_bw" for k in GRF_WINDOWS for c in ("", "_n")], "work_positive_j",
    "cost_of_transport", "section_t_s", *[f"s_{n}" for n in SECTION_COLUMNS], "orbit_distance",
    "section_change", "phase",
]


def step_table(rec: Recording, fell: bool, steps: list[Stance]) -> pd.DataFrame:
    """One row per step of ``steps`` (from :func:`find_steps`; SI units, GRF in BW) with its
    label; see the module docstring."""
    scen = rec.scenario
    iv = contact_intervals(rec)
    along = [foot_along(rec, f) for f in (0, 1)]
    tx, tz = scen.ground.tangent
    hip = rec.q[:, X] * tx + rec.q[:, Z] * tz
    bw = scen.body.body_weight
    T = scen.gait.T_step
    power = np.clip((rec.joint_force * rec.qd[:, KNEE0:ANKLE0 + 2]).sum(axis=1), 0.0, None)
    gaps = sorted((g, s.foot) for s in stances(iv[0], 0) + stances(iv[1], 1) for g in s.gaps)
    orbit = orbit_section(rec)
    times = [s.t_on for s in steps]
    pos0 = float(along[0][0]) if len(rec.t) else 0.0
    positions = [pos0] + [_interp(rec, s.t_on, along[s.foot]) for s in steps]
    rows = []
    prev_section = None
    for k, st in enumerate(steps):
        t_k = st.t_on
        t_prev = times[k - 1] if k else float("nan")
        t_next = times[k + 1] if k + 1 < len(times) else float("nan")
        t_next2 = times[k + 2] if k + 2 < len(times) else float("nan")
        period = t_k - t_prev
        advance = _interp(rec, t_k, hip) - _interp(rec, t_prev, hip) if k else float("nan")
        phi0, phi1 = _interp(rec, t_k, rec.q[:, PHI0]), _interp(rec, t_k, rec.q[:, PHI1])
        work = float("nan")
        if k:
            sel = (rec.t >= t_prev) & (rec.t < t_k)
            if np.all(np.isfinite(power[sel])):
                work = float(power[sel].sum() * rec.dt)
        in_step = [g for g in gaps if t_k <= g[0][0] < (np.inf if np.isnan(t_next) else t_next)]
        ds = _both(iv[0], iv[1], t_k, t_next) if np.isfinite(t_next) else float("nan")
        j = int(np.ceil(t_k / T - 1e-9))
        section = (section_state(rec, j * T, j % 2 == 1) if j * T <= rec.t[-1]
                   else np.full(7, np.nan))
        row = {
            "step": k, "foot": st.foot, "t_touchdown_s": t_k, "period_s": period,
            "length_m": positions[k + 1] - positions[k], "theta_td_rad": abs(phi0 - phi1) / 2,
            "speed_mps": advance / period if k else float("nan"),
            "stance_s": st.t_off - st.t_on if st.closed else float("nan"),
            "double_support_s": ds,
            "double_support_fraction": ds / (t_next - t_k),
            "duty_factor": _overlap(iv[st.foot], t_k, t_next2) / (t_next2 - t_k)
            if np.isfinite(t_next2) else float("nan"),
            "bounces_per_step": len(in_step),
            "bounce_s": sum(g[0][1] - g[0][0] for g in in_step),
            **_grf_features(rec, st),
            "work_positive_j": work,
            "cost_of_transport": work / (bw * advance) if k and advance > 0 else float("nan"),
            "section_t_s": j * T,
            **{f"s_{n}": float(v) for n, v in zip(SECTION_COLUMNS, section, strict=True)},
            "orbit_distance": float(np.max(np.abs(section - orbit))) if orbit is not None
            else float("nan"),
            "section_change": float(np.max(np.abs(section - prev_section)))
            if prev_section is not None else float("nan"),
        }
        rows.append(row)
        prev_section = section
    table = pd.DataFrame(rows, columns=STEP_COLUMNS[:-1]).astype(
        {c: (int if c in ("step", "foot", "bounces_per_step") else float) for c in STEP_COLUMNS[:-1]})
    table["phase"] = label_steps(table, fell, orbit is not None)
    return table



def on_gait(table: pd.DataFrame, has_orbit: bool) -> np.ndarray:
    """(k,) bool: each step's section state near the orbit, or its period and length near the
    median of the three steps before it."""
    n = len(table)
    ok = np.zeros(n, bool)
    period, length = table["period_s"].to_numpy(), table["length_m"].to_numpy()
    dist = table["orbit_distance"].to_numpy()
    for k in range(n):
        if has_orbit and np.isfinite(dist[k]):
            ok[k] = dist[k] <= ORBIT_TOL
            continue
        if k < 4 or not np.isfinite(period[k]):
            ok[k] = has_orbit and k > 0 and ok[k - 1]
            continue
        ref_p, ref_l = np.median(period[k - 3:k]), np.median(length[k - 3:k])
        ok[k] = abs(period[k] / ref_p - 1) <= PERIOD_TOL and abs(length[k] / ref_l - 1) <= PERIOD_TOL
    return ok


def label_steps(table: pd.DataFrame, fell: bool, has_orbit: bool) -> list[str]:
    """``steady``, ``transient`` or ``fall`` per step (see the module docstring)."""
    ok = on_gait(table, has_orbit)
    labels = ["steady" if o else "transient" for o in ok]
    if fell and ok.any():
        last = int(np.flatnonzero(ok)[-1])
        labels[last + 1:] = ["fall"] * (len(labels) - last - 1)
    elif fell:
        labels = ["fall"] * len(labels)
    return labels


def divergence_step(sections, reference) -> int | None:
    """The first step whose section state (7,) is more than ``DIVERGENCE_TOL`` from the
    reference run's at the same step, or None while every common step agrees."""
    for k, (a, b) in enumerate(zip(sections, reference, strict=False)):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return None
        if np.max(np.abs(a - b)) > DIVERGENCE_TOL:
            return k
    return None
