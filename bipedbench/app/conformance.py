"""The conformance suite every adapter must pass (built-in or plugin), with its tolerance table.

Run it as ``bipedbench check-engine NAME`` (or ``module:Class``) or through
``tests/test_conformance.py``. Each check yields a :class:`CheckResult`: the measured value,
the tolerance it is held to, and pass / fail / unsupported (the engine lacks a capability
the check needs) / error (the check itself raised).
"""

from __future__ import annotations

import contextvars
import functools
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np
from tqdm import tqdm

from bipedbench.core.spec import BipedSpec, ContactParams, Ground, Terrain
from bipedbench.core.state import NQ, PHI0, PHI1, PRESCRIBED, X, Z
from bipedbench.engines.base import Capability, SimSetup, mode_capability
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.driver import simulate
from bipedbench.scenarios.gait import Gait, JointProgram, initial_state
from bipedbench.scenarios.scenario import Scenario

#: The one tolerance table: check -> (tolerance, unit, what is compared)
TOLERANCES: dict[str, tuple[float, str, str]] = {
    "state_roundtrip": (1e-12, "", "max |get_state() − set_state()|"),
    "static_stance": (5e-3, "rel", "|Σ vertical GRF / BW − 1| in double stance at rest"),
    "free_fall": (1e-6, "m", "max |z(t) − (z0 − ½gt²)| over 0.5 s, Richardson-extrapolated in dt"),
    "pendulum_period": (5e-3, "rel", "|T / T_compound − 1|, one leg from a fixed hip"),
    "pendulum_energy": (1e-2, "rel", "max |E − E0| / E0 of the undamped swing over 10 periods"),
    "prescribed_tracking": (1e-5, "m", "max |slide − program| at dt = 1e-4 through a 2 s walk"),
    "reference_hip": (1e-3, "m", "max |hip x, z − reference| over the first 1.0 s (shared law)"),
    "reference_angles": (1e-3, "rad", "max |φ − reference| over the first 1.0 s"),
    "reference_grf_peaks": (2e-2, "rel", "max relative difference of the feet's vertical GRF peaks"),
    "convergence_order": (0.9, "≥", "fitted order of the hip deviation vs dt (2e-4 … 5e-5 s)"),
    "determinism": (0.0, "", "max |run1 − run2| of two identical runs (bit-identical)"),
}

AGREEMENT_DURATION = 1.0
CONVERGENCE_DTS = (4e-4, 2e-4, 1e-4, 5e-5)
#: s, the order is judged over dt up to this: at 4e-4 the explicitly applied tanh friction of
#: a loaded stance foot (dF/dv = μ·F_n/v_eps ≈ 4e4 N s/m on a few kg) has λ·dt ≈ 4 > 2 and
#: chatters, so that point measures the law's stiffness, not the engine's order; it is still
#: measured and shown.
CONVERGENCE_FIT_MAX_DT = 2e-4


@dataclass
class CheckResult:
    check: str
    contact: str
    status: str  #: pass, fail, unsupported, error
    measured: float | None
    tolerance: float
    unit: str
    detail: str = ""


class HoldProgram(JointProgram):
    """All slides held at zero (the neutral leg): the gait program with no kick and no knee, so
    the compiled reference solver evaluates it too."""

    def __init__(self) -> None:
        super().__init__(Gait(A=0.0, knee=False), BipedSpec(), Ground())


#: the shared law of this run of the suite: the default, or another normal law (Hunt–Crossley
#: and its d) and friction evaluation (``check-engine --law``, ``--friction``)
SUITE_CONTACT: contextvars.ContextVar[ContactParams] = contextvars.ContextVar(
    "suite_contact", default=ContactParams())  # noqa: B039 - a frozen dataclass


def _contact() -> ContactParams:
    """The suite's contact law (:data:`SUITE_CONTACT`)."""
    return SUITE_CONTACT.get()


def _level_scenario() -> Scenario:
    """The conformance suite's fixed test gait (v0 = 0.5, v_sw = 1.7, φ_sw = 0, A = 3.64 cm,
    T_step = 1.035 s, ψ = 0) under the default contact law, on level ground: pinned here,
    independent of the shipped scenarios and tuned gaits."""
    return Scenario(name="conformance-level", gait=Gait(), contact=_contact())


