"""The shared law's options: the Hunt–Crossley normal law and the implicit friction of stepped engines."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bipedbench.core.contact import ContactLaw, implicit_slip, tangential_masses
from bipedbench.core.contact import hunt_crossley_restitution as hc_restitution
from bipedbench.core.errors import SpecError
from bipedbench.core.spec import BipedSpec, ContactParams, Ground, spec_hash
from bipedbench.core.state import NQ, PHI0, Z, foot_kinematics
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.scenario import load_scenario

SPEC = BipedSpec()
HC = ContactParams(law="hunt-crossley", d=100.0)


# --- the normal law ---------------------------------------------------------------------------
@pytest.mark.parametrize("slope", [0.0, 0.2])
def test_hunt_crossley_is_zero_at_touchdown_and_follows_its_formula(slope):
    ground = Ground(slope=slope)
    law, kv = ContactLaw(HC, ground), ContactLaw(replace(HC, law="kelvin-voigt"), ground)
    (nx, nz), (tx, tz) = ground.normal, ground.tangent
    v = (-0.4 * nx + 0.05 * tx, -0.4 * nz + 0.05 * tz)  # 0.4 m/s into the ground, sliding
    assert law.force(0.0, 0.0, *v) == (0.0, 0.0, 0.0)  # δ = 0: no force
    delta = 1e-9
    assert law.force(-delta * nx, -delta * nz, *v)[2] == pytest.approx(HC.k * delta * 41.0)
    assert kv.force(-delta * nx, -delta * nz, *v)[2] == pytest.approx(HC.c * 0.4, rel=1e-6)
    delta, vn, vt = 2e-3, -0.1, 0.004
    fx, fz, fn = law.force(-delta * nx, -delta * nz, vn * nx + vt * tx, vn * nz + vt * tz)
    assert fn == pytest.approx(HC.k * delta * (1 + HC.d * -vn), rel=1e-12)
    ft = -HC.mu * fn * math.tanh(vt / HC.v_eps)
    assert (fx, fz) == pytest.approx((fn * nx + ft * tx, fn * nz + ft * tz), rel=1e-12)
    # never pulls: leaving faster than 1/d
    assert law.force(-delta * nx, -delta * nz, 0.02 * nx, 0.02 * nz) == (0.0, 0.0, 0.0)


def drop(contact: ContactParams, v0: float) -> float:
    """Restitution of the walker dropped onto both feet, legs vertical (a point mass), g ≈ 0."""
    from bipedbench.app.conformance import HoldProgram
    from bipedbench.engines.base import SimSetup
    from bipedbench.engines.reference import ReferenceEngine

    spec = BipedSpec(gravity=1e-6)
    engine = ReferenceEngine(SimSetup(spec, Ground(), contact, "shared", 1e-4))
    q, qd = np.zeros(NQ), np.zeros(NQ)
    q[Z], qd[Z] = spec.foot_offset + 1e-5, -v0
    engine.set_state(q, qd)
    _, qds, _, _ = engine.advance(HoldProgram(), np.array([0.0, 0.08]))
    return float(qds[-1, Z] / v0)


@pytest.mark.parametrize("d", [50.0, 100.0])
def test_hunt_crossley_restitution_is_its_closed_form(d):
    """Independent of k and the mass: 0.100 at d·v = 10, 0.050 at 20 (the default d at 0.2 m/s)."""
    assert drop(replace(HC, d=d), 0.2) == pytest.approx(hc_restitution(d * 0.2), abs=1e-6)
    assert hc_restitution(20.0) == pytest.approx(0.05, abs=1e-4)
    for dv in (40.0, 1e3, 1e6):  # x1 within rounding of −1: e = 1/dv
        assert hc_restitution(dv) == pytest.approx(1.0 / dv, rel=1e-6)


def test_kelvin_voigt_restitution_is_independent_of_the_speed():
    """Linear law: e depends on the damping ratio only (0.21 at the DESIGN's c = 3e3 N s/m)."""
    soft = [drop(ContactParams(c=3e3), v) for v in (0.1, 0.5)]
    assert soft[0] == pytest.approx(soft[1], abs=1e-6) and 0.15 < soft[0] < 0.3
    assert drop(ContactParams(c=1e4), 0.2) < 0.05


# --- the implicit friction ----------------------------------------------------------------------
def stance_q(phi: float = 0.1) -> np.ndarray:
    q = np.zeros(NQ)
    q[PHI0], q[PHI0 + 1] = phi, -phi
    q[Z] = SPEC.foot_offset * math.cos(phi)
    return q


def test_tangential_masses_solve_the_mass_matrix():
    q = np.array([0.1, 0.9, 0.3, -0.25, 0.01, -0.02, 0.03, -0.01])
    ground = Ground(slope=0.1)
    (_, mt, dt0, it), (_, ms, ds0, is_), (_, mf, s0, _) = SPEC.segments()
    tx, tz = ground.tangent
    mass = np.diag([SPEC.total_mass, SPEC.total_mass, 0.0, 0.0])
    rows = []
    for i in (0, 1):
        ds, df, phi = ds0 + q[4 + i], s0 + q[4 + i] + q[6 + i], q[2 + i]
        w = np.array([math.cos(phi), math.sin(phi)])
        mass[:2, 2 + i] = mass[2 + i, :2] = (mt * dt0 + ms * ds + mf * df) * w
        mass[2 + i, 2 + i] = mt * dt0**2 + it + ms * ds**2 + is_ + mf * df**2
        row = np.array([tx, tz, 0.0, 0.0])
        row[2 + i] = df * (tx * w[0] + tz * w[1])
        rows.append(row)
    want = [1.0 / (r @ np.linalg.solve(mass, r)) for r in rows]
    assert tangential_masses(q, SPEC, ground) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize(("w", "a"), [(0.0, 3.0), (0.3, 0.0), (2.0, 50.0), (-150.0, 400.0), (1e-9, 1e6)])
def test_implicit_slip_solves_its_equation(w, a):
    x = implicit_slip(w, a)
    assert x + a * math.tanh(x) == pytest.approx(w, abs=1e-12 * (1 + abs(w)))
    assert abs(x) <= abs(w) and x * w >= 0


def test_implicit_friction_tends_to_the_explicit_as_dt_to_0():
    delta = SPEC.body_weight / ContactParams().k
    errors = []
    for dt in (1e-5, 1e-6, 1e-7):
        err = 0.0
        for vt in (0.003, -0.02, 0.5):
            implicit = ContactLaw(ContactParams(friction="implicit"), Ground(), dt, SPEC)
            implicit.update_state(stance_q())
            explicit = ContactLaw(ContactParams(), Ground())
            a, b = implicit.force(0.0, -delta, vt, 0.0), explicit.force(0.0, -delta, vt, 0.0)
            assert a[2] == b[2]  # the normal force is the same law
            err = max(err, abs(a[0] - b[0]))
        errors.append(err)
    assert errors[1] < errors[0] / 8 and errors[2] < errors[1] / 8 and errors[2] < 0.2  # N, O(dt)


def slide(law: ContactLaw, load_bw: float, push: float, steps: int = 3000, dt: float = 1e-4):
    """A foot of the walker's effective mass pressed by ``load_bw`` body weights, pushed along the
    ground by ``push``·μ·F_n and started sliding at 0.5 m/s, stepped as a fixed-step engine
    does (the force from the step's start state): its tangential velocities (m/s)."""
    q = stance_q()
    mass = tangential_masses(q, SPEC, Ground())[0]
    law.update_state(q)
    fn = load_bw * SPEC.body_weight
    delta, force = fn / law.params.k, push * law.params.mu * fn
    v, out = 0.5, []
    for _ in range(steps):
        v += dt * (force + law.force(0.0, -delta, v, 0.0)[0]) / mass
        out.append(v)
    return np.array(out)


@pytest.mark.parametrize("load_bw", [1.0, 5.0])
def test_implicit_friction_does_not_chatter(load_bw):
    """v_eps = 0.01 m/s, dt = 1e-4 s: the explicit law chatters at touchdown loads, the implicit
    one settles on the law's creep without a sign change and stays there."""
    p = ContactParams(friction="implicit")
    v = slide(ContactLaw(p, Ground(), 1e-4, SPEC), load_bw, 0.3)
    assert np.all(np.abs(v) <= 0.5) and np.count_nonzero(np.diff(np.sign(v))) == 0
    creep = p.v_eps * math.atanh(0.3)
    assert v[-1] == pytest.approx(creep, rel=1e-6)  # steady creep exact (the Δv_free term)
    if load_bw == 5.0:
        chatter = slide(ContactLaw(replace(p, friction="explicit"), Ground(), 1e-4, SPEC), 5.0, 0.3)
        assert np.count_nonzero(np.diff(np.sign(chatter[-1000:]))) > 100


def test_a_walking_stance_foot_does_not_chatter_in_mujoco():
    """The landing foot of the conformance gait (touchdown at 0.197 s, ≈ 5 BW) at dt = 1e-4: sign
    changes of its tangential velocity over 0.20–0.25 s of stance (204 explicit, 0 implicit)."""
    pytest.importorskip("mujoco")
    from bipedbench.app import conformance

    def sign_changes(friction: str) -> int:
        scen = conformance._level_scenario()
        scen = replace(scen, contact=replace(scen.contact, friction=friction))
        sim = conformance._walk(get_engine("mujoco"), scen, "shared", 1e-4, 0.25)
        vt = np.array([foot_kinematics(q, qd, SPEC.foot_offset)[1][1, 0]
                       for q, qd in zip(sim.q[2000:2500], sim.qd[2000:2500], strict=True)])
        assert np.all(sim.grf[2000:2500, 1, 1] > 0)  # in stance throughout
        return int(np.count_nonzero(np.diff(np.sign(vt))))

    assert sign_changes("implicit") == 0
    assert sign_changes("explicit") > 100


def test_bare_loop_matches_the_driver_under_hunt_crossley():
    pytest.importorskip("mujoco")
    from bipedbench.app.bench_harness import problem
    from bipedbench.scenarios.driver import simulate

    p = problem("mujoco", "shared")
    p.setup = replace(p.setup, contact=replace(p.setup.contact, law="hunt-crossley"))
    n = 600
    sim = simulate(p.cls, p.setup, p.program, p.q0, p.qd0, (n + 20) * p.setup.dt, False, p.every)
    adapter = p.cls(p.setup)
    try:
        adapter.set_state(p.q0, p.qd0)
        adapter.bare_loop(n, *p.program.arrays((np.arange(n) + 1) * p.setup.dt))
        q, _ = adapter.get_state()
    finally:
        adapter.close()
    np.testing.assert_array_equal(q, sim.q[n // p.every])


# --- the spec --------------------------------------------------------------------------------
def test_new_fields_load_from_toml_and_set(tmp_path):
    path = tmp_path / "hc.toml"
    path.write_text('[contact]\nlaw = "hunt-crossley"\nd = 40.0\nfriction = "implicit"\n')
    c = load_scenario(path).contact
    assert (c.law, c.d, c.friction) == ("hunt-crossley", 40.0, "implicit")
    c = load_scenario("level", ["contact.law=hunt-crossley", "contact.d=70"]).contact
    assert (c.law, c.d, c.friction) == ("hunt-crossley", 70.0, "explicit")
    assert spec_hash(ContactParams()) != spec_hash(ContactParams(law="hunt-crossley"))
    assert spec_hash(ContactParams()) != spec_hash(ContactParams(friction="implicit"))


@pytest.mark.parametrize(("override", "needle"), [
    ("contact.d=-1", "contact.d = -1.0: must be a finite number in [0, 10000] s/m"),
    ("contact.d=inf", "contact.d"),
    ("contact.law=hertz", "contact.law = 'hertz': must be one of kelvin-voigt, hunt-crossley"),
    ("contact.friction=midpoint", "contact.friction = 'midpoint': must be one of explicit, implicit"),
])
def test_new_fields_are_validated(override, needle):
    with pytest.raises(SpecError) as info:
        load_scenario("level", [override])
    assert needle in str(info.value)


def test_implicit_law_needs_the_body():
    with pytest.raises(ValueError, match="body"):
        ContactLaw(ContactParams(friction="implicit"), Ground(), 1e-4)
    assert not ContactLaw(ContactParams(), Ground(), 1e-4).implicit


@pytest.mark.parametrize("engine", ["mujoco", "pybullet", "dart", "pymunk"])
def test_implicit_friction_stays_within_the_conformance_tolerances(engine):
    """Shared mode with the implicit friction: the conformance gait's hip and leg angles within
    1 mm / 1 mrad of the reference over the first second, as with the explicit friction."""
    from bipedbench.app import conformance

    ref = conformance.reference_walk(1e-4, conformance.AGREEMENT_DURATION, 1e-10)
    scen = conformance._level_scenario()
    scen = replace(scen, contact=replace(scen.contact, friction="implicit"))
    sim = conformance._walk(get_engine(engine), scen, "shared", 1e-4,
                            conformance.AGREEMENT_DURATION)
    hip, ang = conformance._deviation(sim, ref)
    print(f"{engine}: hip {hip:.2e} m, angles {ang:.2e} rad")
    assert hip <= 1e-3 and ang <= 1e-3, (hip, ang)


def test_check_engine_runs_the_suite_with_the_chosen_law():
    """``check-engine --law hunt-crossley --friction implicit`` runs every check, the
    reference's solution included, under that law."""
    import contextvars

    from bipedbench.app import conformance

    law = ContactParams(law="hunt-crossley", d=40.0, friction="implicit")

    def inside() -> tuple[ContactParams, ContactParams, float]:
        conformance.SUITE_CONTACT.set(law)
        return (conformance._level_scenario().contact, conformance._setup(SPEC, "shared").contact,
                float(conformance.reference_walk(1e-3, 0.3).grf.max()))

    contact, setup, peak = contextvars.copy_context().run(inside)
    assert contact == setup == law
    assert conformance._level_scenario().contact == ContactParams()
    assert peak != pytest.approx(float(conformance.reference_walk(1e-3, 0.3).grf.max()), rel=1e-3)


@pytest.mark.parametrize("engine", ["mujoco", "pybullet", "dart", "pymunk"])
def test_hunt_crossley_touchdown_force_starts_from_zero(engine):
    """The conformance gait's touchdowns (normal speed v, 0.5–0.7 m/s) at dt = 1e-4: the force
    of a touchdown's first engine step is at most k·v·dt·(1 + d·v), the law after one step of
    penetration (→ 0 with dt), where Kelvin–Voigt's is its full c·v (~4.7 BW) at once."""
    from bipedbench.app import conformance

    def onsets(contact: ContactParams) -> list[tuple[float, float]]:
        """(force N, normal speed m/s just before) of every touchdown's first engine step."""
        scen = replace(conformance._level_scenario(), contact=contact)
        sim = conformance._walk(get_engine(engine), scen, "shared", 1e-4, 0.6)
        out = []
        for foot in (0, 1):
            on = sim.grf[:, foot, 1] > 0
            for i in np.flatnonzero(on[1:] & ~on[:-1]) + 1:
                vel = foot_kinematics(sim.q[i - 1], sim.qd[i - 1], SPEC.foot_offset)[1]
                out.append((float(sim.grf[i, foot, 1]), -float(vel[foot, 1])))
        return out

    landing = 0.1  # m/s: a landing, not a graze or a re-touch of a rising foot
    hc = [o for o in onsets(HC) if o[1] > landing]
    kv = [o for o in onsets(ContactParams()) if o[1] > landing]
    assert len(hc) >= 2 and len(kv) >= 2
    for force, v in hc:
        assert 0 < force <= HC.k * v * 1e-4 * (1 + HC.d * v) * 1.05, (force, v)
    for force, v in kv:
        assert force == pytest.approx(ContactParams().c * v, rel=0.1), (force, v)


@pytest.mark.parametrize("rule", ["ahead", "release"])
def test_release_lifts_the_foot_behind_at_the_other_touchdown(rule):
    """Foot 1 stands at x = 0; foot 0, ahead at x = 0.3, touches down. Under ``release`` foot 1
    then takes no force (and a start with both feet in the ground releases the one behind);
    under ``ahead`` both carry load."""
    law = ContactLaw(ContactParams(touchdown=rule), Ground())
    out = np.zeros((2, 2))
    vel = np.zeros((2, 2))
    law.feet(np.array([[0.3, 0.01], [0.0, -1e-3]]), vel, out)  # foot 0 in the air, ahead
    assert out[0].tolist() == [0.0, 0.0] and out[1, 1] > 0
    law.feet(np.array([[0.3, -1e-3], [0.0, -1e-3]]), vel, out)  # foot 0 lands
    assert out[0, 1] > 0
    assert (out[1].tolist() == [0.0, 0.0]) is (rule == "release")
    start = ContactLaw(ContactParams(touchdown=rule), Ground())
    start.feet(np.array([[0.3, -1e-3], [0.0, -1e-3]]), vel, out)  # both in the ground at once
    assert out[0, 1] > 0 and (out[1].tolist() == [0.0, 0.0]) is (rule == "release")
