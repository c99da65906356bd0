"""The compass gait in any registered engine: its step map and its periodic gait.

The engines run the passive walker of :mod:`bipedbench.studies.validation.rigid_compass` through the
driver, by default with the shared contact law (``contact.touchdown = "release"``: the scuffing
swing foot ignored until it is ahead, and the trailing foot released at the heel strike, as the
rigid model assumes; implicit friction, whose explicit form chatters under the heel strike's
~40 BW), or
(``contact = "native"``) with the engine's own contact, the swing foot cleared on its ankle
slide and the events read from the recorded ground force
(:mod:`bipedbench.studies.validation.compass_native`).

Section (:class:`EngineCompassMap`): the instant the landing foot touches the ground (its
penetration δ crosses 0), legs relabelled (the leg in stance = leg 0), the position along the
ground dropped: the 7-vector of :mod:`bipedbench.analysis.stepmap` (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1).
Each evaluation starts an engine at a touchdown (so the impact begins on its time grid), runs
one step through :func:`bipedbench.scenarios.driver.run` sampled every dt and locates the next
touchdown between the samples (linearly in a stepped engine, whose end-of-step velocities a
cubic would bend; by a cubic on the last free-flight samples in the continuous reference): the
map is then smooth, and :func:`find_engine_cycle` solves P(s) = s by chord Newton with a
finite-difference Jacobian on the section's 6 free coordinates (its eigenvalues: the Floquet
multipliers per step). It reports the step period, θ at touchdown, the leg rates just after
the impact (when the landing foot has stopped) and the impact duration. Units SI (m, s, m/s),
angles rad; "along" is the ground line's tangent, the normal points out of the ground
(:mod:`bipedbench.core.terrain`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq

from bipedbench.analysis.orbit import central_jacobian, chord_newton, forward_jacobian
from bipedbench.core.contact import normal_terms
from bipedbench.core.errors import Unsupported
from bipedbench.core.state import NQ, PHI0, PHI1, X, Z
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.scenario import Scenario
from bipedbench.studies.validation.compass_native import (
    CONTACTS,
    NATIVE_DELTA_SCALE,
    ClearanceProgram,
    native_scenario,
)
from bipedbench.studies.validation.rigid_compass import RigidCompass, RigidCycle

HORIZON = 0.78  #: s, simulated per step-map evaluation: the step period (0.74 s) and a margin
MAX_HORIZON = 2.0  #: s, the longest simulated when looking for the next touchdown
TOUCH_DEPTH = 1e-10  #: m, the landing foot's penetration where a step of the map starts
#: the impact ends when the landing foot's normal velocity has decayed to this fraction of its
#: value at touchdown
IMPACT_END = 0.02
SECTION = ("h", "phi_stance", "phi_landing", "xd", "zd", "phid_stance", "phid_landing")
#: s after a touchdown by which the heel strike and the landing foot's rebound (a flight of up
#: to ~26 ms) are over: the state there, carried back to the touchdown by the rigid model's swing
#: flow, gives the impact's effective post-impact rates (what an instantaneous impact would give)
EFFECTIVE_AFTER = 0.06
#: the continuous reference's tolerances (rtol, atol) in the step map: at its defaults (1e-10,
#: 1e-12) the map scatters by ~5e-9, which leaves a period-two cycle near the doubling at a
#: residual of ~1.5e-8; at these ~1e-12, at no extra cost (measured)
REFERENCE_TOLERANCES = (1e-12, 1e-14)


def _engine_class(engine: str) -> Any:
    """The adapter class the map runs: the registered one, the reference at
    ``REFERENCE_TOLERANCES``."""
    cls = get_engine(engine)
    if Capability.CONTINUOUS not in cls.capabilities:
        return cls

    class Tight(cls):  # type: ignore[misc, valid-type]
        def __init__(self, setup: Any) -> None:
            super().__init__(setup, *REFERENCE_TOLERANCES)

    Tight.__name__ = cls.__name__
    return Tight


def effective_post_rates(model: RigidCompass, t: float, q: np.ndarray, qd: np.ndarray,
                         landing: int) -> tuple[float, float]:
    """(φ̇ trailing, φ̇ landing) rad/s just after a heel strike of leg ``landing`` whose state
    ``t`` s later is (q, qd): that state carried back by ``model``'s swing flow (the landing leg
    in stance), the post-impact state an instantaneous impact would have given."""
    y = (q[PHI0 + landing], q[PHI0 + 1 - landing], qd[PHI0 + landing], qd[PHI0 + 1 - landing])
    y0 = model.swing_back(np.array(y, float), t)
    return float(y0[3]), float(y0[2])


def _swap(s: np.ndarray) -> np.ndarray:
    return np.asarray(s, float)[[0, 2, 1, 3, 4, 6, 5]]


@dataclass
class StepOutcome:
    """One evaluation of the engine's step map from a touchdown to the next one."""

    s_next: np.ndarray  #: (7,) section state at the next touchdown, legs relabelled
    ok: bool
    reason: str = ""
    period: float = math.nan  #: s, touchdown to touchdown
    theta: float = math.nan  #: rad, half inter-leg angle at the next touchdown
    advance: float = math.nan  #: m, hip displacement along the ground
    impact_duration: float = math.nan  #: s, touchdown until the landing foot has stopped
    #: rad/s (trailing, landing): the effective post-impact rates (:func:`effective_post_rates`)
    post_rates: tuple[float, float] = (math.nan, math.nan)
    wall_s: float = 0.0
    liftoff: float = math.nan  #: s, touchdown to the trailing foot's lift-off
    bounces: int = 0  #: re-touchdowns of the landing foot during the step


