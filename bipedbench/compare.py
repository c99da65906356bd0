"""The default comparison: every engine × scenario × contact mode, tabulated and reported.

Writes under ``out`` (default ``reports/``): ``index.html`` (self-contained report),
``results.parquet`` (tidy: one row per trial × metric), ``results.csv`` (one row per trial,
with ``--csv``), and per trial ``trials/<engine>-<scenario>-<contact>/`` with the trajectory.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

import bipedbench
from bipedbench.engines.base import CONTACT_MODES
from bipedbench.engines.registry import describe, entries, get_engine
from bipedbench.errors import SpecError
from bipedbench.parallel import default_workers, run_tasks
from bipedbench.reports.html import trial_key, write_report
from bipedbench.reports.payload import plot_payload
from bipedbench.scenarios.scenario import Scenario, load_scenario, resolve_scenario
from bipedbench.spec import spec_hash
from bipedbench.sweeps import stored_sweeps
from bipedbench.trial import atomic_write, run_trial, save_trial, trajectory_digest

DETERMINISM_S = 0.5  #: s, length of the two runs that measure each engine's determinism
ID_COLUMNS = ["engine", "engine_version", "scenario", "contact", "dt", "spec_hash", "status"]
SUMMARY_COLUMNS = [
    "engine", "scenario", "contact", "status", "steps", "step_period_s", "step_length_m",
    "speed_mps", "double_support_fraction", "grf_peak1_bw", "grf_valley_bw", "grf_peak2_bw", "rtf",
]


def trial_folder(out: Path, engine: str, scen: Scenario, contact: str) -> Path:
    """The cache folder of one trial: named by what it is and by the hash of everything it depends on.

    The hash covers the resolved scenario (spec, ground, contact law, gait, duration, dt), the
    engine and its version, the contact mode and the bipedbench version.
    """
    try:
        version = get_engine(engine).engine_version()
    except Exception:  # noqa: BLE001 - an unavailable engine still gets a folder for its row
        version = "unavailable"
    key = spec_hash(scen, engine, version, contact, bipedbench.__version__)
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{engine}-{scen.name}-{contact}")[:80]
    return out / "trials" / f"{safe}-{key}"


def _trial(engine: str, scenario_name: str, overrides: list[str], contact: str,
           duration: float | None, out: str, force: bool, gait: str = "auto",
           ) -> tuple[dict[str, Any], dict[str, Any]]:
    """One trial in a worker: its result row and plot payload, from the cache when finished before."""
    scen = resolve_scenario(scenario_name, overrides, engine, contact, gait)
    if duration is not None:
        scen = scen.with_overrides({"duration": duration})
    folder = trial_folder(Path(out), engine, scen, contact)
    done = folder / "result.json"
    if done.exists() and (folder / "plots.json").exists() and not force:
        row = json.loads(done.read_text())
        return {**row, "cached": True}, json.loads((folder / "plots.json").read_text())
    row, rec = run_trial(engine, scen, contact)
    payload = plot_payload(rec) if rec is not None else {}
    atomic_write(folder / "plots.json", lambda p: p.write_text(json.dumps(payload)))
    save_trial(folder, row, rec)  # result.json is written last: it marks the trial finished
    return {**row, "cached": False}, payload


def _determinism(engine: str, contact: str, out: str, force: bool) -> dict[str, Any]:
    """Two identical short runs of the level gait, compared bit for bit (measured, then cached
    with the trials: the key covers the engine's version)."""
    scen = load_scenario("level").with_overrides({"duration": DETERMINISM_S})
    path = trial_folder(Path(out), engine, scen, contact).with_suffix(".determinism.json")
    if path.exists() and not force:
        return json.loads(path.read_text())
    result = _measure_determinism(engine, contact, scen)
    atomic_write(path, lambda p: p.write_text(json.dumps(result)))
    return result


def _measure_determinism(engine: str, contact: str, scen: Scenario) -> dict[str, Any]:
    digests = []
    for _ in range(2):
        row, rec = run_trial(engine, scen, contact)
        if rec is None:
            return {"engine": engine, "contact": contact, "identical": None,
                    "detail": row.get("reason")}
        digests.append(trajectory_digest(rec))
    return {"engine": engine, "contact": contact, "identical": digests[0] == digests[1],
            "detail": f"two {DETERMINISM_S:g} s runs; sha256 {digests[0][:12]}"
                      + ("" if digests[0] == digests[1] else f" vs {digests[1][:12]}")}


def tidy(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per trial × numeric metric (status and reason stay with the trial's id)."""
    wide = pd.DataFrame(rows)
    for col in [*ID_COLUMNS, "reason"]:
        if col not in wide:
            wide[col] = None
    metric_cols = [c for c in wide.columns if c not in [*ID_COLUMNS, "reason", "duration"]]
    long = wide.melt(id_vars=[*ID_COLUMNS, "reason"], value_vars=metric_cols, var_name="metric")
    long["value"] = pd.to_numeric(long["value"], errors="coerce")
    return long


def compare(
    engines: str | None = None, scenarios: str = "level,slope", contacts: str = "shared,native",
    out: Path = Path("reports"), duration: float | None = None, overrides: list[str] | None = None,
    workers: int | None = None, csv: bool = False, force: bool = False,
    timeout: float | None = 900.0, executor: str = "local", scheduler: str | None = None,
    gait: str = "auto",
) -> int:
    """Run the comparison and write the report; returns the exit status."""
    t0 = time.perf_counter()
    out = Path(out)
    overrides = overrides or []
    names = engines.split(",") if engines else list(entries())
    infos = {n: describe(n) for n in names}
    skipped = {n: i["reason"] for n, i in infos.items() if not i["available"]}
    runnable = [n for n in names if n not in skipped]
    scen_names = [s for s in scenarios.split(",") if s]
    modes = [c for c in contacts.split(",") if c]
    for c in modes:
        if c not in CONTACT_MODES:
            raise SpecError("--contact", c, f"must be among {', '.join(CONTACT_MODES)}")
    # the reference has the shared law only: it is the yardstick, not a native-contact engine
    jobs = [(e, s, c) for s in scen_names for e in runnable for c in modes
            if not (e == "reference" and c != "shared")]
    for s in scen_names:
        load_scenario(s, overrides)  # validate every input before anything runs
    for e, s, c in jobs:
        resolve_scenario(s, overrides, e, c, gait)  # and every gait file it will use
    rows: list[dict[str, Any]] = []
    payloads: dict[str, dict[str, Any]] = {}
    workers = workers or default_workers()
    tasks = [(e, s, overrides, c, duration, str(out), force, gait) for e, s, c in jobs]
    outcomes = run_tasks(_trial, tasks, workers, timeout, executor, scheduler)
    for index, status, value in tqdm(outcomes, total=len(tasks), desc="compare", unit="trial"):
        e, s, c = jobs[index]
        if status == "ok":
            row, payload = value
        else:  # the worker crashed, hung or raised: the fault is the result
            row = {"engine": e, "scenario": s, "contact": c, "status": status, "reason": value}
            payload = {}
        rows.append(row)
        payloads[trial_key(row)] = payload
    det_jobs = [(e, c) for e in runnable for c in modes if not (e == "reference" and c != "shared")]
    determinism = []
    det_tasks = [(e, c, str(out), force) for e, c in det_jobs]
    for index, status, value in run_tasks(_determinism, det_tasks, workers, timeout, executor,
                                          scheduler):
        e, c = det_jobs[index]
        determinism.append(value if status == "ok" else
                           {"engine": e, "contact": c, "identical": None, "detail": value})
    determinism.sort(key=lambda d: (d["engine"], d["contact"]))
    for name, reason in skipped.items():
        rows.append({"engine": name, "scenario": None, "contact": None, "status": "unavailable",
                     "reason": reason})
    rows.sort(key=lambda r: (str(r.get("scenario")), r.get("engine") != "reference",
                             str(r.get("engine")), str(r.get("contact"))))
    wide = pd.DataFrame(rows)
    atomic_write(out / "results.parquet", lambda p: tidy(rows).to_parquet(p, index=False))
    if csv:
        atomic_write(out / "results.csv", lambda p: wide.to_csv(p, index=False))
    settings = {
        "engines": [i for i in infos.values() if i["available"]],
        "scenarios": ", ".join(scen_names), "contact modes": ", ".join(modes),
        "overrides": ", ".join(overrides) or "none",
        "duration": f"{duration} s" if duration else "each scenario's own",
        "workers": workers, "gaits": gait,
    }
    det_section = {
        "id": "determinism", "title": "Determinism (measured)",
        "note": "Each engine and contact mode ran the level gait twice in this comparison; "
                "identical means the recorded trajectories are bit for bit the same.",
        "header": ["engine", "contact", "bit-identical", "detail"],
        "rows": [[d["engine"], d["contact"],
                  {True: "yes", False: "NO", None: "not measured"}[d["identical"]], d["detail"]]
                 for d in determinism],
    }
    sections = [det_section]
    if (out / "compass.json").exists():  # written by `bipedbench validate compass`
        from bipedbench.validation.compass import compass_report_section

        sections.append(compass_report_section(out / "compass.json"))
    report = write_report(out, rows, payloads, settings, extra_sections=sections,
                          sweeps=stored_sweeps(out))
    cols = [c for c in SUMMARY_COLUMNS if c in wide]
    with pd.option_context("display.width", 220, "display.max_columns", 30):
        print(wide[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for name, reason in skipped.items():
        print(f"skipped {name}: {reason}")
    print(f"report: {report}")
    print(f"compare wall time: {time.perf_counter() - t0:.1f} s")
    return 0
