"""The level Hunt–Crossley scenario (``level-hc``): a stable open-loop orbit in every engine.

Each engine's stored gait (``level-hc-<engine>-shared.toml``, tuned by ``bipedbench tune
--engine E --scenario level-hc --contact shared --seed level-hc-reference-shared.toml --out
default``) is a periodic orbit of that engine's own step map whose largest |Floquet
multiplier| is below 1 (docs/hunt-crossley.md). The fast tests read the stored files; the slow
one walks each engine 120 s open loop from its orbit.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from bipedbench.reports.metrics import analyze
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait_file import gait_path
from bipedbench.scenarios.scenario import load_scenario, read_gait_file, resolve_scenario
from bipedbench.studies.tuning.tune import step_map_resolution

from .conftest import engine_params

SCENARIO = "level-hc"
#: the engines with a stored level-hc gait (drake and box2d are plugins: their own gait folders)
ENGINES = ("reference", "mujoco", "pybullet", "dart", "pymunk", "drake", "box2d")
#: s walked by the slow test: the 120 s of the docs, shorter for the slower engines
DURATION = {"drake": 60.0}


def _params() -> list:
    return [p for p in engine_params() if p.values[0] in ENGINES]


def _stored(engine: str) -> dict:
    path = gait_path(SCENARIO, engine, "shared")
    if not path.exists():
        pytest.fail(f"no stored {path.name}")
    return read_gait_file(path)


def test_level_hc_is_a_builtin_with_the_hunt_crossley_law():
    scen = load_scenario(SCENARIO)
    assert scen.contact.law == "hunt-crossley"
    assert scen.contact.d == 100.0
    assert scen.contact.friction == "implicit"
    assert scen.contact.v_eps == 0.01


@pytest.mark.parametrize("engine", _params())
def test_stored_gait_is_a_stable_orbit(engine):
    data = _stored(engine)
    orbit = data["orbit"]
    assert orbit["engine"] == engine and orbit["contact"] == "shared"
    assert data["contact"]["law"] == "hunt-crossley"
    # box2d's float32 step map resolves 1e-7 only: its orbits are solved to 10x that
    assert orbit["residual"] <= max(1e-8, 10.0 * step_map_resolution(engine))
    mult = [math.hypot(re, im) for re, im in
            zip(orbit["multipliers_re"], orbit["multipliers_im"], strict=True)]
    assert max(mult) == pytest.approx(orbit["max_multiplier"], rel=1e-9)
    assert orbit["stable"] is True
    assert orbit["max_multiplier"] < 1.0
    assert orbit["steps_before_fall"] == -1  # still walking after the tuner's 30 steps


@pytest.mark.parametrize("engine", _params())
def test_run_picks_up_the_stored_gait(engine):
    scen = resolve_scenario(SCENARIO, engine=engine, contact="shared")
    assert scen.gait_source == gait_path(SCENARIO, engine, "shared").name, scen.gait_source
    assert not scen.gait_warning
    assert scen.initial.q, "the run starts on the stored orbit"
    assert scen.contact.law == "hunt-crossley"


@pytest.mark.slow
@pytest.mark.parametrize("engine", _params())
def test_open_loop_walk_keeps_walking(engine):
    duration = DURATION.get(engine, 120.0)
    scen = resolve_scenario(SCENARIO, [f"duration={duration}"], engine, "shared")
    rec = run(engine, replace(scen, duration=duration), "shared")
    metrics, _ = analyze(rec)
    assert rec.status == "walking", rec.reason
    assert metrics["control"] == "open loop"
    assert metrics["steps_total"] >= int(0.85 * duration / scen.gait.T_step)
    assert metrics["steps_steady"] == metrics["steps_total"]
    if duration >= 120:
        assert metrics["steps_total"] >= 100


@pytest.mark.parametrize("engine", _params())
def test_touchdown_force_starts_below_a_tenth_of_body_weight(engine):
    """The force of each touchdown's first engine step on the stored orbit: the law after one
    step of penetration, k·v·dt·(1 + d·v) ≤ 0.08 BW at the gait's 0.19 m/s touchdown (Kelvin–
    Voigt applies its full c·v, ~4 BW, at once)."""
    scen = resolve_scenario(SCENARIO, ["duration=3.5"], engine, "shared")
    rec = run(engine, scen, "shared", record_dt=scen.dt)
    bw = scen.body.body_weight
    firsts = []
    for foot in (0, 1):
        on = rec.grf[:, foot, 1] > 0
        firsts += [rec.grf[i, foot, 1] / bw for i in np.flatnonzero(on[1:] & ~on[:-1]) + 1]
    assert len(firsts) >= 3, firsts
    assert max(firsts) < 0.1, firsts


def test_the_comparison_runs_it_with_the_shared_law_only(tmp_path):
    from bipedbench.app.compare import compare
    from bipedbench.scenarios import DEFAULT_SCENARIOS

    assert SCENARIO in DEFAULT_SCENARIOS.split(",")
    assert load_scenario(SCENARIO).native_contact is False
    assert compare(engines="reference,mujoco", scenarios=f"level,{SCENARIO}",
                   contacts="shared,native", out=tmp_path, duration=0.3, workers=1, csv=True) == 0
    rows = pd.read_csv(tmp_path / "results.csv")
    trials = set(zip(rows.engine, rows.scenario, rows.contact, strict=True))
    assert trials == {("reference", "level", "shared"), ("mujoco", "level", "shared"),
                      ("mujoco", "level", "native"), ("reference", SCENARIO, "shared"),
                      ("mujoco", SCENARIO, "shared")}
