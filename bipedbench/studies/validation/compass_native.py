"""The compass gait on an engine's own (native) contact: what the shared law's rules do otherwise.

Scuffing. The published model ignores the swing foot passing through the ground near
mid-swing (on the 3° cycle 3.7 mm deep, 0.21–0.31 s after the touchdown: MuJoCo, shared law);
the shared law ignores it by its touchdown rule (``contact.touchdown`` ``"ahead"`` or
``"release"``), which no native contact has. Natively the swing foot clears the ground
instead: :class:`ClearanceProgram` retracts it on its ankle slide (the prescribed slide
carries only the 1 g foot) by ``CLEARANCE`` m along the leg between ``CLEAR_FROM`` and
``CLEAR_UNTIL`` s after each touchdown (a C² bump, zero at both ends), so the leg is its full
length at lift-off and at the next touchdown. Measured on MuJoCo's native cycle: 10, 20 or
40 mm move its period by < 1e-5 relative and θ at impact by < 2e-6 rad.

Feet. The native contact's collision sphere has the scenario's ``body.foot_radius``, centred
on the foot point (its penetration is the foot point's δ); a sphere fixed to the leg rolls,
i.e. a rounded foot, so the native map runs with ``NATIVE_FOOT_RADIUS`` (the published point
foot, as near as the engines' collision takes it; the spec's 5 cm sphere moves MuJoCo's θ at
impact by +4.6 %).

Events. Touchdown and lift-off are read from the recorded ground force (row n of a recording:
the force over [t_n, t_n + dt], N) and the foot geometry, not from the shared law's terms:
the touchdown is in the step before the first sample whose normal force on the swing foot is
positive once it was free, at its penetration δ = 0 (linear between the two samples); the
lift-off where the trailing foot's normal force returns to zero (linear in that force).
"""

from __future__ import annotations

import numpy as np

#: m, the swing foot's retraction along its leg at mid-swing (the scuff is 3.7 mm deep; so
#: retracted, MuJoCo's swing foot stays ≥ 3.4 mm above the ground until 0.7 s)
CLEARANCE = 0.02
#: s after the touchdown: the retraction's window (the trailing foot is 14 mm up by 0.05 s;
#: the scuff lies within 0.21–0.31 s, the next touchdown at ~0.74 s)
CLEAR_FROM, CLEAR_UNTIL = 0.05, 0.55
NATIVE_FOOT_RADIUS = 1e-3  #: m, the collision sphere of the native map's point feet
#: m, the scale of the stance foot's penetration in the native map's finite differences (a
#: compliant contact's at k = 1e6: ~0.5 BW/k; a rigid one holds the foot at δ ≈ 0)
NATIVE_DELTA_SCALE = 1e-4
CONTACTS = ("shared", "native")  #: the step map's contact modes


class ClearanceProgram:
    """Prescribed slides (knee0, knee1, ankle0, ankle1: m, m/s, m/s²) of the native compass
    map: knees and the stance leg's ankle at 0, the swing leg's (leg 0) ankle
    −depth·b((t − t0)/(t1 − t0)) with b(τ) = 64 τ³ (1 − τ)³ on [0, 1] (peak 1 at τ = ½,
    zero with its first two derivatives at both ends), 0 outside; t s from the touchdown."""

    def __init__(self, depth: float = CLEARANCE, t0: float = CLEAR_FROM,
                 t1: float = CLEAR_UNTIL):
        if not 0 <= t0 < t1:
            raise ValueError(f"clearance window {t0}..{t1} s: need 0 <= t0 < t1")
        self.depth, self.t0, self.t1 = depth, t0, t1

    def _ankle(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = self.t1 - self.t0
        tau = np.clip((np.asarray(t, float) - self.t0) / w, 0.0, 1.0)
        a, b = tau, 1.0 - tau
        pos = -self.depth * 64 * a**3 * b**3
        vel = -self.depth * 192 * a**2 * b**2 * (b - a) / w
        acc = -self.depth * 384 * a * b * (b * b - 3 * a * b + a * a) / (w * w)
        return pos, vel, acc

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities, accelerations), each (4,)."""
        pos, vel, acc = (np.zeros(4) for _ in range(3))
        pos[2], vel[2], acc[2] = (float(v[0]) for v in self._ankle(np.array([t])))
        return pos, vel, acc

    def arrays(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at many times: each (len(t), 4)."""
        t = np.asarray(t, float)
        pos, vel = np.zeros((len(t), 4)), np.zeros((len(t), 4))
        pos[:, 2], vel[:, 2], _ = self._ankle(t)
        return pos, vel


def native_scenario(scenario):
    """The scenario the native map runs: its feet points (``NATIVE_FOOT_RADIUS``)."""
    return scenario.with_overrides({"body.foot_radius": NATIVE_FOOT_RADIUS})


__all__ = ["CLEARANCE", "CLEAR_FROM", "CLEAR_UNTIL", "CONTACTS", "NATIVE_DELTA_SCALE",
           "NATIVE_FOOT_RADIUS",
           "ClearanceProgram", "native_scenario"]
