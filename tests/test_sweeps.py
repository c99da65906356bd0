"""The paper's sweeps: the touchdown classification and the step-length pattern."""

import pytest

from bipedbench.sweeps import classify_touchdown, run_sweep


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
