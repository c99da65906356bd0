"""The compass gait's period-doubling route: the rigid model's and each engine's.

The period-one gait is continued in slope (degrees downhill) from ``SLOPE_DEG``; at each slope
its cycle and Floquet multipliers are solved, and the gait doubles where the most negative real
multiplier crosses −1 (:func:`~bipedbench.studies.validation.rigid_compass.flip_margin` through 0).
The rigid model locates it by bisection
(:func:`~bipedbench.studies.validation.rigid_compass.period_doubling_slope`). An engine steps in
``STEP_DEG`` until the margin is ≤ 0, halves the bracket while the margin at its lower end is
above ``BISECT_ABOVE`` (the complex pair of the 3° gait, or a real multiplier far from −1),
then takes false-position steps on the margin (Illinois: an end kept twice has its margin
halved) until it is within ``MARGIN_TOL`` of 0 or the bracket is narrower than
``BRACKET_DEG``; the slope is the linear zero of the solved margins at the last bracket's
ends. Each engine slope starts from the nearest solved cycle moved by the change of the spec's
rigid cycle between the two slopes (:func:`~bipedbench.studies.validation.compass_map.seed_section`).

The period-two cycle, ``BEYOND_DEG`` past the doubling, is the fixed point of the two-step map:
θ (half inter-leg angle) at both of its impacts. The rigid one starts from the period-one cycle
moved ``FLIP_OFFSET`` along the flip eigenvector and is continued in slope; an engine's starts
from its period-one cycle there plus the spec's rigid period-two offset at the same distance
past the rigid model's own doubling.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bipedbench.scenarios.scenario import Scenario
from bipedbench.studies.validation.compass_map import EngineCycle, find_engine_cycle, seed_section
from bipedbench.studies.validation.rigid_compass import (
    SLOPE_DEG,
    RigidCompass,
    RigidCycle,
    flip_margin,
    period_doubling_slope,
)

STEP_DEG = 0.5  #: deg, the engines' continuation step in slope
HI_DEG = 6.0  #: deg, the steepest slope searched for the doubling
MARGIN_TOL = 1e-3  #: |flip margin| at which an engine's crossing is located
BRACKET_DEG = 0.01  #: deg, the bracket width at which it is located (the margin's noise)
BISECT_ABOVE = 0.5  #: flip margin above which the bracket is halved, not interpolated
REFINE = 6  #: bisection and false-position solves at most, after the bracket is found
BEYOND_DEG = 0.1  #: deg past the doubling where the period-two cycle is solved
FLIP_OFFSET = 1e-2  #: rad or rad/s along the unit flip eigenvector: the rigid period-two seed
#: rad, the least |θ1 − θ2| of a period-two cycle (less: Newton fell back onto period one)
PERIOD_TWO_SPLIT = 1e-4
#: deg, the rigid model's period-one branch shown (from, to, step) and its period-two branch's
#: slopes past the doubling
RIGID_BRANCH = (SLOPE_DEG, 5.0, 0.05)
RIGID_PERIOD_TWO = (0.01, 0.03, 0.1, 0.2, 0.3, 0.4, 0.5)
#: an engine's (settle, Newton) iterations for the period-two cycle (period one: the finder's)
PERIOD_TWO_ITERATIONS = (8, 10)
#: everything above: part of a cached doubling piece's key
SETTINGS = {"step": STEP_DEG, "hi": HI_DEG, "margin": MARGIN_TOL, "refine": REFINE,
            "bracket": BRACKET_DEG, "bisect": BISECT_ABOVE,
            "beyond": BEYOND_DEG, "flip_offset": FLIP_OFFSET, "split": PERIOD_TWO_SPLIT,
            "rigid_branch": RIGID_BRANCH, "rigid_period_two": RIGID_PERIOD_TWO,
            "period_two_iterations": PERIOD_TWO_ITERATIONS}


def alpha(deg: float) -> float:
    """rad, bipedbench's ground slope (uphill positive) of a downhill slope in degrees."""
    return -math.radians(deg)


def slope_scenario(scenario: Scenario, deg: float) -> Scenario:
    """``scenario`` on a downhill slope of ``deg`` degrees."""
    return scenario.with_overrides({"ground.slope": alpha(deg)})


