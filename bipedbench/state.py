"""The full planar state every adapter sets and reports, and the leg kinematics on it.

Generalized coordinates, in this order (``Q_NAMES``):

    x, z        hip position, world frame (m)
    phi0, phi1  leg angles from the downward vertical, + when the foot is ahead (rad)
    knee0/1     knee slide: shank and foot offset along the leg axis (m, + = longer)
    ankle0/1    ankle slide: foot offset from its neutral s0 along the leg axis (m)

The velocity vector has the same order. The foot of leg i is at
``hip + (s0 + knee_i + ankle_i)·(sin φ_i, −cos φ_i)``.
"""

from __future__ import annotations

import math

import numpy as np

Q_NAMES = ("x", "z", "phi0", "phi1", "knee0", "knee1", "ankle0", "ankle1")
NQ = len(Q_NAMES)
X, Z, PHI0, PHI1, KNEE0, KNEE1, ANKLE0, ANKLE1 = range(NQ)
#: indices of the prescribed (position-controlled) joints, the order of joint targets
PRESCRIBED = (KNEE0, KNEE1, ANKLE0, ANKLE1)


def foot_distance(q: np.ndarray, leg: int, s0: float) -> float:
    """m, distance of the foot of ``leg`` from the hip."""
    return s0 + q[KNEE0 + leg] + q[ANKLE0 + leg]


def foot_kinematics(
    q: np.ndarray, qd: np.ndarray, s0: float
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and velocities of both feet, each (2, 2): [leg, (x, z)]."""
    pos = np.empty((2, 2))
    vel = np.empty((2, 2))
    for i in (0, 1):
        phi = q[PHI0 + i]
        s = s0 + q[KNEE0 + i] + q[ANKLE0 + i]
        sd = qd[KNEE0 + i] + qd[ANKLE0 + i]
        sphi, cphi = math.sin(phi), math.cos(phi)
        pos[i] = (q[X] + s * sphi, q[Z] - s * cphi)
        vel[i] = (
            qd[X] + sd * sphi + s * cphi * qd[PHI0 + i],
            qd[Z] - sd * cphi + s * sphi * qd[PHI0 + i],
        )
    return pos, vel
