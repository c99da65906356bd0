"""The stability benchmark: push bisection, basin slice, cache, classification, CLI (MuJoCo,
level, shared contact: each test runs in seconds)."""

from __future__ import annotations

from dataclasses import replace

import pandas as pd
import pytest

from bipedbench.app.cli import main
from bipedbench.studies.robustness import (
    Runner,
    basin_runs,
    combos,
    duration_for,
    run_one,
    steps_to_recover,
)

pytest.importorskip("mujoco")
ARGS = ["stability", "--engines", "mujoco", "--scenarios", "level", "--contact", "shared",
        "--no-basin", "--rtol", "0.25", "--workers", "2"]


@pytest.fixture(scope="module")
def combo():
    [c] = combos(["mujoco"], ["level"], ["shared"])
    return c


def test_steps_to_recover():
    assert steps_to_recover(["transient", "steady", "steady"]) == 1
    assert steps_to_recover(["steady", "transient", "steady"]) == 2
    assert steps_to_recover(["steady", "steady", "transient"]) is None
    assert steps_to_recover([]) is None


@pytest.mark.slow  # a push bisection of a few 15 s walks
def test_push_bisection_cli_and_cache(tmp_path, capsys):
    """A finite positive recoverable push each way, with its impulse; a second call recomputes
    nothing."""
    assert main([*ARGS, "--out", str(tmp_path)]) == 0
    first = capsys.readouterr().out
    summary = pd.read_parquet(tmp_path / "stability_summary.parquet").iloc[0]
    for d in ("fwd", "bwd"):
        assert 1e-3 < summary[f"push_{d}_mps"] < 0.1
        assert summary[f"push_{d}_ns"] == pytest.approx(46.4 * summary[f"push_{d}_mps"])
    assert summary["control"] == "step-to-step"
    assert summary["closed_loop_max"] < 1 < summary["open_loop_max"]
    runs = pd.read_parquet(tmp_path / "stability.parquet")
    assert set(runs["kind"]) == {"push"} and {"recovered"} < set(runs["outcome"])
    assert not runs["cached"].any()
    assert "0 from the cache" in first
    page = (tmp_path / "stability.html").read_text()
    assert 'data-key="mujoco/level/shared"' in page and "no reference run" in page
    assert main([*ARGS, "--out", str(tmp_path)]) == 0
    assert f"{len(runs)} runs (0 computed" in capsys.readouterr().out
    again = pd.read_parquet(tmp_path / "stability.parquet")
    assert again["cached"].all()
    pd.testing.assert_series_equal(again["outcome"], runs["outcome"])


def test_basin_slice_centre_recovers_and_is_cached(combo, tmp_path):
    cells = basin_runs(combo, 3, 0.03, 0.05)
    first = Runner(tmp_path, 10, 2, 300.0, "local", None)
    rows = first.batch(cells)
    assert first.ran == 9
    by_cell = {(r["dxd_mps"], r["dphi1d_radps"]): r for r in rows}
    centre = by_cell[(0.0, 0.0)]
    assert centre["outcome"] == "recovered" and centre["steps_to_recover"] == 0
    assert by_cell[(0.03, 0.05)]["outcome"] == "fell"  # a corner far outside the basin
    second = Runner(tmp_path, 10, 2, 300.0, "local", None)
    assert [r["outcome"] for r in second.batch(cells)] == [r["outcome"] for r in rows]
    assert second.ran == 0


def test_a_fallen_run_is_classified_fell(combo):
    scen = replace(combo.scenario, push=0.05)
    res = run_one("mujoco", scen, "shared", duration_for(scen, 10), None, 10)
    assert res["outcome"] == "fell" and res["status"] == "fell"
    assert res["steps_to_recover"] is None and res["steps_total"] < 5


@pytest.mark.parametrize(("argv", "needle"), [
    (["stability", "--grid", "0"], "--grid = '0': must be an integer >= 1"),
    (["stability", "--rtol", "2", "--engines", "mujoco", "--scenarios", "level"],
     "--rtol = 2.0: must be in (0, 1)"),
    (["stability", "--contact", "rigid"], "--contact = 'rigid': must be one of shared, native"),
])
def test_bad_argument_exits_2_with_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
