"""The default comparison: every engine × scenario × contact mode, tabulated and reported.

Writes under ``out`` (default ``reports/``): ``index.html`` (self-contained report),
``results.parquet`` (tidy: one row per trial × metric), ``results.csv`` (one row per trial,
with ``--csv``), and per trial ``trials/<engine>-<scenario>-<contact>/`` with the trajectory.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

import bipedbench
from bipedbench.core.errors import BipedbenchError, EngineUnavailable, SpecError
from bipedbench.core.io import atomic_write, safe_name
from bipedbench.core.spec import spec_hash
from bipedbench.engines.base import CONTACT_MODES
from bipedbench.engines.registry import describe_all, entries, get_engine
from bipedbench.reports.html import trial_key, write_report
from bipedbench.reports.payload import plot_payload
from bipedbench.reports.stability import section as stability_section
from bipedbench.reports.steps import DIVERGENCE_TOL, STEP_COLUMNS, divergence_step
from bipedbench.runner.cache import load_determinism, load_trial, store_determinism, store_trial, transient
from bipedbench.runner.parallel import default_workers, run_tasks
from bipedbench.runner.trial import run_trial, trajectory_digest
from bipedbench.scenarios import DEFAULT_SCENARIOS
from bipedbench.scenarios.gait_file import control_note
from bipedbench.scenarios.scenario import (
    Scenario,
    check_unique_names,
    load_scenario,
    read_gait_file,
    resolve_scenario,
)
from bipedbench.studies.sweeps import stored_sweeps

DETERMINISM_S = 0.5  #: s, length of the two runs that measure each engine's determinism
ID_COLUMNS = ["engine", "engine_version", "scenario", "contact", "dt", "spec_hash", "status"]
STEP_ID_COLUMNS = ["engine", "scenario", "contact", "gait_source"]
SUMMARY_COLUMNS = [
    "engine", "scenario", "contact", "status", "control", "steps_total", "steps_steady",
    "step_period_s", "step_length_m", "theta_td_rad", "double_support_fraction", "grf_impact_bw",
    "grf_loading_bw", "grf_valley_bw", "grf_pushoff_bw", "rtf",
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
    safe = safe_name(f"{engine}-{scen.name}-{contact}")
    return out / "trials" / f"{safe}-{key}"


def _cached_trial(engine: str, scen: Scenario, contact: str, out: str,
                  ) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """One finished trial's result row (with its ``folder``) and plot payload, or None."""
    folder = trial_folder(Path(out), engine, scen, contact)
    cached = load_trial(folder, {"scenario": scen.name, "contact": contact})
    if cached is None:
        return None
    row, payload = cached
    return {**row, "cached": True, "folder": str(folder)}, payload


def _trial(engine: str, scen: Scenario, contact: str, out: str,
           ) -> tuple[dict[str, Any], dict[str, Any]]:
    """One trial in a worker: run, cached, and returned as its result row (with the trial's
    ``folder``) and plot payload."""
    folder = trial_folder(Path(out), engine, scen, contact)
    row, rec = run_trial(engine, scen, contact)
    payload = plot_payload(rec) if rec is not None else {}
    store_trial(folder, row, rec, payload)  # not when it failed of a transient cause
    return {**row, "cached": False, "folder": str(folder)}, payload


def _determinism_setup(engine: str, contact: str, out: str) -> tuple[Scenario, Path]:
    """The determinism runs' scenario and the file their measurement is cached in."""
    scen = load_scenario("level").with_overrides({"duration": DETERMINISM_S})
    return scen, trial_folder(Path(out), engine, scen, contact).with_suffix(".determinism.json")


def _cached_determinism(engine: str, contact: str, out: str) -> dict[str, Any] | None:
    """A determinism measurement made before, or None."""
    return load_determinism(_determinism_setup(engine, contact, out)[1])


def _determinism(engine: str, contact: str, out: str) -> dict[str, Any]:
    """Two identical short runs of the level gait, compared bit for bit (measured, then cached
    with the trials: the key covers the engine's version)."""
    scen, path = _determinism_setup(engine, contact, out)
    result = _measure_determinism(engine, contact, scen)
    if not result.pop("transient", False):  # out of memory, an OS error: measure again next time
        store_determinism(path, result)
    return result


def _task(kind: str, *args: Any) -> Any:
    """One worker's job of the comparison: a ``trial`` or a ``determinism`` measurement."""
    return (_trial if kind == "trial" else _determinism)(*args)


