"""The paper's four conclusions, each judged on every level trial of a report.

The paper (§4) concludes that its walker resembles human walking in (1) the step length of its
most stable walk, θ = 0.32 rad at touchdown, (2) a double support of about 20 % of the stride,
(3) the pattern and size of the floor reaction force, and that (4) the kick's amplitude and
period hardly change with the slope (its Fig. 7, from the basic movement). :func:`claims` gives,
per claim, our number in every level trial (each engine, scenario and contact mode), a verdict
per trial, and the claim's verdict: reproduced when every trial that measured it does,
not reproduced when none does, partly otherwise, with the reason when not.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from bipedbench.reports.tolerances import PAPER, judge

#: the human vertical GRF features a stance is judged on (targets: :data:`PAPER`)
GRF_FEATURES = {"grf_impact_bw": "impact", "grf_loading_bw": "loading", "grf_valley_bw": "valley",
                "grf_pushoff_bw": "push-off"}
#: Fig. 7: "hardly changes" = the spread (max − min) / median over the slopes with a value
INVARIANCE = 0.10


@dataclass(frozen=True)
class Entry:
    """One trial's (or one sweep series') number for a claim."""

    who: str  #: engine · scenario · contact, or the sweep series
    ours: str  #: the measured value(s), formatted with units
    verdict: str  #: reproduced, not reproduced, not measured
    why: str = ""  #: what misses, with numbers (or why it was not measured)


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) \
        else None


def level_trials(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trials on level ground (slope 0) that ran, reference first."""
    out = [r for r in rows if r.get("scenario") and _num(r.get("slope")) == 0.0
           and r.get("status") not in ("unavailable", "unsupported", "failed", "timeout")]
    return sorted(out, key=lambda r: (r.get("engine") != "reference", str(r.get("engine")),
                                      str(r.get("scenario")), str(r.get("contact"))))


def _who(row: dict[str, Any]) -> str:
    return f"{row.get('engine')} · {row.get('scenario')} · {row.get('contact')}"


def _unmeasured(row: dict[str, Any]) -> Entry:
    why = row.get("metrics_null_reason") or f"no steady step ({row.get('status')})"
    return Entry(_who(row), "–", "not measured", str(why))


def _bounds(name: str, scale: float = 1.0) -> str:
    """The accepted range of a PAPER target × ``scale``, e.g. ``1–1.3`` or ``≤ 2``."""
    t = PAPER[name]
    if t.kind in ("max", "min"):
        return f"{'≤' if t.kind == 'max' else '≥'} {t.value * scale:g}"
    lo, hi = (t.value * (1 - t.tol), t.value * (1 + t.tol)) if t.kind == "rel" else \
        (t.value - t.tol, t.value + t.tol)
    return f"{lo * scale:.4g}–{hi * scale:.4g}"


def _against(row: dict[str, Any], name: str, scale: float, unit: str) -> Entry:
    """One trial's metric ``name`` against its PAPER target (shown × ``scale`` in ``unit``)."""
    value = _num(row.get(name))
    if value is None:
        return _unmeasured(row)
    t = PAPER[name]
    ok = judge(value, t.value, t.tol, t.kind)[1] == "pass"
    return Entry(_who(row), f"{value * scale:.3g} {unit}", "reproduced" if ok else "not reproduced",
                 "" if ok else f"outside {_bounds(name, scale)} {unit}")


def _grf(row: dict[str, Any]) -> Entry:
    values = {k: _num(row.get(k)) for k in GRF_FEATURES}
    if any(v is None for v in values.values()):
        return _unmeasured(row)
    misses = []
    bounces = _num(row.get("bounces_per_step"))
    if bounces is not None and bounces > 0:
        misses.append(f"{bounces:g} bounces per step (the landing foot lifts off again)")
    for key, v in values.items():
        t = PAPER[key]
        if judge(v, t.value, t.tol, t.kind)[1] != "pass":
            misses.append(f"{GRF_FEATURES[key]} {v:.2f} BW (human {_bounds(key)})")
    ours = ", ".join(f"{GRF_FEATURES[k]} {v:.2f}" for k, v in values.items()) + " BW"
    return Entry(_who(row), ours, "not reproduced" if misses else "reproduced", "; ".join(misses))


