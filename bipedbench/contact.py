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
from dataclasses import dataclass

from bipedbench.spec import ContactParams, Ground


@dataclass(frozen=True)
class ContactLaw:
    """The shared law bound to one ground line; call :meth:`force` per foot."""

    params: ContactParams
    ground: Ground

    def __post_init__(self) -> None:
        nx, nz = self.ground.normal
        object.__setattr__(self, "_n", (nx, nz))

    def force(self, px: float, pz: float, vx: float, vz: float) -> tuple[float, float, float]:
        """Ground force on a foot: (F_x, F_z, F_n) in N, world frame."""
        nx, nz = self._n  # type: ignore[attr-defined]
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

    def penetration(self, px: float, pz: float) -> float:
        """m, δ = −p·n (positive inside the ground)."""
        nx, nz = self._n  # type: ignore[attr-defined]
        return -(px * nx + pz * nz)

    def static_penetration(self, load: float) -> float:
        """m, δ0 at which the law carries ``load`` N along the normal at rest."""
        return load / self.params.k


def normal_tangential(fx: float, fz: float, ground: Ground) -> tuple[float, float]:
    """A world-frame force split into ground-normal and ground-tangential parts (N)."""
    nx, nz = ground.normal
    tx, tz = ground.tangent
    return fx * nx + fz * nz, fx * tx + fz * tz
