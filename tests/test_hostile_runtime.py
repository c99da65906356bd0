"""No lost data, no hang, no crash: hostile plugins, adapters, caches, outputs and signals.

Every case ends in a correct result or in one clear line (exit 2 for bad input, a ``failed`` or
``timeout`` row for an engine fault), never a traceback, a hang or lost results.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from bipedbench.app.cli import main
from bipedbench.app.compare import compare, tidy
from bipedbench.engines import registry
from bipedbench.runner import cache
from tests.test_registry import fake_ep

ROOT = Path(__file__).parents[1]
FAULTY = "tests.faulty_engines:"
SMALL = {"scenarios": "level", "contacts": "shared", "duration": 0.05, "workers": 1, "csv": True}


@pytest.fixture
def hostile_plugins(monkeypatch):
    """Two plugins: one hangs while it loads, one segfaults; probes limited to 2 s, not cached."""
    eps = [fake_ep("hangs", FAULTY + "HangAtImport", "bipedbench-hangs"),
           fake_ep("crashes", FAULTY + "CrashAtImport", "bipedbench-crashes")]
    monkeypatch.setattr(registry.metadata, "entry_points",
                        lambda group: eps if group == registry.ENTRY_POINT_GROUP else [])
    monkeypatch.delenv("BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    monkeypatch.setenv(registry.PROBE_TIMEOUT_ENV, "2")
    monkeypatch.setattr(registry, "_PROBED", {})


def test_hanging_and_crashing_plugins_are_unavailable_with_the_reason(hostile_plugins, capsys):
    t0 = time.monotonic()
    assert main(["engines"]) == 0
    out = capsys.readouterr().out
    assert time.monotonic() - t0 < 30
    lines = {line.split()[0]: line for line in out.splitlines()}
    assert "import timed out after 2 s" in lines["hangs"]
    assert "import crashed: signal 11 (SIGSEGV)" in lines["crashes"]
    assert "unavailable" not in lines["mujoco"]


def test_compare_works_beside_hanging_and_crashing_plugins(hostile_plugins, tmp_path):
    assert compare(engines="mujoco,hangs,crashes", out=tmp_path, **SMALL) == 0
    wide = pd.read_csv(tmp_path / "results.csv")
    status = dict(zip(wide.engine, wide.status, strict=True))
    assert status["mujoco"] == "walking"
    assert status["hangs"] == status["crashes"] == "unavailable"
    assert "timed out" in wide.set_index("engine").loc["hangs", "reason"]


@pytest.mark.parametrize("cls, needle", [("NoCapabilitiesEngine", "capabilities are None"),
                                         ("VersionEngine", "engine_version() raised RuntimeError")])
def test_plugin_with_a_broken_adapter_class_is_one_line_unavailable(cls, needle, monkeypatch,
                                                                    capsys):
    eps = [fake_ep("broken", FAULTY + cls, "bipedbench-broken")]
    monkeypatch.setattr(registry.metadata, "entry_points",
                        lambda group: eps if group == registry.ENTRY_POINT_GROUP else [])
    monkeypatch.delenv("BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    info = registry.describe("broken")
    assert not info["available"] and needle in info["reason"]
    assert main(["run", "--engine", "broken", "--duration", "0.05", "--json"]) == 1
    row = json.loads(capsys.readouterr().out)
    assert row["status"] == "unavailable" and needle in row["reason"]


@pytest.mark.parametrize("cls, status, needle", [
    ("AbortEngine", "failed", "SIGABRT"),
    ("ExitEngine", "failed", "SystemExit: 0"),
    ("HangEngine", "timeout", "no result after 1 s"),
])
def test_run_isolates_the_engine(cls, status, needle, tmp_path, capsys):
    argv = ["run", "--engine", FAULTY + cls, "--duration", "0.05", "--json", "--timeout", "1",
            "--out", str(tmp_path)]
    assert main(argv) == 1
    row = json.loads(capsys.readouterr().out)
    assert row["status"] == status and needle in row["reason"]
    assert json.loads((tmp_path / "result.json").read_text())["status"] == status


def test_run_out_into_a_used_folder_keeps_only_the_new_trial(tmp_path, capsys):
    for name in ("plots.json", "steps.parquet", "trajectory.parquet"):
        (tmp_path / name).write_text("stale")
    assert main(["run", "--contact", "native", "--out", str(tmp_path)]) == 1  # unsupported
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]
    assert main(["run", "--duration", "0.05", "--out", str(tmp_path)]) == 0
    assert not (tmp_path / "plots.json").exists()
    for path in tmp_path.glob("*.parquet"):  # the new run's, readable
        pd.read_parquet(path)


@pytest.mark.parametrize("argv", [["check-engine", FAULTY + "AbortEngine", "--contact", "shared"],
                                  ["bench", "--engines", FAULTY + "AbortEngine", "--contact",
                                   "shared", "--steps", "200", "--reps", "1"]])
def test_engine_crash_in_check_engine_and_bench_is_one_line(argv, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and FAULTY + "AbortEngine" in err[0] and "SIGABRT" in err[0], err


def test_tidy_keeps_every_trial_when_none_gave_a_metric():
    rows = [{"engine": "a", "scenario": "level", "contact": "shared", "status": "failed",
             "reason": "worker died (SIGSEGV)"},
            {"engine": "b", "scenario": "level", "contact": "shared", "status": "timeout",
             "reason": "no result after 1 s: killed"}]
    long = tidy(rows)
    assert list(long.engine) == ["a", "b"] and list(long.status) == ["failed", "timeout"]
    assert long.reason.iloc[0] == "worker died (SIGSEGV)"


def test_compare_of_only_crashing_engines_keeps_their_rows(tmp_path):
    assert compare(engines=FAULTY + "AbortEngine", out=tmp_path, **SMALL) == 0
    long = pd.read_parquet(tmp_path / "results.parquet")
    assert len(long) >= 1 and set(long.status) == {"failed"}
    assert long.reason.str.contains("SIGABRT").all()


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A compare output with one finished reference trial and its determinism file."""
    out = tmp_path_factory.mktemp("finished")
    assert compare(engines="reference", out=out, **SMALL) == 0
    return out


