"""The passive compass gait: the published rigid model and the engines' periodic gait."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from bipedbench.scenarios.scenario import load_scenario
from bipedbench.studies.validation.compass import TOLERANCE, scenario_at
from bipedbench.studies.validation.compass_map import (
    TOUCH_DEPTH,
    EngineCompassMap,
    expand_section,
    find_engine_cycle,
    reduce_section,
    seed_section,
)
from bipedbench.studies.validation.compass_report import compass_report_section
from bipedbench.studies.validation.rigid_compass import ALPHA, RigidCompass


@pytest.fixture(scope="module")
def published():
    return RigidCompass.published().limit_cycle()


@pytest.fixture(scope="module")
def scen():
    return load_scenario("compass-gait")


def test_scenario_is_the_published_walker(scen):
    b = scen.body
    assert (b.torso_mass, b.leg_mass, b.leg_length, b.leg_com, b.foot_offset) == (10, 5, 1, 0.5, 1)
    assert scen.ground.slope == pytest.approx(-math.radians(3))
    assert scen.contact.touchdown == "release"
    assert scen.contact.friction == "implicit"
    assert scen.gait.A == 0 and not scen.gait.knee
    assert scen.dt == 1e-4


def test_rigid_limit_cycle(published):
    c = published
    assert c.residual < 1e-10
    # the 3° gait is stable and period one
    assert c.max_multiplier < 1
    assert c.period == pytest.approx(0.7343, abs=2e-3)
    assert c.theta == pytest.approx(0.2710, abs=2e-3)
    # both feet on the ground line at impact: φ_rear + φ_front = 2α
    assert c.pre[0] + c.pre[1] == pytest.approx(2 * ALPHA, abs=1e-9)


def test_impact_conserves_angular_momentum(published):
    m = RigidCompass.published()
    y = published.pre
    qd_minus, qd_plus = m.impact(y)
    q, _ = m.full_velocity(y)
    L = m.L
    landing = q[:2] + L * np.array([math.sin(q[3]), -math.cos(q[3])])
    hip = q[:2]
    h_before = m.angular_momentum(q, qd_minus, landing)
    h_after = m.angular_momentum(q, qd_plus, landing)
    assert h_after == pytest.approx(h_before, rel=1e-12)
    # the trailing leg's about the hip (no impulse acts on it but at the hip)
    assert m.angular_momentum(q, qd_plus, hip, leg=0) == pytest.approx(
        m.angular_momentum(q, qd_minus, hip, leg=0), rel=1e-12)
    # perfectly inelastic: the landing foot stops, energy is lost, the trailing foot lifts off
    J = m._foot_jac((q[2], q[3]), 1)
    assert np.allclose(J @ qd_plus, 0, atol=1e-12)
    M = m._full_mass((q[2], q[3]))
    assert qd_plus @ M @ qd_plus < qd_minus @ M @ qd_minus
    n = np.array([-math.sin(ALPHA), math.cos(ALPHA)])
    assert (m._foot_jac((q[2], q[3]), 0) @ qd_plus) @ n > 0


@pytest.mark.parametrize("leg", [None, 0])
def test_impact_conserves_angular_momentum_with_leg_inertia(published, leg):
    """Legs with their own inertia (two bodies per leg, I > 0): the walker's angular momentum
    about the landing point, and the trailing leg's about the hip, are conserved exactly."""
    m = RigidCompass(10.0, 1.0, ((3.0, 0.3, 0.05), (2.0, 0.8, 0.02)))
    qd_minus, qd_plus = m.impact(published.pre)
    q, _ = m.full_velocity(published.pre)
    about = q[:2] + (m.L * np.array([math.sin(q[3]), -math.cos(q[3])]) if leg is None else 0.0)
    h_before = m.angular_momentum(q, qd_minus, about, leg=leg)
    h_after = m.angular_momentum(q, qd_plus, about, leg=leg)
    assert abs(h_after - h_before) <= 1e-12 * abs(h_before)
    # the legs' spin is part of it: without it the momentum would not be conserved
    spin = sum(b[2] for b in m.bodies) * (qd_plus - qd_minus)[2:]
    assert abs(spin.sum() if leg is None else spin[0]) > 1e-3


