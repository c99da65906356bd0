"""The step map on the Poincaré section at clock phase 0, for any registered engine.

Section: the clock at t = 0 (mod T_step), the legs relabelled so that the leg that is in
stance at that phase is "leg 0". Because the ankle program has phase ω·t + ψ + iπ with
ω = 2π·r/(2·T_step), after one T_step it has advanced by r·π: for an odd integer r
(the paper's r = 3) leg 1's program at t = T_step is exactly leg 0's at t = 0, and the knee
program (one stride per period) relabels the same way. So the map is autonomous.

Section state (7,), the position along the ground dropped (the map is translation-invariant):

    s = (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1)

with h the hip's distance from the ground line (m), the leg angles (rad), the hip's world
velocity (m/s) and the leg rates (rad/s). The slides are not part of s: they are prescribed.

The map is evaluated through the engine-agnostic driver
(``run(engine, scenario, contact, dt, duration=T_step + dt, initial=..., stop_on_fall=False)``),
with the engine's time step adjusted to ``T_step / round(T_step / dt)`` so that the
section falls exactly on a step. The pseudo-engine ``"batch"`` evaluates it with the
vectorized RK4 of :mod:`bipedbench.engines.reference_batch` instead (fast, for seeding).

θ at touchdown (``StepResult.theta_td``, measured when the map is built with
``touchdown=True``): half the inter-leg angle |φ0 − φ1|/2 at the first touchdown of the other
foot (leg 1) inside the step with that foot ahead of the stance foot along the ground. The
touchdown is, by path: the reference's located contact switch (δ = 0; the reference then runs
its solver directly, at its default tolerance unless ``rtol`` is set, and integrates a second
time to that instant for the state there); the driver's located crossing of 1 % BW of the
normal force, the angles linear between the engine's steps (as in
:mod:`bipedbench.reports.steps`); the batch walker's sign change of the foot's penetration,
linear between its RK4 steps.
"""

from __future__ import annotations

import copy
import inspect
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from bipedbench.core.spec import Terrain
from bipedbench.core.state import ANKLE0, KNEE0, NQ, PHI0, PHI1, X, Z
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import has_capability
from bipedbench.scenarios.control import Control, SteppedProgram, section_state, swap
from bipedbench.scenarios.driver import FALL_HIP_HEIGHT, FALL_LEG_ANGLE, fall_reason
from bipedbench.scenarios.gait import Gait, JointProgram
from bipedbench.scenarios.scenario import Scenario

NAN = float("nan")

SECTION_NAMES = ("h", "phi0", "phi1", "xd", "zd", "phi0d", "phi1d")
NS = len(SECTION_NAMES)
#: samples per step period when the reference is run through the driver (it is adaptive:
#: the sample spacing only sets where states are reported)
REFERENCE_SAMPLES = 64


def fallen(q: np.ndarray, ground: Terrain) -> bool:
    """The driver's fall test (:func:`~bipedbench.scenarios.driver.fall_reason`)."""
    return fall_reason(q, ground) is not None


@dataclass(frozen=True)
class StepResult:
    """One evaluation of the step map."""

    s_next: np.ndarray  #: (7,) section state one step later, relabelled
    advance: float  #: m, hip displacement along the ground over the step
    ok: bool  #: finite and not fallen at the end
    status: str = ""
    #: rad, |φ0 − φ1|/2 at the other foot's first touchdown ahead inside the step (module
    #: notes); nan: no such touchdown, or the map does not measure it
    theta_td: float = NAN


