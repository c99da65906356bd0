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


def feet_flat(
    x: float, z: float, p0: float, p1: float, s_0: float, s_1: float,
    xd: float, zd: float, w0: float, w1: float, sd_0: float, sd_1: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """Both feet from plain floats (the adapters' hot path): hip (x, z), leg angles, foot
    distances s_i = s0 + knee_i + ankle_i and their rates -> (p0x, p0z, p1x, p1z, v0x, v0z,
    v1x, v1z), m and m/s, world frame."""
    sa, ca, sb, cb = math.sin(p0), math.cos(p0), math.sin(p1), math.cos(p1)
    return (
        x + s_0 * sa, z - s_0 * ca, x + s_1 * sb, z - s_1 * cb,
        xd + sd_0 * sa + s_0 * ca * w0, zd - sd_0 * ca + s_0 * sa * w0,
        xd + sd_1 * sb + s_1 * cb * w1, zd - sd_1 * cb + s_1 * sb * w1,
    )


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