def test_swing_conserves_energy(published):
    m = RigidCompass.published()
    ps = float(published.x[0])
    y0 = np.array([ps, 2 * ALPHA - ps, published.x[1], published.x[2]])
    T, y1 = m.swing(y0)
    assert T == pytest.approx(published.period, rel=1e-9)
    assert m.energy(y1) == pytest.approx(m.energy(y0), rel=1e-9)


def test_spec_rigid_model_is_the_published_one_within_negligible_terms(scen, published):
    c = RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle(published.x)
    assert c.period == pytest.approx(published.period, rel=1e-3)
    assert c.theta == pytest.approx(published.theta, rel=1e-3)


def test_reduced_section_round_trip(scen, published):
    s = seed_section(published, scen)
    assert np.allclose(expand_section(reduce_section(s, scen), scen), s, atol=1e-12)
    q, _ = EngineCompassMap("reference", scen).state(s)
    mp = EngineCompassMap("reference", scen)
    # the landing foot just touching (TOUCH_DEPTH in), the stance foot pressed in
    assert mp._delta(q, 1) == pytest.approx(TOUCH_DEPTH, abs=1e-14) and mp._delta(q, 0) > 0


def test_reference_finds_the_passive_gait(scen, published):
    """Shooting in the reference converges (residual ≤ 1e-8); period and impact angle agree
    with the published model, post-impact rates with the spec's rigid model, and the map
    contracts like the rigid one."""
    rigid = RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle()
    cyc = find_engine_cycle("reference", scen, seed_section(rigid, scen))
    assert cyc.converged and cyc.residual <= 1e-8, cyc.history
    assert cyc.period == pytest.approx(published.period, rel=TOLERANCE)
    assert cyc.theta == pytest.approx(published.theta, rel=TOLERANCE)
    assert cyc.post_rates == pytest.approx(tuple(rigid.post[2:]), rel=0.02)
    # a step the length of the published one, the landing foot stopping within ~5 ms
    assert cyc.step_length == pytest.approx(published.step_length, rel=0.02)
    assert 0 < cyc.impact_duration < 0.01
    assert cyc.max_multiplier == pytest.approx(rigid.max_multiplier, abs=0.1)


@pytest.mark.parametrize("coordinate", [1, 3])
def test_stepped_step_map_is_smooth(scen, published, coordinate):
    """A stepped engine's step map has one derivative from 1e-8 to 1e-6 (no event between
    the engine's time steps, no cubic through end-of-step velocities)."""
    from bipedbench.studies.validation.compass import available_engines

    if "mujoco" not in available_engines(("mujoco",)):
        pytest.skip("mujoco not installed")
    mp = EngineCompassMap("mujoco", scen)
    u = reduce_section(seed_section(published, scen), scen)

    def P(v):
        return reduce_section(mp.step(expand_section(v, scen)).s_next, scen)

    base = P(u)
    e = np.eye(6)[coordinate]
    d_small, d_large = ((P(u + h * e) - base) / h for h in (1e-8, 1e-6))
    assert np.allclose(d_small, d_large, rtol=1e-2, atol=1e-2 * np.abs(d_large).max())


def test_report_section_shape():
    rows = [{"engine": "mujoco", "k": 1e6, "kind": "cycle", "period": 0.74, "theta": 0.27,
             "period_rel": 0.004, "theta_rel": -0.003, "post_rates": (-0.4, -1.0),
             "impact_duration": 0.004, "multipliers": [(0.1, 0.2)], "max_multiplier": 0.22,
             "residual": 1e-4, "converged": True, "pass": True, "status": "ok"}]
    sec = compass_report_section(rows)
    assert set(sec) == {"id", "title", "note", "header", "rows", "tables", "figure"}
    assert sec["tables"] == [] and sec["figure"] is None  # no doubling rows
    assert all(len(r) == len(sec["header"]) for r in sec["rows"])
    assert "Goswami" in sec["note"]