def _trial_dir(out: Path) -> Path:
    (folder,) = [p for p in (out / "trials").iterdir() if p.is_dir()]
    return folder


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])


CORRUPTIONS = {
    "truncated result.json": lambda d: _truncate(d / "result.json"),
    "result.json a list": lambda d: (d / "result.json").write_text("[1, 2]"),
    "status a number": lambda d: (d / "result.json").write_text(json.dumps(
        {**json.loads((d / "result.json").read_text()), "status": 3})),
    "dt a string": lambda d: (d / "result.json").write_text(json.dumps(
        {**json.loads((d / "result.json").read_text()), "dt": "small"})),
    "garbage plots.json": lambda d: (d / "plots.json").write_bytes(b"\x00\xff garbage"),
    "truncated trajectory.parquet": lambda d: _truncate(d / "trajectory.parquet"),
    "missing trajectory.parquet": lambda d: (d / "trajectory.parquet").unlink(),
    "missing steps.parquet": lambda d: (d / "steps.parquet").unlink(),
    "scenario.json not an object": lambda d: (d / "scenario.json").write_text('"x"'),
}


@pytest.mark.parametrize("corrupt", CORRUPTIONS.values(), ids=CORRUPTIONS.keys())
def test_corrupt_cached_trial_is_not_reused(finished, corrupt, tmp_path):
    folder = tmp_path / "trial"
    shutil.copytree(_trial_dir(finished), folder)
    expect = {"scenario": "level", "contact": "shared"}
    assert cache.load_trial(folder, expect) is not None
    corrupt(folder)
    assert cache.load_trial(folder, expect) is None


def test_corrupt_determinism_file_is_not_reused(finished, tmp_path):
    (src,) = (finished / "trials").glob("*.determinism.json")
    assert cache.load_determinism(src) is not None
    path = tmp_path / src.name
    path.write_bytes(src.read_bytes()[:10])
    assert cache.load_determinism(path) is None
    path.write_text(json.dumps({**json.loads(src.read_text()), "identical": "yes"}))
    assert cache.load_determinism(path) is None