def _slope_scenario() -> Scenario:
    """The same on the paper's 0.2 rad slope with the knee program at θ = 0.27 rad."""
    return Scenario(name="conformance-slope", ground=Ground(slope=0.2),
                    gait=Gait(theta=0.27, knee=True), contact=_contact())


def _setup(spec: BipedSpec, mode: str, dt: float = 1e-4, fixed_hip: bool = False,
           ground: Terrain | None = None, contact: ContactParams | None = None) -> SimSetup:
    return SimSetup(spec, ground or Ground(), contact or _contact(), mode, dt,  # type: ignore[arg-type]
                    fixed_hip)


def _result(check: str, contact: str, measured: float, detail: str = "",
            higher_is_better: bool = False) -> CheckResult:
    tol, unit, _ = TOLERANCES[check]
    ok = (measured >= tol) if higher_is_better else (measured <= tol)
    ok = ok and math.isfinite(measured)
    return CheckResult(check, contact, "pass" if ok else "fail", float(measured), tol, unit, detail)


# --- the checks ------------------------------------------------------------------------------
def check_roundtrip(cls: type, mode: str) -> list[CheckResult]:
    scen = _level_scenario()
    adapter = cls(_setup(scen.body, mode))
    try:
        q = np.array([0.123, 0.987, 0.21, -0.17, 0.004, -0.003, 0.02, -0.015])
        qd = np.array([0.61, -0.05, -0.9, 1.3, 0.01, -0.02, 0.2, -0.1])
        adapter.set_state(q, qd)
        q2, qd2 = adapter.get_state()
        err = float(max(np.max(np.abs(q2 - q)), np.max(np.abs(qd2 - qd))))
    finally:
        adapter.close()
    return [_result("state_roundtrip", mode, err)]


def stance_state(spec: BipedSpec, contact: ContactParams, half_angle: float = 0.3):
    """Both feet pressed in by BW/(2k) at ±half_angle, at rest."""
    q = np.zeros(NQ)
    qd = np.zeros(NQ)
    q[PHI0], q[PHI1] = half_angle, -half_angle
    delta = spec.body_weight / (2 * contact.k)
    q[Z] = spec.foot_offset * math.cos(half_angle) - delta
    return q, qd


def check_static_stance(cls: type, mode: str) -> list[CheckResult]:
    spec, contact = BipedSpec(), _contact()
    q0, qd0 = stance_state(spec, contact)
    sim = simulate(cls, _setup(spec, mode), HoldProgram(), q0, qd0, 1.0, stop_on_fall=False)
    if sim.status == "failed":
        raise RuntimeError(sim.reason)
    tail = sim.grf[-2000:, :, 1].sum(axis=1)
    rel = abs(float(np.mean(tail)) / spec.body_weight - 1.0)
    return [_result("static_stance", mode, rel,
                    f"mean vertical GRF {np.mean(tail):.2f} N over the last 0.2 s; "
                    f"BW {spec.body_weight:.2f} N")]


def check_free_fall(cls: type, mode: str) -> list[CheckResult]:
    spec = BipedSpec()
    z0, duration = 2.0, 0.5
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z] = z0
    devs, traj = [], []
    for dt in (1e-4, 5e-5):
        sim = simulate(cls, _setup(spec, "off", dt), HoldProgram(), q0, qd0, duration,
                       stop_on_fall=False)
        if sim.status == "failed":
            raise RuntimeError(sim.reason)
        step = int(round(1e-3 / dt))
        t, z = sim.t[::step], sim.q[::step, Z]
        traj.append(z)
        devs.append(float(np.max(np.abs(z - (z0 - 0.5 * spec.gravity * t**2)))))
    n = min(len(traj[0]), len(traj[1]))
    t = np.arange(n) * 1e-3
    extrap = 2 * traj[1][:n] - traj[0][:n]
    dev = float(np.max(np.abs(extrap - (z0 - 0.5 * spec.gravity * t**2))))
    return [_result("free_fall", "off", dev,
                    f"raw deviation {devs[0]:.2e} m at dt=1e-4, {devs[1]:.2e} m at dt=5e-5")]


