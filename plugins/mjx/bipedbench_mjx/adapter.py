"""MuJoCo MJX adapter: the MuJoCo adapter's model (:mod:`bipedbench_mjx.model`), stepped by MJX
(JAX, float64) one jitted call per engine step.

Frames and joints are the MuJoCo adapter's (:mod:`bipedbench.engines.mujoco`): planar root =
world slides x and z, hip hinges about −y (positive = foot ahead), knee and ankle slides along
the leg axis, outward positive.

* Integrator: semi-implicit Euler (MJX has no ``discrete``); the prescribed slides are the
  MuJoCo model's joint equality rows with a reference acceleration that lands them on their
  target at the end of the step (to ~1e-12 m); their row force is ``joint_forces()``. As in
  MuJoCo, a slide ends a step moving at its mean rate (target − q)/h, not ``target_vel``.
* Shared contact: contact off; ``foot_forces`` go into ``xfrc_applied`` of the foot bodies for
  the one jitted step. The harness evaluates the shared law from ``foot_state()`` (the state
  at the step's start). The batched rollout (:mod:`bipedbench_mjx.batch`) evaluates the same
  law in JAX (:mod:`bipedbench_mjx.law`) inside its scan instead.
* Native contact: MJX's own soft contact on the MuJoCo adapter's floor–foot pairs (sphere of
  ``foot_radius``, plane shifted by −radius), see :data:`MjxEngine.native_mapping`; GRF from
  the two ``contact`` sensors (net floor force on each foot, world frame).
* ``fixed_hip``: the hip body is welded to the world at the (x, z) given to ``set_state``
  (its ``body_pos``, an input of the jitted step); its velocity must be zero.
* The state lives on the host as one float64 vector (qpos, qvel, solver warm start);
  ``set_state`` clears the warm start, so identical calls give bit-identical runs.
* Compiling a step takes ~10 s; the compiled step is cached per model (module scope).
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import metadata
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from bipedbench.core.spec import ContactParams, Ground
from bipedbench.core.state import NQ, PRESCRIBED, X, Z, feet_flat
from bipedbench.engines.base import AdapterBase, NativeMapping, SimSetup
from bipedbench.engines.mujoco import MujocoEngine
from bipedbench.scenarios.driver import RECORD_DT, Recording
from bipedbench.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from bipedbench_mjx.model import MjxModel
    from bipedbench_mjx.step import Step


def model_key(setup: SimSetup) -> SimSetup:
    """The part of ``setup`` the MJX model depends on: without contact the ground and the law
    do not enter it, so those setups share one compiled step."""
    if setup.mode == "native":
        return setup
    return dataclasses.replace(setup, ground=Ground(), contact=ContactParams())


@functools.lru_cache(maxsize=16)
def compiled(key: SimSetup) -> tuple[MjxModel, Step]:
    """The model of ``key`` and its jitted step (compiled on first call; JAX imported here)."""
    from bipedbench_mjx.jaxsetup import jax
    from bipedbench_mjx.model import build
    from bipedbench_mjx.step import make_step

    model = build(key)
    return model, jax.jit(make_step(model, key.mode == "native", key.fixed_hip))


#: the MuJoCo adapter's native mapping, by parameter (the entries that hold for MJX unchanged)
_MUJOCO = {m.parameter: m for m in MujocoEngine.native_mapping}


class MjxEngine(AdapterBase):
    """The biped in MuJoCo MJX; see the module docstring for every mapping."""

    name: ClassVar[str] = "mjx"
    step_cost: ClassVar[float] = 10.0  #: a step-map evaluation: 2.7 s against MuJoCo's 0.27 s
    #: the MuJoCo adapter's: the same model, with the same features
    capabilities: ClassVar[frozenset[str]] = MujocoEngine.capabilities
    native_mapping: ClassVar[tuple[NativeMapping, ...]] = (
        NativeMapping(
            "k", True,
            "pair solref[0] = −k·Â, solimp d0 = d_width = 1e-4, Â = body_invweight0 of the foot "
            "(the MuJoCo adapter's mapping): under MJX's Euler integrator the row's reference is "
            "taken at the start of the step, so the normal force is the explicit k·δ/(1 − d) in "
            "N/m (the shared law's form), plus an added mass d/Â = 2.8e-4 kg",
        ),
        NativeMapping(
            "c", True,
            "pair solref[1] = −c·Â: −c·v_n/(1 − d) N s/m on the start-of-step normal velocity; "
            "the unilateral cone keeps the normal force ≥ 0 (never pulls)",
        ),
        NativeMapping(
            "mu", True,
            "pair friction = (mu, mu, 0, 0, 0), condim 3, elliptic cone: |F_t| ≤ mu·F_n, at the "
            "sphere's contact point foot_radius below the foot point (lever arm s + r, slip "
            "velocity v_foot,t + r·dφ/dt). Not expressible: while sliding, MJX's soft cone "
            "projects the friction demand onto the cone in the regulariser's metric, which "
            "raises the normal force above k·δ − c·v_n",
        ),
        NativeMapping(
            "v_eps", False,
            "no tanh: inside the cone the friction rows are viscous, F_t = −c_t·v_t (end of "
            "step), c_t = impratio·d/(h·Â·(1 − d)) with solreffriction damping d/h (reference "
            "'stop within the step'); impratio makes c_t = mu·BW/v_eps, the tanh law's slope at "
            "v_t = 0 for F_n = body weight; saturation is linear-then-capped, not tanh",
        ),
        _MUJOCO["restitution"],  # the same rows, refsafe off
        _MUJOCO["law"],
    )

    def __init__(self, setup: SimSetup) -> None:
        from bipedbench_mjx.step import NOUT, NU

        if setup.mode not in ("shared", "native", "off"):
            raise ValueError(f"mode = {setup.mode!r}: must be 'shared', 'native' or 'off'")
        self.setup = setup
        self._model, self._step = compiled(model_key(setup))
        self._nq = self._model.mj.nq
        self._first = 2 if setup.fixed_hip else 0
        self._s0 = setup.spec.foot_offset
        self._shared = setup.mode == "shared"
        self._u = np.zeros(NU)
        self._y = np.zeros(3 * self._nq)
        self._out = np.zeros(NOUT)
        self.set_state(np.zeros(NQ), np.zeros(NQ))

    @classmethod
    def engine_version(cls) -> str:
        # no jax.default_backend() here: it starts JAX's threads, and the harness forks workers
        return f"mujoco-mjx {metadata.version('mujoco-mjx')} (jax {metadata.version('jax')}, float64)"

    @classmethod
    def run_batch(cls, scenario: Scenario, contact: str, duration: float,
                  initials: list[tuple[np.ndarray, np.ndarray]]) -> list[Recording]:
        """Many starts of ``scenario`` as one vmap-ed rollout
        (:class:`bipedbench.scenarios.driver.BatchRollout`, :func:`bipedbench_mjx.batch.run_batch`)."""
        from bipedbench_mjx.batch import run_batch

        return run_batch(scenario, contact, duration, initials)

    @classmethod
    def run_batch_scenarios(
        cls, scenarios: list[Scenario], contact: str, durations: list[float],
        initials: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
        record_dt: float = RECORD_DT, stop_on_fall: bool = True,
    ) -> list[Recording]:
        """Many scenarios as one vmap-ed rollout (:class:`bipedbench.runner.batching.BatchScenarios`,
        :func:`bipedbench_mjx.batch.run_batch_scenarios`)."""
        from bipedbench_mjx.batch import run_batch_scenarios

        return run_batch_scenarios(scenarios, contact, durations, initials, record_dt,
                                   stop_on_fall)

    # --- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        first, nq, adr = self._first, self._nq, self._model.qadr
        if first and (qd[X] != 0.0 or qd[Z] != 0.0):
            raise ValueError("fixed_hip: the pinned hip cannot have a velocity")
        y = np.zeros(3 * nq)
        y[adr] = q[first:]
        y[nq + adr] = qd[first:]
        self._y = y
        self._u[:] = 0.0
        self._u[:4] = q[list(PRESCRIBED)]
        self._u[8:10] = q[X], q[Z]
        self._out = np.zeros_like(self._out)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        y, nq, adr = self._y, self._nq, self._model.qadr
        if not self._first:
            return y[adr], y[nq + adr]
        q, qd = np.zeros(NQ), np.zeros(NQ)
        q[:2] = self._u[8:10]
        q[2:], qd[2:] = y[adr], y[nq + adr]
        return q, qd

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        q, qd = self.get_state()
        s, sd = self._s0 + q[4:6] + q[6:8], qd[4:6] + qd[6:8]  # foot distances and rates
        return feet_flat(*q[:4].tolist(), *s.tolist(), *qd[:4].tolist(), *sd.tolist())

    # --- stepping ----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        u = self._u
        u[:4] = target_pos
        if self._shared:
            u[4:8] = np.ravel(foot_forces)
        y, out = self._step(self._y, u)
        self._y, self._out = np.asarray(y), np.asarray(out)

    def foot_grf(self) -> np.ndarray:
        return self._out[4:8].reshape(2, 2).copy()

    def joint_forces(self) -> np.ndarray:
        return self._out[:4].copy()

    def close(self) -> None:
        self._y = self._out = None  # type: ignore[assignment]


__all__ = ["MjxEngine", "compiled", "model_key"]
