"""The paper's sweeps: the touchdown classification and the step-length pattern."""

import pytest

from bipedbench.studies.sweeps import classify_touchdown, run_sweep


def test_classification_rule():
    assert classify_touchdown(0.6) == "scuffing"
    assert classify_touchdown(0.1) == "normal"
    assert classify_touchdown(-0.4) == "flip-back"
    assert classify_touchdown(None) == "no touchdown"


@pytest.mark.slow
def test_step_length_sweep_goes_from_scuffing_to_flip_back(tmp_path):
    result = run_sweep("step-length", points=3, workers=2, out=tmp_path)
    rows = result["rows"]
    thetas = [r["theta"] for r in rows]
    assert thetas == sorted(thetas) and thetas[0] < 0.22 and thetas[-1] > 0.35
    assert rows[0]["pattern"] == "scuffing"
    assert rows[-1]["pattern"] == "flip-back"
    assert (tmp_path / "sweeps" / "step-length.json").exists()


def test_slope_family_is_a_family_of_orbits_across_the_sweep():
    """The stored slope family (python -m bipedbench.studies.tuning.family): each row an orbit."""
    from dataclasses import replace

    import numpy as np

    from bipedbench.analysis.stepmap import StepMap
    from bipedbench.scenarios.gait_file import gait_path, load_gait
    from bipedbench.studies.sweeps import _tuned_slope_points
    from bipedbench.studies.tuning.family import stored_family

    family = stored_family()
    assert family is not None, "no stored slope family"
    rows = [r for r in family["rows"] if r["converged"]]
    slopes = [r["slope"] for r in rows]
    # it passes a fold of A(α) at α = 0.0949 rad and ends there (module notes)
    assert max(slopes) >= 0.2 and min(slopes) <= 0.1 and len(rows) >= 6
    assert all(r["residual"] < 1e-8 for r in rows)
    assert all(abs(r["advance_m"] - family["step_length_m"]) < 1e-6 for r in rows)
    assert all(r["T_step"] == rows[0]["T_step"] for r in rows)  # held; A is solved for
    # the lowest slope of the family maps onto itself in the reference
    row = rows[0]
    scen, _ = load_gait(gait_path("slope", "reference", "shared"))
    scen = replace(scen, gait=replace(scen.gait, A=row["A"], T_step=row["T_step"]),
                   ground=replace(scen.ground, slope=row["slope"]),
                   contact=replace(scen.contact, touchdown=family["touchdown"]))
    s = np.array(row["section"])
    assert np.max(np.abs(StepMap("reference", scen, rtol=1e-8).step(s).s_next - s)) < 1e-7
    plotted = [p for p in _tuned_slope_points() if p["engine"] == "tuned family (reference)"]
    assert len(plotted) == len(rows)
