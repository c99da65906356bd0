"""The trial cache of ``compare``: a finished trial's folder read back, validated, or written.

A cached trial is reused only when every file of its folder reads back with the expected keys
and types; anything else (a truncated or hand-edited file, a missing trajectory) is a miss and
the trial is recomputed. A trial that failed of a transient cause (out of memory, an OS error)
is not cached: the next run tries it again. Worker crashes and timeouts never reach the cache.
A result that cannot be written (a full or read-only disk) stands, uncached, with a warning.
"""

from __future__ import annotations

import builtins
import json
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from bipedbench.core.io import atomic_write
from bipedbench.runner.trial import clear_trial_files, save_trial
from bipedbench.scenarios.recording import Recording

ROW_KEYS = ("engine", "scenario", "contact", "status")  #: the keys every result row has, as str
RAN_KEYS = ("dt", "sample_dt", "duration")  #: numbers every row of a trial that ran has
RAN_TABLES = ("trajectory.parquet", "steps.parquet")  #: the tables of a trial that ran
SCALARS = (str, int, float, bool, type(None))
#: exception names whose failure says nothing about the engine: MemoryError and every OSError
TRANSIENT = frozenset({"MemoryError", *(
    name for name, obj in vars(builtins).items()
    if isinstance(obj, type) and issubclass(obj, OSError))})


def read_json(path: Path) -> Any:
    """The JSON in ``path``, or None when it is missing or does not parse."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def readable_parquet(path: Path) -> bool:
    """Whether ``path`` reads back whole as a Parquet table."""
    try:
        pq.read_table(path)
    except (OSError, ValueError, pa.ArrowException):
        return False
    return True


def valid_row(row: Any, expect: dict[str, Any]) -> bool:
    """A result row: a flat dict of JSON scalars with the id keys as strings, matching ``expect``."""
    if not (isinstance(row, dict) and all(isinstance(row.get(k), str) for k in ROW_KEYS)
            and isinstance(row.get("reason"), (str, type(None)))
            and all(isinstance(v, SCALARS) for v in row.values())
            and all(row.get(k) == v for k, v in expect.items())):
        return False
    ran = "trajectory_sha256" in row
    return not ran or all(isinstance(row.get(k), (int, float)) and not isinstance(row.get(k), bool)
                          for k in RAN_KEYS)


def load_trial(folder: Path, expect: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The cached (row, plot payload) of the trial in ``folder``, or None to recompute it."""
    row, payload = read_json(folder / "result.json"), read_json(folder / "plots.json")
    if not valid_row(row, expect) or not isinstance(payload, dict):
        return None
    if "trajectory_sha256" in row:  # it ran: what save_trial wrote of its recording must be there
        if not isinstance(read_json(folder / "scenario.json"), dict) or \
                not all((folder / name).is_file() for name in RAN_TABLES):
            return None
    if not all(readable_parquet(p) for p in folder.glob("*.parquet")):
        return None
    return row, payload


def transient(row: dict[str, Any]) -> bool:
    """Whether a failed row failed of a transient cause (its reason names one)."""
    reason = str(row.get("reason") or "")
    return row.get("status") == "failed" and reason.partition(":")[0] in TRANSIENT


def _uncached(path: Path, err: OSError) -> bool:
    """Say on stderr that a result could not be cached (a full or read-only disk): it stands."""
    print(f"bipedbench: warning: not cached: {path}: {err.strerror or err}", file=sys.stderr)
    return False


def store_trial(folder: Path, row: dict[str, Any], rec: Recording | None,
                payload: dict[str, Any]) -> bool:
    """Replace the trial in ``folder`` with this one; returns whether it is cached.

    A transient failure only clears the folder. ``result.json`` is written last: it marks the
    trial finished.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        clear_trial_files(folder)
        if transient(row):
            return False
        atomic_write(folder / "plots.json", lambda p: p.write_text(json.dumps(payload)))
        save_trial(folder, row, rec)
    except OSError as err:
        return _uncached(folder, err)
    return True


def load_determinism(path: Path) -> dict[str, Any] | None:
    """A cached determinism measurement, or None to measure it again."""
    data = read_json(path)
    ok = (isinstance(data, dict) and isinstance(data.get("engine"), str)
          and isinstance(data.get("contact"), str) and "identical" in data
          and isinstance(data["identical"], (bool, type(None)))
          and isinstance(data.get("detail"), (str, type(None))))
    return data if ok else None


def store_determinism(path: Path, result: dict[str, Any]) -> bool:
    """Cache one determinism measurement; returns whether it is cached."""
    try:
        atomic_write(path, lambda p: p.write_text(json.dumps(result)))
    except OSError as err:
        return _uncached(path, err)
    return True