def _cached_task(kind: str, *args: Any) -> Any | None:
    """What :func:`_task` gave when it ran before, from the cache, or None."""
    return (_cached_trial if kind == "trial" else _cached_determinism)(*args)


def _measure_determinism(engine: str, contact: str, scen: Scenario) -> dict[str, Any]:
    digests = []
    for _ in range(2):
        row, rec = run_trial(engine, scen, contact)
        if rec is None or transient(row):
            return {"engine": engine, "contact": contact, "identical": None,
                    "detail": row.get("reason"), "transient": transient(row)}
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
    if not metric_cols:  # no trial gave a metric: still one row per trial, with its status
        return wide[[*ID_COLUMNS, "reason"]].assign(metric=None, value=float("nan"))
    long = wide.melt(id_vars=[*ID_COLUMNS, "reason"], value_vars=metric_cols, var_name="metric")
    long["value"] = pd.to_numeric(long["value"], errors="coerce")
    return long


def all_steps(folders: list[Path]) -> pd.DataFrame:
    """Every trial's step table, one row per trial × step, with the trial's id columns."""
    tables = []
    for folder in folders:
        path, result = folder / "steps.parquet", folder / "result.json"
        if not (path.is_file() and result.is_file()):
            continue
        row = json.loads(result.read_text(encoding="utf-8"))
        ids = {col: row.get(col) for col in STEP_ID_COLUMNS}
        tables.append(pd.read_parquet(path).assign(**ids)[[*STEP_ID_COLUMNS, *STEP_COLUMNS]])
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(
        columns=[*STEP_ID_COLUMNS, *STEP_COLUMNS])


@contextlib.contextmanager
def _writing(path: Path, kept: str = "") -> Iterator[None]:
    """An OS error while writing ``path`` becomes one line naming it (and what is kept)."""
    try:
        yield
    except OSError as err:
        raise BipedbenchError(f"cannot write {path}: {err.strerror or err}{kept}") from err


def _broken_section(path: Path, title: str, why: str) -> dict[str, Any]:
    """A report section that says an optional input could not be used, and why."""
    return {"id": f"broken-{path.stem}", "title": f"{title} (broken)", "header": [], "rows": [],
            "note": f"{path} could not be read, so it is not shown: {why}"}


def _compass_section(out: Path) -> list[dict[str, Any]]:
    """The compass validation written by `bipedbench validate compass`, if any (broken: a note)."""
    path = out / "compass.json"
    if not path.exists():
        return []
    from bipedbench.studies.validation.compass_report import compass_report_section

    try:
        return [compass_report_section(path)]
    except Exception as err:  # noqa: BLE001 - a broken optional input is a note in the report
        return [_broken_section(path, "Validation: the passive compass gait",
                                f"{type(err).__name__}: {err}")]


def _same_gait_section(rows: list[dict[str, Any]], payloads: dict[str, dict[str, Any]]
                       ) -> dict[str, Any]:
    """Every engine from the reference's gait: the step at which each leaves the reference.

    Sets each row's ``divergence_step`` (None: it never left it by ``DIVERGENCE_TOL``)."""
    refs = {r["scenario"]: payloads.get(trial_key(r), {}).get("steps", {}).get("section", [])
            for r in rows if r.get("engine") == "reference"}
    table = []
    for row in rows:
        if row.get("engine") == "reference" or row.get("scenario") not in refs:
            continue
        mine = payloads.get(trial_key(row), {}).get("steps", {}).get("section", [])
        ref = refs[row["scenario"]]
        row["divergence_step"] = divergence_step(mine, ref) if mine and ref else None
        shown = row["divergence_step"] if row["divergence_step"] is not None else (
            f"none in {min(len(mine), len(ref))} common steps")
        table.append([row["engine"], row["scenario"], row["contact"], shown,
                      row.get("steps_total"), row.get("status")])
    return {"id": "same-gait", "title": "Same gait, every engine",
            "note": "Every engine started from the reference's stored gait and periodic-orbit "
                    "start. Divergence step: the first step whose section state (h, φ0, φ1, ẋ, ż, "
                    f"φ̇0, φ̇1) is more than {DIVERGENCE_TOL:g} (m, rad, m/s, rad/s) from the "
                    "reference's at the same step. The orbits are unstable, so every run leaves "
                    "the reference eventually: how soon measures how closely the engine "
                    "integrates the same equations.",
            "header": ["engine", "scenario", "contact", "divergence step", "steps", "status"],
            "rows": table}