ENGINES = ("reference", "mujoco", "pybullet", "dart", "pymunk", "drake")


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_every_engine_finds_the_passive_gait(engine, published):
    """At the scenario's contact at dt = 1e-4 every engine finds the periodic passive gait
    (residual ≤ 1e-8), period and impact angle within the tolerance."""
    from bipedbench.studies.validation.compass import available_engines

    if engine not in available_engines((engine,)):
        pytest.skip(f"{engine} not installed")
    scen = scenario_at(load_scenario("compass-gait").contact.k)
    cyc = find_engine_cycle(engine, scen, seed_section(published, scen))
    assert cyc.converged and cyc.residual <= 1e-8, cyc.reason
    assert cyc.period == pytest.approx(published.period, rel=TOLERANCE)
    assert cyc.theta == pytest.approx(published.theta, rel=TOLERANCE)


def _fake_task(piece):
    """A piece's row without an engine."""
    return {"engine": piece.engine, "k": piece.k, "kind": piece.kind, "status": "ok",
            "converged": True, "period": 0.74, "theta": 0.27}


def test_pieces_are_cached_by_key(tmp_path, monkeypatch):
    """A rerun reads every piece from its cache file, --force recomputes, and a different
    engine version is a different key."""
    from tqdm import tqdm

    from bipedbench.studies.validation import compass

    monkeypatch.setattr(compass, "_task", _fake_task)
    pieces = [compass.Piece("mujoco", 1e6, "cycle"), compass.Piece("dart", 1e5, "sweep")]
    versions = {"mujoco": "1", "dart": "2"}

    def run(force=False, v=versions):
        with tqdm(total=len(pieces), disable=True) as bar:
            return compass.run_pieces(pieces, tmp_path, v, bar, workers=1, force=force)

    first = run()
    assert [r["cached"] for r in first] == [False, False]
    assert [r["engine"] for r in first] == ["mujoco", "dart"]
    assert [r["cached"] for r in run()] == [True, True]
    assert len(list((tmp_path / compass.CACHE_DIR).glob("*.json"))) == 2
    assert [r["cached"] for r in run(force=True)] == [False, False]
    assert [r["cached"] for r in run(v={"mujoco": "1", "dart": "3"})] == [True, False]


def test_cycle_gait_file_starts_a_run_on_the_cycle(tmp_path, scen, published):
    """A cycle stored as a gait file fits the compass-gait scenario by content; `--gait FILE`
    starts the run at mid-swing on it, its clock at the engine's step period."""
    from bipedbench.reports.steps import orbit_section
    from bipedbench.scenarios.scenario import _content_mismatch, read_gait_file, with_tuned_gait
    from bipedbench.studies.validation.compass import available_engines
    from bipedbench.studies.validation.compass_gaits import store_cycle_gaits

    if "mujoco" not in available_engines(("mujoco",)):
        pytest.skip("mujoco not installed")
    row = {"engine": "mujoco", "k": scen.contact.k, "kind": "cycle", "converged": True,
           "s": list(seed_section(published, scen)), "residual": 1e-3,
           "multipliers": [(0.5, 0.1), (0.5, -0.1)], "max_multiplier": 0.51, "period": 0.74,
           "theta": 0.27, "step_length": 0.53}
    (path,) = store_cycle_gaits([row, {**row, "converged": False, "engine": "dart"}], tmp_path, (4, 2))
    assert path.name == "compass-gait-mujoco-shared.toml"
    data = read_gait_file(path)
    assert _content_mismatch(scen, "compass-gait", data) is None
    run_scen = with_tuned_gait(scen, "mujoco", "shared", str(path))
    assert run_scen.dt == scen.dt and np.allclose(run_scen.initial.q, data["orbit"]["q0"])
    assert run_scen.gait.T_step == pytest.approx(published.period, rel=TOLERANCE)
    assert np.allclose(orbit_section(SimpleNamespace(scenario=run_scen)), data["orbit"]["section"])
    # mid-swing: the stance leg near the vertical, the swing leg ahead of it
    phi = np.array(run_scen.initial.q)[[2, 3]]
    assert abs(phi.min() - ALPHA) < 0.1 and phi.max() > phi.min()


