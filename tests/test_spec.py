import math

import pytest

from bipedbench.core.config import parse_override
from bipedbench.core.errors import SpecError
from bipedbench.core.spec import BipedSpec, Ground
from bipedbench.scenarios.scenario import Scenario, load_scenario


def test_derived_quantities_match_table_1():
    s = BipedSpec()
    assert s.bar_inertia == pytest.approx(0.6441, abs=5e-5)
    assert s.total_mass == pytest.approx(46.4)
    assert s.body_weight == pytest.approx(455.2, abs=0.05)
    # thigh + shank at zero knee offset give back the bar exactly
    (_, mt, dt_, it), (_, ms, ds, is_), _ = s.segments()
    com = (mt * dt_ + ms * ds) / (mt + ms)
    assert com == pytest.approx(s.leg_com)
    assert it + is_ + mt * (dt_ - com) ** 2 + ms * (ds - com) ** 2 == pytest.approx(s.bar_inertia)
    # and with the foot, the Table-1 inertia about the combined COM
    cb = s.leg_foot_com
    total = s.bar_inertia + s.leg_mass * (s.leg_com - cb) ** 2 + s.foot_mass * (s.foot_offset - cb) ** 2
    assert total == pytest.approx(0.8549)


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("body.leg_mass=-1", "body.leg_mass = -1.0: must be a finite number in (0, 10000] kg"),
        ("body.foot_offset=1.2", "body.foot_offset = 1.2: must be <= leg_length"),
        ("ground.slope=2.0", "ground.slope = 2.0: must be within ±0.5 rad"),
        ("gait.v0=nan", "gait.v0"),
        ("gait.vv0=1", "did you mean 'v0'"),
        ("contact.k=abc", "contact.k = 'abc': must be a number"),
        ("gait.knee=3", "gait.knee = 3: must be true or false"),
    ],
)
def test_bad_overrides_name_field_and_rule(override, needle):
    with pytest.raises(SpecError) as info:
        load_scenario("level", [override])
    msg = str(info.value)
    assert needle in msg
    assert "\n" not in msg


def test_toml_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "mine.toml"
    bad.write_text("[gait]\nv0 = 0.5\nA = -1\n")
    with pytest.raises(SpecError, match=r"scenario mine.toml: gait.A = -1.0: must be within"):
        load_scenario(bad)
    bad.write_text("[gait\nv0 = ")
    with pytest.raises(SpecError, match="invalid TOML"):
        load_scenario(bad)
    bad.write_text("[gaitt]\nv0 = 1\n")
    with pytest.raises(SpecError, match="did you mean 'gait'"):
        load_scenario(bad)


def test_overrides_parse_toml_values():
    assert parse_override("gait.v0=0.6") == ("gait.v0", 0.6)
    assert parse_override("gait.knee=true") == ("gait.knee", True)
    s = load_scenario("slope", ["gait.v0=0.61", "contact.k=3e5", "ground.slope=-0.1"])
    assert (s.gait.v0, s.contact.k, s.ground.slope) == (0.61, 3e5, -0.1)
    assert isinstance(s, Scenario)


def test_builtin_scenarios():
    level, slope = load_scenario("level"), load_scenario("slope")
    assert level.ground.slope == 0.0 and not level.gait.knee
    assert slope.ground.slope == pytest.approx(0.2) and slope.gait.knee
    assert slope.gait.theta == pytest.approx(0.27)


def test_ground_frame():
    g = Ground(slope=0.2)
    nx, nz = g.normal
    tx, tz = g.tangent
    assert nx * tx + nz * tz == pytest.approx(0.0)
    assert math.hypot(nx, nz) == pytest.approx(1.0)
    assert g.height(1.0) == pytest.approx(math.tan(0.2))
