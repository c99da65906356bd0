"""The report's stability section: push recovery against the reference, basin heat maps, a verdict.

Reads what ``bipedbench stability`` wrote (``OUT/stability.parquet``, one row per run, and
``OUT/stability_summary.parquet``, one row per engine × scenario × contact mode). Pushes are
changes of the hip's ẋ (m/s) at mid-stance; basin cells are offsets of the section state's ẋ
(m/s) and φ̇1 (rad/s). An engine agrees with the reference (same scenario, shared contact law)
when its largest push in each direction is within ``PUSH_TOL`` of the reference's and its basin
cells' outcome (recovered or not) matches the reference's on at least ``BASIN_AGREE`` of the
cells both ran (matched by their offsets, so a reference on a coarser grid is compared on its
own cells).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

PUSH_TOL = 0.05  #: relative, a push within this of the reference's agrees
BASIN_AGREE = 0.95  #: fraction of shared cells whose outcome must match the reference's
CELL_DECIMALS = 9  #: offsets (m/s, rad/s) are matched rounded to this many decimals
#: heat-map codes after the recovered ones (0 … steps = steps to recover)
LATE_OUTCOMES = ("transient", "stalled", "fell", "failed")
COLORS = {"transient": "#f2c14e", "stalled": "#f08a24", "fell": "#c0392b", "failed": "#7f7f7f"}


def load(out: Path) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """(runs, summary) from ``out``, or None when no stability run wrote there."""
    runs, summary = Path(out) / "stability.parquet", Path(out) / "stability_summary.parquet"
    if not (runs.is_file() and summary.is_file()):
        return None
    return pd.read_parquet(runs), pd.read_parquet(summary)


def _cells(basin: pd.DataFrame) -> pd.Series:
    """Per basin cell (rounded offsets): recovered or not."""
    key = list(zip(basin.dxd_mps.round(CELL_DECIMALS), basin.dphi1d_radps.round(CELL_DECIMALS),
                   strict=True))
    return pd.Series((basin.outcome == "recovered").to_numpy(), index=pd.MultiIndex.from_tuples(key))


def basin_agreement(runs: pd.DataFrame) -> pd.DataFrame:
    """Per engine × scenario × contact: cells compared with the reference's and the fraction that
    match (recovered or not); NaN where the reference has no basin for that scenario."""
    basin = runs[runs.kind == "basin"]
    refs = {s: _cells(g) for s, g in basin[basin.engine == "reference"].groupby("scenario")}
    out = []
    for (e, s, c), g in basin.groupby(["engine", "scenario", "contact"], sort=False):
        ref = refs.get(s)
        mine = _cells(g)
        common = mine.index.intersection(ref.index) if ref is not None else []
        n = len(common)
        agree = float((mine[common] == ref[common]).mean()) if n else float("nan")
        out.append({"engine": e, "scenario": s, "contact": c, "cells_compared": n,
                    "basin_agree_ref": agree})
    return pd.DataFrame(out, columns=["engine", "scenario", "contact", "cells_compared",
                                      "basin_agree_ref"])


def cell_code(outcome: str, steps_to_recover: float | None, steps: int) -> int:
    """The heat map's value of one cell: steps to recover (0 … ``steps``) when recovered, then
    ``steps`` + 1 + the index of the outcome in :data:`LATE_OUTCOMES` (timeouts count as failed)."""
    if outcome == "recovered":
        return int(steps_to_recover or 0)
    late = outcome if outcome in LATE_OUTCOMES else "failed"
    return steps + 1 + LATE_OUTCOMES.index(late)


def colorscale(steps: int) -> list[list[Any]]:
    """One discrete colour scale for every heat map: greens (fast → slow recovery), then the
    late outcomes' colours, over codes 0 … steps + len(LATE_OUTCOMES)."""
    n = steps + 1 + len(LATE_OUTCOMES)
    colors = [f"rgb({int(20 + 150 * k / max(steps, 1))},{int(140 + 80 * k / max(steps, 1))},"
              f"{int(60 + 120 * k / max(steps, 1))})" for k in range(steps + 1)]
    colors += [COLORS[o] for o in LATE_OUTCOMES]
    scale = []
    for k, col in enumerate(colors):
        scale += [[k / n, col], [(k + 1) / n, col]]
    return scale


