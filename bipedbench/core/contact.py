"""The shared contact law, the one function every engine and the reference use.

A point foot at world position p (m) with velocity v (m/s) against the ground: the piece of
the terrain (:mod:`bipedbench.core.terrain`) under the foot, through point o with unit normal n and
tangent t:

    δ   = −(p − o)·n               penetration (m)
    v_n = v·n,  v_t = v·t
    F_n = max(0, k·δ − c·v_n)          if δ > 0, else 0   (law = kelvin-voigt, never pulls)
    F_n = max(0, k·δ·(1 + d·δ̇)), δ̇ = −v_n, if δ > 0, else 0   (law = hunt-crossley)
    F_t = −μ·F_n·tanh(v_t / v_eps)                        (regularized Coulomb)
    F   = F_n·n + F_t·t            force of the ground on the foot, world frame (N)

Both normal laws are F_n = δ·(k − k_d·v_n) − c·v_n with (c, k_d) = (c, 0) or (0, k·d)
(:func:`normal_terms`). Hunt–Crossley is zero at δ = 0, so touchdown has no force jump; a
free point mass rebounds with restitution e(d·v_in) from x1 − ln(1 + x1) = x0 − ln(1 + x0),
x0 = d·v_in, x1 = −e·x0, independent of k and the mass: e ≈ 1/(d·v_in) for d·v_in ≫ 1.

A fixed-step engine applies F_t over a step dt. ``friction = "implicit"`` evaluates the law at
the slip velocity at the end of the step,

    F_t = −μ·F_n·tanh((v_t + Δv_free + dt·F_t/m_eff) / v_eps)

m_eff the foot's effective tangential mass of the free walker (:func:`tangential_masses`,
refreshed by :meth:`ContactLaw.update_state`) and Δv_free the slip change of the previous step
less its friction's part, dt·F_t,prev/m_eff (the other forces' part, reused one step later; 0
on a foot's first call). The same law as dt → 0, stable for any dt where the explicit
evaluation chatters (μ·F_n·dt/(m_eff·v_eps) > 2), and exact in steady creep: without
Δv_free a constant tangential load L would shift the creep by L·dt/m_eff, as large as the
creep itself at body weight and dt = 1e-4. ``"explicit"`` (or no dt) evaluates tanh at v_t.

The regularized friction lets a loaded stance foot creep at roughly v_eps·atanh(F_t/μF_n),
about 2 mm/s in a walk; reports say so.
"""

from __future__ import annotations

import math

import numpy as np

from bipedbench.core.spec import BipedSpec, ContactParams, Terrain
from bipedbench.core.state import ANKLE0, KNEE0, PHI0

#: Newton iterations of the implicit friction's slip equation at most (it converges in ~3–6)
SLIP_MAX_ITER = 30
#: convergence of the slip equation, in units of v_eps
SLIP_TOL = 1e-12


def normal_terms(params: ContactParams) -> tuple[float, float, float]:
    """(k N/m, c N s/m, k_d N s/m²) of the normal law F_n = δ·(k − k_d·v_n) − c·v_n."""
    if params.law == "hunt-crossley":
        return params.k, 0.0, params.k * params.d
    return params.k, params.c, 0.0


def hunt_crossley_restitution(dv: float) -> float:
    """Restitution of a free point mass under Hunt–Crossley at d·v_in = ``dv`` (v_in m/s, d
    s/m): e = −x1/x0 with x1 − ln(1 + x1) = x0 − ln(1 + x0), x0 = dv, x1 ∈ (−1, 0); ≈ 1/dv
    for dv ≫ 1, independent of k and the mass. Solved for y = ln(1 + x1) ∈ (−x0 − 1, 0), where
    e^y − 1 − y falls monotonically to 0, so that x1 near −1 keeps its precision."""
    if dv <= 0.0:
        return 1.0
    rhs = dv - math.log1p(dv)
    lo, hi = -rhs - 1.0, 0.0  # e^y − 1 − y > rhs at lo, 0 at hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.expm1(mid) - mid > rhs else (lo, mid)
    return -math.expm1(0.5 * (lo + hi)) / dv


