"""The metric registry (key, label, unit, step-table column, tolerance against the reference)
and the paper's targets: the one table a report judges results by.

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
    """A metric of a trial's result row: its key, label and unit; the step-table column it is
    the steady median of (None: not a step median); its tolerance against the reference solver
    (same scenario, shared contact law: (tol, "rel" | "abs"), None: not judged against it); and
    whether the summary table shows it."""

    name: str
    label: str
    unit: str
    column: str | None = None
    vs_reference: tuple[float, str] | None = None
    summary: bool = True


#: every metric, in the order the result rows and the summary table list them. The tolerances
#: against the reference: shared-mode engines agree per steady step to ~2e-4 in period and
#: length; the tolerances leave room for the engines' first-order time stepping (dt = 1e-4 s),
#: no more.
METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("step_period_s", "step period", "s", "period_s", (1e-3, "rel")),
    Metric("step_length_m", "step length", "m", "length_m", (1e-3, "rel")),
    Metric("speed_mps", "speed", "m/s", "speed_mps", (2e-3, "rel")),
    Metric("theta_td_rad", "θ at touchdown", "rad", "theta_td_rad", (1e-3, "abs")),
    Metric("duty_factor", "duty factor", "–", "duty_factor", (5e-3, "abs")),
    Metric("double_support_fraction", "double support", "of stride", "double_support_fraction",
           (5e-3, "abs")),
    # a fixed-step engine overshoots the Kelvin–Voigt touchdown jump at first order in dt:
    # +1.1 % at dt = 1e-4 s (docs/metrics.md); continuous laws agree to ~1e-4
    Metric("grf_impact_bw", "GRF impact peak", "BW", "grf_impact_bw", (2e-2, "rel")),
    Metric("grf_loading_bw", "GRF loading peak", "BW", "grf_loading_bw", (1e-2, "rel")),
    Metric("grf_valley_bw", "GRF mid-stance valley", "BW", "grf_valley_bw", (1e-2, "rel")),
    Metric("grf_pushoff_bw", "GRF push-off peak", "BW", "grf_pushoff_bw", (1e-2, "rel")),
    Metric("grf_impact_n_bw", "normal GRF impact peak", "BW", "grf_impact_n_bw", summary=False),
    Metric("grf_loading_n_bw", "normal GRF loading peak", "BW", "grf_loading_n_bw", summary=False),
    Metric("grf_valley_n_bw", "normal GRF mid-stance valley", "BW", "grf_valley_n_bw",
           summary=False),
    Metric("grf_pushoff_n_bw", "normal GRF push-off peak", "BW", "grf_pushoff_n_bw",
           summary=False),
    Metric("bounces_per_step", "bounces per step", "–", "bounces_per_step", (0.5, "abs")),
    Metric("work_positive_j", "slide work per step", "J", "work_positive_j", (2e-2, "rel")),
    Metric("cost_of_transport", "cost of transport", "–", "cost_of_transport", (2e-2, "rel")),
    Metric("rtf", "real-time factor", "sim s / wall s"),
    Metric("steps_total", "continuous steps", "steps", summary=False),
)}

#: metric -> its tolerance against the reference solver (the judged metrics of METRICS)
VS_REFERENCE: dict[str, tuple[float, str]] = {
    m.name: m.vs_reference for m in METRICS.values() if m.vs_reference is not None}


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

#: the summary table's rows, in order
SUMMARY_METRICS: tuple[Metric, ...] = tuple(m for m in METRICS.values() if m.summary)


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
