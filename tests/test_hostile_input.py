"""Hostile input on the command line: a correct result, or exit status 2 with one line naming the
input and the rule (never a traceback, a hang, or exit 0 with a wrong result)."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bipedbench.scenarios.scenario import resolve_scenario

BIN = str(Path(sys.executable).with_name("bipedbench"))
DATA = Path(__file__).resolve().parents[1] / "bipedbench" / "scenarios" / "data"


def bipedbench(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def refused(*args: str, needle: str = "") -> str:
    """Run ``bipedbench args``; assert exit 2 and one error line (containing ``needle``)."""
    proc = bipedbench(*args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert len(lines) == 1 and lines[0].startswith("bipedbench: error: "), proc.stderr
    assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """A folder of hostile inputs."""
    d = tmp_path_factory.mktemp("hostile")
    (d / "empty.toml").write_text("")
    (d / "nogait.toml").write_text("[orbit]\ndt = 1e-4\n")
    (d / "gait.json").write_text('{"gait": {"v0": 0.5}}')
    (d / "five.toml").write_text("gait = 5\n")
    (d / "bytes.toml").write_bytes(b"\xff\xfe[gait]\nv0 = 0.5\n")
    (d / "word.toml").write_text('[gait]\nv0 = "fast"\n')
    (d / "q0.toml").write_text("[gait]\nv0 = 0.5\n[orbit]\nq0 = 5\nqd0 = [1]\n")
    (d / "gaitonly.toml").write_text("[gait]\nv0 = 0.5\n")
    (d / "gaitdir").mkdir()
    (d / "afile").write_text("x")
    (d / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    (d / "deepkey.toml").write_text("a" + ".a" * 3000 + " = 1\n")
    (d / "big.toml").write_text("# " + "x" * (1 << 20) + "\n")
    tuned = (DATA / "gaits" / "level-mujoco-shared.toml").read_text()
    for name, dt in (("tiny", "1e-12"), ("negative", "-1")):
        lines = [f"dt = {dt}" if line.startswith("dt = ") else line for line in tuned.splitlines()]
        (d / f"dt-{name}.toml").write_text("\n".join(lines) + "\n")
    slope = (DATA / "slope.toml").read_text().replace("slope = 0.2", "slope = 0.3")
    slope = slope.replace("k = 2.0e5", "k = 1.0e5").replace("v0 = 0.5", "v0 = 0.9")
    (d / "mine").mkdir()
    (d / "mine" / "slope.toml").write_text("\n".join(
        line for line in slope.splitlines() if not line.startswith("name")) + "\n")
    shutil.copy(DATA / "level.toml", d / "mine" / "level.toml")
    return d


# --- 1. a tuned gait only for the scenario it was tuned for ----------------------------------
def test_own_scenario_file_keeps_its_ground_contact_and_gait(files):
    scen = resolve_scenario(files / "mine" / "slope.toml", None, "reference", "shared")
    assert (scen.ground.slope, scen.contact.k, scen.gait.v0) == (0.3, 1e5, 0.9)
    assert "own gait" in scen.gait_source and "ground.slope = 0.3" in scen.gait_source


def test_copy_of_a_builtin_gets_its_tuned_gait_by_content(files):
    scen = resolve_scenario(files / "mine" / "level.toml", None, "reference", "shared")
    assert scen.gait_source == "level-reference-shared.toml"


def test_set_gait_value_starts_from_that_value(tmp_path):
    import pandas as pd

    proc = bipedbench("run", "--engine", "reference", "--scenario", "level", "--set", "gait.v0=0.5",
                      "--json", "--duration", "0.05", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    row = json.loads(proc.stdout)
    assert "started from the gait law" in row["gait_source"]
    assert pd.read_parquet(tmp_path / "trajectory.parquet")["xd"].iloc[0] == pytest.approx(0.5)
    scen = resolve_scenario("level", ["gait.v0=0.5"], "reference", "shared")
    assert scen.gait.v0 == 0.5 and not scen.initial.q


def test_set_of_an_unchanged_value_keeps_the_orbit_start():
    scen = resolve_scenario("level", ["contact.k=2e5"], "reference", "shared")
    assert scen.initial.q and scen.gait_source == "level-reference-shared.toml"


# --- 2. one name per scenario in a comparison ------------------------------------------------
@pytest.mark.parametrize("extra", [["--set", "name=walk"], []])
def test_compare_refuses_two_scenarios_of_one_name(files, tmp_path, extra):
    second = "slope" if extra else str(files / "mine" / "level.toml")
    refused("compare", "--engines", "reference", "--scenarios", f"level,{second}", *extra,
            "--out", str(tmp_path), needle="--scenarios")
    assert not (tmp_path / "trials").exists()


# --- 3. unknown choices, empty lists, counts, times ------------------------------------------
@pytest.mark.parametrize(("argv", "needle"), [
    (["check-engine", "mujoco", "--contact", "shraed"], "--contact = 'shraed'"),
    (["bench", "--contact", "bogus"], "--contact = 'bogus'"),
    (["run", "--contact", "bogus"], "--contact"),
    (["run", "--set", "duration=0"], "duration = 0.0: must be a finite number in (0, 3600] s"),
    (["run", "--duration", "0"], "--duration = 0.0: must be a finite number in (0, 3600] s"),
    (["run", "--dt", "1e-12"], "--dt = 1e-12: must be within"),
    (["compare", "--contact", ""], "--contact"),
    (["compare", "--scenarios", ""], "--scenarios"),
    (["compare", "--engines", ""], "--engines"),
    (["compare", "--scenarios", "level,,slope"], "--scenarios"),
    (["validate", "compass", "--engines", "nosuch"], "unknown engine 'nosuch'"),
    (["compare", "--engines", "mujoco,mujoco"], "lists 'mujoco' twice"),
    (["compare", "--workers", "-1"], "--workers"),
    (["compare", "--workers", "0"], "--workers"),
    (["validate", "compass", "--workers", "0"], "--workers"),
    (["sweep", "slope", "--points", "0"], "--points"),
    (["sweep", "slope", "--points", "-1"], "--points"),
    (["sweep", "slope", "--workers", "0"], "--workers"),
    (["tune", "--candidates", "0"], "--candidates"),
    (["tune", "--candidates", "-5"], "--candidates"),
    (["tune", "--seed", "/nonexistent.toml"], "--seed"),
    (["tune", "--engine-free", "bogus"], "--engine-free = 'bogus'"),
])
def test_bad_choices_and_counts(argv, needle):
    refused(*argv, needle=needle)


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "--dt", "0.005", "--duration", "0.001"], "--dt = 0.005: must be <= the duration"),
    (["compare", "--engines", "reference", "--duration", "5e-5"], "--duration = 5e-05: must be >="),
])
def test_dt_and_duration_together(argv, needle, tmp_path):
    refused(*argv, "--out", str(tmp_path / "o"), needle=needle)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("argv", "needle"), [
    ([], "must be SCENARIO ENGINE"),
    (["level", "nosuch"], "unknown engine 'nosuch'"),
    (["level", "reference", "v_eps=abc"], "v_eps = 'abc': must be a number"),
    (["level", "reference", "law=1"], "must be engine_free or a shared-law field"),
    (["level", "reference", "engine_free=bogus"], "engine_free = 'bogus'"),
    (["level", "reference", "/nonexistent.toml"], "is not a file"),
])
def test_tune_module_arguments(argv, needle, capsys):
    from bipedbench.studies.tuning.tune import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_tune_seed_json_or_without_an_orbit_is_refused(files):
    refused("tune", "--seed", str(DATA / "gaits" / "slope-family-reference-shared.json"),
            needle="invalid TOML")
    refused("tune", "--seed", str(files / "gaitonly.toml"), needle="has no [orbit] section")


def test_dask_without_distributed_names_the_package():
    if importlib.util.find_spec("distributed") is not None:
        pytest.skip("distributed is installed")
    refused("compare", "--executor", "dask", "--scheduler", "tcp://x:1", needle="'distributed'")


@pytest.mark.parametrize(("name", "needle"), [
    ("dt-tiny.toml", "orbit.dt = 1e-12: must be within"),
    ("dt-negative.toml", "orbit.dt = -1"),
])
def test_gait_file_orbit_dt_has_the_dt_rule(files, name, needle):
    refused("run", "--engine", "mujoco", "--gait", str(files / name), "--duration", "0.05",
            needle=needle)


# --- 4. malformed files, hostile paths and entry points --------------------------------------
@pytest.mark.parametrize(("name", "needle"), [
    ("empty.toml", "a gait file has a [gait] table"),
    ("nogait.toml", "a gait file has a [gait] table"),
    ("gait.json", "invalid TOML"),
    ("five.toml", "gait = 5: must be a table"),
    ("bytes.toml", "is not UTF-8 text"),
    ("word.toml", "gait.v0 = 'fast': must be a number"),
    ("q0.toml", "orbit.q0 = 5: must be a list of finite numbers"),
    ("gaitdir", "is a directory"),
    ("deep.toml", "nested deeper than"),
])
def test_malformed_gait_files(files, name, needle):
    line = refused("run", "--gait", str(files / name), "--duration", "0.05", needle=needle)
    assert line.startswith("bipedbench: error: --gait")


@pytest.mark.parametrize(("scenario", "needle"), [
    ("/dev/zero", "is not a regular file"),
    ("deep.toml", "nested deeper than"),
    ("deepkey.toml", "nested deeper than"),
    ("big.toml", "larger than 1 MiB"),
    ("gaitdir", "is a directory"),
])
def test_hostile_scenario_files(files, scenario, needle):
    path = scenario if scenario.startswith("/") else str(files / scenario)
    refused("run", "--scenario", path, needle=needle)


def test_deeply_nested_set_value():
    refused("run", "--set", "gait.v0=" + "[" * 3000 + "]" * 3000, needle="gait.v0")


@pytest.mark.parametrize("engine", ["os:path", "builtins:int", "nosuch.module:X", ":"])
def test_entry_point_that_is_not_an_adapter(engine):
    refused("run", "--engine", engine, needle="--engine")


@pytest.mark.parametrize("argv", [
    ["run", "--duration", "0.05", "--out"],
    ["compare", "--engines", "reference", "--out"],
    ["sweep", "slope", "--out"],
    ["validate", "compass", "--engines", "reference", "--out"],
])
@pytest.mark.parametrize("where", ["afile", "afile/under"])
def test_output_folder_that_is_a_file_or_under_one(files, argv, where):
    refused(*argv, str(files / where), needle="--out")


@pytest.mark.parametrize(("where", "needle"), [
    ("gaitdir", "is a folder"), ("afile/under.xml", "which is a file"),
])
def test_export_output_file(files, where, needle):
    refused("export", "--format", "mjcf", "--out", str(files / where), needle=needle)


def test_export_replaces_an_existing_file(tmp_path):
    for _ in range(2):
        assert bipedbench("export", "--format", "urdf", "--out", str(tmp_path / "b.urdf")).returncode == 0
    refused("export", "--format", "urdf", "--out", str(tmp_path / "new") + "/", needle="is a folder")


def test_unwritable_output(tmp_path):
    refused("run", "--duration", "0.05", "--out", "/proc/bipedbench-out", needle="not writable")
    if os.geteuid() != 0:  # root writes anywhere: only a non-root user meets a read-only folder
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        refused("export", "--format", "urdf", "--out", str(ro / "b.urdf"), needle="not writable")


# --- 5. unknown keys: the key, the valid names, the closest ----------------------------------
def test_unknown_set_key_names_the_key():
    line = refused("run", "--set", "gait.vv0=1")
    assert line.startswith("bipedbench: error: --set: gait.vv0: unknown key (valid: A, T_step")
    assert line.endswith("did you mean 'v0'?")


# --- 6. help, the engines table, the pybullet banner -----------------------------------------
def test_help_has_no_markup_and_documents_engine_and_contact():
    top = bipedbench("--help").stdout
    assert "``" not in top and "The bipedbench command line." in top
    run = bipedbench("run", "--help").stdout
    assert "default: reference" in run and "default: shared" in run


def test_engines_table_has_a_header_and_aligned_columns():
    proc = bipedbench("engines")
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["NAME", "SOURCE", "VERSION"]
    starts = set()
    for line in lines:
        name, source, version = line.split(maxsplit=2)
        starts.add((line.index(source, len(name)), line.index(version, line.index(source) + len(source))))
    assert len(starts) == 1, proc.stdout
    assert "pybullet build time" not in proc.stdout + proc.stderr


# --- 7. exports that hold outside bipedbench -------------------------------------------------
@pytest.mark.parametrize("integrator", ["discrete", "Euler", "RK4", "implicit", "implicitfast"])
def test_exported_mjcf_is_stable_under_every_integrator(tmp_path, integrator):
    mujoco = pytest.importorskip("mujoco")
    import numpy as np

    proc = bipedbench("export", "--format", "mjcf", "--out", str(tmp_path / "b.xml"))
    assert proc.returncode == 0 and "stable under every integrator" in proc.stdout
    xml = (tmp_path / "b.xml").read_text().replace('integrator="discrete"',
                                                   f'integrator="{integrator}"')
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[1] = 0.95  # standing: the feet in contact, the slides loaded
    mujoco.mj_step(model, data, 4000)
    assert np.all(np.isfinite(data.qpos)) and 0.9 < data.qpos[1] < 1.0, data.qpos
    slides = [model.joint(n).qposadr[0] for n in ("knee0", "knee1", "ankle0", "ankle1")]
    assert np.max(np.abs(data.qpos[slides])) < 2e-4  # held at their target 0 under load


def test_exported_urdf_says_how_to_load_it(tmp_path):
    proc = bipedbench("export", "--format", "urdf", "--out", str(tmp_path / "b.urdf"))
    assert proc.returncode == 0 and "URDF_USE_INERTIA_FROM_FILE" in proc.stdout
    assert "URDF_USE_INERTIA_FROM_FILE" in (tmp_path / "b.urdf").read_text()


def test_a_changed_input_file_is_read_again_and_each_read_gets_its_own_copy(tmp_path):
    from bipedbench.core.config import load_toml
    from bipedbench.core.errors import SpecError

    path = tmp_path / "x.toml"
    path.write_text("a = 1\n[t]\nb = [1, 2]\n")
    first = load_toml(path)
    first["t"]["b"].append(3)  # the caller's copy only
    assert load_toml(path) == {"a": 1, "t": {"b": [1, 2]}}
    info = path.stat()
    path.write_text("a = 2\n[t]\nb = [1, 2]\n")  # same size
    os.utime(path, ns=(info.st_atime_ns, info.st_mtime_ns + 1_000_000))
    assert load_toml(path)["a"] == 2
    path.write_text("a = [\n")
    with pytest.raises(SpecError, match="invalid TOML"):
        load_toml(path)