def _order(engine: str, scenario: str, contact: str) -> tuple:
    """Display order: by scenario, shared before native, the reference first, then by name."""
    return scenario, contact != "shared", engine != "reference", engine


def heat_maps(runs: pd.DataFrame, steps: int) -> list[dict[str, Any]]:
    """Every combination's basin as a plotly heat map (x: Δẋ m/s, y: Δφ̇1 rad/s), codes of
    :func:`cell_code`, one colour scale."""
    basin = runs[runs.kind == "basin"]
    maps = []
    groups = sorted(basin.groupby(["scenario", "contact", "engine"]),
                    key=lambda kv: _order(kv[0][2], kv[0][0], kv[0][1]))
    for (s, c, e), g in groups:
        xs = sorted(g.dxd_mps.round(CELL_DECIMALS).unique())
        ys = sorted(g.dphi1d_radps.round(CELL_DECIMALS).unique())
        z = np.full((len(ys), len(xs)), np.nan)
        text = [["" for _ in xs] for _ in ys]
        for r in g.itertuples():
            i = ys.index(round(r.dphi1d_radps, CELL_DECIMALS))
            j = xs.index(round(r.dxd_mps, CELL_DECIMALS))
            z[i, j] = cell_code(r.outcome, r.steps_to_recover, steps)
            after = "" if r.outcome != "recovered" else f" after {int(r.steps_to_recover or 0)} steps"
            text[i][j] = f"{r.outcome}{after} ({r.steps_total} steps run)"
        maps.append({"engine": e, "scenario": s, "contact": c, "x": xs, "y": ys,
                     "z": [[None if np.isnan(v) else int(v) for v in row] for row in z],
                     "text": text, "recovered": float((g.outcome == "recovered").mean())})
    return maps


def _pct(x: Any) -> str:
    return "–" if x is None or pd.isna(x) else f"{x:+.1f} %"


def _push(mps: Any, ns: Any, steps: Any) -> str:
    if mps is None or pd.isna(mps):
        return "–"
    after = "" if steps is None or pd.isna(steps) else f", back in {int(steps)} steps"
    return f"{mps:.4g} m/s ({ns:.3g} N s{after})"


def contact_settings(engine: str, contact: str, info: dict[str, Any]) -> str:
    """One line on the contact a row ran: the shared law, or the engine's native kind and the
    spec parameters it cannot express (``info``: the registry's description of ``engine``)."""
    if contact == "shared":
        return "shared law (the harness's forces)"
    caps = info.get("capabilities", [])
    kind = "compliant" if "native_compliant" in caps else "rigid"
    missing = [m["parameter"] for m in info.get("native_contact", []) if not m.get("expressed")]
    return f"native, {kind}" + (f"; not expressible: {', '.join(missing)}" if missing else "")


def _agrees(row: dict[str, Any]) -> bool | None:
    """Whether a shared-contact row agrees with the reference (None: nothing to compare)."""
    d = [row.get("d_ref_fwd_pct"), row.get("d_ref_bwd_pct")]
    a = row.get("basin_agree_ref")
    if any(x is None or pd.isna(x) for x in d):
        return None
    push_ok = all(abs(x) <= 100 * PUSH_TOL for x in d)
    if a is None or pd.isna(a):
        return push_ok
    return push_ok and a >= BASIN_AGREE