def pendulum_period(spec: BipedSpec) -> float:
    """s, small-amplitude period of one leg with its foot at neutral about a fixed hip."""
    md = spec.leg_mass * spec.leg_com + spec.foot_mass * spec.foot_offset
    return 2 * math.pi * math.sqrt(spec.leg_inertia_about_hip / (md * spec.gravity))


def check_pendulum(cls: type, mode: str) -> list[CheckResult]:
    spec = BipedSpec()
    amp = 0.05
    q0, qd0 = np.zeros(NQ), np.zeros(NQ)
    q0[Z], q0[PHI0], q0[PHI1] = 1.5, amp, -amp
    T0 = pendulum_period(spec)
    sim = simulate(cls, _setup(spec, "off", 1e-4, fixed_hip=True), HoldProgram(), q0, qd0,
                   10.0 * T0, stop_on_fall=False)
    if sim.status == "failed":
        raise RuntimeError(sim.reason)
    phi = sim.q[:, PHI0]
    # upward zero crossings, linearly interpolated
    idx = np.flatnonzero((phi[:-1] < 0) & (phi[1:] >= 0))
    tc = sim.t[idx] + (0 - phi[idx]) / (phi[idx + 1] - phi[idx]) * (sim.t[idx + 1] - sim.t[idx])
    period = float(np.mean(np.diff(tc))) if len(tc) >= 2 else float("nan")
    T_amp = T0 * (1 + amp**2 / 16)  # finite-amplitude correction of the compound pendulum
    md = spec.leg_mass * spec.leg_com + spec.foot_mass * spec.foot_offset
    energy = (0.5 * spec.leg_inertia_about_hip * sim.qd[:, PHI0 : PHI1 + 1] ** 2
              + md * spec.gravity * (1 - np.cos(sim.q[:, PHI0 : PHI1 + 1]))).sum(axis=1)
    drift = float(np.max(np.abs(energy - energy[0])) / energy[0])
    return [
        _result("pendulum_period", "off", abs(period / T_amp - 1),
                f"T = {period:.5f} s vs {T_amp:.5f} s (small-angle {T0:.5f} s)"),
        _result("pendulum_energy", "off", drift, f"over {sim.t[-1]:.1f} s"),
    ]


def check_tracking(cls: type, mode: str) -> list[CheckResult]:
    worst, details = 0.0, []
    for name, scen in (("level", _level_scenario()), ("slope", _slope_scenario())):
        program = JointProgram(scen.gait, scen.body, scen.ground)
        q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
        sim = simulate(cls, _setup(scen.body, mode, 1e-4, ground=scen.ground), program, q0, qd0,
                       2.0, stop_on_fall=False)
        if sim.status == "failed":
            raise RuntimeError(sim.reason)
        target, _ = program.arrays(sim.t)
        err = float(np.max(np.abs(sim.q[:, list(PRESCRIBED)] - target)))
        worst = max(worst, err)
        details.append(f"{name} {err:.1e} m over {sim.t[-1]:.2f} s")
    return [_result("prescribed_tracking", mode, worst, "; ".join(details))]


def reference_walk(dt: float, duration: float, rtol: float = 1e-10):
    """The reference solution of the level gait under the suite's law at the sample times of ``dt``."""
    return _reference_walk(dt, duration, rtol, _contact())


@functools.lru_cache(maxsize=4)
def _reference_walk(dt: float, duration: float, rtol: float, contact: ContactParams):
    from bipedbench.engines.reference import ReferenceEngine

    scen = replace(_level_scenario(), contact=contact)

    class Tight(ReferenceEngine):
        def __init__(self, setup):
            super().__init__(setup, rtol=rtol, atol=rtol * 1e-2)

    return _walk(Tight, scen, "shared", dt, duration)


def _walk(cls, scen: Scenario, mode: str, dt: float, duration: float):
    program = JointProgram(scen.gait, scen.body, scen.ground)
    q0, qd0 = initial_state(scen.body, scen.gait, scen.ground, scen.contact)
    sim = simulate(cls, _setup(scen.body, mode, dt, ground=scen.ground, contact=scen.contact),
                   program, q0, qd0, duration, stop_on_fall=False)
    if sim.status == "failed":
        raise RuntimeError(sim.reason)
    return sim


