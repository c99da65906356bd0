"""The default comparison: every engine × scenario × contact mode, tabulated side by side."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from bipedbench.engines.registry import describe, entries
from bipedbench.scenarios.scenario import load_scenario
from bipedbench.trial import atomic_write, run_trial, save_trial

ID_COLUMNS = ["engine", "engine_version", "scenario", "contact", "dt", "spec_hash", "status"]
SUMMARY_COLUMNS = [
    "engine", "scenario", "contact", "status", "steps", "step_period_s", "step_length_m",
    "speed_mps", "double_support_fraction", "grf_peak1_bw", "grf_valley_bw", "grf_peak2_bw", "rtf",
]


def _trial(engine: str, scenario_name: str, overrides: list[str], contact: str,
           duration: float | None, out: str) -> dict[str, Any]:
    scen = load_scenario(scenario_name, overrides)
    row, rec = run_trial(engine, scen, contact, None, duration)
    save_trial(Path(out) / "trials" / f"{engine}-{scen.name}-{contact}", row, rec)
    return row


def tidy(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per trial × metric (numeric metrics; status/reason stay in the id columns)."""
    wide = pd.DataFrame(rows)
    for col in ID_COLUMNS:
        if col not in wide:
            wide[col] = None
    metric_cols = [c for c in wide.columns if c not in ID_COLUMNS + ["reason", "duration"]]
    long = wide.melt(id_vars=ID_COLUMNS, value_vars=metric_cols, var_name="metric")
    long["value"] = pd.to_numeric(long["value"], errors="coerce")
    return long


def compare(
    engines: str | None = None, scenarios: str = "level,slope", contacts: str = "shared,native",
    out: Path = Path("reports"), duration: float | None = None, overrides: list[str] | None = None,
    workers: int | None = None,
) -> int:
    """Run the comparison, write ``out/results.parquet`` (+ .csv) and print a summary."""
    t0 = time.perf_counter()
    overrides = overrides or []
    names = engines.split(",") if engines else list(entries())
    infos = {n: describe(n) for n in names}
    skipped = {n: i["reason"] for n, i in infos.items() if not i["available"]}
    runnable = [n for n in names if n not in skipped]
    scen_names = [s for s in scenarios.split(",") if s]
    for s in scen_names:
        load_scenario(s, overrides)  # validate every input before anything runs
    jobs = [(e, s, c) for s in scen_names for e in runnable for c in contacts.split(",")]
    rows: list[dict[str, Any]] = []
    workers = workers or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {
            pool.submit(_trial, e, s, overrides, c, duration, str(out)): (e, s, c)
            for e, s, c in jobs
        }
        for fut in tqdm(as_completed(futures), total=len(futures), desc="compare", unit="trial"):
            e, s, c = futures[fut]
            try:
                rows.append(fut.result())
            except Exception as err:  # noqa: BLE001 - a crashed worker is a result
                rows.append({"engine": e, "scenario": s, "contact": c, "status": "failed",
                             "reason": f"{type(err).__name__}: {err}"})
    for name, reason in skipped.items():
        rows.append({"engine": name, "status": "unavailable", "reason": reason})
    rows.sort(key=lambda r: (str(r.get("scenario")), str(r.get("engine")), str(r.get("contact"))))
    wide = pd.DataFrame(rows)
    long = tidy(rows)
    atomic_write(out / "results.parquet", lambda p: long.to_parquet(p, index=False))
    atomic_write(out / "results.csv", lambda p: wide.to_csv(p, index=False))
    cols = [c for c in SUMMARY_COLUMNS if c in wide]
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(wide[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    for name, reason in skipped.items():
        print(f"skipped {name}: {reason}")
    print(f"wrote {out / 'results.parquet'} and {out / 'results.csv'} "
          f"in {time.perf_counter() - t0:.1f} s wall")
    return 0