def _orbits_section(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Each engine's own stored periodic orbit for each trial's scenario and contact mode."""
    from bipedbench.scenarios.gait_file import gait_path

    table = []
    for row in rows:
        if row.get("scenario") is None:
            continue
        path = gait_path(str(row["scenario"]), str(row["engine"]), str(row["contact"]))
        try:
            data = read_gait_file(path) if path.is_file() else None
        except BipedbenchError:
            data = None
        if data is None:
            continue
        orbit, gait = data.get("orbit", {}), data.get("gait", {})
        design = data.get("control_design", {})
        section = ", ".join(f"{v:.5g}" for v in orbit.get("section", []))
        walks = "; ".join(f"push {w[0]:g} m/s: {w[1]}, {w[2]} steps" for w in design.get("walks", []))
        table.append([row["engine"], row["scenario"], row["contact"], path.name,
                      gait.get("T_step"), orbit.get("residual"), orbit.get("max_multiplier"),
                      "yes" if orbit.get("stable") else "no",
                      data.get("control", {}).get("kind", "open-loop"),
                      design.get("closed_loop_max"), walks or orbit.get("steps_walked"),
                      f"({section})" if section else "–"])
    return {"id": "orbits", "title": "Each engine's own periodic orbit",
            "note": "The periodic orbit stored for each engine, scenario and contact mode "
                    "(bipedbench tune): its clock period T_step (s), shooting residual, largest "
                    "open-loop |Floquet multiplier| (stable when < 1), its step-to-step feedback "
                    "(bipedbench control) and the closed loop's largest |multiplier|, the check "
                    "walks (120 s each, on the orbit and pushed) or the steps it walked open "
                    "loop when tuned, and its section state (h m, φ0 rad, φ1 rad, ẋ m/s, ż m/s, "
                    "φ̇0 rad/s, φ̇1 rad/s). Under --gait auto each trial starts on it, with its "
                    "feedback.",
            "header": ["engine", "scenario", "contact", "gait file", "T_step s", "residual",
                       "open-loop max |multiplier|", "stable", "control",
                       "closed-loop max |multiplier|", "check walks", "section state"],
            "rows": table}


def _step_cost(engine: str) -> float:
    """The engine's declared relative step cost (1 when it cannot load)."""
    try:
        return float(get_engine(engine).step_cost)
    except (EngineUnavailable, AttributeError, TypeError, ValueError):
        return 1.0


def _compiling_first(engines: list[str], order: list[int]) -> list[int]:
    """``order`` with the first trial of each engine that compiles its solver on first use
    moved to the front: one worker compiles (and caches) it while the others start the
    costliest trials, and that engine's later trials load the cache instead of compiling it
    side by side."""
    first: dict[str, int] = {}
    for pos, engine in enumerate(engines):
        if engine not in first and _compiles(engine):
            first[engine] = pos
    lead = [order[pos] for pos in first.values()]
    return lead + [i for i in order if i not in lead]


def _compiles(engine: str) -> bool:
    """Whether the engine's solver is compiled on its first use (the reference's numba kernel)."""
    try:
        return bool(getattr(get_engine(engine), "compiled", False))
    except EngineUnavailable:
        return False


def _outcomes(tasks: list[tuple], force: bool, workers: int, timeout: float | None,
              executor: str, scheduler: str | None) -> Iterator[tuple[int, str, Any]]:
    """Every task's (index, status, value): the cached ones read here (no worker to start for
    them), the rest run by workers."""
    todo = []
    for index, task in enumerate(tasks):
        value = None if force else _cached_task(*task)
        if value is None:
            todo.append(index)
        else:
            yield index, "ok", value
    if todo:
        for j, status, value in run_tasks(_task, [tasks[i] for i in todo], workers, timeout,
                                          executor, scheduler):
            yield todo[j], status, value


def compare(
    engines: str | None = None, scenarios: str = DEFAULT_SCENARIOS, contacts: str = "shared,native",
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
    infos = describe_all(names)
    skipped = {n: i["reason"] for n, i in infos.items() if not i["available"]}
    runnable = [n for n in names if n not in skipped]
    scen_names = [s for s in scenarios.split(",") if s]
    modes = [c for c in contacts.split(",") if c]
    for c in modes:
        if c not in CONTACT_MODES:
            raise SpecError("--contact", c, f"must be among {', '.join(CONTACT_MODES)}")
    # the reference has the shared law only: it is the yardstick, not a native-contact engine
    scens = {s: load_scenario(s, overrides) for s in scen_names}  # every input checked first
    jobs = [(e, s, c) for s in scen_names for e in runnable for c in modes
            if not (e == "reference" and c != "shared")
            and (c == "shared" or scens[s].native_contact)]
    check_unique_names(scen_names, overrides)  # one trial name per scenario
    resolved = [resolve_scenario(s, overrides, e, c, gait) for e, s, c in jobs]  # every gait file
    if duration is not None:
        resolved = [scen.with_overrides({"duration": duration}) for scen in resolved]
    rows: list[dict[str, Any]] = []
    payloads: dict[str, dict[str, Any]] = {}
    workers = workers or default_workers()
    det_jobs = [(e, c) for e in runnable for c in modes if not (e == "reference" and c != "shared")]
    # one queue: the trials, costliest first, then the short determinism runs, which fill the
    # workers' tail
    order = sorted(range(len(jobs)), key=lambda i: -_step_cost(jobs[i][0]) / resolved[i].dt
                   * resolved[i].duration)
    order = _compiling_first([jobs[i][0] for i in order], order)
    jobs, resolved = [jobs[i] for i in order], [resolved[i] for i in order]
    tasks = [("trial", e, scen, c, str(out)) for (e, _, c), scen in zip(jobs, resolved, strict=True)]
    tasks += [("determinism", e, c, str(out)) for e, c in det_jobs]
    outcomes = _outcomes(tasks, force, workers, timeout, executor, scheduler)
    folders: list[Path] = []
    determinism = []
    for index, status, value in tqdm(outcomes, total=len(tasks), desc="compare", unit="run"):
        if index >= len(jobs):
            e, c = det_jobs[index - len(jobs)]
            determinism.append(value if status == "ok" else
                               {"engine": e, "contact": c, "identical": None, "detail": value})
            continue
        e, s, c = jobs[index]
        if status == "ok":
            row, payload = value
            folders.append(Path(row.pop("folder")))
        else:  # the worker crashed, hung or raised: the fault is the result
            row = {"engine": e, "scenario": s, "contact": c, "status": status, "reason": value}
            payload = {}
        rows.append(row)
        payloads[trial_key(row)] = payload
    for row in rows:
        row["control_note"] = control_note(row)
    determinism.sort(key=lambda d: (d["engine"], d["contact"]))
    for name, reason in skipped.items():
        rows.append({"engine": name, "scenario": None, "contact": None, "status": "unavailable",
                     "reason": reason})
    rows.sort(key=lambda r: (str(r.get("scenario")), r.get("engine") != "reference",
                             str(r.get("engine")), str(r.get("contact"))))
    # sets each row's divergence_step before the tables are written
    same_gait = [_same_gait_section(rows, payloads)] if gait == "reference" else []
    wide = pd.DataFrame(rows)
    with _writing(out / "results.parquet"):
        atomic_write(out / "results.parquet", lambda p: tidy(rows).to_parquet(p, index=False))
    steps = all_steps(folders)
    with _writing(out / "steps.parquet"):
        atomic_write(out / "steps.parquet", lambda p: steps.to_parquet(p, index=False))
    if csv:
        with _writing(out / "results.csv"):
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
    sweeps, broken = stored_sweeps(out)
    try:
        stability = stability_section(out)
    except (OSError, ValueError, KeyError) as err:
        stability = None
        broken[out / "stability.parquet"] = f"{type(err).__name__}: {err}"
    from bipedbench.studies.tuning.family import stored_family

    sections = [*same_gait, _orbits_section(rows), det_section, *_compass_section(out),
                *(_broken_section(p, f"Sweep {p.stem}" if p.parent.name == "sweeps" else "Stability", why)
                  for p, why in broken.items())]
    with _writing(out / "index.html", "; the results tables are written"):
        report = write_report(out, rows, payloads, settings, extra_sections=sections,
                              sweeps=sweeps, stability=stability, family=stored_family())
    cols = [c for c in SUMMARY_COLUMNS if c in wide]
    with pd.option_context("display.width", 220, "display.max_columns", 30):
        print(wide[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for name, reason in skipped.items():
        print(f"skipped {name}: {reason}")
    print(f"report: {report}")
    print(f"compare wall time: {time.perf_counter() - t0:.1f} s")
    return 0
