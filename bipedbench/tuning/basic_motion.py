"""The paper's "basic motion" (§2.3), reconstructed: nominal step period and amplitude.

Fixed-length legs (no ankle motion; on slopes the knee program is on) opened at ±θ about
the vertical, the front leg's foot on the ground, the rear foot at rest; the torso is
launched forward perpendicular to the stance leg with speed v. The rear leg swings
through as a pendulum hanging from the moving hip (its foot may pass below the ground:
the basic motion ignores the swing foot's contact, that is what the clearance is for) and
lands again, on the way down, ahead of the hip. The launch speed v* is the one that makes
it land at the symmetric point, φ_sw = +θ (the same opening as at the start).

From that motion:

* **nominal T_step** = 1.5 · swing time. The swing (take-off to landing) is one period of
  the kick-and-sink sinusoid: long at take-off, short at mid-swing, long at landing, and
  with the paper's ratio r = 3 that period is T_stride / 3 = 2·T_step / 3. (This is also
  the timing of the gait law with ψ = 0: touchdown at t = T_step/3 after mid-stance, the
  legs' lengths crossing at the extremes of the sinusoid.)
* **nominal A** = half the deepest penetration of the rigid swing foot below the ground
  during the swing: at mid-swing the stance leg is +A and the swing leg −A, a clearance 2A.
* **nominal v0, v_sw, φ_sw**: the hip's and the swing foot's horizontal speeds and the swing
  leg's angle when the stance leg passes the vertical (mid-stance), i.e. the mid-stance
  initial condition of the gait law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq

from bipedbench.scenarios.driver import FALL_LEG_ANGLE
from bipedbench.scenarios.gait import Gait
from bipedbench.spec import BipedSpec, ContactParams, Ground

SWING_PERIODS_PER_STEP = 1.5  #: T_step / swing time for r = 3 (swing = 2·T_step / 3)


@dataclass(frozen=True)
class BasicMotion:
    """One basic-motion run."""

    theta: float
    slope: float
    v_launch: float  #: m/s, torso launch speed (perpendicular to the stance leg)
    swing_time: float  #: s, take-off to landing (nan: never landed)
    landing_angle: float  #: rad, swing leg angle at landing
    stance_angle: float  #: rad, stance leg angle at landing
    max_penetration: float  #: m, deepest point of the rigid swing foot below the ground
    mid_stance: tuple[float, float, float] | None  #: (v0, v_sw, φ_sw) at φ_stance = 0


def _simulate(spec: BipedSpec, ground: Ground, contact: ContactParams, theta: float, v: float,
              gait: Gait, dt: float = 1e-3, t_max: float = 2.5,
              rear_at_rest: bool = False) -> BasicMotion:
    from bipedbench.tuning.search import BatchWalker

    g = replace(gait, A=0.0, theta=theta)
    w = BatchWalker(spec, ground, contact, [g])
    w.mask = np.array([[1.0], [0.0]])  # the swing foot's contact is ignored
    (k, _, _), _ = w.slides(np.zeros(1))
    s0 = spec.foot_offset
    d0, d1 = s0 + k[0, 0], s0 + k[1, 0]
    alpha = ground.slope
    nx, nz = ground.normal
    delta0 = spec.total_mass * spec.gravity / contact.k
    # front (stance, leg 0) foot at the origin, pressed in; legs at +θ (front) and −θ (rear)
    p0, p1 = theta, -theta
    foot = np.array([-delta0 * nx, -delta0 * nz])
    hip = foot - d0 * np.array([math.sin(p0), -math.cos(p0)])
    # launch perpendicular to the stance leg (w = (cos φ, sin φ)), forward: φ̇0 = −v/d0
    phid0 = -v / d0
    # hip velocity of a leg pivoting about its fixed foot: ḣ = −d φ̇ w
    hipd = -d0 * phid0 * np.array([math.cos(p0), math.sin(p0)])
    # rear foot at rest: ḣ + d1 φ̇1 w1 = 0
    w1 = np.array([math.cos(p1), math.sin(p1)])
    phid1 = -float(hipd @ w1) / d1 if rear_at_rest else 0.0
    y = np.array([[hip[0]], [hip[1]], [p0], [p1], [hipd[0]], [hipd[1]], [phid0], [phid1]])
    tx, tz = ground.tangent
    n = int(t_max / dt)
    h = np.full(1, dt)
    max_pen = 0.0
    mid = None
    prev_height = None
    passed = False
    for j in range(n):
        t = j * dt
        y_new, _ = w.rk4(np.full(1, t), y, h)
        t1 = t + dt
        (k, kd, _), _ = w.slides(np.full(1, t1))
        d1 = s0 + k[1, 0]
        ph0, ph1 = float(y_new[2, 0]), float(y_new[3, 0])
        px = y_new[0, 0] + d1 * math.sin(ph1)
        pz = y_new[1, 0] - d1 * math.cos(ph1)
        height = px * nx + pz * nz
        if mid is None and ph0 <= alpha and y[2, 0] > alpha:
            f = (y[2, 0] - alpha) / (y[2, 0] - ph0)
            ym = y[:, 0] + f * (y_new[:, 0] - y[:, 0])
            vsw = ym[4] + d1 * math.cos(ym[3]) * ym[7]
            mid = (float(ym[4] * tx + ym[5] * tz), float(vsw), float(ym[3]))
        if ph1 > ph0:
            passed = True
        if t > 0.02:
            max_pen = max(max_pen, -height)
        if (mid is not None and passed and prev_height is not None and prev_height > 0 >= height
                and ph1 > ph0):
            f = prev_height / (prev_height - height)
            t_land = t + f * dt
            return BasicMotion(theta, alpha, v, t_land, float(ph1), float(ph0), max_pen, mid)
        if not np.all(np.isfinite(y_new)) or abs(ph0) > FALL_LEG_ANGLE or abs(ph1) > 1.5:
            break
        prev_height = height if passed else None
        y = y_new
    return BasicMotion(theta, alpha, v, math.nan, math.nan, math.nan, max_pen, mid)


def basic_motion(spec: BipedSpec, theta: float, slope: float = 0.0,
                 contact: ContactParams | None = None, gait: Gait | None = None,
                 v_range: tuple[float, float] = (0.1, 3.0)) -> BasicMotion:
    """The basic motion whose landing is symmetric (φ_sw = θ at landing), by bisection on v."""
    contact = contact or ContactParams()
    ground = Ground(slope=slope)
    gait = gait or Gait(theta=theta, knee=slope != 0.0)

    def f(v: float) -> float:
        bm = _simulate(spec, ground, contact, theta, v, gait)
        if not math.isfinite(bm.landing_angle):
            return 1.0  # no landing: too fast (the walker vaulted over) or fell
        return bm.landing_angle - theta

    vs = np.linspace(*v_range, 15)
    vals = [f(v) for v in vs]
    for a, b, fa, fb in zip(vs, vs[1:], vals, vals[1:], strict=False):
        if fa < 0 <= fb or fa > 0 >= fb:
            if abs(fb - fa) > 0.5:  # a jump (landing → none), not a crossing
                continue
            v = brentq(f, a, b, xtol=1e-6)
            return _simulate(spec, ground, contact, theta, v, gait)
    raise RuntimeError(f"no launch speed in {v_range} m/s gives a symmetric landing at θ={theta}")


def nominal_gait(spec: BipedSpec, theta: float, slope: float = 0.0,
                 contact: ContactParams | None = None) -> dict:
    """Nominal gait parameters from the basic motion, and how they were found.

    Returns a dict with ``v0``, ``v_sw``, ``phi_sw``, ``T_step``, ``A`` (the gait fields)
    and ``how`` (a dict: launch speed, swing time, landing angles, penetration, rules).
    On slopes the knee program is on during the basic motion; its period depends on
    T_step, so T_step is iterated to a fixed point.
    """
    gait = Gait(theta=theta, knee=slope != 0.0)
    bm = None
    for _ in range(6 if slope else 1):
        bm = basic_motion(spec, theta, slope, contact, gait)
        T = SWING_PERIODS_PER_STEP * bm.swing_time
        if abs(T - gait.T_step) < 1e-4:
            break
        gait = replace(gait, T_step=T)
    assert bm is not None
    T = SWING_PERIODS_PER_STEP * bm.swing_time
    v0, v_sw, phi_sw = bm.mid_stance if bm.mid_stance else (math.nan,) * 3
    return {
        "v0": v0, "v_sw": v_sw, "phi_sw": phi_sw, "T_step": T, "A": bm.max_penetration / 2,
        "theta": theta, "slope": slope,
        "how": {
            "launch_speed_mps": bm.v_launch, "swing_time_s": bm.swing_time,
            "landing_swing_angle_rad": bm.landing_angle,
            "landing_stance_angle_rad": bm.stance_angle,
            "max_swing_penetration_m": bm.max_penetration,
            "rule_T_step": "T_step = 1.5 * swing time (swing = one ankle period = 2 T_step / 3)",
            "rule_A": "A = max swing-foot penetration / 2 (clearance 2A at mid-swing)",
            "rule_v0": "hip speed, swing-foot speed and swing angle at mid-stance",
        },
    }


__all__ = ["BasicMotion", "basic_motion", "nominal_gait"]
