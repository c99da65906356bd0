"""The self-contained HTML comparison report: one Jinja2 template, the data as JSON in the page.

Plotly's JavaScript is inlined once; the page makes no network request. Every user-supplied
string goes through Jinja's autoescaping (HTML) or :func:`script_json` (inside <script>).
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from jinja2 import Environment, PackageLoader, select_autoescape

import bipedbench
from bipedbench.reports.tolerances import PAPER, SUMMARY_METRICS, VS_REFERENCE, judge


def _sanitize(data: Any) -> Any:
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
    return f"{row.get('engine')}/{row.get('scenario')}/{row.get('contact')}"


def summary_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each trial with every metric, its difference from the reference and the paper, judged."""
    refs = {r["scenario"]: r for r in rows
            if r.get("engine") == "reference" and r.get("contact") == "shared"}
    out = []
    for row in rows:
        ref = refs.get(row.get("scenario"))
        cells = []
        for metric, label in SUMMARY_METRICS:
            value = row.get(metric)
            cell: dict[str, Any] = {"metric": metric, "label": label, "value": value,
                                    "ref_diff": None, "ref_status": "n/a",
                                    "paper_diff": None, "paper_status": "n/a"}
            if ref is not None and ref is not row and metric in VS_REFERENCE:
                tol, kind = VS_REFERENCE[metric]
                cell["ref_diff"], cell["ref_status"] = judge(value, ref.get(metric), tol, kind)
            if metric in PAPER and row.get("scenario") == "level":
                t = PAPER[metric]
                cell["paper_diff"], cell["paper_status"] = judge(value, t.value, t.tol, t.kind)
            cells.append(cell)
        failures = sum(c["ref_status"] == "fail" or c["paper_status"] == "fail" for c in cells)
        out.append({"row": row, "key": trial_key(row), "cells": cells, "failures": failures})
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


def render(
    rows: list[dict[str, Any]], payloads: dict[str, dict[str, Any]], settings: dict[str, Any],
    sweeps: dict[str, Any] | None = None, bench: list[dict[str, Any]] | None = None,
    extra_sections: list[dict[str, Any]] | None = None,
) -> str:
    """The report page as a string."""
    env = Environment(loader=PackageLoader("bipedbench.reports", "templates"),
                      autoescape=select_autoescape(["html", "j2"]))
    template = env.get_template("report.html.j2")
    summary = summary_rows(rows)
    trials = [{"key": trial_key(r), "engine": r.get("engine"), "scenario": r.get("scenario"),
               "contact": r.get("contact"), "status": r.get("status"), "slope": r.get("slope"),
               "payload": payloads.get(trial_key(r), {})} for r in rows]
    data = {"trials": trials, "sweeps": sweeps or {}, "bench": bench or [],
            "rtf": [{"key": trial_key(r), "rtf": r.get("rtf")} for r in rows if r.get("rtf")],
            "human": {"peak_bw": PAPER["grf_peak1_bw"].value,
                      "source": PAPER["grf_peak1_bw"].source}}
    return template.render(
        summary=summary, metrics=SUMMARY_METRICS, paper=PAPER, vs_reference=VS_REFERENCE,
        provenance=provenance(rows, settings), data_json=script_json(data),
        plotly_js=_plotly_js(), scenarios=sorted({str(r.get("scenario")) for r in rows}),
        faults=[r for r in rows if r.get("status") in ("failed", "timeout", "diverged",
                                                        "unavailable", "unsupported")],
        extra_sections=extra_sections or [],
    )


def write_report(out: Path, rows, payloads, settings, **kw) -> Path:
    """Write ``out/index.html`` atomically and return its path."""
    from bipedbench.trial import atomic_write

    html = render(rows, payloads, settings, **kw)
    path = out / "index.html"
    atomic_write(path, lambda p: p.write_text(html, encoding="utf-8"))
    return path
