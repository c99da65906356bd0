"""Terrains: a ground profile is one class and a scenario on it one TOML file.

The test defines a two-segment profile (level, then a climb from x = 0.8 m) as a new terrain
class, writes a scenario TOML on it, and runs the reference and MuJoCo on it in shared contact:
both feel the second piece (their walks leave the level ground's), they agree with each other as
closely as on a line, and each touchdown beyond the kink lands on the climb. The built-in
polyline terrain equals the line it draws, and bad profiles are one-line errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pytest
import tomli_w

from bipedbench.core.config import num, to_dict, within
from bipedbench.core.errors import SpecError, Unsupported
from bipedbench.core.state import PHI0, X, Z, foot_kinematics
from bipedbench.core.terrain import Ground, Piece, Polyline, Terrain, register_terrain
from bipedbench.engines.base import Capability, SimSetup
from bipedbench.engines.registry import get_engine
from bipedbench.runner.trial import run_trial
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import load_scenario, resolve_scenario

from .conftest import engine_params

DURATION = 3.0  #: s, the level gait's first three steps (it is an unstable orbit)


@register_terrain
@dataclass(frozen=True)
class Ramp(Terrain):
    """Level ground, then a straight climb at ``slope`` from ``x_start``."""

    kind: ClassVar[str] = "test-ramp"

    x_start: float = num(0.8, within(0.0, 100.0, "m"), "m, where the climb starts")
    climb: float = num(0.02, within(-0.5, 0.5, "rad"), "rad, the climb's slope")

    def pieces(self) -> tuple[Piece, ...]:
        level = Ground().normal
        return (Piece(-math.inf, 0.0, 0.0, *level),
                Piece(self.x_start, self.x_start, 0.0, -math.sin(self.climb), math.cos(self.climb)))


def climb_landings(rec, delay: float) -> list[tuple[float, float]]:
    """(x, z) m of the landing foot ``delay`` s after each touchdown ≥ 0.2 m up the ramp (the
    climb ≥ 4 mm above the level there), within the run."""
    ground, s0, out = rec.scenario.ground, rec.scenario.body.foot_offset, []
    for t_on, foot, sign in rec.detail.events:
        n = int(np.searchsorted(rec.t, t_on + delay))
        if sign < 0 or n >= len(rec.t):
            continue
        px, pz = foot_kinematics(rec.q[n], rec.qd[n], s0)[0][int(foot)]
        if px > ground.x_start + 0.2:
            out.append((float(px), float(pz)))
    return out


@pytest.fixture(scope="module")
def ramp_toml(tmp_path_factory):
    """A scenario file on the ramp, with the level gait and the reference's orbit start."""
    level = resolve_scenario("level", engine="reference")
    table = {"name": "ramp", "description": "level, then a 0.02 rad climb", "duration": DURATION,
             "ground": {"kind": "test-ramp", "x_start": 0.8, "climb": 0.02},
             "contact": to_dict(level.contact), "gait": to_dict(level.gait),
             "initial": {"q": list(level.initial.q), "qd": list(level.initial.qd)}}
    path = tmp_path_factory.mktemp("terrain") / "ramp.toml"
    path.write_text(tomli_w.dumps(table))
    return path


@pytest.fixture(scope="module")
def walks(ramp_toml):
    scen = load_scenario(ramp_toml)
    flat = replace(scen, ground=Ground())
    return {(eng, kind): run(eng, s, "shared") for eng in ("reference", "mujoco")
            for kind, s in (("ramp", scen), ("flat", flat))}


def test_the_scenario_file_loads_the_new_terrain(ramp_toml):
    scen = load_scenario(ramp_toml)
    assert scen.ground == Ramp(x_start=0.8, climb=0.02)
    assert scen.ground.height(1.8) == pytest.approx(math.tan(0.02))
    assert scen.ground.slope == 0.0  # the nominal piece is the one under the origin


@pytest.mark.parametrize("engine", ["reference", "mujoco"])
def test_the_walk_feels_the_second_piece(walks, engine):
    ramp, flat = walks[engine, "ramp"], walks[engine, "flat"]
    assert ramp.status == flat.status == "walking"
    n = min(len(ramp.t), len(flat.t))
    before = ramp.t[:n] < 0.3  # no foot is beyond the kink yet
    assert np.array_equal(ramp.q[:n][before], flat.q[:n][before])
    assert np.abs(ramp.q[:n, Z] - flat.q[:n, Z]).max() > 5e-3  # the climb lifts the hip


@pytest.mark.parametrize("engine", ["reference", "mujoco"])
def test_touchdowns_beyond_the_kink_land_on_the_climb(walks, engine):
    rec = walks[engine, "ramp"]
    ground = rec.scenario.ground
    landed = climb_landings(rec, 0.02)  # loaded, 20 ms after the touchdown
    for px, pz in landed:
        assert pz > 0.5 * ground.height(px)  # nearer the climb than the level ground,
        assert -1e-4 < ground.penetration(px, pz) < 4e-3  # in it by the law's millimetres
    assert len(landed) >= 2


def test_a_result_row_names_the_profile(ramp_toml):
    row, _ = run_trial("reference", load_scenario(ramp_toml).with_overrides({"duration": 0.1}),
                       "shared")
    assert row["status"] == "walking" and row["ground"] == "test-ramp (2 pieces)"