def tangential_masses(q, spec: BipedSpec, ground: Terrain) -> tuple[float, float]:
    """kg, each foot's effective mass along the ground's nominal tangent, 1/m_i = J_i M⁻¹ J_iᵀ.

    M is the free walker's mass matrix in (x, z, φ0, φ1) with the knee and ankle slides
    prescribed (the reference's S1, S2 terms), J_i the foot's tangential velocity row, q the
    generalized positions (:mod:`bipedbench.core.state` order). A lower bound of the foot's mass when
    the hip or the other foot is held as well.
    """
    (_, mt, dt0, it), (_, ms, ds0, is_), (_, mf, s0, _) = spec.segments()
    tx, tz = ground.tangent
    m_tot = spec.total_mass
    a11 = a22 = m_tot
    a12 = 0.0
    legs = []
    for i in (0, 1):
        knee, ankle, phi = float(q[KNEE0 + i]), float(q[ANKLE0 + i]), float(q[PHI0 + i])
        ds, df = ds0 + knee, s0 + knee + ankle
        s1 = mt * dt0 + ms * ds + mf * df
        s2 = mt * dt0 * dt0 + it + ms * ds * ds + is_ + mf * df * df
        wx, wz = math.cos(phi), math.sin(phi)
        r = s1 * s1 / s2
        a11 -= r * wx * wx
        a22 -= r * wz * wz
        a12 -= r * wx * wz
        legs.append((s1, s2, wx, wz, df * (tx * wx + tz * wz)))
    det = a11 * a22 - a12 * a12
    out = []
    for s1, s2, wx, wz, b in legs:
        # M y = Jᵀ by the Schur complement on the hip block: y = (h, φ_i)
        rx, rz = tx - s1 * b / s2 * wx, tz - s1 * b / s2 * wz
        hx, hz = (a22 * rx - a12 * rz) / det, (a11 * rz - a12 * rx) / det
        phi_i = (b - s1 * (wx * hx + wz * hz)) / s2
        out.append(1.0 / (tx * hx + tz * hz + b * phi_i))
    return out[0], out[1]


def implicit_slip(w: float, a: float) -> float:
    """Dimensionless end-of-step slip x solving x + a·tanh(x) = w (x, w in units of v_eps, a ≥ 0).

    Newton from x0 = w/(1 + a), which lies between 0 and the root; the left side is concave on
    that side of 0, so the iterates rise monotonically to the root without overshoot.
    """
    x = abs(w) / (1.0 + a)
    tanh, target = math.tanh, abs(w)
    for _ in range(SLIP_MAX_ITER):
        th = tanh(x)
        step = (x + a * th - target) / (1.0 + a * (1.0 - th * th))
        x -= step
        if -step < SLIP_TOL:
            break
    return math.copysign(x, w)


#: states of a foot under the ``ahead`` and ``release`` touchdown rules
DISARMED, ARMED, IN_CONTACT = 0, 1, 2


def released(modes: list[int], along0: float, along1: float,
             before: list[int] | None = None) -> list[int]:
    """The feet's states under the ``release`` rule: a foot in contact behind the other (``along``:
    m along the ground) is disarmed when the other has just touched down (it was not in contact
    in ``before``), or, with no ``before`` (a start), whenever both are in contact."""
    out = list(modes)
    if out[0] == out[1] == IN_CONTACT:
        for lead, ahead in ((0, along0 >= along1), (1, along1 >= along0)):
            if ahead and (before is None or before[lead] != IN_CONTACT):
                out[1 - lead] = DISARMED
                break
    return out


