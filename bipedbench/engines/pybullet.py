"""PyBullet adapter (Featherstone multibody, DIRECT client, one client per adapter).

The biped is the URDF of :func:`bipedbench.export.urdf.to_urdf`, loaded with its inertias
(``URDF_USE_INERTIA_FROM_FILE``) on a fixed base; the sagittal plane is held by the joints
(root = prismatic x, prismatic z; per leg a revolute hip about −y and prismatic knee and
ankle along the leg axis), so joint values are the state coordinates one to one.

* Prescribed slides: ``POSITION_CONTROL`` with positionGain = velocityGain = 1, target
  velocity 0 and a large force cap. PyBullet's joint motor is a velocity-level constraint
  row asking for ``v⁺ = kp·(q* − q)/dt + v + kd·(v* − v)``; with kp = kd = 1 and v* = 0 that
  is ``v⁺ = (q* − q)/dt``, so the semi-implicit position update lands on ``q*`` (a non-zero
  v* would overshoot by v*·dt). The slide's velocity at the end of the step is therefore
  the step's mean rate (q* − q)/dt, not ``target_vel`` (an O(a·dt/2) difference).
* Passive joints (root slides, hips): the default velocity motors would lock them; they get
  ``VELOCITY_CONTROL`` with force 0. ``fixed_hip`` puts the two root slides under the same
  position motor as the prescribed slides instead, held where ``set_state`` put them.
* Damping: PyBullet's default linear/angular damping (0.04) is set to 0, joint damping 0.
* Shared contact: every collision is disabled (collision filter group/mask 0, no ground
  body at all); the foot force goes in with ``applyExternalForce(..., WORLD_FRAME)`` at the
  foot point (the foot link's COM, so no spurious torque) before each ``stepSimulation``
  (PyBullet clears external forces after every step).
* Native contact: a sphere of ``foot_radius`` at each foot against a static plane tilted by
  the slope and shifted by −foot_radius along its normal, so the contact distance equals
  the shared law's −δ. ``contactStiffness = k``, ``contactDamping = c`` on the feet (Bullet
  turns them into per-contact ERP = h·k/(h·k + c), CFM = 1/(h·k + c): an implicit
  spring–damper in N/m and N·s/m); the plane gets a practically infinite stiffness and zero
  damping, since Bullet combines stiffness in series and adds damping. Friction is Coulomb
  (LCP box) with the product of both objects' coefficients: foot μ, plane 1. Restitution 0,
  contactSlop 0, split impulse off. GRF from ``getContactPoints``.
* Joint forces: ``getJointState(...)[3]``, the motor's impulse / dt along the joint axis
  (+ = pushing the child outward, i.e. the contract's sign).
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pybullet as pb

from bipedbench.engines.base import Capability, NativeMapping, SimSetup
from bipedbench.export.urdf import FOOT_LINKS, JOINT_NAMES, to_urdf
from bipedbench.state import NQ

#: force cap of the position motors (N): large enough never to bind
MOTOR_FORCE = 1.0e8
#: velocity-solver iterations (the motor rows of one leg are coupled through the mass
#: matrix; PGS needs this many to land the slides on target to ~1e-9 m)
SOLVER_ITERATIONS = 100
#: practically rigid stiffness given to the ground plane (combined in series with the foot's)
_RIGID = 1.0e30
RESIDUAL = 0.0
EXTRA = {}


class PybulletEngine:
    """The biped in PyBullet; see the module docstring for every mapping."""

    name = "pybullet"
    capabilities = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NATIVE_COMPLIANT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.DETERMINISTIC,
    })
    native_mapping = (
        NativeMapping("k", True, "foot contactStiffness = k (plane 1e30, combined in series "
                      "→ k); Bullet's implicit ERP/CFM spring, N/m"),
        NativeMapping("c", True, "foot contactDamping = c (plane 0, combined by sum → c); "
                      "N·s/m, implicit"),
        NativeMapping("mu", True, "foot lateralFriction = mu, plane 1 (combined by product "
                      "→ mu); Coulomb box in the LCP, two lateral directions"),
        NativeMapping("v_eps", False, "rigid Coulomb friction (LCP): no tanh regularization, "
                      "the stance foot sticks instead of creeping"),
        NativeMapping("restitution", True, "restitution = 0 on foot and plane (product → 0)"),
    )

    @classmethod
    def engine_version(cls) -> str:
        return f"pybullet 3.2.7 (API {pb.getAPIVersion()})" if _is_327() else (
            f"pybullet (API {pb.getAPIVersion()})"
        )

    def __init__(self, setup: SimSetup) -> None:
        self.setup = setup
        spec = setup.spec
        self.dt = float(setup.dt)
        self.mode = setup.mode
        self.s0 = spec.foot_offset
        self._cid = -1
        self._cid = cid = pb.connect(pb.DIRECT)
        if cid < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0.0, 0.0, -spec.gravity, physicsClientId=cid)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt, numSubSteps=0, numSolverIterations=SOLVER_ITERATIONS,
            solverResidualThreshold=RESIDUAL, contactSlop=0.0, useSplitImpulse=0,
            erp=0.0, contactERP=0.0, frictionERP=0.0, restitutionVelocityThreshold=0.0,
            enableConeFriction=0, deterministicOverlappingPairs=1, warmStartingFactor=0.0, **EXTRA,
            physicsClientId=cid,
        )
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="bipedbench_")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(to_urdf(spec))
            self.body = body = pb.loadURDF(
                path, useFixedBase=True,
                flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_MAINTAIN_LINK_ORDER,
                physicsClientId=cid,
            )
        finally:
            os.unlink(path)
        by_name = {
            pb.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
            for j in range(pb.getNumJoints(body, physicsClientId=cid))
        }
        self.joints = [by_name[n] for n in JOINT_NAMES]  # state order
        self.feet = [by_name[n.replace("foot", "ankle")] for n in FOOT_LINKS]  # link = joint
        self.prescribed = self.joints[4:]
        # no damping anywhere
        for link in range(-1, pb.getNumJoints(body, physicsClientId=cid)):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, restitution=0.0, physicsClientId=cid)
        # passive joints free: zero-force velocity motors
        passive = self.joints[:4] if not setup.fixed_hip else self.joints[2:4]
        pb.setJointMotorControlArray(body, passive, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * len(passive), physicsClientId=cid)
        self.plane = -1
        if self.mode == "native":
            self._build_ground()
        else:
            for link in range(-1, pb.getNumJoints(body, physicsClientId=cid)):
                pb.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=cid)
        # constant motor arguments, built once
        self._n_motor = 4
        self._zero4 = [0.0] * 4
        self._force4 = [MOTOR_FORCE] * 4
        self._one4 = [1.0] * 4
        self._q = np.zeros(NQ)
        self._qd = np.zeros(NQ)
        self._jf = np.full(4, np.nan)
        self._grf = np.zeros((2, 2))
        self._shared_grf = np.zeros((2, 2))
        self._hip_hold = None

    # --- model pieces ---------------------------------------------------------------
    def _build_ground(self) -> None:
        cid, spec, par = self._cid, self.setup.spec, self.setup.contact
        alpha = self.setup.ground.slope
        nx, nz = -math.sin(alpha), math.cos(alpha)
        r = spec.foot_radius
        shape = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=[0, 0, 1],
                                        physicsClientId=cid)
        # rotation about y by −α takes (0, 0, 1) to (−sin α, 0, cos α)
        orn = pb.getQuaternionFromEuler([0.0, -alpha, 0.0])
        self.plane = pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=shape,
            basePosition=[-r * nx, 0.0, -r * nz], baseOrientation=orn, physicsClientId=cid,
        )
        pb.changeDynamics(self.plane, -1, lateralFriction=1.0, restitution=0.0,
                          rollingFriction=0.0, spinningFriction=0.0,
                          contactStiffness=_RIGID, contactDamping=0.0, physicsClientId=cid)
        for link in self.feet:
            pb.changeDynamics(self.body, link, lateralFriction=par.mu, restitution=0.0,
                              rollingFriction=0.0, spinningFriction=0.0,
                              contactStiffness=par.k, contactDamping=par.c,
                              physicsClientId=cid)
        # only the feet collide (the other links have no shapes; self-collision is off)

    # --- state ------------------------------------------------------------------------
    def _read(self) -> None:
        states = pb.getJointStates(self.body, self.joints, physicsClientId=self._cid)
        q, qd = self._q, self._qd
        for k in range(NQ):
            st = states[k]
            q[k] = st[0]
            qd[k] = st[1]
        self._states = states

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        cid, body = self._cid, self.body
        for k, j in enumerate(self.joints):
            pb.resetJointState(body, j, float(q[k]), float(qd[k]), physicsClientId=cid)
        self._read()
        if self.setup.fixed_hip:
            self._hip_hold = (float(q[0]), float(q[1]))
            pb.setJointMotorControlArray(
                body, self.joints[:2], pb.POSITION_CONTROL, targetPositions=list(self._hip_hold),
                targetVelocities=[0.0, 0.0], forces=[MOTOR_FORCE] * 2,
                positionGains=[1.0, 1.0], velocityGains=[1.0, 1.0], physicsClientId=cid,
            )

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._q.copy(), self._qd.copy()

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd, s0 = self._q, self._qd, self.s0
        pos = np.empty((2, 2))
        vel = np.empty((2, 2))
        for i in (0, 1):
            phi = q[2 + i]
            s = s0 + q[4 + i] + q[6 + i]
            sd = qd[4 + i] + qd[6 + i]
            sp, cp = math.sin(phi), math.cos(phi)
            w = qd[2 + i]
            pos[i, 0] = q[0] + s * sp
            pos[i, 1] = q[1] - s * cp
            vel[i, 0] = qd[0] + sd * sp + s * cp * w
            vel[i, 1] = qd[1] - sd * cp + s * sp * w
        return pos, vel

    # --- stepping -----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        cid, body = self._cid, self.body
        if foot_forces is not None:
            f0x, f0z = float(foot_forces[0, 0]), float(foot_forces[0, 1])
            f1x, f1z = float(foot_forces[1, 0]), float(foot_forces[1, 1])
            g = self._shared_grf
            g[0, 0], g[0, 1], g[1, 0], g[1, 1] = f0x, f0z, f1x, f1z
            if f0x != 0.0 or f0z != 0.0 or f1x != 0.0 or f1z != 0.0:
                # PyBullet turns a world-frame force at posObj into a force plus the torque
                # (posObj − link COM) × F, with the link COM from its *cached* transform,
                # which is the one of the start of the previous step (stale by one step).
                # Passing that very point makes the torque exactly zero, i.e. the force acts
                # at the foot point mass itself.
                ls = pb.getLinkStates(body, self.feet, computeForwardKinematics=0,
                                      physicsClientId=cid)
                if f0x != 0.0 or f0z != 0.0:
                    pb.applyExternalForce(body, self.feet[0], (f0x, 0.0, f0z), ls[0][0],
                                          pb.WORLD_FRAME, physicsClientId=cid)
                if f1x != 0.0 or f1z != 0.0:
                    pb.applyExternalForce(body, self.feet[1], (f1x, 0.0, f1z), ls[1][0],
                                          pb.WORLD_FRAME, physicsClientId=cid)
        pb.setJointMotorControlArray(
            body, self.prescribed, pb.POSITION_CONTROL,
            targetPositions=[float(v) for v in target_pos], targetVelocities=self._zero4,
            forces=self._force4, positionGains=self._one4, velocityGains=self._one4,
            physicsClientId=cid,
        )
        pb.stepSimulation(physicsClientId=cid)
        self._read()
        self._grf_fresh = False

    def foot_grf(self) -> np.ndarray:
        if self.mode == "shared":
            return self._shared_grf.copy()
        grf = self._grf
        grf[:] = 0.0
        if self.plane >= 0:
            for cp in pb.getContactPoints(self.body, self.plane, physicsClientId=self._cid):
                leg = 0 if cp[3] == self.feet[0] else 1
                n, d1, d2 = cp[7], cp[11], cp[13]
                fn, f1, f2 = cp[9], cp[10], cp[12]
                grf[leg, 0] += fn * n[0] + f1 * d1[0] + f2 * d2[0]
                grf[leg, 1] += fn * n[2] + f1 * d1[2] + f2 * d2[2]
        return grf.copy()

    def joint_forces(self) -> np.ndarray:
        st = self._states
        jf = self._jf
        for k in range(4):
            jf[k] = st[4 + k][3]
        return jf.copy()

    def close(self) -> None:
        if self._cid >= 0:
            try:
                pb.disconnect(physicsClientId=self._cid)
            finally:
                self._cid = -1

    def __del__(self) -> None:  # a forgotten close() must not leak a client
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def _is_327() -> bool:
    try:
        from importlib.metadata import version

        return version("pybullet") == "3.2.7"
    except Exception:  # noqa: BLE001
        return False