class EngineCompassMap:
    """The compass gait's step map in one engine (see the module docstring for the section).

    s = (h, φ_stance, φ_landing, ẋ, ż, φ̇_stance, φ̇_landing) at the instant the landing
    foot (leg 1) touches the ground (its δ = 0) while the stance foot (leg 0) carries the
    walker. The map runs one step through the driver (sampled every dt) and locates the
    next touchdown of leg 0 between the samples that bracket it (:meth:`_crossing`).
    ``contact``: "shared" (the scenario's law) or "native" (the engine's own contact, on
    :func:`~bipedbench.studies.validation.compass_native.native_scenario`; Unsupported for an
    engine without one).
    """

    def __init__(self, engine: str, scenario: Scenario, horizon: float = HORIZON,
                 contact: str = "shared"):
        if contact not in CONTACTS:
            raise ValueError(f"contact = {contact!r}: one of {', '.join(CONTACTS)}")
        cls = get_engine(engine)
        self.native = contact == "native"
        if self.native and Capability.NATIVE_CONTACT not in cls.capabilities:
            raise Unsupported(f"engine '{engine}' has no native contact")
        self.engine, self.contact = engine, contact
        self.scenario = native_scenario(scenario) if self.native else scenario
        self.horizon = horizon  #: s, simulated per evaluation (doubled when the step is longer)
        spec, ground = scenario.body, scenario.ground
        self.s0 = spec.foot_offset
        self.n = np.array(ground.normal)
        self.t = np.array(ground.tangent)
        self.continuous = Capability.CONTINUOUS in cls.capabilities  #: exact samples, no steps
        #: dt, when the engine's law sees the feet after a step's start (bipedbench.scenarios.driver)
        self.lag = float(getattr(cls, "foot_state_lag", 0.0))
        self.rigid = RigidCompass.from_spec(spec, ground.slope)  #: for the effective post-impact rates
        self._cls = _engine_class(engine)

    def state(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full (q, qd) for section state s, the stance foot near along = 0, the walker
        ``TOUCH_DEPTH`` lower than s says: the landing foot's δ = 0 of the section is otherwise
        a rounding error whose sign decides whether the law's first step applies its damping."""
        q, qd = np.zeros(NQ), np.zeros(NQ)
        u0 = np.array([math.sin(s[1]), -math.cos(s[1])])
        along = -self.s0 * float(u0 @ self.t)
        q[X], q[Z] = along * self.t + (s[0] - TOUCH_DEPTH) * self.n
        q[PHI0], q[PHI1] = s[1], s[2]
        qd[X], qd[Z], qd[PHI0], qd[PHI1] = s[3], s[4], s[5], s[6]
        return q, qd

    def section(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.array([float(q[:2] @ self.n), q[PHI0], q[PHI1], qd[X], qd[Z], qd[PHI0],
                         qd[PHI1]])

    def _delta(self, q: np.ndarray, leg: int) -> float:
        s = self.s0 + q[4 + leg] + q[6 + leg]
        p = q[:2] + s * np.array([math.sin(q[PHI0 + leg]), -math.cos(q[PHI0 + leg])])
        return -float(p @ self.n)

    def _foot_vn(self, q: np.ndarray, qd: np.ndarray, leg: int) -> np.ndarray:
        """Normal velocity (m/s, + out of the ground) of a foot at many samples."""
        phi, phid = q[:, PHI0 + leg], qd[:, PHI0 + leg]
        s = self.s0 + q[:, 4 + leg] + q[:, 6 + leg]
        sd = qd[:, 4 + leg] + qd[:, 6 + leg]
        vx = qd[:, X] + sd * np.sin(phi) + s * np.cos(phi) * phid
        vz = qd[:, Z] - sd * np.cos(phi) + s * np.sin(phi) * phid
        return vx * self.n[0] + vz * self.n[1]

    def _law_state(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (q, qd) whose feet the engine's law sees at a sample: ``foot_state_lag`` dt later."""
        return q + self.lag * self.scenario.dt * qd, qd

    def _gap(self, q: np.ndarray, qd: np.ndarray) -> float:
        """m, the swing foot's (leg 0) penetration as the law sees it (> 0: touching)."""
        return self._delta(self._law_state(q, qd)[0], 0)

    def _load(self, q: np.ndarray, qd: np.ndarray) -> float:
        """N, the law's normal force on the trailing foot (leg 0) as it sees it, unclamped
        (< 0: it would pull, and applies none)."""
        k, c, kd = normal_terms(self.scenario.contact)
        ql, qdl = self._law_state(q, qd)
        vn = float(self._foot_vn(ql[None], qdl[None], 0)[0])
        return self._delta(ql, 0) * (k - kd * vn) - c * vn

    def _run(self, q: np.ndarray, qd: np.ndarray, duration: float) -> Any:
        """The driver's recording of ``duration`` s from (q, qd), sampled every dt."""
        from bipedbench.scenarios.driver import run

        program = ClearanceProgram() if self.native else None
        return run(self._cls, self.scenario, self.contact, initial=(q, qd), duration=duration,
                   stop_on_fall=False, record_dt=self.scenario.dt, program=program)

    def _crossing(self, rec: Any, n: int, g: Any, before: bool = False
                  ) -> tuple[float, np.ndarray, np.ndarray]:
        """(t s, q, qd) where g(q, qd) changes sign between samples n − 1 and n.

        A stepped engine's samples are joined linearly: its velocities are end-of-step values,
        which a cubic through them would bend by ~a·dt within the step, and a linear join is
        continuous and smooth in the start state wherever the crossing falls. A continuous
        engine's samples are exact: a cubic Hermite, on the samples n − 2 and n − 1 extrapolated
        when ``before`` (sample n is already past a force jump)."""
        dt = self.scenario.dt
        if not self.continuous:
            return self._linear(rec, n, g(rec.q[n - 1], rec.qd[n - 1]), g(rec.q[n], rec.qd[n]))
        a = n - 2 if before else n - 1
        seg = (rec.q[a], rec.qd[a], rec.q[a + 1], rec.qd[a + 1], dt)
        lo, hi = (1.0, 2.0) if before else (0.0, 1.0)
        f_lo, f_hi = (g(*hermite(*seg, x)) for x in (lo, hi))
        if f_lo * f_hi > 0:
            tau = lo if abs(f_lo) < abs(f_hi) else hi
        else:
            tau = brentq(lambda x: g(*hermite(*seg, x)), lo, hi, xtol=1e-14)
        return float(rec.t[a] + tau * dt), *hermite(*seg, tau)

    def _linear(self, rec: Any, n: int, g0: float, g1: float
                ) -> tuple[float, np.ndarray, np.ndarray]:
        """(t s, q, qd) where a quantity g0 at sample n − 1 and g1 at n reaches 0, the samples
        joined linearly (at sample n when it does not change)."""
        w = min(max(g0 / (g0 - g1), 0.0), 1.0) if g0 != g1 else 1.0
        return (float(rec.t[n - 1] + w * self.scenario.dt), (1 - w) * rec.q[n - 1] + w * rec.q[n],
                (1 - w) * rec.qd[n - 1] + w * rec.qd[n])

    def _liftoff(self, rec: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t s, q, qd) where the trailing foot's normal force returns to zero, or None when it
        stays loaded."""
        fn = rec.grf @ self.n
        off = np.nonzero(fn[1:, 0] <= 0)[0]
        if not len(off):
            return None
        n = int(off[0]) + 1
        if not self.native:
            return self._crossing(rec, n, self._load)
        return self._linear(rec, n, float(fn[n - 1, 0]), float(fn[n, 0]))  # the engine's force

    def _touchdown(self, rec: Any) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t s, q, qd) where the swing foot (leg 0) reaches the ground (its δ = 0), or None when
        it does not touch down within the recording."""
        fn = rec.grf @ self.n
        free = np.nonzero(fn[:, 0] <= 0)[0]
        if not len(free):
            return None
        on = np.nonzero(fn[free[0]:, 0] > 0)[0]
        n = int(free[0] + on[0]) if len(on) else 0
        if n - 2 < free[0]:
            return None
        if self.native:  # the engine's own contact: the foot point's δ, as the engine sees it
            return self._crossing(rec, n, lambda q, qd: self._delta(q, 0), before=True)
        return self._crossing(rec, n, self._gap, before=True)

    def _impact_end(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> float:
        """s, when the landing foot's normal velocity has decayed to ``IMPACT_END`` of its value
        at touchdown (samples from the touchdown on)."""
        vn = self._foot_vn(q, qd, 1)
        done = np.nonzero(vn[1:] >= -IMPACT_END * abs(vn[0]))[0]
        return float(t[int(done[0]) + 1 if len(done) else len(t) - 1])

    def _post_rates(self, rec: Any) -> tuple[float, float]:
        """The heel strike's effective post-impact rates (:func:`effective_post_rates`) from the
        sample ``EFFECTIVE_AFTER`` s after the touchdown (the recording's start)."""
        j = min(int(np.searchsorted(rec.t, rec.t[0] + EFFECTIVE_AFTER)), len(rec.t) - 1)
        return effective_post_rates(self.rigid, float(rec.t[j] - rec.t[0]), rec.q[j], rec.qd[j], 1)

    def step(self, s: np.ndarray, horizon: float | None = None) -> StepOutcome:
        """One step from section state s, simulating ``horizon`` s (default: the map's), twice
        as long when the next touchdown is not within it."""
        s = np.asarray(s, float)
        nan = np.full(7, np.nan)
        q0, qd0 = self.state(s)
        if not self.native and self._delta(q0, 0) <= 0:
            return StepOutcome(nan, False, "stance foot not in the ground at the section")
        wall = time.perf_counter()
        horizon = horizon or self.horizon
        rec = self._run(q0, qd0, horizon)
        wall = time.perf_counter() - wall
        if rec.status in ("failed", "diverged"):
            return StepOutcome(nan, False, f"{rec.status}: {rec.reason}", wall_s=wall)
        lo, td = self._liftoff(rec), self._touchdown(rec)
        if lo is None:
            return StepOutcome(nan, False, "the trailing foot never lifted off", wall_s=wall)
        if td is None:
            if horizon < MAX_HORIZON:
                return self.step(s, min(2 * horizon, MAX_HORIZON))
            return StepOutcome(nan, False, "no next touchdown within the horizon", wall_s=wall)
        t_td, q1, qd1 = td
        t_imp, post = self._impact_end(rec.t, rec.q, rec.qd), self._post_rates(rec)
        fn1 = rec.grf[:, 1] @ self.n
        bounces = int(np.count_nonzero((fn1[1:] > 0) & (fn1[:-1] <= 0)))
        s1 = _swap(self.section(q1, qd1))
        adv = float((q1[:2] - q0[:2]) @ self.t)
        theta = 0.5 * float(q1[PHI0] - q1[PHI1])
        ok = bool(np.all(np.isfinite(s1))) and adv > 0.05 and abs(theta) < 1.2
        why = "" if ok else "no forward step"
        if ok and self.native and theta <= 0:  # no touchdown rule: a foot may land behind
            ok, why = False, "the swing foot touched down behind the stance foot"
        return StepOutcome(s1, ok, why, t_td, theta, adv, t_imp, post, wall, lo[0], bounces)


def hermite(qa: np.ndarray, va: np.ndarray, qb: np.ndarray, vb: np.ndarray, dt: float,
            tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The cubic Hermite interpolant of samples (qa, va) and (qb, vb) dt s apart at the
    fraction tau of the interval (beyond [0, 1]: its extrapolation): (q, qd)."""
    va, vb = va * dt, vb * dt
    t2, t3 = tau * tau, tau * tau * tau
    q = ((2 * t3 - 3 * t2 + 1) * qa + (t3 - 2 * t2 + tau) * va
         + (-2 * t3 + 3 * t2) * qb + (t3 - t2) * vb)
    qd = ((6 * t2 - 6 * tau) * qa + (3 * t2 - 4 * tau + 1) * va
          + (-6 * t2 + 6 * tau) * qb + (3 * t2 - 2 * tau) * vb) / dt
    return q, qd


def seed_section(cycle: RigidCycle, scenario: Scenario) -> np.ndarray:
    """An engine section state from the rigid cycle's pre-impact state: the landing foot on the
    ground (δ = 0), the stance foot pressed in by its share of the body weight."""
    spec, ground = scenario.body, scenario.ground
    alpha, L = ground.slope, spec.foot_offset
    phi_r, phi_f, w_r, w_f = cycle.pre
    h = L * math.cos(phi_f - alpha)
    delta0 = 0.5 * spec.body_weight / scenario.contact.k
    phi_r = alpha - math.acos(min(1.0, (h + delta0) / L))
    hipd = -L * np.array([math.cos(phi_r), math.sin(phi_r)]) * w_r
    return np.array([h, phi_r, phi_f, hipd[0], hipd[1], w_r, w_f])


@dataclass
class EngineCycle:
    """The periodic passive gait found in one engine (of period one or more steps; the
    one-step fields are then the first step's)."""

    engine: str
    k: float
    converged: bool
    residual: float
    s: list[float]
    period: float
    theta: float
    post_rates: tuple[float, float]
    pre_rates: tuple[float, float]
    impact_duration: float
    step_length: float
    multipliers: list[tuple[float, float]]
    max_multiplier: float
    iterations: int
    evaluations: int
    wall_s: float
    reason: str = ""
    history: list[float] = field(default_factory=list)
    thetas: list[float] = field(default_factory=list)  #: rad, θ at each touchdown of the cycle
    contact: str = "shared"  #: the step map's contact mode (:class:`EngineCompassMap`)


def reduce_section(s: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The 6 free coordinates of a section state: the landing foot is on the ground (δ = 0)
    by definition, so (h, φ_stance) follow from the stance foot's penetration δ_stance and
    φ_landing. u = (δ_stance, φ_landing, ẋ, ż, φ̇_stance, φ̇_landing)."""
    L, alpha = scenario.body.foot_offset, scenario.ground.slope
    delta = L * math.cos(s[1] - alpha) - s[0]
    return np.array([delta, s[2], s[3], s[4], s[5], s[6]])


def expand_section(u: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The section state s (7,) of reduced coordinates u (6,) (inverse of reduce_section)."""
    L, alpha = scenario.body.foot_offset, scenario.ground.slope
    h = L * math.cos(u[1] - alpha)
    phi_st = alpha - math.acos(min(1.0, (h + u[0]) / L))
    return np.array([h, phi_st, u[1], u[2], u[3], u[4], u[5]])


#: finite-difference half-steps of (δ_stance (fraction of itself), angles rad, velocities m/s
#: or rad/s): the step map is smooth well below them in every engine, and the reference's
#: solver tolerance (~1e-9 at k = 1e7) well below them times the Jacobian's entries
FD_STEPS = (1e-2, 1e-6, 1e-6)
#: a chord iteration that shrinks the residual by less than this factor refreshes the Jacobian
CHORD_RATE = 0.3
#: residual below which the settling iterations hand over to Newton (its Jacobian, and so the
#: multipliers, taken that close to the cycle)
SETTLED = 1e-3
CONVERGED = 1e-8  #: largest |P(s) − s| component (m, rad, m/s, rad/s) of a converged cycle


def fd_steps(u: np.ndarray, fd: tuple[float, float, float] = FD_STEPS,
             native: bool = False) -> np.ndarray:
    """Finite-difference steps of the 6 reduced coordinates (m, rad, m/s, m/s, rad/s, rad/s);
    ``native``: δ_stance's is fd[0]·max(|δ_stance|, ``NATIVE_DELTA_SCALE``) (a rigid contact
    holds the foot at δ ≈ 0)."""
    d = fd[0] * max(abs(u[0]), NATIVE_DELTA_SCALE) if native else fd[0] * u[0]
    return np.array([d, fd[1], fd[2], fd[2], fd[2], fd[2]])


def find_engine_cycle(engine: str, scenario: Scenario, s0: np.ndarray, tol: float = 1e-10,
                      settle: int = 8, newton: int = 8, horizon: float = HORIZON,
                      fd: tuple[float, float, float] = FD_STEPS, multipliers: bool = True,
                      verbose: bool = False, steps: int = 1, contact: str = "shared",
                      central: bool = False) -> EngineCycle:
    """The periodic gait of ``steps`` steps in ``engine``, a fixed point of the step map
    composed ``steps`` times (P): up to ``settle`` iterations of P (until the residual is below
    ``SETTLED``), then up to ``newton`` chord-Newton steps on the 6 reduced section
    coordinates: one forward-difference Jacobian (6 evaluations of P), refreshed only when an
    iteration shrinks the residual by less than ``CHORD_RATE``. The Floquet multipliers (of P)
    are the eigenvalues of the last Jacobian (6; the seventh, across the section, is 0), when
    ``multipliers``, or (``central``) of a central-difference Jacobian at the best iterate (12
    more evaluations: the chord one may be taken up to ``SETTLED`` away from the cycle, which
    moves a multiplier near −1 by ~0.05); ``newton = 0`` iterates the map only. ``contact``: the map's
    (:class:`EngineCompassMap`). The iteration is :func:`bipedbench.analysis.orbit.chord_newton`."""
    wall0 = time.perf_counter()
    mp = EngineCompassMap(engine, scenario, horizon, contact)
    native = mp.native
    evals = 0
    last: list[StepOutcome] = []  #: the outcomes of the latest evaluation of P
    outcomes: dict[int, list[StepOutcome]] = {}  #: iteration -> its iterate's outcomes

    def P(u: np.ndarray) -> np.ndarray:
        """The map composed ``steps`` times on reduced coordinates (RuntimeError: it failed)."""
        nonlocal evals, last
        evals += 1
        last = [mp.step(expand_section(u, scenario))]
        while last[-1].ok and len(last) < steps:
            s = expand_section(reduce_section(last[-1].s_next, scenario), scenario)
            last.append(mp.step(s))
        if not last[-1].ok:
            raise RuntimeError(f"step map failed: {last[-1].reason}")
        return reduce_section(last[-1].s_next, scenario)

    def on_iterate(it: int, u: np.ndarray, pu: np.ndarray, err: float) -> None:
        outcomes[it] = last
        if verbose:
            print(f"  [{engine} k={scenario.contact.k:.0e}] it {it} |R|={err:.3e} "
                  f"T={last[0].period:.9f} theta={last[0].theta:.9f}", flush=True)

    res = chord_newton(P, reduce_section(np.asarray(s0, float), scenario), lambda u: fd_steps(u, fd, native),
                       tol, settle, newton, SETTLED, CHORD_RATE, on_iterate)
    reason, u, err, J, it = res.reason, res.u, res.residual, res.jacobian, res.iterations
    outs = outcomes.get(res.best_iteration, [])
    out = outs[0] if outs else None
    mult: list[tuple[float, float]] = []
    maxm = math.nan
    if out is not None and multipliers:
        try:
            if central:
                J = central_jacobian(P, u, fd_steps(u, fd, native))
            elif J is None:
                J = forward_jacobian(lambda U: np.array([P(v) for v in U]), u, res.pu,
                                     fd_steps(u, fd, native))
            ev = np.linalg.eigvals(J)
            ev = ev[np.argsort(-np.abs(ev))]
            mult = [(float(v.real), float(v.imag)) for v in ev]
            maxm = float(np.max(np.abs(ev)))
        except (RuntimeError, np.linalg.LinAlgError) as e:
            reason = str(e)
    s = expand_section(u, scenario)
    ok = out is not None
    nan = math.nan
    return EngineCycle(
        engine=engine, k=scenario.contact.k, converged=bool(ok and err < CONVERGED),
        residual=err, s=[float(v) for v in s], period=out.period if ok else nan,
        theta=out.theta if ok else nan, post_rates=out.post_rates if ok else (nan, nan),
        pre_rates=(float(s[5]), float(s[6])),
        impact_duration=out.impact_duration if ok else nan,
        step_length=out.advance if ok else nan, multipliers=mult, max_multiplier=maxm,
        iterations=it, evaluations=evals, wall_s=time.perf_counter() - wall0, reason=reason,
        history=res.history, thetas=[o.theta for o in outs], contact=contact)