def test_rigid_period_doubling_slope():
    """The published walker's period-one gait doubles where a multiplier passes −1: just
    below that slope the margin is positive, just above it negative."""
    from bipedbench.studies.validation.rigid_compass import flip_margin, period_doubling_slope

    deg, cyc = period_doubling_slope(tol_deg=1e-4)
    assert 4.25 < deg < 4.5
    assert flip_margin(cyc.multipliers) == pytest.approx(0.0, abs=1e-3)
    above = RigidCompass.published(-math.radians(deg + 0.01)).limit_cycle(cyc.x)
    assert flip_margin(above.multipliers) < 0 < flip_margin(cyc.multipliers)


def test_rigid_period_two_cycle_beyond_the_doubling():
    """Past the doubling the two-step map has a stable fixed point whose impacts alternate
    around the (now unstable) period-one cycle; one step maps it onto its other half."""
    from bipedbench.studies.validation.compass_doubling import RigidBranch, alpha

    deg = 4.49  # 0.1° past the published model's doubling
    branch = RigidBranch(RigidCompass.published)
    c1, c2 = branch.at(deg), branch.period_two(deg)
    lo, hi = sorted(c2.thetas)
    assert c2.residual < 1e-10 and hi - lo > 0.01
    assert lo < c1.theta < hi and c2.max_multiplier < 1 < c1.max_multiplier
    x_half = RigidCompass.published(alpha(deg)).step(c2.x)[0]
    swapped = RigidCompass.published(alpha(deg)).limit_cycle(x_half, steps=2)
    assert swapped.thetas == pytest.approx(c2.thetas[::-1], abs=1e-9)


@pytest.mark.slow
def test_rigid_route():
    """The rigid piece's route: the branch stable before the doubling and unstable after it,
    a period-two cycle at every slope listed past it."""
    from bipedbench.studies.validation.compass_doubling import rigid_route

    route = rigid_route()
    assert 4.25 < route["slope_deg"] < 4.5
    assert all((p["slope_deg"] < route["slope_deg"]) == (p["margin"] > 0) for p in route["branch"])
    assert all(abs(p["thetas"][0] - p["thetas"][1]) > 1e-3 for p in route["period_two"])