def flip_direction(model: RigidCompass, cycle: RigidCycle) -> np.ndarray:
    """(3,) unit eigenvector of the cycle's step-map Jacobian for its most negative real
    multiplier (post-impact coordinates: rad, rad/s, rad/s)."""
    w, V = np.linalg.eig(model.jacobian(cycle.x))
    real = [j for j in range(len(w)) if abs(w[j].imag) < 1e-9]
    v = V[:, min(real, key=lambda j: w[j].real)].real
    return v / np.linalg.norm(v)


def period_two(model: RigidCompass, x0: np.ndarray) -> RigidCycle:
    """The rigid period-two cycle from the post-impact seed x0 (RuntimeError when Newton finds
    the period-one cycle instead)."""
    c = model.limit_cycle(x0, steps=2)
    if abs(c.thetas[0] - c.thetas[1]) < PERIOD_TWO_SPLIT:
        raise RuntimeError("the period-two solve fell back onto the period-one cycle")
    return c


class RigidBranch:
    """A rigid walker's period-one cycles by natural continuation in slope from ``SLOPE_DEG``
    (each solve seeded by the nearest shallower one); ``model`` makes the walker of a slope α
    (rad)."""

    def __init__(self, model: Callable[[float], RigidCompass]):
        self.model = model
        self.cycles: dict[float, RigidCycle] = {SLOPE_DEG: model(alpha(SLOPE_DEG)).limit_cycle()}

    def at(self, deg: float) -> RigidCycle:
        if deg not in self.cycles:
            below = [d for d in self.cycles if d < deg] or [min(self.cycles)]
            d0 = max(below)
            if deg - d0 > 0.25:  # natural continuation needs steps of ~0.25° at most
                self.at(d0 + 0.25)
                return self.at(deg)
            self.cycles[deg] = self.model(alpha(deg)).limit_cycle(self.cycles[d0].x)
        return self.cycles[deg]

    def period_two(self, deg: float) -> RigidCycle:
        """The period-two cycle at ``deg`` (past the doubling), seeded off the period-one one."""
        c1 = self.at(deg)
        model = self.model(alpha(deg))
        return period_two(model, c1.x + FLIP_OFFSET * flip_direction(model, c1))


def rigid_route(model: Callable[[float], RigidCompass] = RigidCompass.published
                ) -> dict[str, Any]:
    """A rigid walker's period-doubling route: the doubling slope (deg) and its cycle, the
    period-one branch over ``RIGID_BRANCH`` (θ rad and flip margin per slope) and the
    period-two branch past the doubling (θ at both impacts)."""
    deg, cycle = period_doubling_slope(model=model)
    branch = RigidBranch(model)
    lo, hi, step = RIGID_BRANCH
    p1 = []
    for d in np.round(np.arange(lo, hi + step / 2, step), 6):
        c = branch.at(float(d))
        p1.append({"slope_deg": float(d), "theta": c.theta,
                   "margin": flip_margin(c.multipliers)})
    p2 = []
    x = None
    for off in RIGID_PERIOD_TWO:
        d = deg + off
        m = model(alpha(d))
        c2 = branch.period_two(d) if x is None else period_two(m, x)
        x = c2.x
        p2.append({"slope_deg": d, "thetas": list(c2.thetas),
                   "max_multiplier": c2.max_multiplier})
    return {"slope_deg": deg, "cycle": cycle.as_dict(), "branch": p1, "period_two": p2}


def _margin(c: EngineCycle) -> float:
    return flip_margin(complex(*m) for m in c.multipliers)


def _point(deg: float, c: EngineCycle) -> dict[str, Any]:
    return {"slope_deg": deg, "theta": c.theta, "period": c.period, "residual": c.residual,
            "converged": c.converged, "multipliers": c.multipliers, "margin": _margin(c)}


def linear_zero(a: tuple[float, float], b: tuple[float, float]) -> float:
    """deg, the zero of the line through two (slope deg, flip margin) points."""
    return a[0] + (b[0] - a[0]) * a[1] / (a[1] - b[1])


