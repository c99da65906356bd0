"""What a run records: the sampled trajectory and forces, what the samples miss, provenance.

Units SI, world frame (x forward, z up); the state order of :mod:`bipedbench.core.state`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bipedbench.scenarios.scenario import Scenario


@dataclass
class GrfDetail:
    """What the samples of a run miss: per-sample force extremes and located contact events.

    ``n_max``/``n_min`` (n, 2): the largest and smallest ground-normal force on each foot over
    the engine steps of sample window n (N); ``z_max``/``z_min`` the same for the world
    vertical force. ``events`` (k, 3): (t s, foot, +1 touchdown / −1 lift-off) of the normal
    force crossing ``threshold`` N, in time order.
    """

    n_max: np.ndarray
    n_min: np.ndarray
    z_max: np.ndarray
    z_min: np.ndarray
    events: np.ndarray
    threshold: float

    @classmethod
    def empty(cls, n: int, threshold: float) -> GrfDetail:
        return cls(np.full((n, 2), np.nan), np.full((n, 2), np.nan), np.full((n, 2), np.nan),
                   np.full((n, 2), np.nan), np.empty((0, 3)), threshold)

    def truncated(self, n: int) -> GrfDetail:
        return GrfDetail(self.n_max[:n], self.n_min[:n], self.z_max[:n], self.z_min[:n],
                         self.events, self.threshold)


@dataclass
class Recording:
    """A recorded run: arrays of n samples at t = n·dt (dt = the sampling), plus provenance.

    Row n holds the state at t_n and the ground and joint forces acting at t_n.
    """

    engine: str
    engine_version: str
    scenario: Scenario
    contact: str
    dt: float  #: s, the sampling interval of the arrays
    t: np.ndarray  #: (n,) s
    q: np.ndarray  #: (n, NQ) generalized positions, see bipedbench.core.state
    qd: np.ndarray  #: (n, NQ) generalized velocities
    grf: np.ndarray  #: (n, 2, 2) ground force on each foot, world (x, z), N
    joint_force: np.ndarray  #: (n, 4) prescribed slide forces, N (NaN if not reported)
    status: str  #: walking, fell, diverged, failed
    reason: str | None = None
    wall_s: float = 0.0
    engine_dt: float | None = None  #: s, the engine's time step (dt when None)
    settings: dict = field(default_factory=dict)
    detail: GrfDetail | None = None  #: force extremes and contact events (None: not recorded)

    @property
    def sim_s(self) -> float:
        return float(self.t[-1] + self.dt) if len(self.t) else 0.0


@dataclass
class Simulation:
    """The raw output of :func:`simulate` (see :class:`Recording` for the fields)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    grf: np.ndarray
    joint_force: np.ndarray
    status: str
    reason: str | None
    wall_s: float
    detail: GrfDetail
