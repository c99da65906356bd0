"""The stability section: agreement with the reference on its own (coarser) grid, the verdict,
the heat maps' codes, the stand-alone page and the compare report's section (synthetic runs)."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from bipedbench.reports.html import render_stability
from bipedbench.reports.stability import (
    LATE_OUTCOMES,
    basin_agreement,
    cell_code,
    contact_settings,
    heat_maps,
    section,
)
from bipedbench.studies.robustness_tables import ROW_COLUMNS, against_reference, merged

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
STEPS = 10


def basin(engine: str, grid: int, recovers, contact: str = "shared") -> list[dict]:
    """Rows of a grid × grid basin over ±0.02 m/s × ±0.01 rad/s; ``recovers(x, p)`` decides."""
    rows = []
    for p in np.linspace(-0.01, 0.01, grid):
        for x in np.linspace(-0.02, 0.02, grid):
            ok = recovers(x, p)
            rows.append({c: None for c in ROW_COLUMNS} | {
                "engine": engine, "scenario": "level", "contact": contact, "kind": "basin",
                "dxd_mps": float(x), "dphi1d_radps": float(p), "push_mps": 0.0,
                "outcome": "recovered" if ok else "fell", "steps_to_recover": 1 if ok else None,
                "steps_total": 15 if ok else 4})
    return rows


def inside(x, p):
    return abs(x) <= 0.0101 and abs(p) <= 0.0051


def summary_row(engine: str, fwd: float, bwd: float, contact: str = "shared") -> dict:
    info = {"capabilities": ["native_contact"],
            "native_contact": [{"parameter": "c", "expressed": False, "how": "rigid"}]}
    return {"contact_settings": contact_settings(engine, contact, info),
            "engine": engine, "scenario": "level", "contact": contact, "control": "step-to-step",
            "push_fwd_mps": fwd, "push_fwd_ns": 46.4 * fwd, "steps_fwd": 2,
            "push_bwd_mps": bwd, "push_bwd_ns": 46.4 * bwd, "steps_bwd": 3, "push_runs": 14,
            "basin_cells": 0, "basin_recovered": None, "open_loop_max": 3.4,
            "design_open_loop_max": 3.4, "closed_loop_max": 0.35, "steps": STEPS}


def write(out, runs: list[dict], summary: list[dict]) -> None:
    """The two tables as ``bipedbench stability`` writes them (merged into what ``out`` holds)."""
    runs_df = pd.DataFrame(runs, columns=ROW_COLUMNS)
    s = pd.DataFrame(summary)
    for i, r in s.iterrows():
        mine = runs_df[(runs_df.engine == r.engine) & (runs_df.contact == r.contact)]
        s.loc[i, "basin_cells"] = len(mine)
        s.loc[i, "basin_recovered"] = float((mine.outcome == "recovered").mean())
    runs_df = merged(out / "stability.parquet", runs_df)
    s = against_reference(merged(out / "stability_summary.parquet", s), runs_df)
    runs_df.to_parquet(out / "stability.parquet", index=False)
    s.to_parquet(out / "stability_summary.parquet", index=False)


@pytest.fixture
def runs():
    return (basin("reference", 5, inside) + basin("mujoco", 9, inside)
            + basin("dart", 9, lambda x, p: abs(x) <= 0.0151 and abs(p) <= 0.0051)
            + basin("pymunk", 9, lambda x, p: False, contact="native"))


def test_agreement_is_measured_on_the_reference_s_own_cells(runs):
    agree = basin_agreement(pd.DataFrame(runs, columns=ROW_COLUMNS)).set_index("engine")
    assert agree.loc["mujoco", "cells_compared"] == 25  # the 9 × 9 grid holds the 5 × 5 one
    assert agree.loc["mujoco", "basin_agree_ref"] == 1.0
    # DART recovers at |Δẋ| = 0.015 m/s too: the reference's cells there are ±0.01 and ±0.02 only
    assert agree.loc["dart", "basin_agree_ref"] == 1.0
    assert agree.loc["pymunk", "basin_agree_ref"] == pytest.approx(16 / 25)


def test_codes_put_recoveries_first_and_every_outcome_on_one_scale():
    assert [cell_code("recovered", k, STEPS) for k in (0, 4, STEPS)] == [0, 4, STEPS]
    late = [cell_code(o, None, STEPS) for o in LATE_OUTCOMES]
    assert late == list(range(STEPS + 1, STEPS + 1 + len(LATE_OUTCOMES)))
    assert cell_code("timeout", None, STEPS) == cell_code("failed", None, STEPS)


def test_section_verdict_table_and_maps(runs, tmp_path):
    write(tmp_path, runs, [summary_row("reference", 0.010, 0.012), summary_row("mujoco", 0.0102, 0.0119),
                           summary_row("dart", 0.0093, 0.0125),
                           summary_row("pymunk", 0.0, 0.0, contact="native")])
    sec = section(tmp_path)
    [v] = sec["verdicts"]
    assert v["headline"].startswith("level, shared contact: 1 of 2 engines agree")
    assert v["state"] == "differ"
    assert any(f.startswith("dart: push Δ -7.0 %") for f in v["findings"])
    assert any("pymunk native (native, rigid; not expressible: c)" in f for f in v["findings"])
    rows = {r["engine"]: r for r in sec["rows"]}
    assert rows["mujoco"]["ok"] is True and rows["dart"]["ok"] is False
    assert rows["reference"]["ok"] is None and rows["pymunk"]["ok"] is None
    assert rows["mujoco"]["d_fwd"] == "+2.0 %" and rows["mujoco"]["compared"] == 25
    maps = {(m["engine"], m["contact"]): m for m in sec["maps"]}
    assert len(maps[("mujoco", "shared")]["x"]) == 9 and len(maps[("reference", "shared")]["y"]) == 5
    centre = maps[("mujoco", "shared")]["z"][4][4]
    assert centre == 1 and maps[("pymunk", "native")]["z"][0][0] == cell_code("fell", None, STEPS)
    html = render_stability(sec, "bipedbench stability <x>")
    assert 'data-key="dart/level/shared" class="c-fail"' in html
    assert "bipedbench stability &lt;x&gt;" in html


def test_without_a_run_there_is_no_section_and_maps_need_no_summary(runs, tmp_path):
    assert section(tmp_path) is None
    assert len(heat_maps(pd.DataFrame(runs, columns=ROW_COLUMNS), STEPS)) == 4


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here: .ci/run installs Debian's chromium")
def test_heat_maps_render_in_headless_chromium(runs, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extra")
    write(tmp_path, runs, [summary_row("reference", 0.010, 0.012), summary_row("mujoco", 0.0102, 0.0119),
                           summary_row("dart", 0.0093, 0.0125),
                           summary_row("pymunk", 0.0, 0.0, contact="native")])
    page_path = tmp_path / "stability.html"
    page_path.write_text(render_stability(section(tmp_path), "bipedbench stability"))
    errors = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.as_uri())
        page.wait_for_function("window.bbBasinsRendered >= 4", timeout=30000)
        titles = page.eval_on_selector_all(".basin-plot .gtitle", "els => els.map(e => e.textContent)")
        axes = page.eval_on_selector_all(".basin-plot .xtitle", "els => els.map(e => e.textContent)")
        browser.close()
    assert errors == []
    assert sorted(titles)[0].startswith("dart · level · shared:") and len(titles) == 4
    assert all("(m/s)" in a for a in axes)


def test_invocations_merge_by_combination(runs, tmp_path):
    """A reference slice run on its own joins the engines' tables; a rerun replaces its rows."""
    engines = [r for r in runs if r["engine"] != "reference"]
    write(tmp_path, engines, [summary_row("mujoco", 0.0102, 0.0119), summary_row("dart", 0.0093, 0.0125),
                              summary_row("pymunk", 0.0, 0.0, contact="native")])
    assert section(tmp_path)["verdicts"][0]["state"] == "incomplete"
    ref = [r for r in runs if r["engine"] == "reference"]
    write(tmp_path, ref, [summary_row("reference", 0.010, 0.012)])
    write(tmp_path, ref, [summary_row("reference", 0.010, 0.012)])
    table = pd.read_parquet(tmp_path / "stability_summary.parquet").set_index("engine")
    assert sorted(table.index) == ["dart", "mujoco", "pymunk", "reference"]
    assert table.loc["mujoco", "d_ref_fwd_pct"] == pytest.approx(2.0)
    assert table.loc["mujoco", "cells_compared"] == 25
    assert len(pd.read_parquet(tmp_path / "stability.parquet")) == len(runs)
    (tmp_path / "stability.parquet").write_text("not parquet")
    write(tmp_path, ref, [summary_row("reference", 0.010, 0.012)])
    assert len(pd.read_parquet(tmp_path / "stability.parquet")) == len(ref)
