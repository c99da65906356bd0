"""The combinations with no step-to-step design that holds: listed once per gait folder, with the
measurement that says why, and shown beside their open-loop runs in the report."""

from pathlib import Path

import pytest

from bipedbench.reports.html import render
from bipedbench.scenarios import gait_file
from bipedbench.scenarios.gait_file import DESIGN_GAPS, control_note, design_gap, design_gaps

GAPS = '''
["level-dart-native"]
reason = "rigid contact: the step map jumps"
command = "bipedbench control --engine dart --scenario level --contact native"
'''


@pytest.fixture
def folder(tmp_path, monkeypatch) -> Path:
    (tmp_path / DESIGN_GAPS).write_text(GAPS)
    monkeypatch.setattr(gait_file, "engine_gaits_dir", lambda engine: tmp_path)
    return tmp_path


def test_a_listed_combination_has_its_reason(folder):
    assert design_gap("level", "dart", "native") == "rigid contact: the step map jumps"
    assert design_gap("level", "dart", "shared") is None
    assert design_gap("slope", "dart", "native") is None
    assert design_gaps(folder) == {("level", "dart", "native"): "rigid contact: the step map jumps"}


def test_a_folder_without_the_file_lists_nothing(tmp_path):
    assert design_gaps(tmp_path) == {}


def test_the_note_is_for_open_loop_rows_only(folder):
    row = {"engine": "dart", "scenario": "level", "contact": "native", "status": "fell",
           "control": "open loop"}
    assert control_note(row) == "rigid contact: the step map jumps"
    assert control_note({**row, "control": "step-to-step"}) is None
    assert control_note({"engine": "dart", "scenario": None, "contact": None,
                         "status": "unavailable"}) is None


def test_the_report_shows_why_beside_the_open_loop_run(folder):
    row = {"engine": "dart", "scenario": "level", "contact": "native", "status": "fell",
           "reason": "hip below 0.6 m", "control": "open loop"}
    row["control_note"] = control_note(row)
    html = render([row], {}, {"engines": []})
    assert "no design holds: rigid contact: the step map jumps" in html


def test_every_listed_combination_is_a_stored_scenario_of_a_known_engine():
    from bipedbench.engines.registry import entries
    from bipedbench.scenarios.scenario import builtin_names

    engines, scenarios = set(entries()), set(builtin_names())
    for folder in {gait_file.engine_gaits_dir(e) for e in engines}:
        for (scenario, engine, contact) in design_gaps(folder):
            assert scenario in scenarios and engine in engines and contact in ("shared", "native")


def test_run_prints_why_a_listed_combination_walks_open_loop(capsys):
    import json

    from bipedbench.app.cli import main

    assert main(["run", "--engine", "pymunk", "--scenario", "level", "--contact", "native",
                 "--duration", "0.3", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["control"] == "open loop"
    assert row["control_note"] == design_gap("level", "pymunk", "native") is not None
