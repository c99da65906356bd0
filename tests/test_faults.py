"""Engine faults are results; a killed compare loses nothing it had finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from bipedbench.app.compare import compare

FAULTY = [f"tests.faulty_engines:{c}" for c in ("AbortEngine", "HangEngine", "NaNEngine")]
REAL_COLUMNS = ["engine", "scenario", "contact", "status", "steps_total", "step_length_m",
                "grf_impact_bw", "work_positive_j"]


def _wide(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv")


@pytest.mark.slow  # a hang runs into its 8 s timeout
def test_faulty_engines_are_reported_and_cost_nothing_else(tmp_path):
    with_faults, without = tmp_path / "with", tmp_path / "without"
    engines = ",".join(["reference", *FAULTY])
    assert compare(engines=engines, scenarios="level", contacts="shared", out=with_faults,
                   duration=0.4, workers=2, csv=True, timeout=8) == 0
    assert compare(engines="reference", scenarios="level", contacts="shared", out=without,
                   duration=0.4, workers=2, csv=True) == 0
    a, b = _wide(with_faults), _wide(without)
    status = dict(zip(a.engine, a.status, strict=True))
    assert status[FAULTY[0]] == "failed"
    assert status[FAULTY[1]] == "timeout"
    assert status["faulty-nan"] == "diverged"  # it ran: the row carries the adapter's own name
    reasons = dict(zip(a.engine, a.reason, strict=True))
    assert "SIGABRT" in reasons[FAULTY[0]]
    real_a = a[a.engine == "reference"][REAL_COLUMNS].reset_index(drop=True)
    real_b = b[b.engine == "reference"][REAL_COLUMNS].reset_index(drop=True)
    pd.testing.assert_frame_equal(real_a, real_b, check_dtype=False)
    html = (with_faults / "index.html").read_text()
    trials = html[html.index('id="trials-table"'):]
    trials = trials[:trials.index("</table>")]
    for name, shown in [(FAULTY[0], "failed"), (FAULTY[1], "timeout"), ("faulty-nan", "diverged")]:
        assert f'data-key="{name}/' in trials and f'data-status="{shown}"' in trials


def test_killed_compare_resumes_without_recomputing(tmp_path):
    out = tmp_path / "rep"
    cmd = [sys.executable, "-m", "bipedbench.app.cli", "compare", "--engines", "reference",
           "--scenarios", "level,slope", "--contact", "shared", "--duration", "1.5",
           "--workers", "1", "--csv", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, cwd=Path(__file__).parents[1])
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("trials/*/result.json")):
        time.sleep(0.1)
    finished = list(out.glob("trials/*/result.json"))
    assert finished, "no trial finished in time"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "index.html").exists()
    first = json.loads(finished[0].read_text())
    rerun = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parents[1])
    assert rerun.returncode == 0, rerun.stderr
    wide = _wide(out)
    assert len(wide) == 2
    cached = dict(zip(wide.scenario, wide.cached, strict=True))
    assert cached[first["scenario"]]  # reused, not recomputed
    assert not cached[{"level": "slope", "slope": "level"}[first["scenario"]]]
    pd.read_parquet(out / "results.parquet")
    for f in out.glob("trials/*/*.parquet"):
        pd.read_parquet(f)
    for f in out.glob("trials/*/*.json"):
        json.loads(f.read_text())
