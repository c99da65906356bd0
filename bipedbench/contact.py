"""The shared contact law (DESIGN §2), the one function every engine and the reference use.

A point foot at world position p (m) with velocity v (m/s) against the ground line through
the origin with unit normal n and tangent t:

    δ   = −p·n                     penetration (m)
    v_n = v·n,  v_t = v·t
    F_n = max(0, k·δ − c·v_n)      if δ > 0, else 0   (Kelvin–Voigt, never pulls)
    F_t = −μ·F_n·tanh(v_t / v_eps)                    (regularized Coulomb)
    F   = F_n·n + F_t·t            force of the ground on the foot, world frame (N)

The regularized friction lets a loaded stance foot creep at roughly v_eps·atanh(F_t/μF_n),
about 2 mm/s in a walk; reports say so.
"""

from __future__ import annotations

import math

import numpy as np

from bipedbench.spec import ContactParams, Ground

#: states of a foot under the ``ahead`` touchdown rule
DISARMED, ARMED, IN_CONTACT = 0, 1, 2


class ContactLaw:
    """The shared law bound to one ground line.

    :meth:`force` is the stateless law for one foot. :meth:`feet` evaluates both feet and
    applies the touchdown rule: with ``touchdown = "ahead"`` a foot out of contact is
    *disarmed* while it is behind the other foot along the ground (its contact is ignored),
    *armed* once it passes ahead, and in contact from its next touchdown until its normal
    force returns to zero. This state is the only memory the law has.
    """

    def __init__(self, params: ContactParams, ground: Ground):
        self.params = params
        self.ground = ground
        self._n = ground.normal
        self.gated = params.touchdown == "ahead"
        self._state: list[int] | None = None

    def force(self, px: float, pz: float, vx: float, vz: float) -> tuple[float, float, float]:
        """Ground force on a foot: (F_x, F_z, F_n) in N, world frame."""
        nx, nz = self._n
        delta = -(px * nx + pz * nz)
        if delta <= 0.0:
            return 0.0, 0.0, 0.0
        p = self.params
        fn = p.k * delta - p.c * (vx * nx + vz * nz)
        if fn <= 0.0:
            return 0.0, 0.0, 0.0
        # tangent t = (n_z, -n_x) for n = (-sin α, cos α)
        vt = vx * nz - vz * nx
        ft = -p.mu * fn * math.tanh(vt / p.v_eps)
        return fn * nx + ft * nz, fn * nz - ft * nx, fn

    def feet(self, pos, vel, out) -> None:
        """Both feet's forces into ``out`` (2, 2), N world frame, from (2, 2) positions and velocities."""
        f0 = self.force(pos[0, 0], pos[0, 1], vel[0, 0], vel[0, 1])
        f1 = self.force(pos[1, 0], pos[1, 1], vel[1, 0], vel[1, 1])
        if self.gated:
            nx, nz = self._n
            along0 = pos[0, 0] * nz - pos[0, 1] * nx
            along1 = pos[1, 0] * nz - pos[1, 1] * nx
            if self._state is None:
                self._state = [self.initial_state(f[2], a, b)
                               for f, a, b in ((f0, along0, along1), (f1, along1, along0))]
            s0 = self._step_state(0, f0[2], along0 >= along1)
            s1 = self._step_state(1, f1[2], along1 >= along0)
            if s0 != IN_CONTACT:
                f0 = (0.0, 0.0, 0.0)
            if s1 != IN_CONTACT:
                f1 = (0.0, 0.0, 0.0)
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = f0[0], f0[1], f1[0], f1[1]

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

    def drive(self, adapter, targets_pos, targets_vel) -> None:
        """Step ``adapter`` through its plain contract under this law (both feet per step).

        The engines' bare loops fall back to this for the stateful ``ahead`` touchdown rule.
        """
        forces = np.zeros((2, 2))
        for n in range(len(targets_pos)):
            pos, vel = adapter.foot_state()
            self.feet(pos, vel, forces)
            adapter.step(targets_pos[n], targets_vel[n], forces)

    def penetration(self, px: float, pz: float) -> float:
        """m, δ = −p·n (positive inside the ground)."""
        nx, nz = self._n
        return -(px * nx + pz * nz)

    def static_penetration(self, load: float) -> float:
        """m, δ0 at which the law carries ``load`` N along the normal at rest."""
        return load / self.params.k


def normal_tangential(fx: float, fz: float, ground: Ground) -> tuple[float, float]:
    """A world-frame force split into ground-normal and ground-tangential parts (N)."""
    nx, nz = ground.normal
    tx, tz = ground.tangent
    return fx * nx + fz * nz, fx * tx + fz * tz
