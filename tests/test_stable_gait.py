"""The stable level orbit found beyond the paper (scripts/stability_search.py)."""

import numpy as np
import pytest

from bipedbench.reports.metrics import compute_metrics
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait_file import gaits_dir, load_gait
from bipedbench.scenarios.scenario import load_scenario, with_tuned_gait

PATH = gaits_dir() / "stable-level-reference-shared.toml"


def test_stored_orbit_is_stable():
    scen, orbit = load_gait(PATH)  # the file names its scenario: its name is not one
    assert scen.name == "level" and orbit["scenario"] == "level"
    mult = np.hypot(orbit["multipliers_re"], orbit["multipliers_im"])
    assert orbit["residual"] < 1e-8 and mult.max() < 1.0


def _walk(duration: float):
    scen = with_tuned_gait(load_scenario("level"), "reference", "shared", str(PATH))
    return compute_metrics(run("reference", scen.with_overrides({"duration": duration}), "shared"))


def test_it_walks_from_the_orbit():
    m = _walk(4.0)
    assert m["status"] == "walking" and m["steps_total"] >= 3


@pytest.mark.slow
def test_it_walks_at_least_100_steps():
    m = _walk(110.0)
    assert m["status"] == "walking" and m["steps_total"] >= 100