class StepMap:
    """The step map of one scenario (gait parameters included) in one engine.

    ``engine`` is a registered engine name (``"reference"``, ``"mujoco"``, …) or
    ``"batch"``. ``dt`` defaults to the scenario's. ``touchdown``: also measure θ at the other
    foot's touchdown (module notes; it costs a finer recording, or a second partial
    integration in the reference).
    """

    def __init__(self, engine: str, scenario: Scenario, contact: str = "shared",
                 dt: float | None = None, n_per_step: int = 4000,
                 rtol: float | None = None, touchdown: bool = False):
        g = scenario.gait
        r = g.ratio
        if abs(r - round(r)) > 1e-12 or int(round(r)) % 2 != 1:
            raise ValueError(f"the step map needs an odd integer ratio r (got {r}): only then are "
                             "the programs relabelled after one T_step")
        # the map is open loop from the given state (feedback is designed on it)
        scenario = replace(scenario, control=Control(), push=0.0)
        self.engine, self.scenario, self.contact = engine, scenario, contact
        self.n_per_step = n_per_step
        self.rtol = rtol
        self.touchdown = touchdown
        self.T = g.T_step
        base_dt = scenario.dt if dt is None else dt
        if engine != "batch" and has_capability(engine, Capability.CONTINUOUS):
            self.dt = self.T / REFERENCE_SAMPLES  # sampled only: no time grid
        else:
            self.dt = self.T / max(1, round(self.T / base_dt))
        self.program = JointProgram(g, scenario.body, scenario.ground)
        #: engine's slide (knee0, knee1, ankle0, ankle1) position/velocity minus the program
        #: at the section, in the continuous run (see :meth:`calibrate_slides`); zero by default
        self.slide_q_offset = np.zeros(4)
        self.slide_qd_offset = np.zeros(4)

    def calibrate_slides(self, s: np.ndarray) -> StepMap:
        """Start each step with the slides where the engine has them at the section.

        A fixed-step engine tracks the slide program with a small lag (its end-of-step slide
        velocity is a difference quotient, ~ program acceleration · dt / 2 off the program's),
        so in a continuous walk step n ≥ 2 starts from slides slightly off the program, while
        :meth:`state` puts them on it: the map and the walk then differ by that lag (1e-4 m/s
        with the knee program on). This measures the lag after one step from s (it does not
        depend on the walker's state) and makes :meth:`state` include it.
        """
        from bipedbench.scenarios.driver import run

        q0, qd0 = self.state(s)
        rec = run(self.engine, self.scenario, self.contact, dt=self.dt,
                  duration=self.T + self.dt, initial=(q0, qd0), stop_on_fall=False,
                  record_dt=self.T)
        jp, jv, _ = self.program(rec.t[-1])
        rel = [1, 0, 3, 2]
        self.slide_q_offset = (rec.q[-1, KNEE0:] - jp)[rel]
        self.slide_qd_offset = (rec.qd[-1, KNEE0:] - jv)[rel]
        return self

    # --- section <-> full state ----------------------------------------------------------
    def state(self, s: np.ndarray, program: JointProgram | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """The full (q, qd) at t = 0 for section state s, stance foot near along = 0, the slides
        where ``program`` (default: the gait's) has them."""
        s = np.asarray(s, float)
        spec, ground = self.scenario.body, self.scenario.ground
        jp, jv, _ = (program or self.program)(0.0)
        q, qd = np.zeros(NQ), np.zeros(NQ)
        q[KNEE0:KNEE0 + 2], qd[KNEE0:KNEE0 + 2] = jp[:2], jv[:2]
        q[ANKLE0:ANKLE0 + 2], qd[ANKLE0:ANKLE0 + 2] = jp[2:], jv[2:]
        q[KNEE0:] += self.slide_q_offset
        qd[KNEE0:] += self.slide_qd_offset
        d0 = spec.foot_offset + jp[0] + jp[2]
        alpha = ground.slope
        along = -d0 * math.sin(s[1] - alpha)
        (tx, tz), (nx, nz) = ground.tangent, ground.normal
        q[X], q[Z] = along * tx + s[0] * nx, along * tz + s[0] * nz
        q[PHI0], q[PHI1] = s[1], s[2]
        qd[X], qd[Z], qd[PHI0], qd[PHI1] = s[3], s[4], s[5], s[6]
        return q, qd

    def section(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Section state of (q, qd), without relabelling."""
        return section_state(q, qd, self.scenario.ground)

    def along(self, q: np.ndarray) -> float:
        tx, tz = self.scenario.ground.tangent
        return float(q[X] * tx + q[Z] * tz)

    def feet_along(self, q: np.ndarray) -> np.ndarray:
        """(2,) m, each foot's position along the ground (legs as labelled in q)."""
        tx, tz = self.scenario.ground.tangent
        s = self.scenario.body.foot_offset + q[KNEE0:KNEE0 + 2] + q[ANKLE0:ANKLE0 + 2]
        phi = q[PHI0:PHI0 + 2]
        return (q[X] + s * np.sin(phi)) * tx + (q[Z] - s * np.cos(phi)) * tz

    def _theta_at(self, t_on: np.ndarray, q_on: np.ndarray) -> float:
        """θ at the first of the other foot's touchdowns (times t_on, states q_on (k, NQ)) with
        that foot ahead of the stance foot; nan if none is."""
        for t, q in zip(t_on, q_on, strict=True):
            if 0.0 < t <= self.T + 1e-12:
                feet = self.feet_along(q)
                if feet[1] > feet[0]:
                    return float(abs(q[PHI0] - q[PHI1]) / 2)
        return NAN

    def with_touchdown(self) -> StepMap:
        """This map, also measuring θ at touchdown."""
        mp = copy.copy(self)
        mp.touchdown = True
        return mp

    # --- the map ---------------------------------------------------------------------------
    def step(self, s: np.ndarray, inputs: np.ndarray | None = None) -> StepResult:
        """One step of the map from s (through the driver, or the batch walker).

        ``inputs`` = (u_prev, u) (4,): the step-to-step inputs of the step before and of this
        one (m, see :mod:`bipedbench.scenarios.control`).
        """
        if self.engine == "batch":
            return self.many(np.asarray(s, float)[None, :])[0]
        from bipedbench.scenarios.driver import run

        kw = {}
        if inputs is not None:
            sc = self.scenario
            program = SteppedProgram(sc.gait, sc.body, sc.ground)
            program.set_input(-1, inputs[:2])
            program.set_input(0, inputs[2:])
            kw["program"] = program
        q0, qd0 = self.state(s, kw.get("program"))
        if self.engine == "reference" and inputs is None and (
                self.rtol is not None or self.touchdown):
            return self._step_reference_direct(q0, qd0)
        if "record_dt" in inspect.signature(run).parameters:
            # t = 0 and t = T only, unless the touchdown's angles are wanted
            kw["record_dt"] = self.dt if self.touchdown else self.T
        rec = run(self.engine, self.scenario, self.contact, dt=self.dt,
                  duration=self.T + self.dt, initial=(q0, qd0), stop_on_fall=False, **kw)
        end = int(np.argmin(np.abs(rec.t - self.T))) if len(rec.t) else 0
        if end < 1 or abs(rec.t[end] - self.T) > 1e-9 * max(1.0, self.T):
            return StepResult(np.full(NS, np.nan), NAN, False, rec.status)
        q1, qd1 = rec.q[end], rec.qd[end]
        s1 = swap(self.section(q1, qd1))
        ok = bool(np.all(np.isfinite(s1))) and not fallen(q1, self.scenario.ground)
        theta = NAN
        if self.touchdown:
            ev = rec.detail.events
            t_on = ev[(ev[:, 1] == 1) & (ev[:, 2] > 0), 0]
            q_on = np.array([[np.interp(t, rec.t, rec.q[:, i]) for i in range(NQ)]
                             for t in t_on]).reshape(-1, NQ)
            theta = self._theta_at(t_on, q_on)
        return StepResult(s1, self.along(q1) - self.along(q0), ok, rec.status, theta)

    def _step_reference_direct(self, q0: np.ndarray, qd0: np.ndarray) -> StepResult:
        """The reference solver at a chosen tolerance (its default without ``rtol``), without
        the driver (same equations); with ``touchdown``, a second run to the touchdowns."""
        from bipedbench.engines.base import SimSetup
        from bipedbench.engines.reference import ATOL, RTOL, ReferenceEngine
        sc = self.scenario
        setup = SimSetup(sc.body, sc.ground, sc.contact, self.contact, self.dt)
        rtol, atol = (RTOL, ATOL) if self.rtol is None else (self.rtol, self.rtol * 1e-2)

        def engine() -> ReferenceEngine:
            eng = ReferenceEngine(setup, rtol=rtol, atol=atol)
            eng.set_state(q0, qd0)
            return eng

        eng = engine()
        try:
            q, qd, _, _ = eng.integrate(self.program, np.array([0.0, self.T]))
            t_on = np.array([t for t, foot, kind, _ in eng.contact_switches()
                             if foot == 1 and kind == "on" and 0.0 < t <= self.T])
            theta = NAN
            if self.touchdown and len(t_on):
                t_at = np.concatenate([[0.0], t_on])
                q_on = engine().integrate(self.program, t_at)[0][1:]
                theta = self._theta_at(t_on, q_on)
        except (RuntimeError, ValueError) as err:  # failed, or a non-finite start
            return StepResult(np.full(NS, np.nan), NAN, False, str(err))
        q1, qd1 = q[-1], qd[-1]
        s1 = swap(self.section(q1, qd1))
        ok = bool(np.all(np.isfinite(s1))) and not fallen(q1, sc.ground)
        return StepResult(s1, self.along(q1) - self.along(q0), ok, "reference-direct", theta)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return self.step(s).s_next

    def many(self, S: np.ndarray, workers: int | None = None) -> list[StepResult]:
        """The map at many section states (m, 7): one batch, or a process pool."""
        S = np.atleast_2d(np.asarray(S, float))
        if self.engine == "batch":
            return self._many_batch(S)
        workers = workers or os.cpu_count() or 1
        if workers == 1 or len(S) == 1:
            return [self.step(s) for s in S]
        with ProcessPoolExecutor(max_workers=min(workers, len(S))) as pool:
            return list(pool.map(self.step, list(S)))

    def _many_batch(self, S: np.ndarray, gaits: list[Gait] | None = None) -> list[StepResult]:
        from bipedbench.engines.reference_batch import BatchWalker

        m = len(S)
        gaits = gaits or [self.scenario.gait] * m
        walker = BatchWalker(self.scenario.body, self.scenario.ground, self.scenario.contact,
                             gaits)
        Y0 = np.empty((8, m))
        for j, s in enumerate(S):
            q, qd = self.with_gait_obj(gaits[j]).state(s) if gaits[j] != self.scenario.gait \
                else self.state(s)
            Y0[:4, j], Y0[4:, j] = q[:4], qd[:4]
        if self.touchdown:
            Y1, theta = self._flow_touchdown(walker, Y0)
        else:
            Y1, theta = walker.flow(Y0, self.n_per_step), np.full(m, NAN)
        out = []
        tx, tz = self.scenario.ground.tangent
        for j in range(m):
            q1 = np.zeros(NQ)
            qd1 = np.zeros(NQ)
            q1[:4], qd1[:4] = Y1[:4, j], Y1[4:, j]
            s1 = swap(self.section(q1, qd1))
            adv = (Y1[0, j] - Y0[0, j]) * tx + (Y1[1, j] - Y0[1, j]) * tz
            ok = bool(np.all(np.isfinite(s1)) and s1[0] > FALL_HIP_HEIGHT
                      and abs(s1[1]) < FALL_LEG_ANGLE and abs(s1[2]) < FALL_LEG_ANGLE)
            out.append(StepResult(s1, float(adv), ok, "batch", float(theta[j])))
        return out

    def _flow_touchdown(self, walker, Y0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`BatchWalker.flow` over one step, and θ (m,) where leg 1's penetration first
        turns positive with that foot ahead (linear between the RK4 steps; nan: none)."""
        h = walker.T / self.n_per_step
        (nx, nz), (tx, tz) = self.scenario.ground.normal, self.scenario.ground.tangent

        def feet(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            (k, _, _), (a, _, _) = walker.slides(t)
            d = walker.s0 + k + a  # (2, m)
            px, pz = y[0] + d * np.sin(y[2:4]), y[1] - d * np.cos(y[2:4])
            return -(px[1] * nx + pz[1] * nz), px * tx + pz * tz

        y = Y0.copy()
        theta = np.full(Y0.shape[1], NAN)
        pen, _ = feet(0.0 * h, y)
        for j in range(self.n_per_step):
            y_new, _ = walker.rk4(j * h, y, h)
            pen_new, along = feet((j + 1) * h, y_new)
            hit = np.isnan(theta) & (pen <= 0) & (pen_new > 0) & (along[1] > along[0])
            if hit.any():
                f = pen[hit] / (pen[hit] - pen_new[hit])
                dphi = (1 - f) * (y[2, hit] - y[3, hit]) + f * (y_new[2, hit] - y_new[3, hit])
                theta[hit] = np.abs(dphi) / 2
            y, pen = y_new, pen_new
        return y, theta

    def with_gait_obj(self, gait: Gait) -> StepMap:
        mp = StepMap(self.engine, replace(self.scenario, gait=gait), self.contact,
                     self.scenario.dt, self.n_per_step, self.rtol, self.touchdown)
        mp.slide_q_offset, mp.slide_qd_offset = self.slide_q_offset, self.slide_qd_offset
        return mp

    def evaluate(self, S: np.ndarray, gaits: list[Gait] | None = None,
                 workers: int | None = None) -> list[StepResult]:
        """The map at section states S (m, 7), each with its own gait (default: this one)."""
        S = np.atleast_2d(np.asarray(S, float))
        if gaits is None:
            return self.many(S, workers)
        if self.engine == "batch":
            return self._many_batch(S, list(gaits))
        maps = [self.with_gait_obj(g) if g != self.scenario.gait else self for g in gaits]
        workers = workers or os.cpu_count() or 1
        if workers == 1 or len(S) == 1:
            return [mp.step(s) for mp, s in zip(maps, S, strict=True)]
        with ProcessPoolExecutor(max_workers=min(workers, len(S))) as pool:
            return list(pool.map(_step_task, maps, list(S)))


def _step_task(mp: StepMap, s: np.ndarray, inputs: np.ndarray | None = None) -> StepResult:
    return mp.step(s, inputs)


def mid_stance_section(scenario: Scenario, gait: Gait | None = None) -> np.ndarray:
    """Section state of a gait's mid-stance initial condition."""
    from bipedbench.scenarios.gait import initial_state

    gait = gait or scenario.gait
    q, qd = initial_state(scenario.body, gait, scenario.ground, scenario.contact)
    return section_state(q, qd, scenario.ground)


__all__ = ["NS", "SECTION_NAMES", "StepMap", "StepResult", "mid_stance_section", "swap"]