def _deviation(sim, ref, every: int = 1) -> tuple[float, float]:
    n = min(len(sim.t), len(ref.t[::every]))
    rq = ref.q[::every][:n]
    hip = float(np.max(np.abs(sim.q[:n, [X, Z]] - rq[:, [X, Z]])))
    ang = float(np.max(np.abs(sim.q[:n, [PHI0, PHI1]] - rq[:, [PHI0, PHI1]])))
    return hip, ang


def check_reference_agreement(cls: type, mode: str) -> list[CheckResult]:
    rtol = 1e-12 if cls.name == "reference" else 1e-10
    ref = reference_walk(1e-4, AGREEMENT_DURATION, rtol)
    sim = _walk(cls, _level_scenario(), "shared", 1e-4, AGREEMENT_DURATION)
    hip, ang = _deviation(sim, ref)
    peaks = []
    for foot in (0, 1):
        a, b = np.max(sim.grf[:, foot, 1]), np.max(ref.grf[:, foot, 1])
        if b > 0.05 * BipedSpec().body_weight:
            peaks.append(abs(a / b - 1))
    return [
        _result("reference_hip", mode, hip),
        _result("reference_angles", mode, ang),
        _result("reference_grf_peaks", mode, max(peaks) if peaks else 0.0,
                f"{len(peaks)} feet with a peak"),
    ]


def check_convergence(cls: type, mode: str) -> list[CheckResult]:
    ref = reference_walk(min(CONVERGENCE_DTS), AGREEMENT_DURATION)
    devs = []
    for dt in CONVERGENCE_DTS:
        sim = _walk(cls, _level_scenario(), "shared", dt, AGREEMENT_DURATION)
        devs.append(_deviation(sim, ref, int(round(dt / min(CONVERGENCE_DTS))))[0])
    if cls.name == "reference" or max(devs) < 1e-9:
        return [CheckResult("convergence_order", mode, "pass", float("inf"), TOLERANCES[
            "convergence_order"][0], "≥", f"deviations {devs} m: at the reference's own accuracy")]
    dts = np.array(CONVERGENCE_DTS)
    order_all = float(np.polyfit(np.log(dts), np.log(devs), 1)[0])
    fit = dts <= CONVERGENCE_FIT_MAX_DT
    order = float(np.polyfit(np.log(dts[fit]), np.log(np.array(devs)[fit]), 1)[0])
    listing = ", ".join(f"{d:.2e} m @ {dt:g} s" for d, dt in zip(devs, dts, strict=True))
    return [_result("convergence_order", mode, order,
                    f"deviation {listing}; order {order_all:.2f} over all, {order:.2f} over "
                    f"dt <= {CONVERGENCE_FIT_MAX_DT:g} s", higher_is_better=True)]


def check_determinism(cls: type, mode: str) -> list[CheckResult]:
    scen = _level_scenario()
    a = _walk(cls, scen, mode, 1e-4, 0.5)
    b = _walk(cls, scen, mode, 1e-4, 0.5)
    same_len = len(a.t) == len(b.t)
    diff = float(np.max(np.abs(a.q - b.q))) if same_len else float("inf")
    identical = same_len and np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd) and \
        np.array_equal(a.grf, b.grf)
    res = _result("determinism", mode, 0.0 if identical else max(diff, 1e-300))
    return [res]


#: check name -> (function, contact modes it runs in ("any" = the run's mode), capabilities)
CHECKS: dict[str, tuple[Callable[[type, str], list[CheckResult]], tuple[str, ...], tuple[str, ...]]] = {
    "state_roundtrip": (check_roundtrip, ("shared", "native"), ()),
    "static_stance": (check_static_stance, ("shared", "native"), ()),
    "free_fall": (check_free_fall, ("off",), (Capability.NO_CONTACT,)),
    "pendulum": (check_pendulum, ("off",), (Capability.NO_CONTACT, Capability.FIXED_HIP)),
    "prescribed_tracking": (check_tracking, ("shared", "native"), ()),
    "reference_agreement": (check_reference_agreement, ("shared",), ()),
    "convergence": (check_convergence, ("shared",), ()),
    "determinism": (check_determinism, ("shared", "native"), ()),
}

