"""The compass gait's fields of a run (`bipedbench run --scenario compass-gait --json`)."""

from __future__ import annotations

import pytest

from bipedbench.runner.trial import run_trial
from bipedbench.scenarios.scenario import resolve_scenario
from bipedbench.studies.validation.compass import available_engines
from bipedbench.studies.validation.compass_run import FIELDS, run_fields
from bipedbench.studies.validation.rigid_compass import RigidCompass


@pytest.fixture(scope="module")
def mujoco_run():
    if "mujoco" not in available_engines(("mujoco",)):
        pytest.skip("mujoco not installed")
    scen = resolve_scenario("compass-gait", [], "mujoco", "shared", "auto")
    return run_trial("mujoco", scen, "shared", None, 8.0)


def test_run_walks_on_the_stored_cycle(mujoco_run):
    row, _ = mujoco_run
    assert row["status"] == "walking"
    assert row["steps_steady"] == row["steps_total"] >= 9


def test_post_impact_rates_match_the_rigid_model(mujoco_run):
    """The run's effective post-impact rates (median over steady steps: the state 60 ms after
    each touchdown carried back to it by the rigid swing flow) are the rigid model's within
    2 %, the impact lasting a few ms."""
    _, rec = mujoco_run
    fields = run_fields(rec)
    assert set(fields) == {*FIELDS, *(f"{f}_spread" for f in FIELDS)}
    rigid = RigidCompass.from_spec(rec.scenario.body, rec.scenario.ground.slope).limit_cycle()
    trailing, landing = rigid.post[2], rigid.post[3]
    assert fields["post_impact_phid_trailing_rad_s"] == pytest.approx(trailing, rel=0.02)
    assert fields["post_impact_phid_landing_rad_s"] == pytest.approx(landing, rel=0.02)
    assert 0.001 < fields["impact_duration_s"] < 0.01
    assert fields["post_impact_phid_landing_rad_s_spread"] < 1e-2
