"""One trial = one engine × scenario × contact mode run, summarized as a flat result row."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bipedbench.core.config import to_dict
from bipedbench.core.errors import EngineUnavailable
from bipedbench.core.io import atomic_write
from bipedbench.core.spec import spec_hash
from bipedbench.engines.base import SimSetup, mode_capability, terrain_unsupported
from bipedbench.engines.registry import get_engine
from bipedbench.reports.metrics import analyze, compute_metrics, trajectory_frame
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.recording import Recording
from bipedbench.scenarios.scenario import Scenario


def _clean(value: Any) -> Any:
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def trajectory_digest(rec: Recording) -> str:
    """sha256 of the recorded arrays: equal digests mean bit-identical trajectories."""
    h = hashlib.sha256()
    for arr in (rec.t, rec.q, rec.qd, rec.grf, rec.joint_force):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def result_row(rec: Recording, metrics: dict[str, Any]) -> dict[str, Any]:
    """The flat summary of one run (what ``run --json`` prints)."""
    scen = rec.scenario
    row = {
        "engine": rec.engine, "engine_version": rec.engine_version, "scenario": scen.name,
        "contact": rec.contact, "dt": rec.engine_dt or rec.dt, "sample_dt": rec.dt,
        "duration": scen.duration,
        "spec_hash": spec_hash(scen.body, scen.ground, scen.contact, scen.gait),
        "gait_source": scen.gait_source, "slope": scen.ground.slope, "push_mps": scen.push,
    }
    if not scen.ground.straight:  # "slope" is then the nominal piece's
        row["ground"] = scen.ground.describe()
    if scen.gait_warning:
        row["gait_warning"] = scen.gait_warning
    row.update(metrics)
    row["trajectory_sha256"] = trajectory_digest(rec)
    return {k: _clean(v) for k, v in row.items()}


def run_trial(
    engine: str, scenario: Scenario, contact: str, dt: float | None = None,
    duration: float | None = None,
) -> tuple[dict[str, Any], Recording | None]:
    """Run one trial; an unavailable engine or missing capability is a row, not an error."""
    base = {"engine": engine, "scenario": scenario.name, "contact": contact,
            "dt": dt or scenario.dt, "duration": duration or scenario.duration}
    try:
        cls = get_engine(engine)
    except EngineUnavailable as err:
        return {**base, "status": "unavailable", "reason": str(err)}, None
    if mode_capability(contact) not in cls.capabilities:
        return {**base, "engine_version": cls.engine_version(), "status": "unsupported",
                "reason": f"{engine} has no {contact} contact"}, None
    why = terrain_unsupported(cls, SimSetup(scenario.body, scenario.ground, scenario.contact,
                                            contact))  # type: ignore[arg-type]
    if why is not None:
        return {**base, "engine_version": cls.engine_version(), "status": "unsupported",
                "reason": why}, None
    if duration is not None or dt is not None:
        overrides = {}
        if duration is not None:
            overrides["duration"] = duration
        if dt is not None:
            overrides["dt"] = dt
        scenario = scenario.with_overrides(overrides)
    rec = run(cls, scenario, contact)
    return result_row(rec, compute_metrics(rec)), rec


#: the files of a trial folder (``run --out``, the compare cache), result.json first: it marks
#: a trial finished
TRIAL_FILES = ("result.json", "trajectory.parquet", "scenario.json", "steps.parquet", "plots.json")


def clear_trial_files(out: Path) -> None:
    """Remove a previous trial's files from ``out``, so that none is left beside a new one."""
    for name in TRIAL_FILES:
        (out / name).unlink(missing_ok=True)


def save_trial(out: Path, row: dict[str, Any], rec: Recording | None) -> None:
    """``out/trajectory.parquet``, ``out/steps.parquet`` (one row per step), ``out/result.json``
    and the resolved ``out/scenario.json``."""
    out.mkdir(parents=True, exist_ok=True)
    if rec is not None:
        frame = trajectory_frame(rec)
        atomic_write(out / "trajectory.parquet", lambda p: frame.to_parquet(p, index=False))
        steps = analyze(rec)[1]
        atomic_write(out / "steps.parquet", lambda p: steps.to_parquet(p, index=False))
        atomic_write(out / "scenario.json",
                     lambda p: p.write_text(json.dumps(to_dict(rec.scenario), indent=2)))
    atomic_write(out / "result.json", lambda p: p.write_text(json.dumps(row, indent=2)))
