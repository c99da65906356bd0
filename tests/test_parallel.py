"""Parallel trials: the Dask executor, worker sweeps and the trial cache.

The speed-up of a sweep from 1 to 2 workers is a speed target: it is measured side by side and
printed by ``bipedbench bench --sweep`` (and ``benchmarks/bench_sweep.py``), not asserted.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pandas as pd
import pytest

from bipedbench.app import compare as compare_module
from bipedbench.app.bench_sweep import bench_sweep, sweep_tasks, time_sweep
from bipedbench.app.compare import compare
from bipedbench.runner.parallel import run_isolated, run_local

#: columns that legitimately differ between two runs of the same trial
VOLATILE = ["wall_s", "rtf", "cached"]

SMALL = {"engines": "reference", "scenarios": "level", "contacts": "shared", "duration": 0.3,
         "csv": True}


def _results(out) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv")


def _stable(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in VOLATILE if c in frame]).reset_index(drop=True)


def _trajectory(out) -> pd.DataFrame:
    (path,) = (out / "trials").glob("*/trajectory.parquet")
    return pd.read_parquet(path)


def test_dask_cluster_runs_the_same_compare(tmp_path):
    distributed = pytest.importorskip("distributed")
    local, remote = tmp_path / "local", tmp_path / "dask"
    assert compare(**SMALL, out=local, workers=1) == 0
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        assert compare(**SMALL, out=remote, executor="dask",
                       scheduler=cluster.scheduler_address) == 0
    a, b = _results(local), _results(remote)
    assert list(a["status"]) == list(b["status"]) == ["walking"]
    assert not a["cached"].any() and not b["cached"].any()
    pd.testing.assert_frame_equal(_stable(a), _stable(b))
    pd.testing.assert_frame_equal(_trajectory(local), _trajectory(remote))  # bit for bit


def test_second_compare_is_cached_and_force_recomputes(tmp_path):
    kw = {**SMALL, "duration": 0.2, "out": tmp_path, "workers": 1}
    assert compare(**kw) == 0
    first = _results(tmp_path)
    assert list(first["cached"]) == [False]
    def no_worker(*args, **kwargs):
        raise AssertionError("a finished trial is read in the parent, not given to a worker")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(compare_module, "run_tasks", no_worker)
        assert compare(**kw) == 0
    second = _results(tmp_path)
    assert list(second["cached"]) == [True]
    pd.testing.assert_frame_equal(_stable(first), _stable(second))
    assert second["wall_s"].tolist() == first["wall_s"].tolist()  # the stored row, not a rerun
    assert compare(**kw, force=True) == 0
    third = _results(tmp_path)
    assert list(third["cached"]) == [False]
    pd.testing.assert_frame_equal(_stable(first), _stable(third))
    assert compare(**kw, overrides=["gait.v0=0.45"]) == 0  # another input: another trial
    assert list(_results(tmp_path)["cached"]) == [False]
    assert len([p for p in (tmp_path / "trials").iterdir() if p.is_dir()]) == 2  # + determinism files


def _nested(n: int) -> list[int]:
    return sorted(value for _, _, value in run_local(abs, [(-i,) for i in range(n)], 2))


def _interrupt() -> None:
    raise KeyboardInterrupt


def _killed() -> None:
    os.kill(os.getpid(), 9)


def test_isolated_worker_may_run_workers_and_its_exits_are_failures():
    assert run_isolated(_nested, (3,)) == ("ok", [0, 1, 2])
    status, why = run_isolated(sys.exit, (0,))
    assert status == "failed" and why.startswith("SystemExit: 0")
    status, why = run_isolated(_interrupt, ())
    assert status == "failed" and why.startswith("KeyboardInterrupt")
    assert run_isolated(_killed, ()) == ("failed", "worker died (SIGKILL)")


def test_sweep_results_do_not_depend_on_the_workers():
    tasks = sweep_tasks(4, "reference", 0.05)
    _, one = time_sweep(tasks, 1)
    _, two = time_sweep(tasks, 2)
    def stable(rows):
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]

    assert stable(one) == stable(two)
    assert all(r["status"] == "walking" for r in one)
    assert [r["v_scale"] for r in one] == pytest.approx(np.linspace(0.98, 1.02, 4).tolist())


def test_sweep_bench_measures_both_runners_side_by_side():
    """``bench --sweep``'s measurement (its speed-up is printed, not asserted: a speed target
    belongs in the benchmark): the same trials on 1 and 2 workers give the same results, and
    the ratios are the ones it reports."""
    tasks = sweep_tasks(4, "mujoco", 0.5)
    _, one = time_sweep(tasks, 1)
    _, two = time_sweep(tasks, 2)
    def steady(rows):
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]

    assert steady(one) == steady(two) and len(one) == 4
    result = bench_sweep(4, "mujoco", 0.5, workers=2, reps=1)
    assert result["speedup"] == pytest.approx(result["wall_1_worker_s"] / result["wall_2_workers_s"])
    assert result["efficiency"] == pytest.approx(result["speedup"] / result["calibration_speedup"])
    assert result["speedup"] > 0 and result["calibration_speedup"] > 0


def test_compare_queues_the_costliest_trials_first(tmp_path, monkeypatch):
    queued = []

    def record(fn, tasks, *args):
        queued.extend(tasks)
        return iter(())

    monkeypatch.setattr(compare_module, "run_tasks", record)
    compare(engines="mujoco,pybullet", scenarios="level", contacts="shared", out=tmp_path)
    trials = [t[1] for t in queued if t[0] == "trial"]
    assert trials == ["pybullet", "mujoco"]  # PyBullet's step costs 3.5 MuJoCo steps
    assert [t[0] for t in queued] == ["trial"] * 2 + ["determinism"] * 2


def test_compare_starts_with_one_trial_of_the_compiled_reference(tmp_path, monkeypatch):
    """The reference's first trial leads (one worker compiles its kernel while the other starts
    the costliest trial); its other trials keep their place by cost."""
    queued = []

    def record(fn, tasks, *args):
        queued.extend(tasks)
        return iter(())

    monkeypatch.setattr(compare_module, "run_tasks", record)
    compare(engines="mujoco,pybullet,reference", scenarios="level,slope", contacts="shared",
            out=tmp_path)
    trials = [(t[1], t[2].name) for t in queued if t[0] == "trial"]
    assert trials[0][0] == "reference" and trials[1][0] == "pybullet"
    assert [e for e, _ in trials[1:]] == ["pybullet", "pybullet", "mujoco", "mujoco", "reference"]