def test_engine_route_brackets_and_interpolates_the_flip(monkeypatch):
    """The engines' route on an analytic stand-in (a complex pair below 4.1°, then a real
    multiplier −0.9 − x − 3x², x = slope − 4.1°): it bisects across the complex pair, takes
    false-position steps, and finds where the multiplier is −1; without a crossing it fails."""
    from bipedbench.studies.validation import compass_doubling as cd
    from bipedbench.studies.validation.compass_map import EngineCycle

    base = scenario_at(load_scenario("compass-gait").contact.k)
    cycle = RigidCompass.from_spec(base.body, base.ground.slope).limit_cycle()

    class OneCycle:  # the rigid seeds: the 3° cycle at every slope
        model = None

        def at(self, deg):
            return cycle

        def period_two(self, deg):
            return cycle

    monkeypatch.setattr(cd, "RigidBranch", lambda model: OneCycle())
    monkeypatch.setattr(cd, "period_doubling_slope", lambda **kw: (4.4, cycle))
    doubles = True
    passed = []  # the finder's keyword arguments: the route's central and contact reach it

    def stand_in(engine, scen, s0, steps=1, **kw):
        passed.append((kw.get("central", False), kw.get("contact", "shared")))
        x = -math.degrees(scen.ground.slope) - 4.1
        ms = ([complex(-0.5, 0.3), complex(-0.5, -0.3)] if x < 0 or not doubles
              else [complex(-0.9 - x - 3 * x * x), complex(-0.2)])
        thetas = [0.3] if steps == 1 else [0.29, 0.31]
        return EngineCycle(engine, scen.contact.k, True, 1e-12, list(s0), 0.74, thetas[0],
                           (0.0, 0.0), (0.0, 0.0), 0.0, 0.5, [(m.real, m.imag) for m in ms],
                           max(abs(m) for m in ms), 1, 1, 0.0, thetas=thetas)

    monkeypatch.setattr(cd, "find_engine_cycle", stand_in)
    row = cd.engine_route("analytic", base)
    x = (math.sqrt(1 + 12 * 0.1) - 1) / 6  # −0.9 − x − 3x² = −1
    assert row["status"] == "ok", row["reason"]
    assert row["slope_deg"] == pytest.approx(4.1 + x, abs=1e-3)
    slopes = [p["slope_deg"] for p in row["points"]]
    assert slopes[:3] == [3.0, 3.5, 4.0] and {4.125, 4.25, 4.5} <= set(slopes)
    assert len(slopes) <= 4 + 2 + cd.REFINE
    assert row["period_two"]["slope_deg"] == pytest.approx(4.1 + x + cd.BEYOND_DEG, abs=1e-3)
    assert row["period_two"]["converged"]
    assert set(passed) == {(False, "shared")}
    passed.clear()
    assert cd.engine_route("analytic", base, central=True, contact="native")["status"] == "ok"
    assert set(passed) == {(True, "native")} and len(passed) == len(slopes) + 1
    doubles = False
    row = cd.engine_route("analytic", base)
    assert row["status"] == "failed" and "no period doubling" in row["reason"]


@pytest.mark.slow
def test_engine_route_locates_the_doubling_of_a_rigid_stand_in(monkeypatch):
    """The engines' route (continuation, bracketing, false position, period-two seeding) run
    on the spec's rigid model standing in for an engine finds that model's doubling slope."""
    from bipedbench.studies.validation import compass_doubling as cd
    from bipedbench.studies.validation.compass_map import EngineCycle

    base = scenario_at(load_scenario("compass-gait").contact.k)
    branch = cd.RigidBranch(lambda a: RigidCompass.from_spec(base.body, a))

    def stand_in(engine, scen, s0, steps=1, **_):
        deg = round(-math.degrees(scen.ground.slope), 12)
        c = branch.at(deg) if steps == 1 else branch.period_two(deg)
        return EngineCycle(engine, scen.contact.k, True, c.residual, list(seed_section(c, scen)),
                           c.period, c.theta, (0.0, 0.0), (0.0, 0.0), 0.0, c.step_length,
                           [(m.real, m.imag) for m in c.multipliers], c.max_multiplier,
                           c.iterations, 1, 0.0, thetas=list(c.thetas))

    found = []
    real = cd.period_doubling_slope
    monkeypatch.setattr(cd, "find_engine_cycle", stand_in)
    monkeypatch.setattr(cd, "RigidBranch", lambda model: branch)  # one set of rigid cycles
    monkeypatch.setattr(cd, "period_doubling_slope",
                        lambda **kw: found.append(real(**kw)) or found[-1])
    row = cd.engine_route("rigid stand-in", base)
    [(expected, _)] = found  # the route's own bisection of the spec's rigid model (to 1e-4°)
    assert row["status"] == "ok", row["reason"]
    assert row["slope_deg"] == pytest.approx(expected, abs=2e-3)
    slopes = [p["slope_deg"] for p in row["points"]]
    assert slopes[:3] == [3.0, 3.5, 4.0] and 4.5 in slopes
    two = row["period_two"]
    assert two["converged"] and two["slope_deg"] == pytest.approx(expected + cd.BEYOND_DEG, abs=2e-3)
    assert abs(two["thetas"][0] - two["thetas"][1]) > 0.01


