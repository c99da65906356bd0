"""The compass-gait validation's report section (``reports.html.render(extra_sections=...)``).

The section's main table is the published cycle and each engine's periodic gait on the shared
contact law, then (when measured) on the engine's own contact, then the stiffness sweep; its
``tables`` add each engine's period-doubling slope against the rigid model's, and its
``figure`` (a Plotly figure: ``data`` and ``layout``) is the bifurcation diagram, θ at impact
against the downhill slope.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bipedbench.scenarios.scenario import load_scenario
from bipedbench.studies.validation.compass import (
    DOUBLING_TOLERANCE,
    POST_TOLERANCE,
    RIGID,
    SCENARIO,
    TOLERANCE,
)
from bipedbench.studies.validation.compass_doubling import BEYOND_DEG, MARGIN_TOL, STEP_DEG
from bipedbench.studies.validation.compass_map import CONVERGED
from bipedbench.studies.validation.compass_native import CLEARANCE, NATIVE_FOOT_RADIUS
from bipedbench.studies.validation.rigid_compass import PUBLISHED, SLOPE_DEG, RigidCompass, RigidCycle


def _fmt(v: Any, spec: str = ".4f") -> str:
    if isinstance(v, (int, float)) and math.isfinite(v):
        return format(v, spec)
    return "—"


def _pct(v: Any) -> str:
    return f"{100 * v:+.2f} %" if isinstance(v, (int, float)) and math.isfinite(v) else "—"


#: the main table's row order by kind: shared-law cycles, native cycles, the stiffness sweep
KIND_ORDER = {"cycle": 0, "native": 1, "sweep": 2}
LABEL = {"cycle": "", "native": " (native)", "sweep": " (sweep)"}


def _mults(row: dict[str, Any], n: int = 3) -> str:
    ms = row.get("multipliers") or []
    return ", ".join(f"{complex(*m):.3f}".strip("()") for m in ms[:n]) or "—"


def compass_report_section(results: list[dict[str, Any]] | str | Path | None = None
                           ) -> dict[str, Any]:
    """The report section (``{"id", "title", "note", "header", "rows", "tables", "figure"}``)
    for ``reports.html.render(extra_sections=[...])``: the published model's cycle and each
    engine's periodic gait beside it, then the stiffness sweep; the period-doubling table and
    figure (:func:`doubling_table`, :func:`bifurcation_figure`; none without doubling rows).
    ``results`` is the list from :func:`run_compass_validation` or the path of its
    ``compass.json``."""
    if results is None or isinstance(results, (str, Path)):
        path = Path(results or "reports/compass.json")
        results = json.loads(path.read_text())["rows"]
    base = load_scenario(SCENARIO)
    pub = RigidCompass.published(base.ground.slope).limit_cycle()
    spec_rigid = RigidCompass.from_spec(base.body, base.ground.slope).limit_cycle()
    header = ["engine", "k (N/m)", "step period (s)", "Δ period", "θ at impact (rad)", "Δ θ",
              "φ̇ trailing / landing after impact (rad/s)", "Δ φ̇ (rigid)", "impact (ms)",
              "Floquet multipliers (largest)", "max |λ|", "Δ λ (rigid)", "orbit residual",
              "result"]

    def rigid_row(name: str, c: RigidCycle, what: str) -> list[str]:
        return [name, "rigid", _fmt(c.period), _pct(c.period / pub.period - 1), _fmt(c.theta),
                _pct(c.theta / pub.theta - 1), f"{c.post[2]:.3f} / {c.post[3]:.3f}", "—", "0",
                ", ".join(f"{m:.3f}".strip("()") for m in c.multipliers),
                _fmt(c.max_multiplier, ".3f"), "—", _fmt(c.residual, ".1e"), what]

    def result(r: dict[str, Any]) -> str:
        if r.get("status") in ("unavailable", "failed", "skipped"):
            return str(r["status"]) + (f": {r['reason']}" if r.get("reason") else "")
        if not r.get("converged"):
            res, why = r.get("residual"), f" ({r['reason']})" if r.get("reason") else ""
            if r.get("kind") != "native":
                return f"no periodic gait (residual > {CONVERGED:g})"
            if _fmt(res) == "—":  # not one step of the map
                return "not converged, no step" + why
            return f"not converged, residual {_fmt(res, '.1e')}{why}"
        return "within the tolerances" if r.get("pass") else "off by more than a tolerance"

    rows = [rigid_row("published model (Goswami et al. 1998)", pub, "the yardstick"),
            rigid_row("rigid, exactly this spec", spec_rigid, "rigid model, no engine")]
    unique = {(KIND_ORDER[r["kind"]], str(r.get("engine")), float(r.get("k") or 0)): r
              for r in results if r.get("kind") in KIND_ORDER}
    for _, r in sorted(unique.items(), key=lambda item: item[0]):
        post = r.get("post_rates") or (math.nan, math.nan)
        post_rel = r.get("post_rates_rel") or (None, None)
        rows.append([
            r.get("engine", "?") + LABEL[r["kind"]],
            "native" if r["kind"] == "native" else _fmt(r.get("k"), ".0e"),
            _fmt(r.get("period")), _pct(r.get("period_rel")),
            _fmt(r.get("theta")), _pct(r.get("theta_rel")),
            f"{_fmt(post[0], '.3f')} / {_fmt(post[1], '.3f')}",
            f"{_pct(post_rel[0])} / {_pct(post_rel[1])}",
            _fmt(1e3 * r["impact_duration"], ".1f") if r.get("impact_duration") else "—",
            _mults(r), _fmt(r.get("max_multiplier"), ".3f"), _fmt(r.get("multiplier_gap"), ".3f"),
            _fmt(r.get("residual"), ".1e"), result(r),
        ])
    note = (f"Passive compass gait, {SLOPE_DEG:g}° downhill, m_H = 10 kg, m = 5 kg, a = b = 0.5 m. "
            f"Published values: {PUBLISHED['values_note']}. Source: {PUBLISHED['source']}. "
            "Engines: shared contact law (stiff, restitution ≈ 0, a foot may touch down only "
            "ahead of the other: the scuffing treatment; each touchdown releases the trailing "
            "foot, as the rigid model assumes), dt = 1e-4 s; periodic gait by "
            "shooting on the touchdown section; θ = half inter-leg angle at touchdown; rates "
            "after impact taken when the landing foot has stopped; Δ period and Δ θ relative to "
            "the published model, Δ φ̇ relative and Δ λ (the largest distance between the three "
            "largest multipliers) absolute against the rigid model of exactly this spec (Δ φ̇ "
            "against its rates at the same time after the touchdown: its post-impact state "
            "carried by its swing flow over the impact's duration); "
            f"result: within the tolerances when |Δ period|, |Δ θ| ≤ {100 * TOLERANCE:g} % and "
            f"|Δ φ̇| ≤ {100 * POST_TOLERANCE:g} % on an orbit of residual ≤ {CONVERGED:g} (the "
            "largest component of the section state's return error). Sweep rows: the same gait "
            "at other stiffnesses (damping ∝ √k), up to the stiffest one at which dt = 1e-4 "
            "holds the engine. Native rows (bipedbench validate compass --native): the engine's "
            "own contact (DART's LCP and pymunk's impulses rigid, MuJoCo, PyBullet and Drake "
            f"compliant, each mapping the scenario's contact its own way), point feet "
            f"({1e3 * NATIVE_FOOT_RADIUS:g} mm spheres) and, instead of the touchdown rule, the "
            f"swing foot retracted {1e3 * CLEARANCE:g} mm on its 1 g ankle slide at mid-swing; "
            "touchdown and lift-off read from the engine's ground force; reported as found, "
            f"converged only at a residual ≤ {CONVERGED:g}.")
    doubling = [r for r in results if r.get("kind") == "doubling"]
    return {"id": "compass-gait", "title": "Validation: the passive compass gait (published)",
            "note": note, "header": header, "rows": rows,
            "tables": [doubling_table(doubling)] if doubling else [],
            "figure": bifurcation_figure(doubling) if doubling else None}


def _num(v: Any) -> float | None:
    """A finite number as float, anything else None (the figure is JSON)."""
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def _rigid(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return next((r for r in rows if r.get("engine") == RIGID), {})


def doubling_table(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The period-doubling table (``{"note", "header", "rows"}``) of the doubling rows: the
    rigid models' slopes, then each engine's with Δ against the published model's."""
    rigid = _rigid(rows)
    ref = rigid.get("slope_deg")
    header = ["model / engine", "period doubling at (° downhill)", "Δ slope (published rigid)",
              "period two at (°)", "θ at its two impacts (rad)", "period-two max |λ|",
              "period-one cycles solved", "result"]

    def rel(v: Any) -> str:
        return _pct(v / ref - 1) if _num(v) is not None and _num(ref) else "—"

    p2 = next((p for p in rigid.get("period_two", []) if p["slope_deg"] >= (ref or 0) + BEYOND_DEG
               - 1e-9), {})
    out = [["published model (rigid)", _fmt(ref, ".3f"), "—", _fmt(p2.get("slope_deg"), ".3f"),
            " / ".join(_fmt(v) for v in p2.get("thetas", [])) or "—",
            _fmt(p2.get("max_multiplier"), ".3f"), "bisection",
            "the yardstick" if rigid.get("status") == "ok" else str(rigid.get("reason", "—"))],
           ["rigid, exactly this spec", _fmt(rigid.get("spec_slope_deg"), ".3f"),
            rel(rigid.get("spec_slope_deg")), "—", "—", "—", "bisection", "rigid model, no engine"]]
    for r in rows:
        if r.get("engine") == RIGID:
            continue
        two = r.get("period_two") or {}
        result = (f"within {100 * DOUBLING_TOLERANCE:g} %" if r.get("pass") else
                  f"{r.get('status')}: {r.get('reason')}" if r.get("status") != "ok" else
                  f"off by more than {100 * DOUBLING_TOLERANCE:g} %")
        out.append([r.get("engine", "?"), _fmt(r.get("slope_deg"), ".3f"), rel(r.get("slope_deg")),
                    _fmt(two.get("slope_deg"), ".3f"),
                    " / ".join(_fmt(v) for v in two.get("thetas", [])) or "—",
                    _fmt(two.get("max_multiplier"), ".3f"), str(len(r.get("points", []))), result])
    note = ("Period doubling: the period-one gait continued in slope from "
            f"{SLOPE_DEG:g}° (engines: steps of {STEP_DEG:g}°, then bisection and false position "
            f"on 1 + the most negative real Floquet multiplier until it is within {MARGIN_TOL:g} "
            "of 0; the rigid models: bisection) doubles where that multiplier crosses −1. Engines "
            "at the scenario's contact (shared law, the cycle rows' k), every cycle to a residual "
            f"≤ {CONVERGED:g}. Period two: the fixed point of the two-step map {BEYOND_DEG:g}° "
            "past the doubling. Result: within the tolerance when |Δ slope| ≤ "
            f"{100 * DOUBLING_TOLERANCE:g} % and the period-two cycle is found.")
    return {"note": note, "header": header, "rows": out}


