"""MuJoCo adapter (MuJoCo 4, ``discrete`` integrator, one MjModel/MjData per adapter).

The model is :func:`bipedbench.export.mjcf.to_mjcf` (see its docstring for the bodies):
planar root = world slides x and z, hip hinges about −y (positive = foot ahead), knee and
ankle slides along the leg axis, outward positive.

* Integrator: ``discrete`` (MuJoCo ≥ 3.13/4.0): semi-implicit Euler whose velocity update is
  solved in the effective metric M̂ = M + h·D + h²·K, with actuator position gains in K. The
  slides' ``pid`` servos (position setpoint only, kv = 0) have h²·kp = 1e5 kg, so each step
  lands a slide on its setpoint to within (load)/kp ≈ 1e-11 m while it carries its real load
  (the servo force kp·(u − q⁺) is the slide's constraint force). The slide's velocity at the
  end of a step is therefore the step's mean rate (target − q)/h, not ``target_vel`` (an
  O(a·h/2) ≈ 1.5e-4 m/s difference; the semi-implicit position update cannot hit both).
  Overwriting the slides' qpos/qvel instead would leave them carrying no load.
* Joints: no damping, stiffness, armature, friction loss or limits; the hips are passive.
* Point masses (torso, feet) carry an own inertia of 1e-11 kg m² (MuJoCo refuses a moving
  body without inertia); the torso never rotates and the feet add 1e-11 relative to a leg.
* Shared contact: contact is disabled (flag) and no geom collides (contype = conaffinity =
  0); the foot force goes into ``xfrc_applied`` of each foot body, whose COM is the foot
  point (so it exerts no torque), before ``mj_step``; it persists for exactly that step.
* Native contact: explicit floor–foot ``<pair>``s, sphere of ``foot_radius`` against the
  tilted plane shifted by −radius; see :data:`MujocoEngine.native_mapping` and
  :func:`bipedbench.export.mjcf.native_contact_params`. GRF from two ``contact`` sensors
  (``reduce="netforce"``, world frame): the floor's force on each foot, averaged over the step
  (under ``discrete`` the constraint force is the step's impulse / h).
* ``fixed_hip``: the model has no root slides; the hip body is welded to the world and
  ``set_state`` moves it (``body_pos``) to the given (x, z). Its velocity must be zero.
* Determinism: ``set_state`` starts from ``mj_resetData`` (which clears the solver warmstart),
  so identical calls give bit-identical runs.
"""

from __future__ import annotations

import math
from typing import ClassVar

import mujoco
import numpy as np

from bipedbench.engines.base import Capability, NativeMapping, SimSetup
from bipedbench.export.mjcf import (
    CONTACT_IMPEDANCE,
    NativeContact,
    foot_inv_weight,
    native_contact_params,
    servo_gain,
    to_mjcf,
)
from bipedbench.state import NQ, X, Z

#: MuJoCo joint names in the order of bipedbench.state.Q_NAMES
JOINTS = ("x", "z", "phi0", "phi1", "knee0", "knee1", "ankle0", "ankle1")
SLIDES = ("knee0", "knee1", "ankle0", "ankle1")


