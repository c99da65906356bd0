"""The one table a report judges results by: tolerances against the reference and the paper.

Every headline metric of a trial is a median over its steady steps (see
:mod:`bipedbench.reports.steps`); ``<metric>_spread`` beside it is the interquartile range over
the same steps. A Δ is relative (a fraction, shown as %) for ``rel`` tolerances and absolute (in
the metric's unit) for ``abs`` ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    """A published value and how close a result must be to it."""

    value: float
    tol: float
    kind: str  #: "rel" (|x/v − 1| ≤ tol), "abs" (|x − v| ≤ tol), "min" (x ≥ v) or "max" (x ≤ v)
    source: str


@dataclass(frozen=True)
class Metric:
    """A headline metric: its row key, label and unit."""

    name: str
    label: str
    unit: str


#: metric -> tolerance against the reference solver (same scenario, shared contact law).
#: Shared-mode engines agree per steady step to ~2e-4 in period and length; the tolerances
#: leave room for the engines' first-order time stepping (dt = 1e-4 s), no more.
VS_REFERENCE: dict[str, tuple[float, str]] = {
    "step_period_s": (1e-3, "rel"),
    "step_length_m": (1e-3, "rel"),
    "speed_mps": (2e-3, "rel"),
    "theta_td_rad": (1e-3, "abs"),
    "duty_factor": (5e-3, "abs"),
    "double_support_fraction": (5e-3, "abs"),
    # a fixed-step engine overshoots the Kelvin–Voigt touchdown jump at first order in dt:
    # +1.1 % at dt = 1e-4 s (docs/metrics.md); continuous laws agree to ~1e-4
    "grf_impact_bw": (2e-2, "rel"),
    "grf_loading_bw": (1e-2, "rel"),
    "grf_valley_bw": (1e-2, "rel"),
    "grf_pushoff_bw": (1e-2, "rel"),
    "bounces_per_step": (0.5, "abs"),
    "work_positive_j": (2e-2, "rel"),
    "cost_of_transport": (2e-2, "rel"),
}

#: metric -> the paper's (or the gait literature's) value
PAPER: dict[str, Target] = {
    "steps_total": Target(11, 0, "min", "paper §3.1: eleven continuous steps"),
    "step_period_s": Target(1.035, 0.05, "rel", "paper §3.1: step period 1.035 s"),
    "theta_td_rad": Target(0.32, 0.03, "abs", "paper §3.1: hip angle 0.32 rad"),
    "double_support_fraction": Target(0.20, 0.05, "abs", "paper §3.2: double support ~20 % of a stride"),
    "duty_factor": Target(0.61, 0.05, "abs", "human stance 60–62 % of the cycle (Kirtley)"),
    "grf_impact_bw": Target(2.0, 0.0, "max", "human-like landing: impact peak ≤ 2 BW"),
    "grf_loading_bw": Target(1.15, 0.15, "abs", "human vertical GRF loading peak 1.0–1.3 BW (Keller 1996)"),
    "grf_valley_bw": Target(0.75, 0.15, "abs", "human mid-stance valley 0.6–0.9 BW (Keller 1996)"),
    "grf_pushoff_bw": Target(1.15, 0.15, "abs", "human vertical GRF push-off peak 1.0–1.3 BW (Keller 1996)"),
}

#: the summary table's columns, in order
SUMMARY_METRICS: tuple[Metric, ...] = (
    Metric("step_period_s", "step period", "s"),
    Metric("step_length_m", "step length", "m"),
    Metric("speed_mps", "speed", "m/s"),
    Metric("theta_td_rad", "θ at touchdown", "rad"),
    Metric("duty_factor", "duty factor", "–"),
    Metric("double_support_fraction", "double support", "of stride"),
    Metric("grf_impact_bw", "GRF impact peak", "BW"),
    Metric("grf_loading_bw", "GRF loading peak", "BW"),
    Metric("grf_valley_bw", "GRF mid-stance valley", "BW"),
    Metric("grf_pushoff_bw", "GRF push-off peak", "BW"),
    Metric("bounces_per_step", "bounces per step", "–"),
    Metric("work_positive_j", "slide work per step", "J"),
    Metric("cost_of_transport", "cost of transport", "–"),
    Metric("rtf", "real-time factor", "sim s / wall s"),
)


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def judge(value: object, target: float, tol: float, kind: str) -> tuple[float | None, str]:
    """(difference, "pass"/"fail"/"n/a") of a value against a target."""
    if not (_finite(value) and _finite(target)):
        return None, "n/a"
    v, t = float(value), float(target)  # type: ignore[arg-type]
    if kind == "min":
        return v - t, "pass" if v >= t else "fail"
    if kind == "max":
        return v - t, "pass" if v <= t else "fail"
    if kind == "rel":
        if t == 0:
            return None, "n/a"
        d = v / t - 1
        return d, "pass" if abs(d) <= tol else "fail"
    d = v - t
    return d, "pass" if abs(d) <= tol + 1e-12 * max(1.0, abs(t)) else "fail"  # a bound is in
