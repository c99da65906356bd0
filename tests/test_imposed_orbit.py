"""Imposed conditions of the orbit solve: the residual, the CLI's checks, the stored paper gaits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bipedbench.analysis.orbit import residual_batch, solve_orbit
from bipedbench.analysis.stepmap import NS, StepMap, StepResult
from bipedbench.app.cli import main
from bipedbench.engines.registry import describe
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_path, gaits_dir, load_gait
from bipedbench.scenarios.scenario import load_scenario
from bipedbench.studies.tuning.tuned_gait import stored_orbit

PAPER = {"theta_td": 0.32, "T_step": 1.035}  #: the paper's level walk (rad, s)
PAPER_GAITS = ("level-paper-reference-shared.toml", "level-paper-hc-reference-shared.toml")


class LinearMap:
    """A cheap affine step map: P(s; A) = s* + M (s − s*) + b (A − A*), with θ at touchdown
    and the step length affine in (s, A) too; its orbit under imposed θ is known exactly."""

    engine = "linear"
    touchdown = True

    def __init__(self) -> None:
        rng = np.random.default_rng(1)
        self.scenario = load_scenario("level")
        self.s_star = rng.normal(size=NS)
        self.M = 0.3 * rng.normal(size=(NS, NS))
        self.b = rng.normal(size=NS)
        self.c = rng.normal(size=NS)
        self.A_star = self.scenario.gait.A

    def evaluate(self, S: np.ndarray, gaits: list[Gait] | None = None,
                 workers: int | None = None) -> list[StepResult]:
        gaits = gaits or [self.scenario.gait] * len(S)
        out = []
        for s, g in zip(S, gaits, strict=True):
            da = g.A - self.A_star
            out.append(StepResult(self.s_star + self.M @ (s - self.s_star) + self.b * da,
                                  0.5 + 2.0 * da, True, "linear",
                                  0.3 + self.c @ (s - self.s_star) + 5.0 * da))
        return out


def test_imposed_residual_is_quantity_minus_target():
    mp = LinearMap()
    z = np.concatenate([mp.s_star + 0.01, [mp.A_star + 0.002]])
    F, qty, ok = residual_batch(mp, z, ("A",), workers=1,
                                impose={"theta_td": 0.31, "advance": 0.52})
    res = mp.evaluate(z[None, :NS], [replace(mp.scenario.gait, A=z[NS])])[0]
    assert ok[0] and F.shape == (1, NS + 2)
    np.testing.assert_allclose(F[0, :NS], res.s_next - z[:NS], atol=1e-15)
    assert F[0, NS] == pytest.approx(res.theta_td - 0.31, abs=1e-15)
    assert F[0, NS + 1] == pytest.approx(res.advance - 0.52, abs=1e-15)
    assert qty["theta_td"][0] == res.theta_td and qty["advance"][0] == res.advance


def test_imposed_theta_solves_the_square_system():
    mp = LinearMap()
    o = solve_orbit(mp, mp.s_star + 0.05, free=("A",), tol=1e-12, workers=1,
                    impose={"theta_td": 0.33})
    # exact: (I − M)(s − s*) = b·da and c·(s − s*) + 5·da = 0.03
    K = np.linalg.solve(np.eye(NS) - mp.M, mp.b)
    da = 0.03 / (mp.c @ K + 5.0)
    assert o.converged and o.theta_td == pytest.approx(0.33, abs=1e-12)
    assert o.gait.A - mp.A_star == pytest.approx(da, abs=1e-9)
    assert o.achieved() == {"theta_td": o.theta_td}


def test_more_conditions_than_free_fields_is_refused():
    mp = LinearMap()
    with pytest.raises(ValueError, match="at least as many free"):
        solve_orbit(mp, mp.s_star, free=("A",), impose={"theta_td": 0.3, "advance": 0.5})
    with pytest.raises(ValueError, match="cannot impose 'speed'"):
        solve_orbit(mp, mp.s_star, free=("A",), impose={"speed": 0.5})


def test_theta_td_of_the_stored_level_orbit_on_every_path():
    """The tuned level orbit's θ at touchdown, 0.2844 rad (docs/results.md), from the
    reference directly, through the driver (MuJoCo) and on the batch walker."""
    scen, info = load_gait(gait_path("level", "reference", "shared"))
    s = np.array(info["section"])
    ref = StepMap("reference", scen, touchdown=True).step(s)
    assert ref.theta_td == pytest.approx(0.28444, abs=1e-5)
    assert math.isnan(StepMap("reference", scen, rtol=1e-8).step(s).theta_td)  # not measured
    batch = StepMap("batch", scen, touchdown=True).step(s)
    assert batch.theta_td == pytest.approx(ref.theta_td, abs=1e-5)
    if describe("mujoco")["available"]:
        stepped = StepMap("mujoco", scen, touchdown=True).step(s)
        assert stepped.theta_td == pytest.approx(ref.theta_td, abs=1e-5)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--impose", "theta=0.3"], "--impose = 'theta=0.3': must be NAME=VALUE with NAME one of "
                                    "advance, theta_td"),
        (["--impose", "theta_td"], "must be NAME=VALUE"),
        (["--impose", "theta_td=abc"], "--impose theta_td = 'abc': must be a number"),
        (["--impose", "theta_td=1.5"], "--impose theta_td = '1.5': must be in (0.0, 1.0) rad"),
        (["--impose", "advance=0.05"], "--impose advance = '0.05': must be in (0.1, 5.0) m"),
        (["--impose", "theta_td=0.3", "--impose", "theta_td=0.31", "--free", "A,psi"],
         "--impose = 'theta_td': is imposed twice"),
        (["--impose", "theta_td=0.3", "--impose", "advance=0.5", "--free", "A"],
         "2 condition(s) need at least as many --free fields"),
        (["--impose", "theta_td=0.3", "--free", "A,v0"], "--free = 'v0': must be among the "
                                                         "program's fields"),
        (["--impose", "theta_td=0.3", "--objective", "stability"], "--impose: needs --objective orbit"),
        (["--seed", str(gaits_dir() / "level-reference-shared.toml"), "--set", "gait.T_step=1.0"],
         "--set gait.T_step: the gait of a --seed run is the seed orbit's"),
    ],
)
def test_tune_bad_input_is_one_line_exit_2(argv, needle, capsys):
    assert main(["tune", "--engine", "reference", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1


def test_sweep_gait_only_for_step_length(capsys, tmp_path):
    path = str(gaits_dir() / PAPER_GAITS[0])
    assert main(["sweep", "slope", "--gait", path, "--out", str(tmp_path)]) == 2
    assert "--gait" in capsys.readouterr().err


@pytest.mark.parametrize("name", PAPER_GAITS)
def test_stored_paper_gait_satisfies_its_conditions(name):
    path = gaits_dir() / name
    scen, info = load_gait(path, load_scenario("level"))
    orbit = stored_orbit(scen, info)
    assert orbit.imposed == {"theta_td": PAPER["theta_td"]}
    assert orbit.residual <= 1e-9
    assert scen.gait.T_step == pytest.approx(PAPER["T_step"], rel=5e-3)
    assert info["imposed"]["theta_td"]["achieved"] == pytest.approx(PAPER["theta_td"], abs=5e-3)
    # the stored orbit is one: one step of the reference from it
    res = StepMap("reference", scen, touchdown=True).step(orbit.s)
    assert np.max(np.abs(res.s_next - orbit.s)) < 1e-9
    assert res.theta_td == pytest.approx(PAPER["theta_td"], abs=1e-6)
    assert res.advance == pytest.approx(orbit.advance, abs=1e-8)


def test_paper_gait_resolves_from_the_level_orbit():
    """The stored Kelvin–Voigt paper orbit is the tuned level orbit continued to the paper's
    T_step and θ at touchdown with A free (a few seconds on the reference at rtol 1e-8)."""
    scen, info = load_gait(gait_path("level", "reference", "shared"))
    scen = replace(scen, gait=replace(scen.gait, T_step=PAPER["T_step"]))
    o = solve_orbit(StepMap("reference", scen, rtol=1e-8), np.array(info["section"]), free=("A",),
                    tol=1e-9, max_iter=30, workers=1, impose={"theta_td": PAPER["theta_td"]})
    stored, _ = load_gait(gaits_dir() / PAPER_GAITS[0], load_scenario("level"))
    assert o.converged
    assert o.gait.A == pytest.approx(stored.gait.A, abs=1e-7)


@pytest.mark.slow
def test_paper_hc_gait_resolves_from_the_random_search():
    """The stored Hunt–Crossley paper orbit from the tuner's random search (about 30 s)."""
    from bipedbench.studies.tuning.tune import tune

    scen = load_scenario("level", ["contact.law=hunt-crossley", "contact.d=100",
                                   f"gait.T_step={PAPER['T_step']}"])
    res = tune("reference", scen, free=("A",), impose={"theta_td": PAPER["theta_td"]},
               verbose=False, workers=1)
    stored, _ = load_gait(gaits_dir() / PAPER_GAITS[1], load_scenario("level"))
    assert res.orbit.converged
    assert res.orbit.achieved()["theta_td"] == pytest.approx(PAPER["theta_td"], abs=1e-6)
    assert res.gait.A == pytest.approx(stored.gait.A, abs=1e-6)
