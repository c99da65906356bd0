"""The compass gait's period-doubling floor in the reference: which part of the step map moves it.

The continuous reference on the shared law doubles ~2.1 % before the rigid model (4.388°)
however stiff the contact and however little the friction creeps. This script decomposes the
reference's step map against the rigid model's (:mod:`bipedbench.studies.validation.rigid_compass`)
on the pre-impact section z = (φ_rear, φ̇_rear, φ̇_front) (φ_front = 2α − φ_rear):

* ``strike``: the heel strike's first 0.3 ms from the rigid cycle's pre-impact state (sampled
  every 1e-7 s): the landing foot's slide, the trailing foot's load, least normal velocity,
  lift-off and impulse.
* ``impact``: the same strike over ``TAU`` (sampled every 1e-5 s), with the trailing foot in
  contact or released: the landing foot's rebound (restitution e, flight, re-touch), the
  angles' motion during it, and the effective post-impact rates (the reference's state at
  ``TAU`` after touchdown carried back to the touchdown by the rigid swing flow) against the
  rigid impact map's.
* ``swing``: from the rigid post-impact state, the reference's single-support flow to the next
  touchdown against the rigid swing.
* ``hybrid``: the doubling slope of maps on z: rigid impact + rigid swing (RR), the
  reference's compliant impact (its first ``TAU`` s) + rigid swing (CR; CR-: with the trailing
  foot released), rigid impact + the reference's flow (RC), and the reference on both (CC;
  CC-: trailing foot released); each fixed point by chord Newton, its multipliers from a
  central-difference Jacobian, the flip located by the secant on the flip margin.
* ``route``: the library's own route (``compass_doubling.engine_route``, central Jacobians)
  for ``--route-engines``, optionally (``--release``) with the trailing foot released at the
  landing foot's touchdown (:class:`release_rule`, a monkeypatch of the initial contact modes).
* ``engines``: the stepped engines' multipliers at 3° (central Jacobian at the cycle, dt =
  1e-4) against the rigid ones, at the stiffest contact dt = 1e-4 holds (k = 1e7 for MuJoCo,
  PyBullet, DART; 3e6 for Drake, pymunk).

The compass scenario itself now releases the trailing foot (``contact.touchdown =
"release"``); every part here starts from ``touchdown = "ahead"`` (the trailing foot in
contact) and releases it by :class:`release_rule` where asked, as it was measured.

Commands behind docs/compass-floor.md (one heavy process at a time; wall on 2 shared cores)::

    nice -n 5 .venv/bin/python scripts/compass_floor.py strike impact --k 1e7 3e7 1e8   # 40 s
    nice -n 5 .venv/bin/python scripts/compass_floor.py strike impact --k 1e7 --c-factor 3 --slopes 4.25
    nice -n 5 .venv/bin/python scripts/compass_floor.py swing --k 1e7 3e7               # 10 s
    nice -n 5 .venv/bin/python scripts/compass_floor.py hybrid --k 1e7 3e7              # 2 min
    nice -n 5 .venv/bin/python scripts/compass_floor.py hybrid --k 1e7 --c-factor 3 --maps CR CR- \\
        --slopes 4.25
    nice -n 5 .venv/bin/python scripts/compass_floor.py route --k 1e7 --release both    # 2 min
    nice -n 5 .venv/bin/python scripts/compass_floor.py route --k 1e7 --release on \\
        --route-engines mujoco pybullet dart drake pymunk                                # 11 min
    nice -n 5 .venv/bin/python scripts/compass_floor.py route --k 1e6 --v-eps 0.01 --release on \\
        --route-engines reference mujoco                                                 # 1.5 min
    nice -n 5 .venv/bin/python scripts/compass_floor.py engines --release both          # 3 min
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from bipedbench.core.state import NQ, PHI0, PHI1, X, Z
from bipedbench.engines.reference import ReferenceEngine
from bipedbench.scenarios.driver import run
from bipedbench.studies.validation.compass import scenario_at
from bipedbench.studies.validation.compass_doubling import (
    RigidBranch,
    alpha,
    engine_route,
    slope_scenario,
)
from bipedbench.studies.validation.compass_map import EngineCompassMap
from bipedbench.studies.validation.rigid_compass import RigidCompass, flip_margin

TAU = 0.06  #: s after touchdown at which the compliant impact (with its rebound) is over
FINE_DT = 1e-5  #: s, the sampling of the impact runs
#: the reference solver's (rtol, atol) here: at its defaults (1e-10, 1e-12) the map on z is
#: noisy at ~5e-9 rad/s (measured: the scatter about a quadratic fit over ±1e-6), which a 1e-6
#: difference step turns into ~0.005 in Jacobian entries of up to ~60, enough to turn the two
#: negative real multipliers near 4.25° into a complex pair; at (1e-12, 1e-14) the scatter is
#: ~1e-12 and a step costs no more (``--ref-tol``)
REF_TOL = (1e-12, 1e-14)
FD = 1e-6  #: rad or rad/s, the central-difference half-step on z
RIGID_DOUBLING = 4.388  #: deg, the spec's rigid model (docs/results.md)


# --- scenario and rigid model ----------------------------------------------------------------
def base_scenario(k: float, v_eps: float, c_factor: float = 1.0, mu: float | None = None):
    """The compass scenario at stiffness k (damping ∝ √k), friction v_eps, damping × c_factor
    and friction coefficient mu (None: the scenario's 0.7), the trailing foot in contact in the
    heel strike (``touchdown = "ahead"``)."""
    s = scenario_at(k).with_overrides({"contact.v_eps": v_eps, "contact.touchdown": "ahead"})
    if mu is not None:
        s = s.with_overrides({"contact.mu": mu})
    return s.with_overrides({"contact.c": s.contact.c * c_factor}) if c_factor != 1.0 else s


class Setting:
    """One contact (k, v_eps, c factor, μ): its scenarios per slope and the rigid branch."""

    def __init__(self, k: float, v_eps: float, c_factor: float = 1.0, mu: float | None = None):
        self.k, self.v_eps, self.c_factor, self.mu = k, v_eps, c_factor, mu
        self.base = base_scenario(k, v_eps, c_factor, mu)
        self.branch = RigidBranch(lambda a: RigidCompass.from_spec(self.base.body, a))

    def scen(self, deg: float):
        return slope_scenario(self.base, deg)

    def model(self, deg: float) -> RigidCompass:
        return RigidCompass.from_spec(self.base.body, alpha(deg))

    def label(self) -> str:
        c = f", c×{self.c_factor:g}" if self.c_factor != 1.0 else ""
        mu = f", μ={self.mu:g}" if self.mu is not None else ""
        return f"k={self.k:.0e}, v_eps={self.v_eps:g}{c}{mu}"


def rigid_z(cycle) -> np.ndarray:
    """The rigid cycle's pre-impact z = (φ_rear, φ̇_rear, φ̇_front)."""
    return np.array([cycle.pre[0], cycle.pre[2], cycle.pre[3]])


def pre4(z: np.ndarray, a: float) -> np.ndarray:
    """(φ_rear, φ_front, φ̇_rear, φ̇_front) of z on the strike surface of slope α = a."""
    return np.array([z[0], 2 * a - z[0], z[1], z[2]])


def stance_load(model: RigidCompass, y: np.ndarray, n: np.ndarray, h: float = 1e-4) -> float:
    """N, the normal force on the pinned stance foot of the rigid swing state y (the whole
    walker's centre-of-mass acceleration less gravity, times its mass)."""
    def com(yy):
        q, _ = model.full_velocity(yy)
        hip = q[:2]
        tot = model.m_hip * hip
        for p in (q[2], q[3]):
            u = np.array([math.sin(p), -math.cos(p)])
            for m, d, _ in model.bodies:
                tot = tot + m * (hip + d * u)
        return tot / model.total_mass

    def at(t):
        if t == 0:
            return np.asarray(y, float)
        return solve_ivp(model.rhs, (0, t), y, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]

    acc = (com(at(h)) - 2 * com(y) + com(at(-h))) / (h * h)
    f = model.total_mass * (acc - np.array([0.0, -model.g]))
    return float(f @ n)


def walker_state(scen, stance: int, y: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Full (q, qd) of the rigid swing state y = (φ_stance, φ_swing, φ̇_stance, φ̇_swing) with
    leg ``stance`` the stance leg, its foot at the origin pressed ``delta`` m into the ground
    and at rest (the hip velocity of the pinned foot)."""
    L = scen.body.foot_offset
    n = np.array(scen.ground.normal)
    ps, pw, ws, ww = y
    u = np.array([math.sin(ps), -math.cos(ps)])
    w = np.array([math.cos(ps), math.sin(ps)])
    q, qd = np.zeros(NQ), np.zeros(NQ)
    q[X], q[Z] = -L * u - delta * n
    qd[X], qd[Z] = -L * w * ws
    q[PHI0 + stance], q[PHI0 + 1 - stance] = ps, pw
    qd[PHI0 + stance], qd[PHI0 + 1 - stance] = ws, ww
    return q, qd


#: m, how far above the ground both feet start when the trailing foot's contact is off
LIFT = 1e-7


def section_state(st: Setting, deg: float, z: np.ndarray, trailing: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Reference (q, qd) at the touchdown of z: leg 0 the stance (rear) leg pressed in by its
    rigid normal load / k, leg 1 landing (both feet on the ground line in the rigid geometry:
    the walker is lowered by δ_stance, so the landing foot touches that deep). ``trailing``
    False: the walker ``LIFT`` above the ground instead, so the trailing foot, behind the other,
    is disarmed by the touchdown rule and takes no force in the heel strike."""
    scen, model = st.scen(deg), st.model(deg)
    y = pre4(z, alpha(deg))
    if not trailing:
        return walker_state(scen, 0, y, -LIFT)
    load = stance_load(model, y, np.array(scen.ground.normal))
    return walker_state(scen, 0, y, load / scen.contact.k)


# --- the reference's pieces --------------------------------------------------------------
def ref_run(scen, q, qd, duration: float, dt: float):
    return run("reference", scen.with_overrides({"dt": dt}), "shared", initial=(q, qd),
               duration=duration, stop_on_fall=False, record_dt=dt)


def cases(settings: list[Setting], slopes: list[float]):
    """Every (setting, slope deg, its rigid cycle, its rigid model) of a table."""
    for st in settings:
        for deg in slopes:
            yield st, deg, st.branch.at(deg), st.model(deg)


def impact_run(st: Setting, deg: float, z: np.ndarray, dt: float = 1e-4, tau: float = TAU,
               trailing: bool = True):
    """The reference from the touchdown of z for ``tau`` s (sampled every dt)."""
    q, qd = section_state(st, deg, z, trailing)
    return ref_run(st.scen(deg), q, qd, tau + 0.5 * dt, dt)


def after_impact(rec, tau: float = TAU) -> np.ndarray:
    """Rigid swing state (φ_stance, φ_swing, rates) at ``tau``: the landing leg (1) in stance."""
    i = int(np.argmin(np.abs(rec.t - tau)))
    q, qd = rec.q[i], rec.qd[i]
    return np.array([q[PHI1], q[PHI0], qd[PHI1], qd[PHI0]]), float(rec.t[i])


def rigid_flow(model: RigidCompass, y: np.ndarray, t: float) -> np.ndarray:
    """The rigid swing flow of y over t s (t < 0: backwards)."""
    if t == 0:
        return np.asarray(y, float)
    return solve_ivp(model.rhs, (0, t), y, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]


def rigid_post(model: RigidCompass, y_pre: np.ndarray) -> np.ndarray:
    """The rigid impact of y_pre as a swing state of the new stance leg (the landing leg)."""
    _, qdp = model.impact(y_pre)
    return np.array([y_pre[1], y_pre[0], qdp[3], qdp[2]])


def z_of_swing(y_pre: np.ndarray) -> np.ndarray:
    return np.array([y_pre[0], y_pre[2], y_pre[3]])


def reference_swing(st: Setting, deg: float, y_post: np.ndarray):
    """The reference's flow from the rigid swing state y_post (the new stance leg = leg 1 at
    its rigid normal load / k, the trailing leg 0 leaving) to the next touchdown of leg 0:
    (T s, q, qd) there, or None."""
    scen, model = st.scen(deg), st.model(deg)
    load = stance_load(model, y_post, np.array(scen.ground.normal))
    q, qd = walker_state(scen, 1, y_post, load / scen.contact.k)
    mp = EngineCompassMap("reference", scen)
    rec = mp._run(q, qd, 0.95)
    return mp._touchdown(rec)


def touchdown_z(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """z at a reference touchdown of leg 0 with leg 1 in stance (rear = leg 1)."""
    return np.array([q[PHI1], qd[PHI1], qd[PHI0]])


# --- the four maps on z --------------------------------------------------------------------
def make_map(kind: str, st: Setting, deg: float):
    """The step map z -> z' of ``kind``: RR, CR (compliant impact, rigid swing), CR- (the
    same with the trailing foot's contact off in the impact), RC (rigid impact, reference
    flow), CC (reference impact and flow, projected on z each step) or CC- (the same with the
    trailing foot's contact off in the impact)."""
    model, a = st.model(deg), alpha(deg)

    def rigid_swing(y0):
        out = model.swing(y0)
        if out is None:
            raise RuntimeError("rigid swing: no strike")
        return z_of_swing(out[1])

    def compliant_impact(z, trailing=True):
        rec = impact_run(st, deg, z, trailing=trailing)
        y, _ = after_impact(rec)
        return y

    def ref_flow(y_post):
        td = reference_swing(st, deg, y_post)
        if td is None:
            raise RuntimeError("reference swing: no touchdown")
        return touchdown_z(td[1], td[2])

    def cc(z, trailing=True):
        q, qd = section_state(st, deg, z, trailing)
        mp = EngineCompassMap("reference", st.scen(deg))
        rec = mp._run(q, qd, 0.95)
        td = mp._touchdown(rec)
        if td is None:
            raise RuntimeError("reference: no touchdown")
        return touchdown_z(td[1], td[2])

    maps = {
        "RR": lambda z: rigid_swing(rigid_post(model, pre4(z, a))),
        "CR": lambda z: rigid_swing(compliant_impact(z)),
        "CR-": lambda z: rigid_swing(compliant_impact(z, False)),
        "RC": lambda z: ref_flow(rigid_post(model, pre4(z, a))),
        "CC": cc,
        "CC-": lambda z: cc(z, False),
    }
    return maps[kind]


def jac(P, z: np.ndarray, h: float | None = None) -> np.ndarray:
    h = FD if h is None else h
    cols = []
    for j in range(len(z)):
        e = np.zeros(len(z))
        e[j] = h
        cols.append((P(z + e) - P(z - e)) / (2 * h))
    return np.column_stack(cols)


def fixed_point(P, z0: np.ndarray, J0: np.ndarray | None = None, tol: float = 1e-10,
                iters: int = 12):
    """Chord Newton on P(z) = z from z0 (J0 or a central Jacobian at z0); returns
    (z, residual, central Jacobian at z, evaluations)."""
    evals = 0
    z = np.asarray(z0, float)
    J = J0
    if J is None:
        J, evals = jac(P, z), evals + 6
    best = (math.inf, z)
    for _ in range(iters):
        r = P(z) - z
        evals += 1
        err = float(np.max(np.abs(r)))
        if err < best[0]:
            best = (err, z)
        if err < tol:
            break
        z = z - np.linalg.solve(J - np.eye(3), r)
    err, z = best
    Jc = jac(P, z)
    return z, err, Jc, evals + 6


def ordered(ev: np.ndarray) -> np.ndarray:
    return ev[np.argsort(-np.abs(ev))]


def fmt_mults(ev) -> str:
    out = []
    for v in ordered(np.asarray(ev)):
        out.append(f"{v.real:+.4f}" if abs(v.imag) < 1e-9 else f"{v.real:+.4f}{v.imag:+.4f}i")
    return ", ".join(out)


# --- impact table --------------------------------------------------------------------------
def foot_vt(rec, leg: int, t: np.ndarray, s0: float) -> np.ndarray:
    """m/s, foot ``leg``'s velocity along the ground tangent t at every sample."""
    phi, w = rec.q[:, PHI0 + leg], rec.qd[:, PHI0 + leg]
    v = np.stack([rec.qd[:, X] + s0 * np.cos(phi) * w, rec.qd[:, Z] + s0 * np.sin(phi) * w], 1)
    return v @ t


def strike_table(settings: list[Setting], slopes: list[float], dt: float = 1e-7,
                 window: float = 3e-4) -> None:
    print(f"\n== strike: the heel strike's first {window * 1e3:g} ms in the reference (sampled "
          f"{dt:g} s), from the rigid cycle's pre-impact state ==")
    print("| contact | slope | landing foot v_n / v_t at touchdown (m/s) | landing foot slides "
          "(|F_t| = μF_n) for | trailing foot: load at touchdown | peak force | least v_n | "
          "lift-off | impulse n / t (N s) | rigid landing impulse n / t (N s) |")
    print("|" + "---|" * 10)
    for st, deg, cyc, model in cases(settings, slopes):
        scen = st.scen(deg)
        rec = impact_run(st, deg, rigid_z(cyc), dt, window)
        n, t = np.array(scen.ground.normal), np.array(scen.ground.tangent)
        fn, ftan = rec.grf @ n, rec.grf @ t
        mp = EngineCompassMap("reference", scen)
        vn0, vn1 = mp._foot_vn(rec.q, rec.qd, 0), mp._foot_vn(rec.q, rec.qd, 1)
        vt1 = foot_vt(rec, 1, t, scen.body.foot_offset)
        mu = scen.contact.mu
        slide = np.abs(ftan[:, 1]) >= 0.99 * mu * np.maximum(fn[:, 1], 1e-12)
        t_slide = rec.t[int(np.argmax(~slide))] if slide[0] else 0.0
        off0 = int(np.argmax(fn[:, 0] <= 0))
        tr_n, tr_t = fn[:off0 + 1, 0].sum() * dt, ftan[:off0 + 1, 0].sum() * dt
        qdm, qdp = model.impact(cyc.pre)
        imp = model._full_mass((cyc.pre[0], cyc.pre[1])) @ (qdp - qdm)
        print(f"| {st.label()} | {deg:g}° | {vn1[0]:+.3f} / {vt1[0]:+.3f} | "
              f"{t_slide * 1e6:.1f} µs | {fn[0, 0]:.0f} N | {fn[:, 0].max():.0f} N | "
              f"{vn0[:off0 + 1].min():+.4f} m/s | {rec.t[off0] * 1e6:.1f} µs | "
              f"{tr_n:.4f} / {tr_t:+.4f} | {imp[:2] @ n:.2f} / {imp[:2] @ t:+.2f} |",
              flush=True)
    print("v_n > 0 leaves the ground. The trailing foot's least v_n < 0: the strike pushes it "
          "into the ground while the landing foot slides.")


def impact_table(settings: list[Setting], slopes: list[float]) -> None:
    print("\n== impact: the reference's compliant heel strike from the rigid cycle's pre-impact "
          f"state (sampled {FINE_DT:g} s, {TAU * 1e3:g} ms) ==")
    print("| contact | slope | trailing foot | landing: 1st contact | e | flight | re-touches | "
          "landing impulse n in 1st contact (rigid) | Δφ0, Δφ1 during 1st contact / to "
          "re-touch (mrad) | eff. post rates trailing / landing (rigid) | Δ | "
          "eff. post angles − rigid, trailing / landing (mrad) |")
    print("|" + "---|" * 12)
    for st, deg, cyc, model in cases(settings, slopes):
        scen = st.scen(deg)
        z = rigid_z(cyc)
        for trailing in (True, False):
            rec = impact_run(st, deg, z, FINE_DT, TAU, trailing)
            n = np.array(scen.ground.normal)
            fn = rec.grf @ n
            mp = EngineCompassMap("reference", scen)
            vn1 = mp._foot_vn(rec.q, rec.qd, 1)
            on1 = fn[:, 1] > 0
            first = int(np.argmax(on1))
            sw1 = np.nonzero(np.diff(on1[first:].astype(int)))[0] + 1 + first
            off1 = int(sw1[0]) if len(sw1) else len(rec.t) - 1
            retouch = [int(i) for i in sw1[1::2]]
            e = -vn1[off1] / vn1[first] if len(sw1) else 0.0
            flight = (rec.t[retouch[0]] - rec.t[off1]) if retouch else 0.0
            land_n = fn[:off1 + 1, 1].sum() * FINE_DT
            qdm, qdp = model.impact(cyc.pre)
            imp = model._full_mass((cyc.pre[0], cyc.pre[1])) @ (qdp - qdm)
            rig_n = float(imp[:2] @ n)
            end = retouch[0] if retouch else off1
            dphi1 = (rec.q[off1, PHI0:PHI1 + 1] - rec.q[0, PHI0:PHI1 + 1]) * 1e3
            dphi2 = (rec.q[end, PHI0:PHI1 + 1] - rec.q[0, PHI0:PHI1 + 1]) * 1e3
            y_tau, t_tau = after_impact(rec)
            y_eff = rigid_flow(model, y_tau, -t_tau)  # carried back to the touchdown
            y_rig = rigid_post(model, cyc.pre)
            # the trailing leg is the new swing leg, the landing leg the new stance leg
            tr_eff, ld_eff = y_eff[3], y_eff[2]
            tr_rig, ld_rig = y_rig[3], y_rig[2]
            dang = (y_eff[:2] - y_rig[:2]) * 1e3
            print(f"| {st.label()} | {deg:g}° | {'in contact' if trailing else 'released'} | "
                  f"{(rec.t[off1] - rec.t[first]) * 1e3:.2f} ms | {e:.3f} | "
                  f"{flight * 1e3:.1f} ms | {len(retouch)} | {land_n:.2f} ({rig_n:.2f}) | "
                  f"{dphi1[0]:+.2f},{dphi1[1]:+.2f} / {dphi2[0]:+.2f},{dphi2[1]:+.2f} | "
                  f"{tr_eff:+.4f} / {ld_eff:+.4f} ({tr_rig:+.4f} / {ld_rig:+.4f}) | "
                  f"{tr_eff / tr_rig - 1:+.2%} / {ld_eff / ld_rig - 1:+.2%} | "
                  f"{dang[1]:+.3f} / {dang[0]:+.3f} |", flush=True)
    print("Trailing foot: in contact (pressed in by its rigid load / k, as in the step map) or "
          f"released (both feet {LIFT:g} m above the ground, the trailing foot disarmed). e: the "
          "landing foot's normal velocity leaving its first contact over the one arriving. "
          "Landing impulse: its normal impulse until it first leaves, beside the rigid impact's. "
          f"Eff. post rates: the reference's leg rates at {TAU * 1e3:g} ms carried back to the "
          "touchdown by the rigid swing flow, beside the rigid impact map's.")


# --- swing table -----------------------------------------------------------------------------
def swing_table(settings: list[Setting], slopes: list[float]) -> None:
    print("\n== swing: from the rigid post-impact state, the reference's flow to the next "
          "touchdown against the rigid swing ==")
    print("| contact | slope | step period ref (rigid) | Δ period | θ ref (rigid) | Δθ | "
          "pre-impact rates rear / front ref (rigid) | Δ |")
    print("|" + "---|" * 8)
    for st, deg, cyc, model in cases(settings, slopes):
        y_post = rigid_post(model, cyc.pre)
        T_r, y_r = model.swing(y_post)
        td = reference_swing(st, deg, y_post)
        T_c, q1, qd1 = td
        th_c = 0.5 * (q1[PHI0] - q1[PHI1])
        th_r = 0.5 * (y_r[1] - y_r[0])
        zc, zr = touchdown_z(q1, qd1), z_of_swing(y_r)
        print(f"| {st.label()} | {deg:g}° | {T_c:.6f} ({T_r:.6f}) | {T_c / T_r - 1:+.3%} | "
              f"{th_c:.6f} ({th_r:.6f}) | {th_c / th_r - 1:+.3%} | {zc[1]:+.5f} / "
              f"{zc[2]:+.5f} ({zr[1]:+.5f} / {zr[2]:+.5f}) | {zc[1] / zr[1] - 1:+.3%} / "
              f"{zc[2] / zr[2] - 1:+.3%} |", flush=True)


# --- hybrid maps -----------------------------------------------------------------------------
def hybrid_point(kind: str, st: Setting, deg: float, z0: np.ndarray | None = None):
    P = make_map(kind, st, deg)
    cyc = st.branch.at(deg)
    z_start = rigid_z(cyc) if z0 is None else z0
    J0 = None
    if kind != "RR":  # the rigid map's Jacobian is a good chord for the hybrids
        J0 = jac(make_map("RR", st, deg), rigid_z(cyc))
    z, err, J, evals = fixed_point(P, z_start, J0)
    ev = ordered(np.linalg.eigvals(J))
    return z, err, ev, flip_margin(ev), evals


def hybrid_doubling(kind: str, st: Setting, lo: float, hi: float, tol: float = 2e-3):
    """deg where the flip margin of map ``kind`` crosses 0 (secant/false position from lo, hi)."""
    pts = {}
    for d in (lo, hi):
        pts[d] = hybrid_point(kind, st, d)
    a, b = lo, hi
    for _ in range(8):
        ma, mb = pts[a][3], pts[b][3]
        if ma * mb > 0:
            return math.nan, pts
        # a complex pair at a (margin 1): bisect until both ends have a real flip multiplier
        m = 0.5 * (a + b) if ma == 1.0 else a + (b - a) * ma / (ma - mb)
        if abs(m - a) < 1e-4 or abs(b - m) < 1e-4 or b - a < tol:
            return m, pts
        pts[m] = hybrid_point(kind, st, m)
        if abs(pts[m][3]) < 2e-4:
            return m, pts
        a, b = (m, b) if pts[m][3] > 0 else (a, m)
    return a + (b - a) * pts[a][3] / (pts[a][3] - pts[b][3]), pts


def hybrid_table(settings: list[Setting], kinds: list[str], at: list[float], lo: float,
                 hi: float) -> None:
    print("\n== hybrid step maps on z = (φ_rear, φ̇_rear, φ̇_front) at touchdown: "
          "R = rigid, C = the reference (impact first, swing second) ==")
    print("| contact | map | slope | fixed point residual | multipliers | flip margin | "
          "Δz vs rigid cycle | evals | wall |")
    print("|" + "---|" * 9)
    rows = []
    for st in settings:
        for kind in kinds:
            for deg in at:
                w = time.perf_counter()
                z, err, ev, mg, evals = hybrid_point(kind, st, deg)
                dz = np.max(np.abs(z - rigid_z(st.branch.at(deg))))
                print(f"| {st.label()} | {kind} | {deg:g}° | {err:.1e} | {fmt_mults(ev)} | "
                      f"{mg:+.4f} | {dz:.1e} | {evals} | {time.perf_counter() - w:.0f} s |",
                      flush=True)
            w = time.perf_counter()
            d, pts = hybrid_doubling(kind, st, lo, hi)
            rows.append((st.label(), kind, d, time.perf_counter() - w,
                         sorted((p, v[3]) for p, v in pts.items())))
            print(f"   doubling of {kind} at {st.label()}: {d:.4f}° "
                  f"({d / RIGID_DOUBLING - 1:+.2%} vs the rigid {RIGID_DOUBLING}°), margins "
                  + ", ".join(f"{p:.4f}°: {m:+.4f}" for p, m in rows[-1][4]), flush=True)
    print("\n| contact | map | doubling slope | Δ vs rigid (4.388°) | wall |")
    print("|---|---|---|---|---|")
    for lab, kind, d, wall, _ in rows:
        print(f"| {lab} | {kind} | {d:.4f}° | {d / RIGID_DOUBLING - 1:+.2%} | {wall:.0f} s |")


# --- the release rule: the trailing foot's contact off at the other foot's touchdown ----------
class release_rule:  # noqa: N801 - used as a context manager, like a function
    """Within the block, a run that starts with one foot behind the other starts with that foot
    disarmed by the touchdown rule whatever its force (its contact ignored until it is ahead
    again). Every evaluation of the compass step map starts at a touchdown, so this is the
    trailing foot released at the landing foot's touchdown: the rigid model's assumption that
    the old stance foot leaves the ground and takes no impulse. It patches the reference's
    initial contact modes and the shared law's (:class:`bipedbench.core.contact.ContactLaw`,
    the stepped engines'); a library version would be a touchdown rule of the law."""

    def __enter__(self):
        from bipedbench.core.contact import ARMED, DISARMED, ContactLaw

        self._ref, self._law = ReferenceEngine._initial_modes, ContactLaw.__dict__["initial_state"]
        orig = self._ref

        def modes(eng, t, y, slides):
            out = orig(eng, t, y, slides)
            if eng.contact_on and eng.gated:
                feet = [eng.dynamics.foot(i, t, y, slides) for i in (0, 1)]
                out = [DISARMED if feet[i][2] < feet[1 - i][2] else out[i] for i in (0, 1)]
            return out

        def initial(fn, along, other):
            return ARMED if along >= other else DISARMED

        ReferenceEngine._initial_modes = modes
        ContactLaw.initial_state = staticmethod(initial)
        return self

    def __exit__(self, *exc):
        from bipedbench.core.contact import ContactLaw

        ReferenceEngine._initial_modes = self._ref
        ContactLaw.initial_state = self._law
        return False


# --- the library's own reference route --------------------------------------------------------
def route_table(runs: list[tuple[str, float, float, float, float | None, tuple | None, bool]]
                ) -> None:
    """Each run (engine, k, v_eps, c factor, dt or None, reference tol or None, release)."""
    import contextlib

    import bipedbench.studies.validation.compass_map as cm

    cm.CONVERGED = 1e-7  # the reference's solver floor at k ≥ 3e6 (docs/results.md)
    print("\n== route: compass_doubling.engine_route(engine, central=True) ==")
    print("| engine | contact | dt | reference rtol / atol | trailing foot at touchdown | "
          "doubling slope | Δ vs rigid 4.388° (published 4.391°) | λ at 3° | period two θ | "
          "status | wall |")
    print("|" + "---|" * 11)
    defaults = ReferenceEngine.__init__.__defaults__
    for eng, k, v_eps, cf, dt, tol, release in runs:
        ReferenceEngine.__init__.__defaults__ = defaults if tol is None else (*tol, None)
        st = Setting(k, v_eps, cf)
        base = st.base if dt is None else st.base.with_overrides({"dt": dt})
        with release_rule() if release else contextlib.nullcontext():
            r = engine_route(eng, base, central=True)
        d = r.get("slope_deg", math.nan)
        lam = fmt_mults([complex(*m) for m in r["points"][0]["multipliers"][:3]]) \
            if r["points"] else ""
        p2 = r.get("period_two") or {}
        th = " / ".join(f"{v:.4f}" for v in p2.get("thetas") or [])
        rt = defaults[:2] if tol is None or eng != "reference" else tol
        tl = f"{rt[0]:g} / {rt[1]:g}" if eng == "reference" else "—"
        print(f"| {eng} | {st.label()} | {base.dt:g} | {tl} | "
              f"{'released' if release else 'in contact'} | {d:.4f}° | "
              f"{d / RIGID_DOUBLING - 1:+.2%} ({d / 4.391 - 1:+.2%}) | {lam} | {th} | "
              f"{r['status']} {r.get('reason', '')} | {r['wall_s']:.0f} s |", flush=True)
    ReferenceEngine.__init__.__defaults__ = defaults


# --- the stepped engines' multipliers ----------------------------------------------------------
ENGINE_K = {"mujoco": 1e7, "pybullet": 1e7, "dart": 1e7, "drake": 3e6, "pymunk": 3e6}


def engines_table(engines: list[str], v_eps: float | None, release: bool = False) -> None:
    import contextlib

    from bipedbench.studies.validation.compass import multiplier_gap
    from bipedbench.studies.validation.compass_map import find_engine_cycle, seed_section

    print("\n== engines: multipliers at 3° (central-difference Jacobian at the cycle, dt = 1e-4) "
          f"against the rigid model's; trailing foot {'released' if release else 'in contact'} "
          "at touchdown ==")
    print("| engine | k | v_eps | residual | three largest λ | rigid λ | Δλ | wall |")
    print("|---|---|---|---|---|---|---|---|")
    for eng in engines:
        k = ENGINE_K[eng]
        s = scenario_at(k)
        if v_eps is not None:
            s = s.with_overrides({"contact.v_eps": v_eps})
        rigid = RigidCompass.from_spec(s.body, s.ground.slope).limit_cycle()
        w = time.perf_counter()
        try:
            with release_rule() if release else contextlib.nullcontext():
                c = find_engine_cycle(eng, s, seed_section(rigid, s), central=True)
        except Exception as err:  # noqa: BLE001 - an engine fault is a row
            print(f"| {eng} | {k:.0e} | {s.contact.v_eps:g} | failed: {err} | | | | |")
            continue
        gap = multiplier_gap({"multipliers": c.multipliers}, rigid)
        lam = fmt_mults([complex(*m) for m in c.multipliers[:3]])
        print(f"| {eng} | {k:.0e} | {s.contact.v_eps:g} | {c.residual:.1e} | {lam} | "
              f"{fmt_mults(rigid.multipliers)} | {gap:.3f} | {time.perf_counter() - w:.0f} s |",
              flush=True)


def main() -> None:
    global FD
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 1)[1])
    ap.add_argument("parts", nargs="*", default=["strike", "impact", "swing", "hybrid"],
                    choices=["strike", "impact", "swing", "hybrid", "route", "engines"],
                    help="what to measure (default: strike impact swing hybrid)")
    ap.add_argument("--k", type=float, nargs="+", default=[1e7, 3e7], help="N/m (default 1e7 3e7)")
    ap.add_argument("--v-eps", type=float, default=1e-3, help="m/s (default 1e-3)")
    ap.add_argument("--c-factor", type=float, nargs="+", default=[1.0],
                    help="contact damping × these (default 1)")
    ap.add_argument("--slopes", type=float, nargs="+", default=[3.0, 4.25],
                    help="deg, the impact / swing / hybrid slopes (default 3 4.25)")
    ap.add_argument("--maps", nargs="+", default=["RR", "CR", "CR-", "RC", "CC", "CC-"],
                    choices=["RR", "CR", "CR-", "RC", "CC", "CC-"], help="hybrid maps (default all)")
    ap.add_argument("--bracket", type=float, nargs=2, default=[4.25, 4.40],
                    help="deg, the hybrid doubling's first bracket (default 4.25 4.40)")
    ap.add_argument("--fd", type=float, default=FD, help=f"central-difference half-step on z "
                    f"(default {FD:g})")
    ap.add_argument("--ref-tol", type=float, nargs=2, default=REF_TOL,
                    help="the reference solver's rtol atol in the impact, swing and hybrid parts "
                         "(default 1e-12 1e-14; the library's: 1e-10 1e-12)")
    ap.add_argument("--route-engines", nargs="+", default=["reference"],
                    choices=["reference", *ENGINE_K],
                    help="the route part's engines (default reference; a stepped engine runs "
                         "at min(--k, the stiffest k dt = 1e-4 holds))")
    ap.add_argument("--route-dt", type=float, default=None,
                    help="s, a stepped engine's dt in the route part (default the scenario's)")
    ap.add_argument("--release", choices=["off", "on", "both"], default="off",
                    help="the route and engines parts: the trailing foot released at the landing "
                         "foot's touchdown (release_rule; default off)")
    ap.add_argument("--route-tight", action="store_true",
                    help="the route part: also with the reference at --ref-tol")
    ap.add_argument("--mu", type=float, nargs="+", default=[None],
                    help="friction coefficient(s) (default: the scenario's 0.7)")
    ap.add_argument("--engines", nargs="+", default=list(ENGINE_K), choices=list(ENGINE_K))
    ap.add_argument("--engine-v-eps", type=float, default=None,
                    help="m/s for the engines part (default: the scenario's 0.01)")
    args = ap.parse_args()
    FD = args.fd
    settings = [Setting(k, args.v_eps, cf, mu) for k in args.k for cf in args.c_factor
                for mu in args.mu]
    defaults = ReferenceEngine.__init__.__defaults__
    ReferenceEngine.__init__.__defaults__ = (*args.ref_tol, None)
    if "strike" in args.parts:
        strike_table(settings, args.slopes)
    if "impact" in args.parts:
        impact_table(settings, args.slopes)
    if "swing" in args.parts:
        swing_table(settings, args.slopes)
    if "hybrid" in args.parts:
        hybrid_table(settings, args.maps, args.slopes, *args.bracket)
    ReferenceEngine.__init__.__defaults__ = defaults  # the library's own, for its route
    if "route" in args.parts:
        tols = [None] + ([tuple(args.ref_tol)] if args.route_tight else [])
        runs = []
        for eng in args.route_engines:
            dt = args.route_dt if eng != "reference" else None
            k = args.k[0] if eng == "reference" else min(args.k[0], ENGINE_K[eng])
            for cf in args.c_factor:
                for tol in (tols if eng == "reference" else [None]):
                    for rel in ([False, True] if args.release == "both" else
                                [args.release == "on"]):
                        runs.append((eng, k, args.v_eps, cf, dt, tol, rel))
        route_table(runs)
    if "engines" in args.parts:
        for rel in ([False, True] if args.release == "both" else [args.release == "on"]):
            engines_table(args.engines, args.engine_v_eps, rel)


if __name__ == "__main__":
    main()