class ContactLaw:
    """The shared law bound to one terrain.

    :meth:`force` is the law for one foot. :meth:`feet` evaluates both feet and
    applies the touchdown rule: with ``touchdown = "ahead"`` a foot out of contact is
    *disarmed* while it is behind the other foot along the ground's nominal tangent (its
    contact is ignored), *armed* once it passes ahead, and in contact from its next touchdown
    until its normal force returns to zero. ``touchdown = "release"`` adds: a foot's touchdown
    disarms the other foot, in contact behind it (as does a start with both feet in contact).
    That state and, for implicit friction, each foot's slip and friction impulse of its
    previous call (Δv_free) are the law's only memory: one law per run.
    """

    def __init__(self, params: ContactParams, ground: Terrain, dt: float | None = None,
                 body: BipedSpec | None = None):
        """``dt`` (s) is the step of a fixed-step engine applying the law: with
        ``friction = "implicit"`` it and ``body`` (for the feet's effective masses) make
        :meth:`force` implicit in the slip; None keeps the explicit evaluation."""
        self.params = params
        self.ground = ground
        self._n = ground.normal
        self._piece = ground.frame_lookup()  #: px m -> the piece under it, (x0, z0, nx, nz)
        self.gated = params.touchdown in ("ahead", "release")
        self.release = params.touchdown == "release"
        self._state: list[int] | None = None
        self._k, self._c, self._kd = normal_terms(params)
        self._mu, self._v_eps = params.mu, params.v_eps
        self.implicit = dt is not None and params.friction == "implicit"
        self._dt, self._body = dt, body
        #: per foot: dt·μ/(m_eff·v_eps) (1/N), so a = F_n·_gain[i] in the slip equation
        self._gain = [0.0, 0.0]
        #: per foot: (v_t m/s, dt·F_t/m_eff m/s) of its previous implicit call, None before it
        self._prev: list[tuple[float, float] | None] = [None, None]
        if self.implicit:
            if body is None:
                raise ValueError("implicit friction needs the body (effective masses)")
            self.force = self._force_implicit  # type: ignore[method-assign]
            self.update_state(np.zeros(8))

    def update_state(self, q) -> None:
        """Refresh the feet's effective tangential masses from generalized positions ``q``
        (:mod:`bipedbench.core.state` order); a no-op for the explicit law. Fixed-step drivers call
        it once per recorded sample."""
        if not self.implicit:
            return
        m0, m1 = tangential_masses(q, self._body, self.ground)  # type: ignore[arg-type]
        scale = self._dt * self._mu / self._v_eps  # type: ignore[operator]
        self._gain[0], self._gain[1] = scale / m0, scale / m1

    def force(self, px: float, pz: float, vx: float, vz: float,
              foot: int = 0) -> tuple[float, float, float]:
        """Ground force on ``foot`` (0 or 1) at (px, pz) m moving at (vx, vz) m/s:
        (F_x, F_z, F_n) in N, world frame. The explicit evaluation; an implicit law binds
        :meth:`_force_implicit` in its place at construction."""
        x0, z0, nx, nz = self._piece(px)
        delta = -((px - x0) * nx + (pz - z0) * nz)
        if delta <= 0.0:
            return 0.0, 0.0, 0.0
        vn = vx * nx + vz * nz
        fn = delta * (self._k - self._kd * vn) - self._c * vn
        if fn <= 0.0:
            return 0.0, 0.0, 0.0
        # tangent t = (n_z, -n_x) for n = (-sin α, cos α)
        vt = vx * nz - vz * nx
        ft = -self._mu * fn * math.tanh(vt / self._v_eps)
        return fn * nx + ft * nz, fn * nz - ft * nx, fn

    def _force_implicit(self, px: float, pz: float, vx: float, vz: float,
                        foot: int = 0) -> tuple[float, float, float]:
        """:meth:`force` with tanh at the end-of-step slip (see the module docstring)."""
        x0, z0, nx, nz = self._piece(px)
        vt = vx * nz - vz * nx
        delta = -((px - x0) * nx + (pz - z0) * nz)
        vn = vx * nx + vz * nz
        fn = delta * (self._k - self._kd * vn) - self._c * vn if delta > 0.0 else 0.0
        if fn <= 0.0:
            self._prev[foot] = (vt, 0.0)
            return 0.0, 0.0, 0.0
        prev = self._prev[foot]
        # the end-of-step slip before this step's friction: v_t + Δv_free
        ahead = vt + (vt - prev[0] - prev[1] if prev is not None else 0.0)
        gain = self._gain[foot]
        ft = -self._mu * fn * math.tanh(implicit_slip(ahead / self._v_eps, fn * gain))
        self._prev[foot] = (vt, ft * gain * self._v_eps / self._mu)
        return fn * nx + ft * nz, fn * nz - ft * nx, fn

    def feet(self, pos, vel, out) -> None:
        """Both feet's forces into ``out`` (2, 2), N world frame, from (2, 2) positions and velocities."""
        f0 = self.force(pos[0, 0], pos[0, 1], vel[0, 0], vel[0, 1], 0)
        f1 = self.force(pos[1, 0], pos[1, 1], vel[1, 0], vel[1, 1], 1)
        if self.gated:
            nx, nz = self._n
            along0 = pos[0, 0] * nz - pos[0, 1] * nx
            along1 = pos[1, 0] * nz - pos[1, 1] * nx
            if self._state is None:
                self._state = [self.initial_state(f[2], a, b)
                               for f, a, b in ((f0, along0, along1), (f1, along1, along0))]
                if self.release:
                    self._state = released(self._state, along0, along1)
            was = list(self._state) if self.release else None
            s0 = self._step_state(0, f0[2], along0 >= along1)
            s1 = self._step_state(1, f1[2], along1 >= along0)
            if was is not None:
                s0, s1 = self._state = released(self._state, along0, along1, was)
            if s0 != IN_CONTACT:
                f0 = self._gated_off(0)
            if s1 != IN_CONTACT:
                f1 = self._gated_off(1)
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = f0[0], f0[1], f1[0], f1[1]

    def _gated_off(self, i: int) -> tuple[float, float, float]:
        """No force on foot i (touchdown rule); its implicit-friction memory applied none."""
        prev = self._prev[i]
        if prev is not None:
            self._prev[i] = (prev[0], 0.0)
        return 0.0, 0.0, 0.0

    @staticmethod
    def initial_state(fn: float, along: float, other: float) -> int:
        if fn > 0:
            return IN_CONTACT
        return ARMED if along >= other else DISARMED

    def _step_state(self, i: int, fn: float, ahead: bool) -> int:
        state = self._state[i]  # type: ignore[index]
        if state == IN_CONTACT and fn <= 0:
            state = ARMED if ahead else DISARMED
        elif state == DISARMED and ahead:
            state = ARMED
        if state == ARMED and fn > 0:
            state = IN_CONTACT
        self._state[i] = state  # type: ignore[index]
        return state

    def drive(self, adapter, targets_pos, targets_vel, every: int = 1) -> None:
        """Step ``adapter`` through its plain contract under this law (both feet per step),
        refreshing the effective masses every ``every`` steps (the driver's samples).

        The engines' bare loops fall back to this for the stateful ``ahead`` touchdown rule.
        """
        forces = np.zeros((2, 2))
        for n in range(len(targets_pos)):
            if n % every == 0:
                self.update_state(adapter.get_state()[0])
            pos, vel = adapter.foot_state()
            self.feet(pos, vel, forces)
            adapter.step(targets_pos[n], targets_vel[n], forces)

    def penetration(self, px: float, pz: float) -> float:
        """m, δ = −(p − o)·n (positive inside the ground)."""
        x0, z0, nx, nz = self._piece(px)
        return -((px - x0) * nx + (pz - z0) * nz)


#: s, the default sampling of a recorded run: the driver refreshes the law's touchdown state and
#: checks for a fall at each sample
RECORD_DT = 1e-3


def sample_every(dt: float) -> int:
    """Engine steps of ``dt`` s per recorded sample of the driver's default recording
    (:data:`RECORD_DT`): how often a bare loop refreshes the law as the driver does."""
    return max(1, int(round(RECORD_DT / dt)))