def verdicts(table: pd.DataFrame) -> list[dict[str, Any]]:
    """Per scenario: how many shared-contact engines agree with the reference, and the native
    rows' pushes beside the reference's."""
    out = []
    for scen, g in table.groupby("scenario", sort=True):
        rows = g.to_dict("records")
        ref = next((r for r in rows if r["engine"] == "reference"), None)
        shared = [r for r in rows if r["contact"] == "shared" and r["engine"] != "reference"]
        findings = []
        if ref is None:
            head = f"{scen}: no reference run, so no Δ (add reference to --engines)"
            state = "incomplete"
        else:
            judged = [(r, _agrees(r)) for r in shared]
            agree = [r["engine"] for r, ok in judged if ok]
            differ = [r for r, ok in judged if ok is False]
            head = (f"{scen}, shared contact: {len(agree)} of {len(shared)} engines agree with the "
                    f"reference (push within {100 * PUSH_TOL:.0f} %, basin on ≥ "
                    f"{100 * BASIN_AGREE:.0f} % of cells)")
            state = "agree" if shared and len(agree) == len(shared) else "differ"
            for r in differ:
                findings.append(
                    f"{r['engine']}: push Δ {_pct(r.get('d_ref_fwd_pct'))} forward, "
                    f"{_pct(r.get('d_ref_bwd_pct'))} backward; basin agreement "
                    f"{_frac(r.get('basin_agree_ref'))} of {int(r.get('cells_compared') or 0)} cells")
            findings.append(
                f"reference: largest push {_push(ref['push_fwd_mps'], ref['push_fwd_ns'], None)} "
                f"forward, {_push(ref['push_bwd_mps'], ref['push_bwd_ns'], None)} backward; "
                f"{_frac(ref.get('basin_recovered'))} of its basin cells recover")
        for r in (r for r in rows if r["contact"] == "native"):
            findings.append(
                f"{r['engine']} native ({r['contact_settings']}): pushes {r['push_fwd_mps']:.4g} / "
                f"{r['push_bwd_mps']:.4g} m/s, {r['control']}")
        out.append({"scenario": scen, "headline": head, "state": state, "findings": findings})
    return out


def _frac(x: Any) -> str:
    return "–" if x is None or pd.isna(x) else f"{100 * x:.0f} %"


def section(out: Path) -> dict[str, Any] | None:
    """The stability section's data (table rows, verdicts, heat maps), or None without a run."""
    loaded = load(out)
    if loaded is None:
        return None
    runs, summary = loaded
    steps = int(summary["steps"].max()) if len(summary) else 10
    table = summary
    rows = []
    records = sorted(table.to_dict("records"),
                     key=lambda r: _order(r["engine"], r["scenario"], r["contact"]))
    for r in records:
        rows.append({
            "engine": r["engine"], "scenario": r["scenario"], "contact": r["contact"],
            "settings": r["contact_settings"], "control": r["control"],
            "forward": _push(r["push_fwd_mps"], r["push_fwd_ns"], r["steps_fwd"]),
            "d_fwd": _pct(r.get("d_ref_fwd_pct")),
            "backward": _push(r["push_bwd_mps"], r["push_bwd_ns"], r["steps_bwd"]),
            "d_bwd": _pct(r.get("d_ref_bwd_pct")),
            "basin": _frac(r.get("basin_recovered")),
            "cells": int(r["basin_cells"] or 0),
            "agree": _frac(r.get("basin_agree_ref")),
            "compared": int(r["cells_compared"]) if not pd.isna(r.get("cells_compared")) else 0,
            "open_loop": _num(r.get("open_loop_max")), "closed_loop": _num(r.get("closed_loop_max")),
            "ok": _agrees(r) if r["contact"] == "shared" and r["engine"] != "reference" else None,
        })
    return {"rows": rows, "verdicts": verdicts(table), "steps": steps,
            "maps": heat_maps(runs, steps), "colorscale": colorscale(steps),
            "zmax": steps + len(LATE_OUTCOMES),
            "late": [{"outcome": o, "color": COLORS[o]} for o in LATE_OUTCOMES]}


def _num(x: Any) -> str:
    return "–" if x is None or pd.isna(x) else f"{x:.3g}"