def test_report_has_the_doubling_table_and_bifurcation_figure():
    """Doubling rows add a table (Δ slope against the published model's) and a JSON figure."""
    import json

    from bipedbench.studies.validation.compass import RIGID, _judge_doubling

    ref = 4.4
    rigid = {"engine": RIGID, "k": 1e6, "kind": "doubling", "status": "ok", "slope_deg": ref,
             "spec_slope_deg": ref, "branch": [{"slope_deg": d, "theta": 0.27 + 0.02 * (d - 3),
                                                "margin": (ref - d) / 2} for d in (3, 4, 5)],
             "period_two": [{"slope_deg": ref + 0.1, "thetas": [0.30, 0.32], "max_multiplier": 0.6}]}
    engine = {"engine": "mujoco", "k": 1e6, "kind": "doubling", "status": "ok", "reason": "",
              "slope_deg": 1.01 * ref,
              "points": [{"slope_deg": 3.0, "theta": 0.27, "margin": 1.0},
                         {"slope_deg": 4.5, "theta": 0.31, "margin": -0.1}],
              "period_two": {"slope_deg": ref + 0.1, "thetas": [0.30, 0.32], "converged": True,
                             "max_multiplier": 0.6}}
    far = {**engine, "engine": "dart", "slope_deg": 0.95 * ref}
    rows = [rigid, _judge_doubling(engine, ref), _judge_doubling(far, ref)]
    assert rows[1]["pass"] and not rows[2]["pass"]
    sec = compass_report_section(rows)
    (table,) = sec["tables"]
    assert [r[0] for r in table["rows"]][2:] == ["mujoco", "dart"]
    assert [r[2] for r in table["rows"]][2:] == ["+1.00 %", "-5.00 %"]
    assert table["rows"][2][-1] == "within 2 %" and table["rows"][3][-1].startswith("off by")
    fig = json.loads(json.dumps(sec["figure"], allow_nan=False))
    names = [t["name"] for t in fig["data"]]
    assert "rigid model, period two" in names and "mujoco, period two" in names
    stable, unstable = fig["data"][:2]
    assert stable["x"] == [3, 4] and unstable["x"] == [5]


def _quadratic_map():
    """(A, c, P): the analytic map P(u) = c + A(u − c) + (u − c)²/2, fixed point c,
    ∂P/∂u = A + diag(u − c)."""
    rng = np.random.default_rng(3)
    A = 0.3 * rng.normal(size=(4, 4))
    c = np.array([0.1, -0.2, 0.3, 0.05])

    def P(u):
        d = u - c
        return c + A @ d + 0.5 * d * d

    return A, c, P


def test_chord_newton_finds_a_fixed_point_and_its_jacobian():
    """The shared solver on an analytic map P(u) = c + A(u − c) + (u − c)²/2: it settles,
    then converges to c; its last Jacobian is ∂P/∂u = A + diag(u − c) where it was taken,
    within the difference error; a map that fails is a reason, not an exception."""
    from bipedbench.analysis.orbit import chord_newton

    A, c, P = _quadratic_map()

    seen = []
    res = chord_newton(P, c + 0.05, lambda u: np.full(4, 1e-7), tol=1e-10, settle=3, newton=20,
                       settled=1e-3, rate=0.3, on_iterate=lambda *a: seen.append(a[0]))
    assert res.reason == "" and res.residual < 1e-10 and np.allclose(res.u, c, atol=1e-10)
    assert seen == list(range(1, res.iterations + 1)) and len(res.history) == res.iterations
    assert res.best_iteration == res.iterations and res.evaluations >= res.iterations + 4
    assert np.allclose(res.jacobian, A + np.diag(res.jacobian_at - c), atol=1e-6)
    assert not np.allclose(res.jacobian, A, atol=1e-6)  # a chord: not refreshed at c

    def failing(u):
        raise RuntimeError("step map failed: test")

    bad = chord_newton(failing, c, lambda u: np.full(4, 1e-7), 1e-12, 3, 10, 1e-3, 0.3)
    assert bad.reason == "step map failed: test" and bad.pu is None and bad.residual == math.inf


