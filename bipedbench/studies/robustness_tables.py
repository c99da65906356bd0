"""The stability benchmark's tables: one row per run (:data:`ROW_COLUMNS`), one per combination
(:func:`summarize`), Δ to the reference (:func:`against_reference`), and the merge that lets
several invocations share them (:func:`merged`). Pushes in m/s (and N s), basin fractions 0–1.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from bipedbench.engines.registry import describe
from bipedbench.reports.stability import basin_agreement, contact_settings

#: the columns of OUT/stability.parquet, one row per run
ROW_COLUMNS = [
    "engine", "scenario", "contact", "kind", "push_mps", "impulse_ns", "dxd_mps", "dphi1d_radps",
    "outcome", "steps_to_recover", "steps_total", "status", "reason", "control", "duration_s",
    "wall_s", "cached", "key",
]


def summarize(cs: list[Any], searches: list[Any], rows: list[dict[str, Any]],
              steps: int) -> pd.DataFrame:
    """One row per combination (``cs``: :class:`bipedbench.studies.robustness.Combo`) from its two push
    searches (:class:`bipedbench.studies.robustness.PushSearch`) and its run ``rows``: pushes (m/s, N s),
    basin fraction, multipliers (no Δ yet: :func:`against_reference`)."""
    df = pd.DataFrame(rows, columns=ROW_COLUMNS)
    out = []
    for c in cs:
        fwd, bwd = (next(s for s in searches if s.combo is c and s.sign == sign) for sign in (1, -1))
        mine = df[(df.engine == c.engine) & (df.scenario == c.scenario.name) & (df.contact == c.contact)]
        basin = mine[mine.kind == "basin"]
        m = c.scenario.body.total_mass
        out.append({
            "engine": c.engine, "scenario": c.scenario.name, "contact": c.contact,
            "control": c.scenario.control.kind,
            "push_fwd_mps": fwd.lo, "push_fwd_ns": m * fwd.lo, "steps_fwd": fwd.lo_steps,
            "push_bwd_mps": bwd.lo, "push_bwd_ns": m * bwd.lo, "steps_bwd": bwd.lo_steps,
            "push_runs": fwd.runs + bwd.runs,
            "basin_cells": len(basin),
            "basin_recovered": float((basin.outcome == "recovered").mean()) if len(basin)
            else None,
            "open_loop_max": c.open_loop_max, "design_open_loop_max": c.design_open_loop_max,
            "closed_loop_max": c.closed_loop_max, "steps": steps,
            "contact_settings": contact_settings(c.engine, c.contact, describe(c.engine)),
        })
    return pd.DataFrame(out)


def against_reference(summary: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """``summary`` with Δ to the reference's pushes (%, same scenario) and the basin's agreement
    with the reference's cells (``basin_agree_ref`` over ``cells_compared``)."""
    summary = summary.drop(columns=[c for c in ("d_ref_fwd_pct", "d_ref_bwd_pct", "cells_compared",
                                                "basin_agree_ref") if c in summary])
    for d in ("fwd", "bwd"):
        ref = {r.scenario: getattr(r, f"push_{d}_mps") for r in summary.itertuples()
               if r.engine == "reference"}
        summary[f"d_ref_{d}_pct"] = [
            100 * (p / ref[s] - 1) if ref.get(s) else None
            for p, s in zip(summary[f"push_{d}_mps"], summary.scenario, strict=True)]
    if len(summary):
        summary = summary.merge(basin_agreement(runs), on=["engine", "scenario", "contact"], how="left")
    return summary


COMBO_KEY = ["engine", "scenario", "contact"]


def merged(path: Path, new: pd.DataFrame) -> pd.DataFrame:
    """``new`` with the rows of the table already at ``path`` whose combination it does not hold
    (so the slices of several invocations share one table); a table that does not read back is
    replaced, with a note."""
    if not path.is_file():
        return new
    try:
        old = pd.read_parquet(path)
        keep = ~old.set_index(COMBO_KEY).index.isin(new.set_index(COMBO_KEY).index)
    except (OSError, ValueError, KeyError) as err:
        print(f"note: {path} did not read back ({type(err).__name__}: {err}); replaced")
        return new
    return pd.concat([old[keep], new], ignore_index=True) if keep.any() else new