def test_reference_and_mujoco_agree_on_the_ramp(walks):
    """Within the conformance tolerance over the first 2 s (two touchdowns on the climb); the
    unstable orbit parts them later, on the line as well (2.0 mm, 2.5 mrad by 3 s)."""
    ref, mj = walks["reference", "ramp"], walks["mujoco", "ramp"]
    n = int(np.searchsorted(ref.t, 2.0))
    assert np.array_equal(ref.t[:n], mj.t[:n])
    assert np.abs(ref.q[:n, [X, Z]] - mj.q[:n, [X, Z]]).max() < 1e-3  # m
    assert np.abs(ref.q[:n, PHI0:PHI0 + 2] - mj.q[:n, PHI0:PHI0 + 2]).max() < 1e-3  # rad


def test_a_straight_polyline_is_the_line():
    line = Ground(slope=0.1)
    poly = Polyline(x=(-1.0, 2.0), z=(-math.tan(0.1), 2.0 * math.tan(0.1)))
    for x in (-3.0, 0.0, 0.7, 5.0):
        assert poly.height(x) == pytest.approx(line.height(x), abs=1e-15)
        assert poly.normal_at(x) == pytest.approx(line.normal, abs=1e-15)
        assert poly.penetration(x, 0.01) == pytest.approx(-(x * line.normal[0]
                                                            + 0.01 * line.normal[1]), abs=1e-15)
    level = resolve_scenario("level", engine="reference").with_overrides({"duration": 1.0})
    a = run("mujoco", level, "shared")
    b = run("mujoco", replace(level, ground=Polyline(x=(-1.0, 5.0), z=(0.0, 0.0))), "shared")
    assert np.array_equal(a.q, b.q)


@pytest.mark.parametrize("table, field, rule", [
    ({"kind": "stairs"}, "ground.kind", "unknown terrain"),
    ({"kind": "polyline", "x": [0.0], "z": [0.0]}, "ground.x", "at least 2"),
    ({"kind": "polyline", "x": [0.0, -1.0], "z": [0.0, 0.0]}, "ground.x", "increase"),
    ({"kind": "polyline", "x": [-1.0, 1.0], "z": [0.1, 0.1]}, "ground.z", "origin"),
    ({"kind": "polyline", "x": [-1.0, 1.0], "z": [-0.9, 0.9]}, "ground.z", "rad"),
    ({"kind": "polyline", "x": [-1.0, 1.0], "z": [0.0]}, "ground.z", "one height per x"),
    ({"kind": "polyline", "x": [-1.0, 1.0], "z": [0.0, 0.0], "slope": 0.1}, "ground.slope",
     "unknown key"),
])
def test_bad_profiles_are_one_line_errors(tmp_path, table, field, rule):
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps({"ground": table}))
    with pytest.raises(SpecError, match=rule) as err:
        load_scenario(path)
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_a_terrain_field_may_not_shadow_the_nominal_slope():
    @dataclass(frozen=True)
    class Tilted(Terrain):
        kind: ClassVar[str] = "test-tilted"
        slope: float = 0.1  # type: ignore[assignment]

    with pytest.raises(ValueError, match="slope"):
        register_terrain(Tilted)


def test_tuning_refuses_a_profile():
    from bipedbench.engines.reference_batch import BatchWalker

    scen = load_scenario("level")
    with pytest.raises(Unsupported, match="straight ground"):
        BatchWalker(scen.body, Polyline(x=(-1.0, 1.0, 2.0), z=(0.0, 0.0, 0.1)), scen.contact,
                    [scen.gait])
    assert SimSetup(scen.body, Ramp(), scen.contact).ground.straight is False


@pytest.mark.parametrize("engine", engine_params())
def test_native_contact_builds_the_profile(engine):
    """An engine with ``native_terrain`` builds one box per piece: a profile of two collinear
    pieces walks as the line does, and a landing on the climb stands on it; without the
    capability a profile is an unsupported row."""
    cls = get_engine(engine)
    if Capability.NATIVE_CONTACT not in cls.capabilities:
        pytest.skip(f"{engine} has no native contact")
    level = resolve_scenario("level", engine=engine, contact="native")
    if Capability.NATIVE_TERRAIN not in cls.capabilities:
        row, rec = run_trial(engine, replace(level, ground=Ramp()), "native")
        assert row["status"] == "unsupported" and "straight ground only" in row["reason"]
        return
    slope = 0.1
    line = replace(level, ground=Ground(slope=slope), duration=1.0)
    t = math.tan(slope)
    bent = replace(line, ground=Polyline(x=(-1.0, 0.8, 5.0), z=(-t, 0.8 * t, 5.0 * t)))
    a, b = run(engine, line, "native"), run(engine, bent, "native")
    assert len(a.t) == len(b.t)
    assert np.abs(a.q - b.q).max() < 1e-9  # m, rad: the boxes' faces are the line

    rec = run(engine, replace(level, ground=Ramp(), duration=2.5), "native")
    ground = rec.scenario.ground
    landed = climb_landings(rec, 2e-3)  # 2 ms on: a rigid foot may lift again soon
    for px, pz in landed:
        assert pz > 0.5 * ground.height(px)  # on the climb,
        assert abs(ground.penetration(px, pz)) < 2e-3  # at its surface within millimetres
    assert len(landed) >= 1