def test_central_jacobian_is_exact_on_a_quadratic_map():
    """The multipliers' central differences (``find_engine_cycle(central=True)``) on the
    quadratic map above: exact (rounding only) even with a step of 1e-2, where forward
    differences are off by half the step."""
    from bipedbench.analysis.orbit import central_jacobian, forward_jacobian

    A, c, P = _quadratic_map()

    u = c + np.array([0.02, -0.01, 0.03, 0.0])
    steps = np.full(4, 1e-2)
    exact = A + np.diag(u - c)
    assert np.allclose(central_jacobian(P, u, steps), exact, atol=1e-12)
    fwd = forward_jacobian(lambda U: np.array([P(v) for v in U]), u, P(u), steps)
    assert np.allclose(fwd, exact + np.diag(steps / 2), atol=1e-12)


def test_clearance_program_retracts_only_the_swing_foot():
    """The native map's clearance: the swing leg's ankle (leg 0) retracted by CLEARANCE at the
    window's middle, zero with its rate outside and at the ends; rates and accelerations the
    derivatives of the positions; the other slides at 0."""
    from bipedbench.studies.validation.compass_native import (
        CLEAR_FROM,
        CLEAR_UNTIL,
        CLEARANCE,
        ClearanceProgram,
    )

    prog = ClearanceProgram()
    mid = 0.5 * (CLEAR_FROM + CLEAR_UNTIL)
    pos, vel, acc = prog(mid)
    assert pos[2] == pytest.approx(-CLEARANCE) and vel[2] == pytest.approx(0, abs=1e-12)
    assert not np.any(pos[[0, 1, 3]]) and not np.any(vel[[0, 1, 3]])
    for t in (0.0, CLEAR_FROM, CLEAR_UNTIL, 0.74):
        assert np.all(prog(t)[0] == 0) and abs(prog(t)[1][2]) < 1e-15
    t, h = 0.2, 1e-6
    assert vel[2] == pytest.approx(0.0, abs=1e-12)
    assert prog(t)[1][2] == pytest.approx((prog(t + h)[0][2] - prog(t - h)[0][2]) / (2 * h), rel=1e-6)
    assert prog(t)[2][2] == pytest.approx((prog(t + h)[1][2] - prog(t - h)[1][2]) / (2 * h), rel=1e-5)
    P, V = prog.arrays(np.array([t, mid]))
    assert np.allclose(P[:, 2], [prog(t)[0][2], -CLEARANCE]) and np.allclose(V[1], 0, atol=1e-12)


def test_native_map_needs_a_native_contact(scen):
    from bipedbench.core.errors import Unsupported

    with pytest.raises(Unsupported, match="no native contact"):
        EngineCompassMap("reference", scen, contact="native")
    with pytest.raises(ValueError, match="contact"):
        EngineCompassMap("reference", scen, contact="off")


def test_mujoco_native_contact_finds_the_passive_gait(scen, published):
    """MuJoCo's own (compliant) contact: the periodic gait converges (residual ≤ 1e-8), its
    period and impact angle near the rigid model of this spec. Measured (dt = 1e-4, k = 1e6,
    v_eps = 1e-3): period +0.68 %, θ +0.34 % against it (+0.71 %, +0.35 % against the published
    cycle), so the bounds are 1.2 % and 0.5 %; the clearance changes the period by < 1e-5
    relative (1 to 4 cm measured)."""
    from bipedbench.studies.validation.compass import available_engines

    if "mujoco" not in available_engines(("mujoco",)):
        pytest.skip("mujoco not installed")
    rigid = RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle()
    cyc = find_engine_cycle("mujoco", scen, seed_section(rigid, scen), contact="native")
    assert cyc.contact == "native"
    assert cyc.converged and cyc.residual <= 1e-8, (cyc.reason, cyc.history)
    assert cyc.period == pytest.approx(rigid.period, rel=0.012)
    assert cyc.theta == pytest.approx(rigid.theta, rel=0.005)
    assert cyc.period != pytest.approx(rigid.period, rel=1e-3)  # not the shared law's cycle
    assert 0 < cyc.impact_duration < 0.02 and cyc.max_multiplier < 1


