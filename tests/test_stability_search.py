"""The stability search (bipedbench/tuning/stability.py): refusals, objective, smoothness, file."""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields

import numpy as np
import pytest

from bipedbench.analysis.orbit import solve_orbit
from bipedbench.analysis.stepmap import NS, StepMap, StepResult
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_path, load_gait
from bipedbench.scenarios.scenario import load_scenario, resolve_scenario, with_tuned_gait
from bipedbench.studies.tuning.stability import (
    BOUNDS,
    CONVERGED,
    STEPS,
    objective,
    smooth_radius,
    stability_search,
    write_stable_gait,
)
from bipedbench.studies.tuning.tuned_gait import stored_orbit

BUDGET = 3


@pytest.fixture(scope="module")
def level_mujoco():
    return resolve_scenario("level", [], "mujoco", "shared")


@pytest.fixture(scope="module")
def search(level_mujoco):
    return stability_search("mujoco", level_mujoco, budget=BUDGET, say=lambda _msg: None)


@pytest.mark.parametrize("bad", [("ratio",), ("A", "ratio"), ("v0",), (), ("A", "A")])
def test_refused_free_fields(level_mujoco, bad):
    with pytest.raises(ValueError, match="ratio" if "ratio" in bad else "free gait fields") as err:
        stability_search("mujoco", level_mujoco, free=bad, budget=1)
    if "ratio" in bad:
        assert "odd integer" in str(err.value)


def test_bounds_are_the_gait_rules():
    rules = {f.name: f.metadata["rule"] for f in fields(Gait) if f.name in BOUNDS}
    assert set(rules) == set(BOUNDS) == set(STEPS)
    for k, (lo, hi) in BOUNDS.items():
        assert rules[k].ok(lo) and rules[k].ok(hi), k
        assert not rules[k].ok(lo - 1e-9) and not rules[k].ok(hi + 1e-9), k


def test_unconverged_ranks_below_converged():
    assert objective(1e-12, 50.0, True) == 50.0
    assert objective(CONVERGED, 0.1, False) > objective(1e-8, 1e6, True) > 990.0
    assert objective(1e-2, 0.1, False) > objective(1e-5, 0.1, False)
    assert math.isfinite(objective(math.inf, math.nan, False))


class _Quadratic:
    """A map s -> J s + c (s_3)² e_0 plus a jump of ``jump`` where s_3 > ``at``."""

    def __init__(self, J: np.ndarray, c: float, jump: float = 0.0, at: float = math.inf):
        self.J, self.c, self.jump, self.at = J, c, jump, at

    def many(self, S: np.ndarray, workers: int | None = None) -> list[StepResult]:
        out = []
        for s in S:
            p = self.J @ s
            p[0] += self.c * s[3] ** 2 + (self.jump if s[3] > self.at else 0.0)
            out.append(StepResult(p, 0.5, True))
        return out


def test_smooth_radius_of_a_known_map():
    J = np.diag(np.arange(1.0, NS + 1))  # |J e_3| = 4
    radius, errors = smooth_radius(_Quadratic(J, c=40.0), np.zeros(NS), J)  # error 10 r
    assert [r for r, _ in errors] == [1e-6, 1e-5, 1e-4, 1e-3, 1e-2]
    assert np.allclose([e for _, e in errors], [10 * r for r, _ in errors], rtol=1e-6)
    assert radius == 1e-3  # 1e-2 has error 0.1, not below tol
    radius, errors = smooth_radius(_Quadratic(J, c=0.0, jump=1e-3, at=5e-5), np.zeros(NS), J)
    assert radius == 1e-5 and errors[2][1] > 1.0  # the jump at ẋ = 5e-5: isolated, not smooth


def test_smooth_radius_of_the_reference_map():
    scen = resolve_scenario("level", [], "reference", "shared")
    mp = StepMap("reference", scen, "shared", rtol=1e-8)
    o = solve_orbit(mp, mp.section(np.array(scen.initial.q), np.array(scen.initial.qd)),
                    tol=1e-9, max_iter=1, workers=2)
    assert o.residual < 1e-9
    radius, errors = smooth_radius(mp, o.s, o.jacobian, radii=(1e-5, 1e-3, 1e-2), workers=2)
    err = [e for _, e in errors]
    assert radius >= 1e-3 and err[0] < err[1] < err[2]  # nonlinearity grows with r


def _calibrated(scen, s: np.ndarray) -> StepMap:
    return StepMap("mujoco", scen, "shared").calibrate_slides(s)


@pytest.mark.slow  # a search of BUDGET orbit solves in MuJoCo (~25 s)
def test_search_keeps_the_best_orbit(search, level_mujoco):
    assert 1 <= len(search.history) <= BUDGET == search.evaluations
    p0, r0, m0, ok0 = search.history[0]
    assert p0 == {k: getattr(level_mujoco.gait, k) for k in ("A", "T_step", "psi")}
    # the start is solved from the stored orbit: never worse than that orbit's own residual
    s_start = StepMap("mujoco", level_mujoco).section(np.array(level_mujoco.initial.q),
                                                      np.array(level_mujoco.initial.qd))
    mp0 = _calibrated(level_mujoco, s_start)
    assert r0 <= np.max(np.abs(mp0.step(s_start).s_next - s_start)) * (1 + 1e-9)
    if ok0:
        _, stored = load_gait(gait_path("level", "mujoco", "shared"))
        assert m0 == pytest.approx(stored["max_multiplier"], rel=1e-2)
    assert all(ok == (r < CONVERGED) for _, r, _, ok in search.history)
    assert search.best_objective <= search.start_objective
    o = search.orbit
    assert objective(o.residual, o.max_multiplier, o.residual < CONVERGED) == search.best_objective
    # the best orbit's residual is what its gait's map gives there
    mp = _calibrated(search.scenario, o.s)
    assert mp.dt == search.dt
    assert np.max(np.abs(mp.step(o.s).s_next - o.s)) == pytest.approx(o.residual, rel=1e-6,
                                                                       abs=1e-12)
    assert [r for r, _ in search.smooth_errors] == [1e-6, 1e-5, 1e-4, 1e-3, 1e-2]
    assert search.smooth_radius in (0.0, *(r for r, e in search.smooth_errors if e < 0.1))
    assert f"{search.converged_count} converged" in search.summary()


@pytest.mark.slow
def test_written_gait_loads_back(search, tmp_path):
    path = write_stable_gait(search, tmp_path / "level-mujoco-shared-stable.toml")
    scen, info = load_gait(path)  # the scenario named by the file
    orbit = stored_orbit(scen, info)
    assert np.array_equal(orbit.s, search.orbit.s) and orbit.residual == search.orbit.residual
    assert orbit.max_multiplier == pytest.approx(search.orbit.max_multiplier, rel=1e-12)
    assert orbit.converged == (search.orbit.residual < CONVERGED) and orbit.engine == "mujoco"
    for k in search.free:
        assert getattr(scen.gait, k) == getattr(search.gait, k)
    run_scen = with_tuned_gait(load_scenario("level"), "mujoco", "shared", str(path))
    assert run_scen.dt == search.dt
    mp = StepMap("mujoco", run_scen, "shared")
    s0 = mp.section(np.array(run_scen.initial.q), np.array(run_scen.initial.qd))
    assert np.allclose(s0, search.orbit.s, atol=1e-12)
    table = tomllib.loads(path.read_text(encoding="utf-8"))["search"]
    assert table["objective"] == "stability" and table["free"] == list(search.free)
    assert table["evaluations"] == search.evaluations
    assert table["start_max_multiplier"] == search.start_max_multiplier