#: the engines' marker colours in the bifurcation figure, in the rows' order
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def bifurcation_figure(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The bifurcation diagram (a Plotly figure): θ at impact (rad) against the downhill slope
    (deg): the published rigid model's period-one branch (solid where stable, dotted past the
    doubling) and period-two branch from the doubling on; each engine's period-one cycles
    (circles), its doubling (a diamond, θ linear between its cycles) and period-two cycle."""
    rigid = _rigid(rows)
    branch = rigid.get("branch", [])
    fork = ([{"slope_deg": rigid["slope_deg"], "theta": rigid["cycle"]["theta_rad"]}]
            if rigid.get("cycle") else [])
    data: list[dict[str, Any]] = []
    for name, pts, dash in (("stable", [p for p in branch if p["margin"] > 0] + fork, "solid"),
                            ("unstable", fork + [p for p in branch if p["margin"] <= 0], "dot")):
        data.append({"x": [_num(p["slope_deg"]) for p in pts], "y": [_num(p["theta"]) for p in pts],
                     "name": f"rigid model, period one ({name})", "mode": "lines",
                     "line": {"color": "#444", "dash": dash}})
    two = rigid.get("period_two", [])
    for i in (0, 1):
        half = [(p["slope_deg"], sorted(p["thetas"])[i]) for p in two]
        half = [(f["slope_deg"], f["theta"]) for f in fork] + half
        data.append({"x": [_num(x) for x, _ in half], "y": [_num(y) for _, y in half],
                     "name": "rigid model, period two", "legendgroup": "rigid-2", "mode": "lines",
                     "showlegend": i == 0, "line": {"color": "#444", "dash": "dash"}})
    engines = [r for r in rows if r.get("engine") != RIGID]
    for r, color in zip(engines, COLORS * (1 + len(engines) // len(COLORS)), strict=False):
        name = str(r.get("engine"))
        pts = sorted(r.get("points", []), key=lambda p: p["slope_deg"])
        marker = {"color": color, "size": 8}
        data.append({"x": [_num(p["slope_deg"]) for p in pts], "y": [_num(p["theta"]) for p in pts],
                     "name": f"{name}, period one", "legendgroup": name, "mode": "markers",
                     "marker": {**marker, "symbol": "circle-open"}})
        if _num(r.get("slope_deg")) is not None and pts:
            theta = float(np.interp(r["slope_deg"], [p["slope_deg"] for p in pts],
                                    [p["theta"] for p in pts]))
            data.append({"x": [r["slope_deg"]], "y": [theta], "name": f"{name}, doubling",
                         "legendgroup": name, "mode": "markers", "showlegend": False,
                         "marker": {**marker, "symbol": "diamond", "size": 10}})
        p2 = r.get("period_two") or {}
        if p2.get("converged"):
            data.append({"x": [_num(p2["slope_deg"])] * 2, "y": [_num(v) for v in p2["thetas"]],
                         "name": f"{name}, period two", "legendgroup": name, "mode": "markers",
                         "marker": {**marker, "symbol": "x"}})
    layout = {"title": {"text": "compass gait: half inter-leg angle at impact vs slope"},
              "xaxis": {"title": {"text": "downhill slope (deg)"}},
              "yaxis": {"title": {"text": "θ at impact (rad)"}}}
    return {"data": data, "layout": layout}

