"""Batched sweeps: the step-length sweep's points as one MJX rollout give the per-point rows.

The sweep's two ends (T_step, v0, v_sw ×0.8: scuffing, ×1.3: flip-back) run per point through
the driver and as one batched rollout in this process; the CLI's batched sweep (one forked
worker) runs in a process of its own (JAX's threads do not survive forks of this one). The
members differ in gait and engine step (T_step / N, set by the step-to-step feedback).
Measured when written: states equal to 5e-16 m up to the touchdown sample the rows are read
from, 3.2e-13 m (rates 3.5e-10) over the whole runs (the tanh friction magnifies rounding
after touchdown).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("mujoco.mjx")

from bipedbench.core.errors import Unsupported  # noqa: E402
from bipedbench.core.spec import BipedSpec  # noqa: E402
from bipedbench.runner.batching import BatchScenarios  # noqa: E402
from bipedbench.scenarios.driver import run  # noqa: E402
from bipedbench.studies.sweeps import (  # noqa: E402
    STEP_LENGTH_RECORD_DT,
    _batch_refused,
    _step_length_batch,
    _step_length_row,
    _step_length_scenario,
)

from bipedbench_mjx.adapter import MjxEngine  # noqa: E402

SCALES = (0.8, 1.3)  #: the sweep's ends: `--points 2`
STATE_TOL = 1e-9  #: m and rad, states up to touchdown (rows' inputs); m/s and rad/s for rates
ROW_RTOL = 1e-9  #: relative, the rows' numbers


@pytest.fixture(scope="module")
def scenarios():
    return [_step_length_scenario(x) for x in SCALES]


@pytest.fixture(scope="module")
def per_point(scenarios):
    return [run("mjx", s, "shared", stop_on_fall=False, record_dt=STEP_LENGTH_RECORD_DT)
            for s in scenarios]


@pytest.fixture(scope="module")
def batched(scenarios):
    return MjxEngine.run_batch_scenarios(scenarios, "shared", [s.duration for s in scenarios],
                                         None, STEP_LENGTH_RECORD_DT, False)


def _touchdown(row: dict, rec) -> int:
    """The sample of the swing foot's first touchdown a row was read from."""
    return int(round(row["touchdown_phase"] * rec.scenario.gait.T_step / rec.dt))


def _assert_rows_equal(got: list[dict], want: list[dict]) -> None:
    """Same keys and classification; numbers to ROW_RTOL."""
    for a, b in zip(got, want, strict=True):
        assert a.keys() == b.keys()
        assert a["pattern"] == b["pattern"] and a["label"] == b["label"]
        for k, v in b.items():
            if isinstance(v, float):
                assert math.isclose(a[k], v, rel_tol=ROW_RTOL, abs_tol=1e-12), (k, a[k], v)
            else:
                assert a[k] == v


def test_mjx_offers_batched_scenarios():
    assert isinstance(MjxEngine, BatchScenarios)
    assert _batch_refused("step-length", "mjx") is None
    assert "run_batch_scenarios" in _batch_refused("step-length", "reference")
    assert "nothing to batch" in _batch_refused("slope", "mjx")


def test_members_differing_in_body_are_refused(scenarios):
    other = replace(scenarios[1], body=BipedSpec(torso_mass=30.0))
    with pytest.raises(Unsupported, match="differ in the body"):
        MjxEngine.run_batch_scenarios([scenarios[0], other], "shared", [0.01, 0.01])


def test_batched_recordings_are_the_per_point_recordings(scenarios, per_point, batched):
    """Each member keeps its own engine step and length; its states equal the per-point run's
    to STATE_TOL up to the touchdown, its feedback log and contact events to rounding."""
    assert batched[0].engine_dt != batched[1].engine_dt
    for s, single, rec in zip(scenarios, per_point, batched, strict=True):
        assert rec.engine_dt == single.engine_dt and rec.q.shape == single.q.shape
        assert rec.status == single.status and rec.reason == single.reason
        i = _touchdown(_step_length_row("mjx", 1.0, s, single), single)
        np.testing.assert_allclose(rec.q[: i + 1], single.q[: i + 1], rtol=0, atol=STATE_TOL)
        np.testing.assert_allclose(rec.qd[: i + 1], single.qd[: i + 1], rtol=0, atol=STATE_TOL)
        np.testing.assert_allclose(rec.grf[: i + 1], single.grf[: i + 1], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rec.q, single.q, rtol=0, atol=1e-6)
        np.testing.assert_allclose(rec.detail.events, single.detail.events, rtol=0, atol=1e-9)
        log, want = rec.settings["control"]["inputs"], single.settings["control"]["inputs"]
        np.testing.assert_allclose(np.array(log), np.array(want), rtol=0, atol=1e-9)


def test_members_may_differ_in_slope_contact_and_duration(scenarios, batched):
    """Beyond a sweep's members (the compiled chunk of ``batched`` is reused): one member on a
    0.05 rad slope with k = 3e5 N/m, each with its own length; as the driver runs them."""
    other = replace(scenarios[1], ground=replace(scenarios[1].ground, slope=0.05),
                    contact=replace(scenarios[1].contact, k=3e5))
    members, durations = [scenarios[0], other], [0.3, 0.25]
    recs = MjxEngine.run_batch_scenarios(members, "shared", durations, None, STEP_LENGTH_RECORD_DT)
    for s, d, rec in zip(members, durations, recs, strict=True):
        single = run("mjx", s, "shared", duration=d, record_dt=STEP_LENGTH_RECORD_DT)
        assert rec.q.shape == single.q.shape and rec.status == single.status == "walking"
        np.testing.assert_allclose(rec.q, single.q, rtol=0, atol=STATE_TOL)
        np.testing.assert_allclose(rec.grf, single.grf, rtol=0, atol=1e-6)
        np.testing.assert_allclose(rec.detail.events, single.detail.events, rtol=0, atol=1e-9)


def test_batched_rows_are_the_per_point_rows(scenarios, per_point):
    rows = _step_length_batch("mjx", list(SCALES))
    assert [r["pattern"] for r in rows] == ["scuffing", "flip-back"]
    _assert_rows_equal(rows, [_step_length_row("mjx", x, s, r)
                              for x, s, r in zip(SCALES, scenarios, per_point, strict=True)])


def test_cli_batched_sweep_writes_the_per_point_rows(tmp_path, scenarios, per_point):
    """``bipedbench sweep step-length --engine mjx --batch --points 2``, as a user runs it."""
    proc = subprocess.run([sys.executable, "-m", "bipedbench.app.cli", "sweep", "step-length",
                           "--engine", "mjx", "--batch", "--points", "2", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "sweep step-length: 2 points as one batched rollout" in proc.stdout
    rows = json.loads((tmp_path / "sweeps" / "step-length.json").read_text())["rows"]
    _assert_rows_equal(rows, [_step_length_row("mjx", x, s, r)
                              for x, s, r in zip(SCALES, scenarios, per_point, strict=True)])


def test_cli_batch_without_the_capability_notes_it_and_runs_per_point(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bipedbench.app.cli", "sweep", "step-length",
                           "--engine", "reference", "--batch", "--points", "1",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert ("sweep step-length --batch: engine 'reference' has no batched rollout of many "
            "scenarios (run_batch_scenarios): running per point\n") in proc.stdout
    rows = json.loads((tmp_path / "sweeps" / "step-length.json").read_text())["rows"]
    assert [r["pattern"] for r in rows] == ["scuffing"]
