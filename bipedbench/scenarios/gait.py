"""The gait law: the prescribed joint programs and the mid-stance initial state.

Clock t (s) starts at mid-stance of leg 0. Ankle ("kick and sink"):
    a_i(t) = A·cos(ω t + ψ + iπ),  ω = 2π·r / (2·T_step)
so the foot distance from the hip is s_i = s0 + k_i + a_i. Knee (slopes only):
    k_i(t) = (x/2)·sin(π t / T_step + ψ_k + iπ),  x = 2·s0·tan θ·tan α.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bipedbench.core.config import num, positive, within
from bipedbench.core.spec import BipedSpec, ContactParams, Terrain
from bipedbench.core.state import ANKLE0, KNEE0, NQ, PHI0, PHI1, X, Z


@dataclass(frozen=True)
class Gait:
    """A gait: initial condition plus the parameters of the joint programs."""

    v0: float = num(0.5, within(-5.0, 5.0, "m/s"), "m/s, hip horizontal velocity at t=0")
    v_sw: float = num(1.7, within(-10.0, 10.0, "m/s"), "m/s, swing foot horizontal velocity")
    phi_sw: float = num(0.0, within(-1.2, 1.2, "rad"), "rad, swing leg angle at t=0")
    phi0: float = num(0.0, within(-1.2, 1.2, "rad"), "rad, stance leg angle at t=0")
    A: float = num(0.0364, within(0.0, 0.2, "m"), "m, ankle sinusoid amplitude")
    T_step: float = num(1.035, within(0.1, 10.0, "s"), "s, step period of the clock")
    psi: float = num(0.0, within(-2 * math.pi, 2 * math.pi, "rad"), "rad, ankle phase")
    ratio: float = num(3.0, positive(20.0), "ankle frequency / stride frequency")
    theta: float = num(0.32, within(0.0, 1.0, "rad"), "rad, half inter-leg angle (knee program)")
    psi_knee: float = num(0.0, within(-2 * math.pi, 2 * math.pi, "rad"), "rad, knee phase")
    knee: bool = False


class JointProgram:
    """Prescribed knee and ankle slides of both legs as functions of the clock t (s).

    Values are in the order of :data:`bipedbench.core.state.PRESCRIBED`: knee0, knee1, ankle0,
    ankle1 (m), their rates (m/s) and accelerations (m/s²).
    """

    def __init__(self, gait: Gait, spec: BipedSpec, ground: Terrain):
        self.gait = gait
        self.omega = 2 * math.pi * gait.ratio / (2 * gait.T_step)
        self.knee_omega = math.pi / gait.T_step
        self.knee_amp = (
            spec.foot_offset * math.tan(gait.theta) * math.tan(ground.slope) if gait.knee else 0.0
        )

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities, accelerations), each (4,)."""
        g = self.gait
        pos = np.empty(4)
        vel = np.empty(4)
        acc = np.empty(4)
        w, kw, ka = self.omega, self.knee_omega, self.knee_amp
        for i in (0, 1):
            ph = w * t + g.psi + i * math.pi
            c, s = math.cos(ph), math.sin(ph)
            pos[2 + i], vel[2 + i], acc[2 + i] = g.A * c, -g.A * w * s, -g.A * w * w * c
            kph = kw * t + g.psi_knee + i * math.pi
            kc, ks = math.cos(kph), math.sin(kph)
            pos[i], vel[i], acc[i] = ka * ks, ka * kw * kc, -ka * kw * kw * ks
        return pos, vel, acc

    def kernel_params(self) -> np.ndarray:
        """The program as floats for a compiled evaluator (:mod:`bipedbench.engines.reference_kernel`):
        ω rad/s, ψ rad, A m, knee ω rad/s, knee ψ rad, knee amplitude m, T_step s, then the number
        n of step inputs and the first step k0 they start at (none here, see SteppedProgram)."""
        g = self.gait
        return np.array([self.omega, g.psi, g.A, self.knee_omega, g.psi_knee, self.knee_amp,
                         g.T_step, 0.0, 0.0])

    #: the call the compiled evaluator reproduces (a subclass that changes the call is not)
    kernel_evaluates = __call__

    def arrays(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at many times: each (len(t), 4)."""
        g = self.gait
        t = np.asarray(t, dtype=float)[:, None]
        legs = np.array([0.0, math.pi])
        ph = self.omega * t + g.psi + legs
        kph = self.knee_omega * t + g.psi_knee + legs
        pos = np.hstack([self.knee_amp * np.sin(kph), g.A * np.cos(ph)])
        vel = np.hstack(
            [self.knee_amp * self.knee_omega * np.cos(kph), -g.A * self.omega * np.sin(ph)]
        )
        return pos, vel


def initial_state(
    spec: BipedSpec, gait: Gait, ground: Terrain, contact: ContactParams
) -> tuple[np.ndarray, np.ndarray]:
    """The mid-stance state at t = 0, (q, qd) each of length NQ.

    Stance foot (leg 0) at the origin pressed in by δ0 = m_total·g/k along the ground
    normal and at rest; hip horizontal velocity v0; swing foot horizontal velocity v_sw.
    """
    prog = JointProgram(gait, spec, ground)
    jp, jv, _ = prog(0.0)
    q = np.zeros(NQ)
    qd = np.zeros(NQ)
    q[KNEE0:KNEE0 + 2], qd[KNEE0:KNEE0 + 2] = jp[:2], jv[:2]
    q[ANKLE0:ANKLE0 + 2], qd[ANKLE0:ANKLE0 + 2] = jp[2:], jv[2:]
    s = spec.foot_offset + jp[:2] + jp[2:]
    sd = jv[:2] + jv[2:]
    delta0 = spec.total_mass * spec.gravity / contact.k
    nx, nz = ground.normal
    foot = (-delta0 * nx, -delta0 * nz)
    p0, psw = gait.phi0, gait.phi_sw
    q[PHI0], q[PHI1] = p0, psw
    q[X] = foot[0] - s[0] * math.sin(p0)
    q[Z] = foot[1] + s[0] * math.cos(p0)
    v0 = gait.v0
    qd[X] = v0
    qd[PHI0] = -(v0 + sd[0] * math.sin(p0)) / (s[0] * math.cos(p0))
    qd[Z] = sd[0] * math.cos(p0) - s[0] * math.sin(p0) * qd[PHI0]
    qd[PHI1] = (gait.v_sw - v0 - sd[1] * math.sin(psw)) / (s[1] * math.cos(psw))
    return q, qd


