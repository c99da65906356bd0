"""Fast checks of the tuning tools (basic motion, step map, batch walker, gait files)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bipedbench.analysis.stepmap import StepMap, swap
from bipedbench.core.spec import BipedSpec, ContactParams, Ground
from bipedbench.scenarios.control import Control
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_path, gait_toml, load_gait
from bipedbench.studies.tuning.basic_motion import _simulate
from bipedbench.studies.tuning.tuned_gait import TuneResult, stored_orbit, write_gait

LEVEL_REF = gait_path("level", "reference", "shared")


@pytest.fixture(scope="module")
def level_orbit():
    if not LEVEL_REF.exists():
        pytest.skip("no stored level gait")
    return load_gait(LEVEL_REF)


def test_gait_file_is_a_valid_orbit_record(level_orbit):
    scen, orbit = level_orbit
    assert scen.gait.ratio == 3.0 and scen.gait.psi == 0.0
    assert orbit["residual"] < 1e-8
    assert orbit["steps_walked"] >= 11
    assert len(orbit["section"]) == 7 and len(orbit["q0"]) == 8
    assert len(orbit["multipliers_re"]) == len(orbit["multipliers_im"]) == 7
    mods = np.hypot(orbit["multipliers_re"], orbit["multipliers_im"])
    assert math.isclose(max(mods), orbit["max_multiplier"], rel_tol=1e-9)


def test_write_gait_reads_back_what_it_wrote(level_orbit, tmp_path):
    scen, orbit = level_orbit
    o = stored_orbit(scen, orbit)
    res = TuneResult(scen, o, orbit["engine"], orbit["contact"], orbit["dt"], None,
                     orbit["steps_walked"], dict(zip(orbit["push_mps"], orbit["push_steps"], strict=True)),
                     command=orbit["command"], initial=(np.array(orbit["q0"]), np.array(orbit["qd0"])))
    path = write_gait(res, tmp_path / "level-reference-shared.toml")
    assert path.read_text().startswith("# tuned gait: scenario level, engine reference, shared contact\n"
                                       f"# regenerate: {orbit['command']}\n\n[gait]\n")
    scen2, orbit2 = load_gait(path)
    assert scen2 == replace(scen, control=Control())  # a re-tuned orbit needs its own feedback
    assert orbit2 == {**orbit, "scenario": "level", "steps_before_fall": -1,
                      "max_multiplier": o.max_multiplier, "stable": o.stable}
    # numpy to Python, a non-finite float as a string (as the hand-written writer did)
    assert gait_toml({"orbit": {"x": math.nan, "n": np.int64(3)}}) == '[orbit]\nx = "nan"\nn = 3\n'


def test_step_map_returns_the_stored_orbit(level_orbit):
    scen, orbit = level_orbit
    mp = StepMap("reference", scen)
    s = np.array(orbit["section"])
    res = mp.step(s)
    assert res.ok
    assert np.max(np.abs(res.s_next - s)) < 1e-8
    assert res.advance > 0.4  # a walking step, not the standing fixed point


def test_swap_relabels_legs():
    s = np.arange(7.0)
    assert list(swap(s)) == [0, 2, 1, 3, 4, 6, 5]
    assert np.all(swap(swap(s)) == s)


def test_step_map_rejects_even_ratio(level_orbit):
    scen, _ = level_orbit
    with pytest.raises(ValueError):
        StepMap("batch", replace(scen, gait=replace(scen.gait, ratio=2.0)))


def test_batch_walker_agrees_with_reference(level_orbit):
    scen, orbit = level_orbit
    s = np.array(orbit["section"])
    ref = StepMap("reference", scen, rtol=1e-10).step(s).s_next
    batch = StepMap("batch", scen, n_per_step=4000).step(s).s_next
    assert np.max(np.abs(batch - ref)) < 2e-3


def test_basic_motion_lands_symmetrically():
    # the launch speed nominal_gait finds for θ = 0.32 rad lands at φ_sw = +θ, φ_st = −θ
    bm = _simulate(BipedSpec(), Ground(), ContactParams(), 0.32, 1.221227777445936, Gait())
    assert abs(bm.landing_angle - 0.32) < 3e-3
    assert abs(bm.stance_angle + 0.32) < 1e-2
    assert 0.6 < bm.swing_time < 1.1
    # slower: the stance leg does not get to −θ before the swing lands
    slow = _simulate(BipedSpec(), Ground(), ContactParams(), 0.32, 1.15, Gait())
    assert not (abs(slow.landing_angle - 0.32) < 3e-3)