@pytest.mark.slow
def test_dart_rigid_contact_has_the_rigid_multipliers_by_central_differences(scen):
    """DART's rigid LCP contact: its cycle's chord Jacobian, taken ~1e-3 from the cycle, puts
    the complex pair 0.15 and the third multiplier 0.35 from the rigid ones (measured); a
    central-difference Jacobian at the cycle puts all three within 0.008 (bound 0.02) of the
    spec's rigid multipliers."""
    from bipedbench.studies.validation.compass import available_engines, multiplier_gap

    if "dart" not in available_engines(("dart",)):
        pytest.skip("dart not installed")
    rigid = RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle()
    cyc = find_engine_cycle("dart", scen, seed_section(rigid, scen), contact="native",
                            central=True)
    assert cyc.converged, (cyc.reason, cyc.history)
    assert multiplier_gap({"multipliers": cyc.multipliers}, rigid) < 0.02
    assert cyc.evaluations >= len(cyc.history) + 12  # the 12 central differences


def test_report_section_lists_native_rows_beside_the_shared_ones():
    base = {"k": 1e6, "period": 0.74, "theta": 0.27, "period_rel": 0.004, "theta_rel": 0.0,
            "post_rates": (-0.4, -1.0), "post_rates_rel": (0.1, -0.02), "converged": True,
            "pass": True, "status": "ok", "residual": 1e-12}
    rows = [{**base, "engine": "mujoco", "kind": "native"},
            {**base, "engine": "mujoco", "kind": "cycle"},
            {**base, "engine": "pybullet", "kind": "native", "converged": False, "pass": False,
             "status": "not converged", "residual": 8.7e-3},
            {"engine": "reference", "k": 1e6, "kind": "native", "status": "skipped",
             "reason": "no native contact", "converged": False, "pass": False}]
    sec = compass_report_section(rows)
    names = [r[0] for r in sec["rows"][2:]]
    assert names == ["mujoco", "mujoco (native)", "pybullet (native)", "reference (native)"]
    assert sec["rows"][3][1] == "native"
    assert sec["rows"][4][-1] == "not converged, residual 8.7e-03"
    assert sec["rows"][5][-1] == "skipped: no native contact"
    assert "native" in sec["note"]


def test_default_engines_come_from_the_registry(monkeypatch):
    """Every registered engine is in the default set or left out with a reason: those of
    LEFT_OUT, a float32 engine whose step map resolves less than a converged cycle needs, a
    name clash; one that does not load stays in (its row says unavailable)."""
    from types import SimpleNamespace as NS

    from bipedbench.core.errors import EngineUnavailable
    from bipedbench.engines import registry
    from bipedbench.studies.validation import compass

    fake = {"reference": NS(conflict=None), "coarse": NS(conflict=None),
            "mjx": NS(conflict=None), "broken": NS(conflict=None),
            "twice": NS(conflict="registered twice")}
    classes = {"reference": NS(), "coarse": NS(step_map_resolution=1e-7), "mjx": NS()}

    def get(name):
        if name not in classes:
            raise EngineUnavailable(f"engine '{name}' is unavailable")
        return classes[name]

    monkeypatch.setattr(compass, "entries", lambda: fake)
    monkeypatch.setattr(compass, "get_engine", get)
    monkeypatch.setattr(registry, "get_engine", get)  # tune.step_map_resolution's lookup
    keep, out = compass.default_engines()
    assert keep == ["reference", "broken"]
    assert set(out) == {"coarse", "mjx", "twice"} and all(out.values())
    assert "1e-07" in out["coarse"] and out["mjx"] == compass.LEFT_OUT["mjx"]
    monkeypatch.undo()
    keep, out = compass.default_engines()
    from bipedbench.engines.registry import entries

    assert set(keep) | set(out) == set(entries()) and not set(keep) & set(out)
