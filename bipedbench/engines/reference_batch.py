"""A fast batch evaluator of candidate gaits: the reference's equations, vectorized.

:class:`BatchWalker` is a vectorized numpy fixed-step RK4 of *the same equations* as the
reference solver (:mod:`bipedbench.engines.reference`, shared contact law with its clamp)
over many candidate gaits at once. Per candidate the time step is ``T_step / n_per_step``,
so every clock phase 0 falls exactly on a step. It agrees with the reference to ~1e-5 in
the state over one step (checked in ``tests/test_tuning.py``). It is the step map's
``"batch"`` pseudo-engine (:mod:`bipedbench.analysis.stepmap`), which seeds shooting, and the
basic-motion integrator (:mod:`bipedbench.studies.tuning.basic_motion`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from bipedbench.core.contact import normal_terms
from bipedbench.core.errors import Unsupported
from bipedbench.core.spec import BipedSpec, ContactParams, Terrain
from bipedbench.engines.reference_dynamics import accelerations, leg_loads, leg_terms, segment_terms

if TYPE_CHECKING:
    from bipedbench.scenarios.gait import Gait


class BatchWalker:
    """The reference's equations of motion for N gaits at once (arrays of shape (N,)).

    State y is (8, N): x, z, φ0, φ1, ẋ, ż, φ̇0, φ̇1. The slides follow each gait's
    :class:`~bipedbench.scenarios.gait.JointProgram` analytically.
    """

    def __init__(self, spec: BipedSpec, ground: Terrain, contact: ContactParams,
                 gaits: Sequence[Gait]):
        if not ground.straight:
            raise Unsupported(f"the batched walker of tuning needs a straight ground, not "
                              f"{ground.describe()} (a periodic gait repeats on a line)")
        self.spec, self.ground, self.contact = spec, ground, contact
        self.body = segment_terms(spec)
        self.s0 = self.body[7]  #: m, the foot's distance from the hip with the slides at zero
        self.M, self.g = spec.total_mass, spec.gravity
        self.k, self.c, self.kd = normal_terms(contact)  # either normal law
        self.mu, self.v_eps = contact.mu, contact.v_eps
        self.nx, self.nz = ground.normal
        self.A = np.array([gt.A for gt in gaits], float)
        self.T = np.array([gt.T_step for gt in gaits], float)
        self.omega = 2 * np.pi * np.array([gt.ratio for gt in gaits]) / (2 * self.T)
        self.psi = np.array([gt.psi for gt in gaits], float)
        self.kw = np.pi / self.T
        self.ka = np.array([
            spec.foot_offset * math.tan(gt.theta) * math.tan(ground.slope) if gt.knee else 0.0
            for gt in gaits
        ])
        self.psik = np.array([gt.psi_knee for gt in gaits], float)
        #: per-foot contact switch (1 = the shared law, 0 = no contact for that foot)
        self.mask = np.ones((2, 1))

    # --- programs and dynamics ---------------------------------------------------------
    def slides(self, t: np.ndarray):
        """Knee and ankle (pos, vel, acc), each (2 legs, N)."""
        legs = np.array([[0.0], [np.pi]])
        ph = self.omega * t + self.psi + legs
        c, s = np.cos(ph), np.sin(ph)
        a, ad, add = self.A * c, -self.A * self.omega * s, -self.A * self.omega**2 * c
        kph = self.kw * t + self.psik + legs
        kc, ks = np.cos(kph), np.sin(kph)
        k, kd, kdd = self.ka * ks, self.ka * self.kw * kc, -self.ka * self.kw**2 * ks
        return (k, kd, kdd), (a, ad, add)

    def rhs(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dy/dt (8, N) and the normal contact force per foot (2, N): the reference's equations
        (:func:`~bipedbench.engines.reference_dynamics.accelerations`) with the shared law clamped
        (F_n ≥ 0 and only while δ > 0), per foot."""
        (k, kd, kdd), (a, ad, add) = self.slides(t)
        x, z, ph, phd = y[0], y[1], y[2:4], y[6:8]
        xd, zd = y[4], y[5]
        ds, df, dfd, dfdd, S1, S2, P1, P2, Q = leg_terms(self.body, k, kd, kdd, a, ad, add)
        s, c = np.sin(ph), np.cos(ph)
        nx, nz = self.nx, self.nz
        px, pz = x + df * s, z - df * c
        vx = xd + dfd * s + df * c * phd
        vz = zd - dfd * c + df * s * phd
        delta = -(px * nx + pz * nz)
        vn = vx * nx + vz * nz
        fn = delta * (self.k - self.kd * vn) - self.c * vn
        fn = np.where((delta > 0) & (fn > 0), fn, 0.0) * self.mask
        vt = vx * nz - vz * nx
        ft = -self.mu * fn * np.tanh(vt / self.v_eps)
        fx, fz = fn * nx + ft * nz, fn * nz - ft * nx
        b, cu, cw = leg_loads(S1, P1, P2, Q, df, phd, s, c, fx, fz, self.g)
        # per leg, u = (s, −c), w = (c, s)
        legs = [(S1[i], S2[i], b[i], c[i], s[i], s[i], -c[i], fx[i], fz[i], cu[i], cw[i])
                for i in (0, 1)]
        xdd, zdd, phdd = accelerations(self.M, self.g, legs)
        out = np.empty_like(y)
        out[0:4] = y[4:8]
        out[4], out[5], out[6], out[7] = xdd, zdd, phdd[0], phdd[1]
        return out, fn

    def rk4(self, t: np.ndarray, y: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of size h (N,); returns the new state and fn at the step's start."""
        k1, fn = self.rhs(t, y)
        k2, _ = self.rhs(t + h / 2, y + h / 2 * k1)
        k3, _ = self.rhs(t + h / 2, y + h / 2 * k2)
        k4, _ = self.rhs(t + h, y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), fn

    def flow(self, y0: np.ndarray, n_per_step: int = 4000, periods: float = 1.0) -> np.ndarray:
        """The state after ``periods`` clock step periods from t = 0 (8, N)."""
        h = self.T / n_per_step
        y = y0.copy()
        n = int(round(periods * n_per_step))
        for j in range(n):
            y, _ = self.rk4(j * h, y, h)
        return y


__all__ = ["BatchWalker"]
