"""MJX against the MuJoCo adapter and the reference: the conformance suite's foundation gait
(level, shared contact, dt = 1e-4) over its first second.

``python -m bipedbench_mjx.agreement`` prints the max |Δ| of the hip (x, z) in m and of the leg
angles in rad for MJX vs the reference, MuJoCo vs the reference and MJX vs MuJoCo, and, to
separate the integrator from float ordering, against :class:`MujocoEuler` (MuJoCo's C code on
MJX's Euler model), with the times at which the pairs first differ by more than 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from bipedbench.app.conformance import AGREEMENT_DURATION, _deviation, _level_scenario, _walk, reference_walk
from bipedbench.core.state import PHI0, PHI1, X, Z
from bipedbench.engines.mujoco import MujocoEngine

from bipedbench_mjx.adapter import MjxEngine
from bipedbench_mjx.model import to_euler


class MujocoEuler(MujocoEngine):
    """The MuJoCo adapter with its model changed as MJX's is (:func:`to_euler`): the same
    equations as MJX, computed by MuJoCo's C code."""

    def __init__(self, setup) -> None:
        super().__init__(setup)
        to_euler(self.model, setup)


@dataclass(frozen=True)
class Agreement:
    """Max |Δ| over the run, (hip x, z in m, leg angles in rad), and the first time (s) two
    solutions differ by more than 1e-12 (inf: never), per pair."""

    mjx_ref: tuple[float, float]
    mujoco_ref: tuple[float, float]
    mjx_mujoco: tuple[float, float]
    mjx_mujoco_euler: tuple[float, float]
    mujoco_euler_mujoco: tuple[float, float]
    split_mujoco_s: float  #: MJX vs MuJoCo
    split_euler_s: float  #: MJX vs MuJoCo C on the Euler model


def _split(a, b) -> float:
    cols = [X, Z, PHI0, PHI1]
    late = np.flatnonzero(np.max(np.abs(a.q[:, cols] - b.q[:, cols]), axis=1) > 1e-12)
    return float(a.t[late[0]]) if len(late) else float("inf")


def measure(duration: float = AGREEMENT_DURATION, dt: float = 1e-4) -> Agreement:
    """The agreement over ``duration`` s of the suite's level gait at engine step ``dt``."""
    scen = _level_scenario()
    mjx, muj, eul = (_walk(cls, scen, "shared", dt, duration)
                     for cls in (MjxEngine, MujocoEngine, MujocoEuler))
    ref = reference_walk(dt, duration)
    return Agreement(_deviation(mjx, ref), _deviation(muj, ref), _deviation(mjx, muj),
                     _deviation(mjx, eul), _deviation(eul, muj), _split(mjx, muj), _split(mjx, eul))


def main() -> None:
    a = measure()
    for label, (hip, ang) in (("mjx vs reference", a.mjx_ref), ("mujoco vs reference", a.mujoco_ref),
                              ("mjx vs mujoco", a.mjx_mujoco),
                              ("mjx vs mujoco-euler", a.mjx_mujoco_euler),
                              ("mujoco-euler vs mujoco", a.mujoco_euler_mujoco)):
        print(f"{label:<23} hip {hip:.3e} m   angles {ang:.3e} rad")
    print(f"mjx agrees with mujoco to 1e-12 until t = {a.split_mujoco_s:.4f} s, "
          f"with mujoco-euler until t = {a.split_euler_s:.4f} s")


if __name__ == "__main__":
    main()