class MujocoEngine:
    """The biped in MuJoCo; see the module docstring for every mapping."""

    name: ClassVar[str] = "mujoco"
    capabilities: ClassVar[frozenset[str]] = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NATIVE_COMPLIANT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.DETERMINISTIC,
    })
    native_mapping: ClassVar[tuple[NativeMapping, ...]] = (
        NativeMapping(
            "k", True,
            "pair solref[0] = −k·Â, solimp d0 = d_width = 1e-4 (MuJoCo's minimum impedance). "
            "Direct-format solref is stiffness per unit effective mass, but with d → 0 the "
            "row force tends to (stiffness·δ − damping·v_n)/Â where Â is MuJoCo's approximate "
            "diagonal of the row, a model constant frozen at qpos0 (body_invweight0 of the foot, "
            "0.0293 1/kg for the default spec; diagexact off), so it realises k in N/m "
            "(relative error ~d·A/Â ≤ 1e-3, plus d·a0/Â ≈ 0.05 N). Evaluated implicitly at the "
            "end of the step (discrete integrator); refsafe off so the row is as authored.",
        ),
        NativeMapping(
            "c", True,
            "pair solref[1] = −c·Â (same conversion as k): N s/m on the normal velocity, "
            "implicit; the cone keeps the normal force ≥ 0 (no pulling), as in the shared law",
        ),
        NativeMapping(
            "mu", True,
            "pair friction = (mu, mu), condim 3, elliptic cone (impratio 1): Coulomb limit "
            "|F_t| ≤ mu·F_n",
        ),
        NativeMapping(
            "v_eps", False,
            "no tanh: friction rows are a viscous damper capped by the cone, "
            "F_t = −c_t·v_t with |F_t| ≤ mu·F_n; solreffriction = (0, −c_t·Â) with "
            "c_t = mu·BW/v_eps, the tanh law's slope at v_t = 0 for F_n = body weight "
            "(exact slope only at that load; saturation at |v_t| = mu·F_n/c_t, linear not tanh)",
        ),
        NativeMapping(
            "restitution", True,
            "no separate coefficient: the impact follows from the same spring–damper and the "
            "unilateral cone, as in the shared law (refsafe off: no row is replaced)",
        ),
    )

    def __init__(self, setup: SimSetup) -> None:
        if setup.mode not in ("shared", "native", "off"):
            raise ValueError(f"mode = {setup.mode!r}: must be 'shared', 'native' or 'off'")
        self.setup = setup
        spec = setup.spec
        self._shared = setup.mode == "shared"
        self._native_mode = setup.mode == "native"
        self._fixed = setup.fixed_hip
        self.native: NativeContact | None = None
        if self._native_mode:
            self.native = native_contact_params(
                setup.contact, spec.body_weight, foot_inv_weight(spec, setup.dt)
            )
        self.xml = to_mjcf(
            spec, setup.ground, setup.mode, setup.dt, setup.fixed_hip,
            contact=setup.contact, native=self.native,
        )
        m = mujoco.MjModel.from_xml_string(self.xml)
        d = mujoco.MjData(m)
        self.model, self.data = m, d
        self._s0 = spec.foot_offset
        self._kp = servo_gain(setup.dt)

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        first = 2 if self._fixed else 0
        self._first = first
        self._qadr = np.array([m.jnt_qposadr[jid(n)] for n in JOINTS[first:]], dtype=np.intp)
        self._vadr = np.array([m.jnt_dofadr[jid(n)] for n in JOINTS[first:]], dtype=np.intp)
        self._slide_qadr = np.array([m.jnt_qposadr[jid(n)] for n in SLIDES], dtype=np.intp)
        for i, n in enumerate(SLIDES):
            act = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
            if act != i or m.actuator_trnid[act, 0] != jid(n):
                raise RuntimeError(f"MuJoCo actuator order broken at {n}")
        self._hip_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hip")
        f0 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "foot0")
        f1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "foot1")
        # (2, 2) view on xfrc_applied[foot, (fx, fz)]: one copy per step, no fancy indexing
        self._xfrc = d.xfrc_applied[f0:f1 + 1:f1 - f0, 0:3:2]
        if not np.shares_memory(self._xfrc, d.xfrc_applied) or self._xfrc.shape != (2, 2):
            raise RuntimeError("MuJoCo xfrc_applied view is not a (2, 2) view")
        if self._native_mode:
            self._sensor = d.sensordata.reshape(2, 3)[:, 0:3:2]  # world (x, z) of each foot
            if not np.shares_memory(self._sensor, d.sensordata):
                raise RuntimeError("MuJoCo sensordata view is not a view")
        self._ctrl = d.ctrl
        self._grf = np.zeros((2, 2))
        self._hip = np.zeros(2)
        self.set_state(np.zeros(NQ), np.zeros(NQ))

    @classmethod
    def engine_version(cls) -> str:
        return f"mujoco {mujoco.__version__}"

    # --- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if self._fixed:
            if qd[X] != 0.0 or qd[Z] != 0.0:
                raise ValueError("fixed_hip: the pinned hip cannot have a velocity")
            m.body_pos[self._hip_body] = (q[X], 0.0, q[Z])
            self._hip[:] = q[X], q[Z]
        first = self._first
        d.qpos[self._qadr] = q[first:]
        d.qvel[self._vadr] = qd[first:]
        d.ctrl[:] = d.qpos[self._slide_qadr]
        self._grf[:] = 0.0
        mujoco.mj_forward(m, d)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        if self._fixed:
            q = np.empty(NQ)
            qd = np.zeros(NQ)
            q[:2] = self._hip
            q[2:] = d.qpos[self._qadr]
            qd[2:] = d.qvel[self._vadr]
            return q, qd
        return d.qpos[self._qadr], d.qvel[self._vadr]

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        qa, va = self._qadr, self._vadr
        qpos, qvel = d.qpos, d.qvel
        if self._fixed:
            x, z, xd, zd = self._hip[0], self._hip[1], 0.0, 0.0
            o = -2
        else:
            x, z, xd, zd = qpos[qa[0]], qpos[qa[1]], qvel[va[0]], qvel[va[1]]
            o = 0
        pos = np.empty((2, 2))
        vel = np.empty((2, 2))
        s0 = self._s0
        for i in (0, 1):
            phi = qpos[qa[o + 2 + i]]
            phid = qvel[va[o + 2 + i]]
            s = s0 + qpos[qa[o + 4 + i]] + qpos[qa[o + 6 + i]]
            sd = qvel[va[o + 4 + i]] + qvel[va[o + 6 + i]]
            sp, cp = math.sin(phi), math.cos(phi)
            pos[i, 0] = x + s * sp
            pos[i, 1] = z - s * cp
            vel[i, 0] = xd + sd * sp + s * cp * phid
            vel[i, 1] = zd - sd * cp + s * sp * phid
        return pos, vel

    # --- stepping ----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        self._ctrl[:] = target_pos
        if self._shared:
            self._xfrc[:] = foot_forces
            self._grf[:] = foot_forces
        mujoco.mj_step(self.model, self.data)

    def foot_grf(self) -> np.ndarray:
        if self._native_mode:
            return self._sensor.copy()
        return self._grf.copy()

    def joint_forces(self) -> np.ndarray:
        d = self.data
        return self._kp * (self._ctrl - d.qpos[self._slide_qadr])

    def close(self) -> None:
        self.model = None  # type: ignore[assignment]
        self.data = None  # type: ignore[assignment]
        self._xfrc = self._ctrl = self._sensor = None  # type: ignore[assignment]


__all__ = ["CONTACT_IMPEDANCE", "MujocoEngine"]