def _spread(values: list[float]) -> float:
    mid = sorted(values)[len(values) // 2]
    return (max(values) - min(values)) / abs(mid) if mid else math.inf


def _invariance(series: str, rows: list[dict[str, Any]], span: tuple[float, float]) -> Entry:
    """Fig. 7 for one sweep series: the spread of A and T_step over the slopes with a value."""
    have = [r for r in rows if _num(r.get("A")) is not None and _num(r.get("T_step")) is not None]
    if len(have) < 2:
        reasons = sorted({str(r.get("label")) for r in rows if r.get("label")})
        return Entry(series, "–", "not measured",
                     f"{len(have)} slope(s) with a value; " + ("; ".join(reasons[:2]) or "no rows"))
    slopes = [float(r["slope"]) for r in have]
    a = [float(r["A"]) for r in have]
    t = [float(r["T_step"]) for r in have]
    sa, st = _spread(a), _spread(t)
    ours = (f"A {100 * min(a):.2f}–{100 * max(a):.2f} cm, T_step {min(t):.3f}–{max(t):.3f} s over "
            f"slope {min(slopes):+.3f}…{max(slopes):+.3f} rad ({len(have)} points)")
    misses = [f"{name} spreads {100 * s:.0f} % of its median" for name, s in (("A", sa), ("T_step", st))
              if s > INVARIANCE]
    lo, hi = span
    if min(slopes) > lo + 1e-9 or max(slopes) < hi - 1e-9:
        misses.append(f"covers {min(slopes):+.3f}…{max(slopes):+.3f} of {lo:+.2f}…{hi:+.2f} rad")
    return Entry(series, ours, "not reproduced" if misses else "reproduced", "; ".join(misses))


def _fig7(sweeps: dict[str, Any], family: dict[str, Any] | None) -> list[Entry]:
    """Fig. 7 per series of the stored slope sweep (else the stored tuned family alone)."""
    span = (-0.2, 0.2)
    sweep = (sweeps or {}).get("slope")
    if sweep:
        series: dict[str, list[dict[str, Any]]] = {}
        for r in sweep.get("rows", []):
            name = str(r.get("engine"))
            if name == "basic motion" or name.startswith("tuned family"):
                series.setdefault(name, []).append(r)
        return [_invariance(name, rs, span) for name, rs in sorted(series.items())]
    out = [Entry("basic motion", "–", "not measured",
                 "no slope sweep in this report: run bipedbench sweep slope --out OUT")]
    if family:
        rows = [r for r in family.get("rows", []) if r.get("converged")]
        out.append(_invariance("tuned family (reference)", rows, span))
    return out


def verdict(entries: list[Entry]) -> str:
    """reproduced / not reproduced / partly / not measured over a claim's entries."""
    measured = [e.verdict for e in entries if e.verdict != "not measured"]
    if not measured:
        return "not measured"
    if all(v == "reproduced" for v in measured):
        return "reproduced"
    return "not reproduced" if all(v == "not reproduced" for v in measured) else "partly"


def claims(rows: list[dict[str, Any]], sweeps: dict[str, Any] | None = None,
           family: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The four claims: text, the paper's value, each trial's (or sweep series') entry, verdict."""
    level = level_trials(rows)
    grf = "; ".join(f"{GRF_FEATURES[k]} {_bounds(k)} BW" for k in GRF_FEATURES)
    table = [
        ("step length of the most stable walk",
         f"θ = 0.32 rad at touchdown (§3.1), judged within {_bounds('theta_td_rad')} rad",
         [_against(r, "theta_td_rad", 1.0, "rad") for r in level]),
        ("double support", f"~20 % of the stride (§3.2), judged within "
                           f"{_bounds('double_support_fraction', 100.0)} %",
         [_against(r, "double_support_fraction", 100.0, "%") for r in level]),
        ("floor reaction force", f"human-like double hump (§3.2): one contact per foot per step; "
                                 f"{grf} (Keller et al. 1996)", [_grf(r) for r in level]),
        ("kick parameters against slope (Fig. 7)", f"A and T_step nearly constant over −0.2…+0.2 "
         f"rad (judged: spread ≤ {100 * INVARIANCE:.0f} % of the median)", _fig7(sweeps or {}, family)),
    ]
    return [{"claim": claim, "paper": paper, "entries": entries, "verdict": verdict(entries)}
            for claim, paper, entries in table]


__all__ = ["GRF_FEATURES", "INVARIANCE", "Entry", "claims", "level_trials", "verdict"]
