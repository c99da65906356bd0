import json
import subprocess
import sys

import pandas as pd
import pytest

from bipedbench.app.cli import main

RUN_KEYS = {
    "engine", "engine_version", "scenario", "contact", "dt", "duration", "status", "steps_total",
    "steps_steady", "steps_before_fall", "fall_time_s", "step_period_s", "step_length_m", "speed_mps",
    "duty_factor", "double_support_fraction", "theta_td_rad", "grf_impact_bw", "grf_loading_bw",
    "grf_valley_bw", "grf_pushoff_bw",
    "rtf", "wall_s",
}


def test_run_json_and_trajectory(tmp_path, capsys):
    assert main(["run", "--engine", "reference", "--duration", "0.3", "--json",
                 "--out", str(tmp_path)]) == 0
    row = json.loads(capsys.readouterr().out)
    assert RUN_KEYS <= set(row)
    assert row["status"] in ("walking", "fell", "diverged")
    traj = pd.read_parquet(tmp_path / "trajectory.parquet")
    for col in ["t", "x", "z", "phi0", "phi1", "len0", "len1", "grf0_x", "grf0_z", "grf1_x", "grf1_z"]:
        assert col in traj
    assert traj["t"].diff().max() <= 1e-3 + 1e-12
    assert len(traj) == 300


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--set", "gait.v0=abc"], "gait.v0 = 'abc': must be a number"),
        (["run", "--engine", "mujco"], "did you mean 'mujoco'"),
        (["run", "--scenario", "levle"], "did you mean 'level'"),
        (["run", "--set", "ground.slope=2.0"], "ground.slope = 2.0: must be within ±0.5 rad"),
        (["run", "--set", "gait.vv0=1"], "--set: gait.vv0: unknown key (valid: A, T_step, knee"),
        (["run", "--contact", "shraed"], "--contact: invalid choice: 'shraed'"),
        (["bench", "--contact", "shared,bogus"], "--contact = 'bogus': must be one of shared, native"),
        (["run", "--duration", "-1"], "--duration = -1.0: must be a finite number in (0, 3600] s"),
        (["sweep", "slope", "--points", "0"], "--points = '0': must be an integer >= 1"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1


def test_engines_json_is_clean_json():
    out = subprocess.run([sys.executable, "-m", "bipedbench.app.cli", "engines", "--json"],
                         capture_output=True, text=True, check=True).stdout
    infos = {d["name"]: d for d in json.loads(out)}
    assert {"reference", "mujoco", "pybullet", "dart", "pymunk"} <= set(infos)
    assert infos["reference"]["available"]


def test_export_commands_write_loadable_models(tmp_path):
    import mujoco
    import pybullet as p

    from bipedbench.core.spec import BipedSpec

    spec = BipedSpec()
    assert main(["export", "--format", "mjcf", "--out", str(tmp_path / "b.xml")]) == 0
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "b.xml"))
    assert sum(model.body_mass) == pytest.approx(spec.total_mass, rel=1e-9)
    assert main(["export", "--format", "urdf", "--out", str(tmp_path / "b.urdf")]) == 0
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(tmp_path / "b.urdf"), flags=p.URDF_USE_INERTIA_FROM_FILE,
                          physicsClientId=cid)
        masses = [p.getDynamicsInfo(body, j, physicsClientId=cid)[0]
                  for j in range(-1, p.getNumJoints(body, physicsClientId=cid))]
        assert sum(masses) == pytest.approx(spec.total_mass, rel=1e-9)
    finally:
        p.disconnect(cid)
