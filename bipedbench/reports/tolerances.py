"""The one table a report judges results by: tolerances against the reference and the paper."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    """A published value and how close a result must be to it."""

    value: float
    tol: float
    kind: str  #: "rel" (|x/v − 1| ≤ tol), "abs" (|x − v| ≤ tol) or "min" (x ≥ v)
    source: str


#: metric -> tolerance against the reference solver (same scenario, shared contact)
VS_REFERENCE: dict[str, tuple[float, str]] = {
    "steps": (0.0, "abs"),
    "step_period_s": (0.02, "rel"),
    "step_length_m": (0.02, "rel"),
    "speed_mps": (0.02, "rel"),
    "duty_factor": (0.02, "abs"),
    "double_support_fraction": (0.02, "abs"),
    "theta_td_rad": (0.01, "abs"),
    "grf_peak1_bw": (0.02, "rel"),
    "grf_valley_bw": (0.02, "rel"),
    "grf_peak2_bw": (0.02, "rel"),
    "work_positive_j": (0.05, "rel"),
    "cost_of_transport": (0.05, "rel"),
}

#: metric -> the paper's (or the gait literature's) value, DESIGN §5
PAPER: dict[str, Target] = {
    "steps": Target(11, 0, "min", "paper §3.1: eleven continuous steps"),
    "step_period_s": Target(1.035, 0.05, "rel", "paper §3.1: 1.035 s"),
    "theta_td_rad": Target(0.32, 0.03, "abs", "paper §3.1: hip angle 0.32 rad"),
    "double_support_fraction": Target(0.20, 0.05, "abs", "paper §3.2: ~20 % of a stride"),
    "duty_factor": Target(0.61, 0.05, "abs", "human stance 60–62 % of the cycle (Kirtley)"),
    "grf_peak1_bw": Target(1.2, 0.25, "rel", "human vertical GRF peak ~1.2 BW (Keller 1996)"),
    "grf_peak2_bw": Target(1.2, 0.25, "rel", "human vertical GRF peak ~1.2 BW (Keller 1996)"),
}

SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("steps", "steps"),
    ("step_period_s", "step period s"),
    ("step_length_m", "step length m"),
    ("speed_mps", "speed m/s"),
    ("theta_td_rad", "θ at touchdown rad"),
    ("duty_factor", "duty factor"),
    ("double_support_fraction", "double support"),
    ("grf_peak1_bw", "GRF peak 1 BW"),
    ("grf_valley_bw", "GRF valley BW"),
    ("grf_peak2_bw", "GRF peak 2 BW"),
    ("work_positive_j", "slide work J"),
    ("cost_of_transport", "CoT"),
    ("rtf", "real-time factor"),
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
    if kind == "rel":
        if t == 0:
            return None, "n/a"
        d = v / t - 1
        return d, "pass" if abs(d) <= tol else "fail"
    d = v - t
    return d, "pass" if abs(d) <= tol else "fail"
