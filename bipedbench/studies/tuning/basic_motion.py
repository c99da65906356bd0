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

On slopes the knees stretch and contract over the basic motion as the paper's §4.1 has it
(:func:`knee_gait`): a sinusoid of half period the swing, at its extremes at the launch
and the landing, so both feet stand on the slope at the launch (the rear leg longer by
x = 2·s0·tan θ·tan α uphill, shorter downhill) and have swapped lengths at a symmetric
landing. Its period depends on the swing, so the two are iterated to agree. (Timed by the
gait law's clock from the launch instead, the knees lengthen the swing leg at mid-swing
downhill: the swing foot goes ~11 cm under the ground at α = −0.2 and no launch speed lands
it at θ.) The launch speeds are scanned 0.03 m/s apart: the speeds that land
at all span only ~0.1–0.3 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq

from bipedbench.core.spec import BipedSpec, ContactParams, Ground
from bipedbench.scenarios.driver import FALL_LEG_ANGLE
from bipedbench.scenarios.gait import Gait

SWING_PERIODS_PER_STEP = 1.5  #: T_step / swing time for r = 3 (swing = 2·T_step / 3)
V_RANGE = (0.5, 2.0)  #: m/s, the launch speeds scanned
STANCE_TOL = 0.03  #: rad, a landing with the stance leg this near −θ counts as symmetric
SCAN_POINTS = 51  #: launch speeds in the scan (0.03 m/s apart: the landings span ~0.1 m/s)
FIXED_POINT_ITERATIONS = 12  #: of the swing time and the knee program's period on slopes
KNEE_SWING_GUESSES = (0.6, 0.75, 0.9)  #: s, first swing times the knee program is timed for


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
    #: (v0, v_sw, φ_sw) at mid-stance, φ_stance = 0: the hip's and the swing foot's horizontal
    #: speeds (m/s, world x, as the gait law's v0 and v_sw) and the swing leg's angle (rad)
    mid_stance: tuple[float, float, float] | None


def _simulate(spec: BipedSpec, ground: Ground, contact: ContactParams, theta: float, v: float,
              gait: Gait, dt: float = 1e-3, t_max: float = 2.5,
              rear_at_rest: bool = False) -> BasicMotion:
    """One basic motion launched at speed v (m/s), ``gait``'s knee program on its clock from
    t = 0 at the launch."""
    from bipedbench.engines.reference_batch import BatchWalker

    g = replace(gait, A=0.0, theta=theta)
    w = BatchWalker(spec, ground, contact, [g])
    w.mask = np.array([[1.0], [0.0]])  # the swing foot's contact is ignored
    (k, kd, _), _ = w.slides(np.zeros(1))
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
    # hip velocity over a fixed foot, the leg pivoting and sliding: ḣ = −d φ̇ w − ḋ u
    hipd = (-d0 * phid0 * np.array([math.cos(p0), math.sin(p0)])
            - kd[0, 0] * np.array([math.sin(p0), -math.cos(p0)]))
    # rear foot at rest: ḣ + d1 φ̇1 w1 = 0
    w1 = np.array([math.cos(p1), math.sin(p1)])
    phid1 = -float(hipd @ w1) / d1 if rear_at_rest else 0.0
    y = np.array([[hip[0]], [hip[1]], [p0], [p1], [hipd[0]], [hipd[1]], [phid0], [phid1]])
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
        if mid is None and ph0 <= 0.0 < y[2, 0]:  # mid-stance: the stance leg vertical
            f = y[2, 0] / (y[2, 0] - ph0)
            ym = y[:, 0] + f * (y_new[:, 0] - y[:, 0])
            vsw = ym[4] + d1 * math.cos(ym[3]) * ym[7]
            mid = (float(ym[4]), float(vsw), float(ym[3]))
        if ph1 > ph0:
            passed = True
        if t > 0.02:
            max_pen = max(max_pen, -height)
        if (mid is not None and passed and prev_height is not None and prev_height > 0 >= height
                and ph1 > ph0):
            f = prev_height / (prev_height - height)
            t_land = t + f * dt
            land = y[2:4, 0] + f * (y_new[2:4, 0] - y[2:4, 0])
            return BasicMotion(theta, alpha, v, t_land, float(land[1]), float(land[0]), max_pen,
                               mid)
        if not np.all(np.isfinite(y_new)) or abs(ph0) > FALL_LEG_ANGLE or abs(ph1) > 1.5:
            break
        prev_height = height if passed else None
        y = y_new
    return BasicMotion(theta, alpha, v, math.nan, math.nan, math.nan, max_pen, mid)