_RESULT_NAMES = {
    "pendulum": ("pendulum_period", "pendulum_energy"),
    "reference_agreement": ("reference_hip", "reference_angles", "reference_grf_peaks"),
    "convergence": ("convergence_order",),
}


def run_check(cls: type, check: str, mode: str) -> list[CheckResult]:
    """One check of the suite on adapter ``cls`` in contact ``mode``; never raises."""
    func, _, needs = CHECKS[check]
    names = _RESULT_NAMES.get(check, (check,))
    missing = [c for c in (*needs, mode_capability(mode)) if c not in cls.capabilities]
    if missing:
        return [CheckResult(n, mode, "unsupported", None, TOLERANCES[n][0], TOLERANCES[n][1],
                            f"needs {', '.join(missing)}") for n in names]
    try:
        return func(cls, mode)
    except Exception as err:  # noqa: BLE001 - a crashing check is a reported result
        return [CheckResult(n, mode, "error", None, TOLERANCES[n][0], TOLERANCES[n][1],
                            f"{type(err).__name__}: {err}") for n in names]


def suite_cases(contacts: tuple[str, ...]) -> list[tuple[str, str]]:
    """The (check, contact mode) pairs the suite runs for ``contacts`` ("off" checks always)."""
    return [(check, mode) for check, (_, modes, _) in CHECKS.items() for mode in modes
            if mode in contacts or mode == "off"]


def run_suite(cls: type, contacts: tuple[str, ...] = ("shared", "native"),
              on_result=None) -> list[CheckResult]:
    """Every check of the suite on ``cls``; ``on_result(result)`` is called as each one ends."""
    out: list[CheckResult] = []
    for check, mode in suite_cases(contacts):
        for result in run_check(cls, check, mode):
            out.append(result)
            if on_result is not None:
                on_result(result)
    return out


TABLE_HEADER = f"{'check':<22} {'contact':<7} {'measured':>11} {'tolerance':>11} {'unit':<4} status"


def format_row(r: CheckResult) -> str:
    meas = "-" if r.measured is None else f"{r.measured:.3e}"
    return (f"{r.check:<22} {r.contact:<7} {meas:>11} {r.tolerance:>11.3e} {r.unit:<4} "
            f"{r.status}{'  ' + r.detail if r.detail else ''}")


def summary_line(results: list[CheckResult]) -> str:
    """``N passed, N unsupported, N failed`` (errors count as failed)."""
    count = {s: sum(r.status == s for r in results) for s in ("pass", "unsupported")}
    failed = len(results) - count["pass"] - count["unsupported"]
    return f"{count['pass']} passed, {count['unsupported']} unsupported, {failed} failed"


def check_engine(name: str, contacts: str = "shared,native", as_json: bool = False,
                 friction: str = "explicit", law: str = "kelvin-voigt",
                 d: float | None = None) -> int:
    """CLI entry: print each check's row as it ends, then the counts; exit status 0 only if
    every supported check passed. ``friction``, ``law`` and ``d`` (s/m, Hunt–Crossley): the
    suite's contact law (the default's otherwise)."""
    cls = get_engine(name)
    contact = replace(ContactParams(), friction=friction, law=law)
    if d is not None:
        contact = replace(contact, d=d)
    SUITE_CONTACT.set(contact)
    if not as_json:
        hc = f", d = {contact.d:g} s/m" if law == "hunt-crossley" else ""
        print(f"conformance of {cls.name} ({cls.engine_version()}), {law}{hc}, {friction} friction")
        print(TABLE_HEADER, flush=True)
    modes = tuple(contacts.split(","))
    total = sum(len(_RESULT_NAMES.get(check, (check,))) for check, _ in suite_cases(modes))
    with tqdm(total=total, desc=f"check-engine {cls.name}", unit="check", leave=False,
              disable=as_json) as bar:
        def show(r: CheckResult) -> None:
            bar.write(format_row(r))
            bar.update()

        results = run_suite(cls, modes, None if as_json else show)
    if as_json:
        print(json.dumps([asdict(r) for r in results], indent=2))
    else:
        print(summary_line(results))
    return 0 if all(r.status in ("pass", "unsupported") for r in results) else 1
