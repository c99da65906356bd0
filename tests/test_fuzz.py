"""Property-based fuzzing of every input path: bad input is one clear line, never a traceback."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bipedbench.app.cli import main
from bipedbench.core.errors import SpecError
from bipedbench.core.io import check_out_dir, check_out_file
from bipedbench.scenarios.scenario import Scenario, load_scenario, with_tuned_gait

FUZZ = settings(max_examples=400, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _numeric_fields(cls=Scenario, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            out += _numeric_fields(type(default), path + ".")
        elif isinstance(default, float):
            out.append(path)
    return out


NUMERIC = _numeric_fields()
KNOWN_TOP = {f.name for f in dataclasses.fields(Scenario)}

bad_numbers = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e30, -1e30])
wrong_types = st.one_of(
    st.text(min_size=1, max_size=8).map(lambda s: f'"{s}"'),
    st.just("true"), st.just("[1, 2]"), st.just("{a = 1}"), st.just("'x'"),
)


def _assert_contract(err: SpecError, field: str | None = None) -> None:
    """One line ``[source: ]field[ = value]: rule``, naming ``field`` when given."""
    msg = str(err)
    assert "\n" not in msg
    assert err.rule and msg.endswith(err.rule) and ": " in msg
    if field is not None:
        assert field in msg


@FUZZ
@given(field=st.sampled_from(NUMERIC), value=st.one_of(bad_numbers.map(repr), wrong_types))
def test_invalid_override_values(field, value):
    value = {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(value, value)
    with pytest.raises(SpecError) as info:
        load_scenario("level", [f"{field}={value}"])
    _assert_contract(info.value, field)


@FUZZ
@given(field=st.sampled_from(NUMERIC), value=st.floats(allow_nan=False, allow_infinity=False))
def test_any_finite_override_loads_or_names_its_field(field, value):
    try:
        scen = load_scenario("level", [f"{field}={value!r}"])
    except SpecError as err:
        _assert_contract(err)
        return
    assert isinstance(scen, Scenario)


@FUZZ
@given(key=st.from_regex(r"[a-z_]{1,10}(\.[a-z_]{1,10})?", fullmatch=True))
def test_unknown_keys_suggest_or_list(key):
    head = key.split(".")[0]
    if head in KNOWN_TOP:
        return  # a real field: covered above
    with pytest.raises(SpecError) as info:
        load_scenario("level", [f"{key}=1.0"])
    _assert_contract(info.value)
    assert "unknown key" in str(info.value)


VALID = """name = "fuzz"
duration = 2.0
dt = 1e-4
[ground]
slope = 0.1
[gait]
v0 = 0.5
A = 0.03
knee = true
[contact]
k = 2e5
[body]
leg_mass = 7.85
"""


@FUZZ
@given(cut=st.integers(min_value=0, max_value=len(VALID)),
       junk=st.text(alphabet=st.characters(codec="utf-8"), max_size=12))
def test_truncated_or_corrupted_toml(tmp_path_factory, cut, junk):
    path = tmp_path_factory.mktemp("fuzz") / "s.toml"
    text = VALID[:cut] + junk
    path.write_text(text, encoding="utf-8")
    try:
        tomllib.loads(text)
        parses = True
    except tomllib.TOMLDecodeError:
        parses = False
    try:
        load_scenario(path)
    except SpecError as err:
        _assert_contract(err)
        if not parses:
            assert "invalid TOML" in str(err) and "s.toml" in str(err)
        return
    assert parses


@settings(max_examples=150, deadline=None, derandomize=True)
@given(field=st.sampled_from(NUMERIC), value=bad_numbers)
def test_cli_exit_status_2_and_one_line(field, value):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["run", "--engine", "reference", "--set", f"{field}={value!r}"])
    assert code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bipedbench: error:") and field in lines[0]


# --- gait files, nested TOML, output paths ---------------------------------------------------
toml_scalars = st.one_of(
    st.floats(allow_nan=False, width=32).map(repr), st.integers(-10, 10).map(str),
    st.sampled_from(["true", '"x"', "nan", "inf", "-1e-12", "1e300", "[]", "[1, 2]", "{a = 1}"]),
)
GAIT_KEYS = ["v0", "T_step", "A", "knee", "vv0"]
ORBIT_KEYS = ["dt", "q0", "qd0", "engine", "section", "residual"]


@st.composite
def gait_files(draw) -> str:
    """Gait-file texts: some tables missing, mistyped or holding bad values."""
    lines = []
    for table, keys in (("gait", GAIT_KEYS), ("contact", ["k", "mu"]), ("ground", ["slope"]),
                        ("orbit", ORBIT_KEYS)):
        shape = draw(st.sampled_from(["table", "table", "absent", "scalar"]))
        if shape == "scalar":
            lines.insert(0, f"{table} = {draw(toml_scalars)}")
        elif shape == "table":
            lines.append(f"[{table}]")
            for key in draw(st.lists(st.sampled_from(keys), unique=True, max_size=3)):
                value = draw(st.one_of(toml_scalars, st.lists(toml_scalars, max_size=9).map(
                    lambda v: "[" + ", ".join(v) + "]")))
                lines.append(f"{key} = {value}")
    return "\n".join(lines) + "\n"


def _valid_toml(text: str) -> bool:
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return False
    return True


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=gait_files(), engine=st.sampled_from(["reference", "mujoco"]))
def test_gait_files_apply_or_name_their_field(tmp_path_factory, text, engine):
    path = tmp_path_factory.mktemp("gait") / "g.toml"
    path.write_text(text)
    try:
        scen = with_tuned_gait(load_scenario("level"), engine, "shared", str(path))
    except SpecError as err:
        _assert_contract(err)
        return
    assert _valid_toml(text) and isinstance(scen, Scenario) and scen.gait_source == "g.toml"


nested = st.tuples(st.sampled_from(["[]", "{}", "."]), st.integers(1, 3000))


def _nested_text(kind: str, depth: int) -> str:
    """``depth`` levels of arrays, inline tables or dotted keys."""
    if kind == ".":
        return "a" + ".a" * depth + " = 1"
    if kind == "[]":
        return "v = " + "[" * depth + "1" + "]" * depth
    return "v = " + "{w = " * depth + "1" + "}" * depth


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shape=nested, where=st.sampled_from(["file", "set"]))
def test_nested_toml_is_one_line(tmp_path_factory, shape, where):
    kind, depth = shape
    text = _nested_text(kind, depth)
    try:
        if where == "file":
            path = tmp_path_factory.mktemp("deep") / "s.toml"
            path.write_text(text)
            load_scenario(path)
        else:
            load_scenario("level", ["gait." + text.replace("v = ", "v0=")])
    except SpecError as err:
        _assert_contract(err)
        return
    raise AssertionError("a nested value loaded as a scenario")


path_parts = st.lists(st.sampled_from(["afile", "adir", "new", "..", "."]), min_size=1, max_size=4)


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(parts=path_parts, as_file=st.booleans())
def test_output_paths_accepted_are_writable(tmp_path_factory, parts, as_file):
    root = tmp_path_factory.mktemp("out") / "a" / "b"
    root.mkdir(parents=True)
    (root / "afile").write_text("x")
    (root / "adir").mkdir()
    target = root.joinpath(*parts)
    try:
        (check_out_file if as_file else check_out_dir)(target)
    except SpecError as err:
        _assert_contract(err, "--out")
        assert not (target.is_file() if as_file else target.is_dir())  # an existing target is fine
        return
    if as_file:  # accepted: writing it works
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("ok")
    else:
        target.mkdir(parents=True, exist_ok=True)
        (target / "result.json").write_text("{}")
