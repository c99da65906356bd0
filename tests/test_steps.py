"""Per-step results and steady-gait metrics: the headline numbers describe the gait, not the fall."""

import numpy as np
import pandas as pd
import pytest

from bipedbench.engines.registry import available
from bipedbench.reports.metrics import HEADLINE, analyze
from bipedbench.reports.steps import Stance, divergence_step, stances
from bipedbench.runner.trial import run_trial, save_trial
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import resolve_scenario

BW_TOL = 1e-9


def _walk(engine: str, duration: float | None = None, scenario: str = "level"):
    """The stored gait, open loop (the paper's; its unstable orbit falls within 20 s)."""
    scen = resolve_scenario(scenario, ["control.kind=open-loop"], engine, "shared")
    if duration is not None:
        scen = scen.with_overrides({"duration": duration})
    return run(engine, scen, "shared")


@pytest.fixture(scope="module")
def mujoco_walk():
    if "mujoco" not in available():
        pytest.skip("mujoco not installed")
    rec = _walk("mujoco")
    metrics, table = analyze(rec)
    return rec, metrics, table


def test_bounces_merge_into_one_stance():
    intervals = [(0.40, 0.45, True), (0.47, 1.50, True), (2.6, 3.0, False)]
    out = stances(intervals, 1)
    assert [(s.t_on, s.t_off, len(s.gaps)) for s in out] == [(0.40, 1.50, 1), (2.6, 3.0, 0)]
    assert out[0].contact_s == pytest.approx(0.05 + 1.03)
    assert isinstance(out[0], Stance) and not out[1].closed


def test_steps_are_labelled_and_the_fall_is_excluded(mujoco_walk):
    rec, m, table = mujoco_walk
    assert m["status"] == "fell" and m["steps_total"] == len(table) >= 8
    phases = table["phase"].tolist()
    assert set(phases) <= {"steady", "transient", "fall"}
    assert phases[-1] == "fall" and phases[0] == "steady"  # started on its orbit
    assert m["steps_steady"] == phases.count("steady") >= 6
    assert m["steps_before_fall"] == len(table) and m["fall_time_s"] == pytest.approx(rec.t[-1])
    steady = table[table.phase == "steady"]
    # the steady steps are the orbit's: the median is the orbit's clock period
    assert m["step_period_s"] == pytest.approx(rec.scenario.gait.T_step, rel=1e-4)
    assert steady["orbit_distance"].max() <= 1e-2
    for metric in HEADLINE:
        assert metric in m and f"{metric}_spread" in m


def test_gait_analysis_grf_features(mujoco_walk):
    _, m, table = mujoco_walk
    # the Kelvin–Voigt touchdown jump is the impact peak; the rest of the stance is human-like
    assert 4.5 < m["grf_impact_bw"] < 5.5
    assert 1.0 < m["grf_loading_bw"] < 1.3 and 1.0 < m["grf_pushoff_bw"] < 1.3
    assert 0.6 < m["grf_valley_bw"] < 0.9
    assert m["bounces_per_step"] >= 1  # the landing foot's touch-and-go, counted, not a stance
    assert m["grf_impact_bw"] == pytest.approx(m["grf_impact_n_bw"], rel=1e-9)  # level ground
    assert m["work_positive_j"] > 0 and m["cost_of_transport"] > 0


def test_headline_metrics_ignore_the_fall(mujoco_walk):
    """Cut two steps before the fall, the headline metrics move by at most 0.1 %."""
    rec, m, table = mujoco_walk
    fall_steps = table[table.phase == "fall"]
    cut_at = float(table["t_touchdown_s"].iloc[fall_steps.index[0] - 2]) + 0.05
    m_cut, _ = analyze(_walk("mujoco", duration=cut_at))
    assert m_cut["status"] == "walking"
    for metric in ("step_period_s", "step_length_m", "theta_td_rad", "speed_mps", "grf_loading_bw",
                   "grf_valley_bw", "grf_pushoff_bw", "duty_factor", "double_support_fraction"):
        assert m_cut[metric] == pytest.approx(m[metric], rel=1e-3), metric


def test_a_run_with_no_steady_step_says_why():
    m, table = analyze(_walk("reference", duration=0.3))
    assert m["steps_total"] == len(table) == 0 and m["step_period_s"] is None
    assert "no steady step" in m["metrics_null_reason"]


def test_steps_parquet_is_written(tmp_path):
    scen = resolve_scenario("level", None, "reference", "shared").with_overrides({"duration": 2.5})
    row, rec = run_trial("reference", scen, "shared")
    save_trial(tmp_path, row, rec)
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    assert len(steps) == row["steps_total"] == 2
    assert {"t_touchdown_s", "period_s", "length_m", "theta_td_rad", "grf_impact_bw", "phase",
            "orbit_distance", "bounces_per_step", "s_xd"} <= set(steps.columns)
    # located within the integration, not at a 1 ms sample
    assert np.all(np.abs(steps["t_touchdown_s"] * 1e3 - np.round(steps["t_touchdown_s"] * 1e3)) > 1e-6)


def test_divergence_step():
    ref = [[0.0] * 7, [0.0] * 7, [0.0] * 7]
    assert divergence_step([[0.0] * 7, [5e-4] * 7, [2e-3] * 7], ref) == 2
    assert divergence_step([[0.0] * 7, [5e-4] * 7], ref) is None


@pytest.mark.slow
def test_touchdowns_agree_across_engines_within_one_engine_step():
    """Shared contact, level ground, each engine on its own orbit: steps 1–7 touch down within
    one engine step of the reference, and the steady medians agree to 0.1 %."""
    ref_m, ref = analyze(_walk("reference", duration=8.0))
    for engine in [e for e in ("mujoco", "pybullet", "dart", "pymunk") if e in available()]:
        rec = _walk(engine, duration=8.0)
        m, table = analyze(rec)
        n = min(len(table), len(ref), 7)
        assert n == 7, engine
        dt = rec.engine_dt
        gap = np.abs(table["t_touchdown_s"].to_numpy()[:n] - ref["t_touchdown_s"].to_numpy()[:n])
        assert gap.max() < dt, (engine, gap)
        for metric in ("step_period_s", "step_length_m"):
            assert m[metric] == pytest.approx(ref_m[metric], rel=1e-3), (engine, metric)
        assert abs(m["theta_td_rad"] - ref_m["theta_td_rad"]) < 1e-3


def test_compare_on_the_reference_gait_reports_divergence_steps(tmp_path):
    from bipedbench.app.compare import compare

    if "mujoco" not in available():
        pytest.skip("mujoco not installed")
    assert compare(engines="reference,mujoco", scenarios="level", contacts="shared", out=tmp_path,
                   duration=4.0, workers=2, gait="reference") == 0
    tidy = pd.read_parquet(tmp_path / "results.parquet")
    mj = tidy[(tidy.engine == "mujoco") & (tidy.metric == "divergence_step")]
    assert len(mj) == 1 and mj.value.iloc[0] >= 0
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    assert set(steps.engine) == {"reference", "mujoco"}
    assert set(steps.gait_source) == {"level-reference-shared.toml"}
    html = (tmp_path / "index.html").read_text()
    assert 'id="same-gait"' in html and "level-mujoco-shared.toml" in html  # its own orbit beside