def test_compare_recomputes_a_corrupt_cached_trial(finished, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    _truncate(_trial_dir(out) / "trajectory.parquet")
    (det,) = (out / "trials").glob("*.determinism.json")
    _truncate(det)
    assert compare(engines="reference", out=out, **SMALL) == 0
    assert list(pd.read_csv(out / "results.csv").cached) == [False]
    pd.read_parquet(_trial_dir(out) / "trajectory.parquet")
    assert cache.load_determinism(det) is not None


def test_transient_failure_is_not_cached(tmp_path):
    for _ in range(2):
        assert compare(engines=FAULTY + "MemoryEngine", out=tmp_path, **SMALL) == 0
        wide = pd.read_csv(tmp_path / "results.csv")
        assert list(wide.status) == ["failed"] and list(wide.cached) == [False]
        assert wide.reason[0].startswith("MemoryError")
    assert not list((tmp_path / "trials").glob("*/result.json"))
    assert not list((tmp_path / "trials").glob("*.determinism.json"))


def test_unwritable_cache_keeps_the_results(tmp_path, capfd):
    (tmp_path / "trials").write_text("not a folder")  # as a full disk would refuse it
    assert compare(engines="reference", out=tmp_path, **SMALL) == 0
    wide = pd.read_csv(tmp_path / "results.csv")
    assert list(wide.status) == ["walking"] and list(wide.cached) == [False]
    assert "bipedbench: warning: not cached" in capfd.readouterr().err


def test_broken_optional_sections_are_notes_in_the_report(finished, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    (out / "sweeps").mkdir()
    (out / "sweeps" / "slope.json").write_text("{truncated")
    (out / "sweeps" / "step-length.json").write_text(json.dumps({"name": "step-length"}))
    (out / "compass.json").write_text(json.dumps({"no rows": []}))
    assert compare(engines="reference", out=out, **SMALL) == 0
    html = (out / "index.html").read_text()
    for title in ("Sweep slope (broken)", "Sweep step-length (broken)",
                  "Validation: the passive compass gait (broken)"):
        assert title in html
    assert "KeyError" in html


def test_unwritable_report_keeps_the_tables_and_is_one_line(finished, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    (out / "index.html").unlink()
    (out / "index.html").mkdir()
    (out / "results.parquet").unlink()
    argv = ["compare", "--engines", "reference", "--scenarios", "level", "--contact", "shared",
            "--duration", "0.05", "--workers", "1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("bipedbench: error: cannot write") and "index.html" in err
    assert "Traceback" not in err
    assert len(pd.read_parquet(out / "results.parquet")) > 0


def _children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


def _default_sigint() -> None:
    """In the child: Ctrl-C as at a terminal, even when the tests run where SIGINT is ignored
    (a shell's background job inherits SIG_IGN, and Python then never raises KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _compare_with_a_hung_worker(out: Path) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, "-m", "bipedbench.app.cli", "compare", "--engines", FAULTY + "HangEngine",
           "--scenarios", "level", "--contact", "shared", "--duration", "0.05", "--workers", "1",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not _children(proc.pid):
        time.sleep(0.1)
    workers = _children(proc.pid)
    assert workers, "no worker started"
    time.sleep(0.5)  # into the hang
    return proc, workers[0]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_compare_leaves_no_live_worker(sig, tmp_path):
    proc, worker = _compare_with_a_hung_worker(tmp_path)
    os.kill(proc.pid, sig)
    proc.communicate(timeout=30)
    assert proc.returncode == -sig
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _alive(worker):
        time.sleep(0.1)
    assert not _alive(worker)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_interrupted_compare_is_one_line_exit_130(tmp_path):
    proc, worker = _compare_with_a_hung_worker(tmp_path)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "bipedbench: interrupted"
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _alive(worker):
        time.sleep(0.1)
    assert not _alive(worker)