def basic_motion(spec: BipedSpec, theta: float, slope: float = 0.0,
                 contact: ContactParams | None = None, gait: Gait | None = None,
                 v_range: tuple[float, float] = V_RANGE, points: int = SCAN_POINTS
                 ) -> BasicMotion:
    """The basic motion whose landing is symmetric (φ_sw = θ at landing).

    Scans ``points`` launch speeds over ``v_range`` (m/s) and bisects every sign change of
    φ_sw − θ between two landings. Of the roots whose stance leg lands within
    ``STANCE_TOL`` of −θ it returns the fastest (there can be a slow one too, with a longer
    swing); else the root with the stance leg nearest −θ. RuntimeError, saying what the
    scan found, if there is no root.
    """
    contact = contact or ContactParams()
    ground = Ground(slope=slope)
    gait = gait or Gait(theta=theta, knee=slope != 0.0)

    def run(v: float) -> BasicMotion:
        return _simulate(spec, ground, contact, theta, v, gait)

    vs = np.linspace(*v_range, points)
    bms = [run(float(v)) for v in vs]
    roots = []
    for a, b in zip(bms, bms[1:], strict=False):
        fa, fb = a.landing_angle - theta, b.landing_angle - theta
        if math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0 and fa != fb:
            try:
                v = brentq(lambda v: run(v).landing_angle - theta, a.v_launch, b.v_launch,
                           xtol=1e-5)
            except (ValueError, RuntimeError):  # no landing inside the bracket
                continue
            roots.append(run(v))
    roots = [r for r in roots if abs(r.landing_angle - theta) < 1e-3]
    symmetric = [r for r in roots if abs(r.stance_angle + theta) < STANCE_TOL]
    if symmetric:  # the fastest: the level ground's (and so the branch continuous in α)
        return max(symmetric, key=lambda r: r.v_launch)
    if roots:
        return min(roots, key=lambda r: abs(r.stance_angle + theta))
    landed = [bm for bm in bms if math.isfinite(bm.landing_angle)]
    if not landed:
        raise RuntimeError(f"no landing for any launch speed in {v_range} m/s "
                           f"(swing foot down to {min(bm.max_penetration for bm in bms):.3f} m "
                           "below the ground)")
    best = max(landed, key=lambda bm: bm.landing_angle)
    worst = min(landed, key=lambda bm: bm.landing_angle)
    raise RuntimeError(
        f"no symmetric landing: over {v_range} m/s the swing leg lands at φ_sw "
        f"{worst.landing_angle:.3f}…{best.landing_angle:.3f} rad (θ = {theta}; largest at "
        f"v = {best.v_launch:.3f} m/s, the swing foot {best.max_penetration:.3f} m below the "
        "ground at worst)")


def knee_gait(theta: float, slope: float, swing_time: float) -> Gait:
    """The basic motion's knee program: the paper's (§4.1) stretching and contracting of the
    knees over one step. Its half period is the swing (launch to landing, s), with the
    extremes there: at the launch the front (stance) leg is shortest and the rear longest
    uphill (the reverse downhill), both feet on the slope with the legs at ±θ; at a
    symmetric landing the two have swapped."""
    return Gait(theta=theta, knee=slope != 0.0, T_step=swing_time, psi_knee=-math.pi / 2)


def _timed_basic_motion(spec: BipedSpec, theta: float, slope: float,
                        contact: ContactParams | None) -> BasicMotion:
    """The symmetric basic motion whose knee program is timed for its own swing: a secant
    iteration on swing(T) − T (s) over the knee program's half period T, from the first of
    ``KNEE_SWING_GUESSES`` for which a symmetric landing exists; each step scans launch
    speeds near the last root first."""
    why = ""
    for guess in KNEE_SWING_GUESSES:
        try:
            bm = basic_motion(spec, theta, slope, contact, knee_gait(theta, slope, guess))
        except RuntimeError as err:
            why = str(err)
            continue
        T0, g0 = guess, bm.swing_time - guess
        T1 = bm.swing_time
        for _ in range(FIXED_POINT_ITERATIONS):
            gait = knee_gait(theta, slope, T1)
            near = (bm.v_launch - 0.03, bm.v_launch + 0.03)
            try:
                bm = basic_motion(spec, theta, slope, contact, gait, near, 5)
            except RuntimeError:
                try:
                    bm = basic_motion(spec, theta, slope, contact, gait)
                except RuntimeError as err:
                    why = f"knee timed for a swing of {T1:.3f} s: {err}"
                    break
            g1 = bm.swing_time - T1
            if abs(g1) < 1e-4:
                return bm
            T0, g0, T1 = T1, g1, T1 - g1 * (T1 - T0) / (g1 - g0) if g1 != g0 else bm.swing_time
        else:
            why = f"the knee program's period did not settle ({FIXED_POINT_ITERATIONS} steps)"
    raise RuntimeError(why)


def nominal_gait(spec: BipedSpec, theta: float, slope: float = 0.0,
                 contact: ContactParams | None = None) -> dict:
    """Nominal gait parameters from the basic motion, and how they were found.

    Returns a dict with ``v0``, ``v_sw``, ``phi_sw``, ``T_step``, ``A`` (the gait fields)
    and ``how`` (a dict: launch speed, swing time, landing angles, penetration, rules).
    On slopes the knee program (:func:`knee_gait`) is on during the basic motion, timed for
    its own swing (:func:`_timed_basic_motion`).
    """
    bm = (_timed_basic_motion(spec, theta, slope, contact) if slope
          else basic_motion(spec, theta, slope, contact))
    T = SWING_PERIODS_PER_STEP * bm.swing_time
    v0, v_sw, phi_sw = bm.mid_stance if bm.mid_stance else (math.nan,) * 3
    return {
        "v0": v0, "v_sw": v_sw, "phi_sw": phi_sw, "T_step": T, "A": bm.max_penetration / 2,
        "theta": theta, "slope": slope,
        "how": {
            "launch_speed_mps": bm.v_launch, "swing_time_s": bm.swing_time,
            "knee_half_period_s": bm.swing_time if slope else None,
            "landing_swing_angle_rad": bm.landing_angle,
            "landing_stance_angle_rad": bm.stance_angle,
            "max_swing_penetration_m": bm.max_penetration,
            "rule_T_step": "T_step = 1.5 * swing time (swing = one ankle period = 2 T_step / 3)",
            "rule_A": "A = max swing-foot penetration / 2 (clearance 2A at mid-swing)",
            "rule_v0": "hip speed, swing-foot speed and swing angle at mid-stance",
            "rule_knee": "knee half period = swing, extremes at launch and landing (paper §4.1)",
        },
    }


__all__ = ["BasicMotion", "basic_motion", "knee_gait", "nominal_gait"]