def engine_route(engine: str, base: Scenario, central: bool = False,
                 contact: str = "shared") -> dict[str, Any]:
    """One engine's period-doubling route at ``base``'s contact: ``slope_deg`` (where it
    doubles), ``points`` (every period-one cycle solved: slope, θ, margin, …) and
    ``period_two`` (the cycle ``BEYOND_DEG`` past it). ``status`` "ok", or why not, in
    ``reason``. ``central``: each cycle's multipliers (so its flip margin) from a
    central-difference Jacobian at the cycle, not the chord one; ``contact``: the step map's
    ("shared" or "native", :class:`~bipedbench.studies.validation.compass_map.EngineCompassMap`)."""
    wall0 = time.perf_counter()
    rigid = RigidBranch(lambda a: RigidCompass.from_spec(base.body, a))
    solved: dict[float, EngineCycle] = {}
    evals = 0

    def seed(deg: float) -> np.ndarray:
        """The section seed at ``deg``: the nearest solved cycle moved by the rigid change."""
        scen = slope_scenario(base, deg)
        here = seed_section(rigid.at(deg), scen)
        if not solved:
            return here
        near = min(solved, key=lambda d: abs(d - deg))
        there = seed_section(rigid.at(near), slope_scenario(base, near))
        return np.array(solved[near].s) + here - there

    def solve(deg: float) -> tuple[float, float]:
        nonlocal evals
        c = find_engine_cycle(engine, slope_scenario(base, deg), seed(deg), central=central,
                              contact=contact)
        evals += c.evaluations
        if not c.converged:
            raise RuntimeError(f"no period-one cycle at {deg:g}°: {c.reason or c.residual}")
        solved[deg] = c
        return deg, _margin(c)

    row: dict[str, Any] = {"status": "ok", "reason": ""}
    try:
        a = solve(SLOPE_DEG)
        while (b := solve(round(a[0] + STEP_DEG, 9)))[1] > 0:
            if b[0] >= HI_DEG:
                raise RuntimeError(f"no period doubling up to {HI_DEG:g}°")
            a = b
        kept = 0  # +1: the upper end b was kept by the last step, −1: the lower end a
        for _ in range(REFINE):
            far = a[1] > BISECT_ABOVE
            if not far and (min(abs(a[1]), abs(b[1])) < MARGIN_TOL or b[0] - a[0] < BRACKET_DEG):
                break
            m = solve(0.5 * (a[0] + b[0]) if far else linear_zero(a, b))
            if m[1] > 0:
                a, b, kept = m, (b[0], b[1] / 2 if kept == 1 else b[1]), 1
            else:
                a, b, kept = (a[0], a[1] / 2 if kept == -1 else a[1]), m, -1
        if a[1] > BISECT_ABOVE:
            raise RuntimeError("the flip multiplier's crossing was not bracketed")
        deg = linear_zero(*((d, _margin(solved[d])) for d in (a[0], b[0])))
        row["slope_deg"] = deg
        # the period-two cycle: the spec's rigid offset at the same distance past its doubling
        rigid_deg = period_doubling_slope(model=rigid.model, tol_deg=1e-4)[0] + BEYOND_DEG
        offset = (seed_section(rigid.period_two(rigid_deg), slope_scenario(base, rigid_deg))
                  - seed_section(rigid.at(rigid_deg), slope_scenario(base, rigid_deg)))
        d2 = deg + BEYOND_DEG
        c2 = find_engine_cycle(engine, slope_scenario(base, d2), seed(d2) + offset,
                               settle=PERIOD_TWO_ITERATIONS[0], newton=PERIOD_TWO_ITERATIONS[1],
                               steps=2, central=central, contact=contact)
        evals += c2.evaluations
        split = abs(c2.thetas[0] - c2.thetas[1]) if len(c2.thetas) == 2 else math.nan
        row["period_two"] = {"slope_deg": d2, "thetas": c2.thetas, "residual": c2.residual,
                             "converged": bool(c2.converged and split >= PERIOD_TWO_SPLIT),
                             "multipliers": c2.multipliers, "max_multiplier": c2.max_multiplier}
        if not row["period_two"]["converged"]:
            row["status"] = "no period-two cycle"
            row["reason"] = c2.reason or f"residual {c2.residual:.1e}, |θ1 − θ2| {split:.1e} rad"
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as err:
        row["status"], row["reason"] = "failed", str(err)
    row["points"] = [_point(d, solved[d]) for d in sorted(solved)]
    row["evaluations"], row["wall_s"] = evals, time.perf_counter() - wall0
    return row
