"""The self-contained HTML comparison report: one Jinja2 template, the data as JSON in the page.

Plotly's JavaScript is inlined once; the page makes no network request. Every user-supplied
string goes through Jinja's autoescaping (HTML) or :func:`script_json` (inside <script>).

The page opens with :func:`verdicts` (do the engines agree with the reference, per scenario ×
contact mode), then the trials (status, steps, falls: the one place a fall is shown), one metric
table per scenario × contact mode (:func:`metric_tables`) and the paper's claims
(:func:`paper_rows`), every Δ judged by :mod:`bipedbench.reports.tolerances`.
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from jinja2 import Environment, PackageLoader, select_autoescape

import bipedbench
from bipedbench.reports.paper import claims
from bipedbench.reports.tolerances import METRICS, PAPER, SUMMARY_METRICS, VS_REFERENCE, Metric, judge

REFERENCE = "reference"
#: metrics of PAPER that are not summary columns
#: the human vertical GRF features (PAPER) and the % of stance each is taken over
HUMAN_GRF = (("grf_loading_bw", 10, 40), ("grf_valley_bw", 35, 65), ("grf_pushoff_bw", 60, 90))
#: sweep column -> axis title with its unit
AXIS_TITLES = {
    "theta": "θ, half inter-leg angle (rad)", "slope": "ground slope (rad)",
    "A": "ankle amplitude A (m)", "T_step": "step period T_step (s)",
    "rate_ratio": "rate ratio (–)", "touchdown_phase": "touchdown phase (fraction of step)",
    "max_multiplier": "largest |Floquet multiplier| (–)",
}


def _sanitize(data: Any) -> Any:
    """The data with every non-finite float as None (JSON has no NaN)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {str(k): _sanitize(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [_sanitize(v) for v in data]
    return data


def script_json(data: Any) -> str:
    """JSON safe to embed in a <script> element (no '</script>', no HTML comment openers)."""
    text = json.dumps(_sanitize(data), allow_nan=False, default=str)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def trial_key(row: dict[str, Any]) -> str:
    """``engine/scenario/contact``: a trial's id in the page and its payload's key."""
    return f"{row.get('engine')}/{row.get('scenario')}/{row.get('contact')}"


def _number(x: object) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _sig(x: float) -> str:
    """A signed difference to two significant digits (no exponent from 100 up)."""
    return f"{x:+.0f}" if abs(x) >= 100 else f"{x:+.2g}"


def _unit(unit: str) -> str:
    """The unit as a suffix ("" for dimensionless)."""
    return "" if unit in ("", "–") else f" {unit}"


def format_delta(diff: float | None, kind: str, unit: str) -> str | None:
    """A difference in one form: % for ``rel`` tolerances, the metric's unit otherwise."""
    if diff is None:
        return None
    return f"{_sig(100 * diff)} %" if kind == "rel" else f"{_sig(diff)}{_unit(unit)}"


def format_tolerance(tol: float, kind: str, unit: str) -> str:
    """A tolerance in the same form as its Δ."""
    if kind == "rel":
        return f"± {100 * tol:g} %"
    if kind == "min":
        return f"≥ {tol:g}{_unit(unit)}"
    if kind == "max":
        return f"≤ {tol:g}{_unit(unit)}"
    return f"± {tol:g}{_unit(unit)}"


def _reference(rows: list[dict[str, Any]], scenario: object) -> dict[str, Any] | None:
    """The yardstick of a scenario: the reference solver's shared-contact trial."""
    return next((r for r in rows if r.get("engine") == REFERENCE and r.get("contact") == "shared"
                 and r.get("scenario") == scenario), None)


def groups(rows: list[dict[str, Any]]) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """(scenario, contact, trials): scenarios in the rows' order, shared before native; skipped
    engines (no scenario) left out."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in rows:
        if r.get("scenario") is not None:
            out.setdefault(str(r["scenario"]), {}).setdefault(str(r.get("contact")), []).append(r)
    return [(s, c, by[c]) for s, by in out.items() for c in sorted(by, key=lambda c: (c != "shared", c))]


def null_reason(row: dict[str, Any]) -> str:
    """Why a trial's metrics are null."""
    return str(row.get("metrics_null_reason") or row.get("reason") or f"status {row.get('status')}")


def metric_cell(row: dict[str, Any], ref: dict[str, Any] | None, metric: Metric) -> dict[str, Any]:
    """One metric of one trial: value, spread and Δ to the reference, judged.

    ``status``: "ref" (the yardstick itself), "pass", "fail", "null" (no value: grey, with the
    reason) or "n/a" (not judged: no tolerance, or no reference value)."""
    value = row.get(metric.name)
    cell: dict[str, Any] = {"metric": metric.name, "value": value, "spread": row.get(f"{metric.name}_spread"),
                            "status": "n/a", "delta": None, "reason": None}
    if not _number(value):
        cell.update(value=None, status="null", reason=null_reason(row))
    elif row is ref:
        cell["status"] = "ref"
    elif ref is not None and metric.name in VS_REFERENCE:
        tol, kind = VS_REFERENCE[metric.name]
        diff, cell["status"] = judge(value, ref.get(metric.name), tol, kind)
        cell["delta"] = format_delta(diff, kind, metric.unit)
    return cell


def _judged() -> list[Metric]:
    """The summary metrics judged against the reference."""
    return [m for m in SUMMARY_METRICS if m.name in VS_REFERENCE]


def _engine_finding(row: dict[str, Any], ref: dict[str, Any], metrics: list[Metric]
                    ) -> tuple[str, bool] | None:
    """What keeps one engine from agreeing with the reference, and whether it is a real
    disagreement (a Δ beyond tolerance, not a missing value); None when it agrees."""
    cells = [metric_cell(row, ref, m) for m in metrics]
    nulls = [m.label for m, c in zip(metrics, cells, strict=True) if c["status"] == "null"]
    who = str(row.get("engine")) + ("" if row.get("status") == "walking" else f" ({row.get('status')})")
    if len(nulls) == len(metrics):
        return f"{who}: {null_reason(row)}", False
    fails = [f"{m.label} ({c['delta']})" for m, c in zip(metrics, cells, strict=True)
             if c["status"] == "fail"]
    parts = [f"differs on {', '.join(fails)}"] if fails else []
    if nulls:
        parts.append(f"null {', '.join(nulls)} ({null_reason(row)})")
    if not parts:
        return None
    agree = sum(c["status"] == "pass" for c in cells)
    return f"{who} agrees on {agree} of {len(metrics)}, " + "; ".join(parts), bool(fails)


def _or_dash(x: object) -> str:
    """``x`` as text, "–" for None."""
    return "–" if x is None else str(x)


def _steady_list(rows: Iterable[dict[str, Any]]) -> str:
    """"engine n, …": the steady steps of each trial."""
    return ", ".join(f"{r.get('engine')} {_or_dash(r.get('steps_steady'))}" for r in rows)


def _headline(agree: int, n: int, scope: str) -> str:
    """"a of n engines agree with the reference on …" (or: only the reference ran)."""
    if n == 0:
        return "only the reference ran"
    verb = "agrees" if n == 1 else "agree"
    return f"{agree} of {n} engine{'s' if n != 1 else ''} {verb} with the reference on {scope}"


def verdict(scenario: str, contact: str, ref: dict[str, Any] | None,
            trials: list[dict[str, Any]]) -> dict[str, Any]:
    """The verdict of one scenario × contact mode (see :func:`verdicts`)."""
    head = f"{scenario} · {contact}: "
    base = {"scenario": scenario, "contact": contact, "engines": len(trials), "agree": 0}
    judged = _judged()
    metrics = [m for m in judged if ref is not None and _number(ref.get(m.name))]
    if not metrics:
        why = ("no reference trial" if ref is None
               else f"the reference has no steady step ({null_reason(ref)})")
        text = f"{head}no verdict: {why}."
        return {**base, "state": "none", "metrics": 0, "headline": text, "findings": [], "steady": "",
                "text": text}
    findings = [f for f in (_engine_finding(r, ref, metrics) for r in trials) if f]
    agree = len(trials) - len(findings)
    scope = f"all {len(metrics)} metrics" if len(metrics) > 1 else "its 1 metric"
    if len(metrics) < len(judged):
        scope += f" ({', '.join(m.label for m in judged if m not in metrics)}: null in the reference)"
    headline, notes = head + _headline(agree, len(trials), scope), [f for f, _ in findings]
    steady = f"steady steps: {_steady_list([ref, *trials])}"
    state = "differ" if any(d for _, d in findings) else "incomplete" if findings else "agree"
    return {**base, "state": state, "agree": agree, "metrics": len(metrics), "headline": headline,
            "findings": notes, "steady": steady, "text": "; ".join([headline, *notes]) + f" ({steady})."}


def verdicts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario × contact mode: how many engines agree with the reference (that scenario's
    shared-contact reference trial) on how many metrics, over how many steady steps each.

    Each item: scenario, contact, state ("agree"; "differ": a Δ beyond tolerance; "incomplete":
    no disagreement, but values missing, e.g. a fall; "none": no reference value),
    engines, agree, metrics (the number compared), headline, findings (what keeps each engine
    from agreeing), steady (the steady steps of each trial) and text (all of it, one sentence)."""
    out = []
    for scenario, contact, trials in groups(rows):
        ref = _reference(rows, scenario)
        out.append(verdict(scenario, contact, ref, [r for r in trials if r is not ref]))
    return out


def metric_tables(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario × contact mode: the reference and each engine (columns) × every summary
    metric (rows), each cell from :func:`metric_cell`."""
    out = []
    for scenario, contact, trials in groups(rows):
        ref = _reference(rows, scenario)
        cols = ([ref] if ref is not None else []) + [r for r in trials if r is not ref]
        lines = []
        for m in SUMMARY_METRICS:
            tol = VS_REFERENCE.get(m.name)
            lines.append({"metric": m, "tolerance": format_tolerance(*tol, m.unit) if tol else "–",
                          "cells": [metric_cell(r, ref, m) for r in cols]})
        out.append({"scenario": scenario, "contact": contact, "lines": lines,
                    "columns": [{"key": trial_key(r), "engine": r.get("engine"), "contact": r.get("contact")}
                                for r in cols]})
    return out


def _metric(name: str) -> Metric:
    """The label and unit of a summary or PAPER metric."""
    return METRICS[name]


def _range(values: list[float]) -> str | None:
    """min – max to four digits (one value when they agree)."""
    if not values:
        return None
    lo, hi = f"{min(values):.4g}", f"{max(values):.4g}"
    return lo if lo == hi else f"{lo} – {hi}"


def _paper_verdict(ref: dict[str, Any] | None, name: str, status: str) -> tuple[str, str | None]:
    """(reproduced / not reproduced / not measured, why not measured) of one PAPER claim."""
    if ref is None:
        return "not measured", "no level reference trial in this report"
    if status == "n/a":
        return "not measured", null_reason(ref)
    if status == "fail" and PAPER[name].kind == "min" and ref.get("status") == "walking":
        return "not measured", "the reference was still walking when the run ended: run longer"
    return ("reproduced" if status == "pass" else "not reproduced"), None


def paper_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each PAPER claim: the published value and source, ours (the reference, level, shared),
    the range over the other level trials, and reproduced (the reference within tolerance)."""
    ref = _reference(rows, "level")
    others = [r for r in rows if r.get("scenario") == "level" and r is not ref]
    out = []
    for name, target in PAPER.items():
        m = _metric(name)
        ours = ref.get(name) if ref is not None else None
        diff, status = judge(ours, target.value, target.tol, target.kind)
        values = [float(r[name]) for r in others if _number(r.get(name))]
        within = sum(judge(v, target.value, target.tol, target.kind)[1] == "pass" for v in values)
        tol = target.value if target.kind in ("min", "max") else target.tol
        verdict, reason = _paper_verdict(ref, name, status)
        out.append({
            "metric": name, "label": m.label, "source": target.source,
            "paper": f"{target.value:g}{_unit(m.unit)}",
            "tolerance": format_tolerance(tol, target.kind, m.unit),
            "ours": ours if _number(ours) else None, "delta": format_delta(diff, target.kind, m.unit),
            "range": _range(values), "within": f"{within} of {len(values)}" if values else None,
            "verdict": verdict, "reason": reason,
        })
    return out


def _git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def provenance(rows: list[dict[str, Any]], settings: dict[str, Any]) -> dict[str, Any]:
    """Versions, machine, date and the run settings, for the report's last section."""
    engines = sorted({(r.get("engine"), r.get("engine_version")) for r in rows
                      if r.get("engine_version")}, key=str)
    return {
        "bipedbench": bipedbench.__version__, "commit": _git_commit(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} · {platform.machine()} · {platform.processor() or '?'} · "
                   f"Python {platform.python_version()} · {platform.platform()}",
        "engines": [{"engine": e, "version": v} for e, v in engines],
        "spec_hashes": sorted({str(r.get("spec_hash")) for r in rows if r.get("spec_hash")}),
        "settings": settings,
    }


def _plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def _plot_data(rows: list[dict[str, Any]], payloads: dict[str, dict[str, Any]],
               sweeps: dict[str, Any] | None, bench: list[dict[str, Any]] | None) -> dict[str, Any]:
    """The JSON the page's plots read."""
    trials = [{"key": trial_key(r), "engine": r.get("engine"), "scenario": r.get("scenario"),
               "contact": r.get("contact"), "status": r.get("status"), "slope": r.get("slope"),
               "payload": payloads.get(trial_key(r), {})} for r in rows]
    human = [{"x": [lo, hi], "y": PAPER[name].value} for name, lo, hi in HUMAN_GRF]
    return {"trials": trials, "sweeps": sweeps or {}, "bench": bench or [],
            "rtf": [{"engine": r.get("engine"), "rtf": r.get("rtf"),
                     "label": f"{r.get('engine')} · {r.get('scenario')} · {r.get('contact')}"}
                    for r in rows if _number(r.get("rtf"))],
            "human": human, "axis_titles": AXIS_TITLES}


def render(
    rows: list[dict[str, Any]], payloads: dict[str, dict[str, Any]], settings: dict[str, Any],
    sweeps: dict[str, Any] | None = None, bench: list[dict[str, Any]] | None = None,
    extra_sections: list[dict[str, Any]] | None = None, stability: dict[str, Any] | None = None,
    family: dict[str, Any] | None = None,
) -> str:
    """The report page as a string (``stability``: :func:`bipedbench.reports.stability.section`;
    ``family``: the stored tuned slope family, Fig. 7's fallback without a slope sweep)."""
    env = Environment(loader=PackageLoader("bipedbench.reports", "templates"),
                      autoescape=select_autoescape(["html", "j2"]))
    template = env.get_template("report.html.j2")
    return template.render(
        verdicts=verdicts(rows), tables=metric_tables(rows), paper=paper_rows(rows),
        claims=claims(rows, sweeps, family),
        trials=rows,
        grf_groups=[(s, c) for s, c, _ in groups(rows)],
        provenance=provenance(rows, settings),
        data_json=script_json(_plot_data(rows, payloads, sweeps, bench)),
        human_source="; ".join(PAPER[name].source for name, _, _ in HUMAN_GRF), plotly_js=_plotly_js(),
        extra_sections=extra_sections or [],
        stability=stability, stability_json=script_json(stability or {}),
    )


def render_stability(stability: dict[str, Any], command: str) -> str:
    """The stand-alone stability page (the report's stability section) as a string."""
    env = Environment(loader=PackageLoader("bipedbench.reports", "templates"),
                      autoescape=select_autoescape(["html", "j2"]))
    return env.get_template("stability.html.j2").render(
        stability=stability, stability_json=script_json(stability), plotly_js=_plotly_js(),
        version=bipedbench.__version__, command=command,
        date=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"))


def write_report(out: Path, rows, payloads, settings, **kw) -> Path:
    """Write ``out/index.html`` atomically and return its path."""
    from bipedbench.core.io import atomic_write

    html = render(rows, payloads, settings, **kw)
    path = out / "index.html"
    atomic_write(path, lambda p: p.write_text(html, encoding="utf-8"))
    return path
