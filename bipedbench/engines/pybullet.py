"""PyBullet adapter (Featherstone multibody, one DIRECT client per adapter): the URDF of
:func:`bipedbench.export.urdf.to_urdf` on prismatic x and z root slides.

How every part of the spec maps onto the engine, and why: ``docs/engines/pybullet.md``.
"""

from __future__ import annotations

import math
import os
import tempfile
from importlib import metadata

import numpy as np

from bipedbench.core.state import feet_flat
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup
from bipedbench.export.urdf import FOOT_LINKS, JOINT_NAMES, to_urdf


def _import_quietly():
    """Import pybullet with its "pybullet build time" banner (written by C to fd 2) dropped."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        import pybullet
    finally:
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)
    return pybullet


pb = _import_quietly()

#: force cap of the position motors (N): large enough never to bind
MOTOR_FORCE = 1.0e8
#: PGS iterations at most: the knee and ankle rows of a leg are coupled through the mass
#: matrix, so PGS converges only linearly; with the residual threshold below the slides land
#: on target to ~1e-16 m in shared mode and ~1e-10 m with native contact
SOLVER_ITERATIONS = 50
#: PGS stops early once the squared impulse residual (N²s²) is below this: ~10 % faster
#: than always running every iteration, at no visible cost (PyBullet's default 1e-7 leaves
#: the slides ~1e-5 m off target with native contact)
RESIDUAL_THRESHOLD = 1e-24
#: stiffness given to the ground plane (combined in series with the foot's k → k)
_RIGID = 1.0e30
#: PyBullet clamps joint speeds (default 100): lift the clamp
_MAX_JOINT_VELOCITY = 1.0e6


class PybulletEngine(AdapterBase):
    """The biped in PyBullet; every mapping: docs/engines/pybullet.md."""

    name = "pybullet"
    step_cost = 3.5  #: a 20 s compare trial: ~7 s against MuJoCo's ~2 s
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
        NativeMapping("k", True, "foot contactStiffness = k, plane 1e30 (Bullet combines "
                      "stiffness in series → k): implicit ERP/CFM spring, N/m"),
        NativeMapping("c", True, "foot contactDamping = c, plane 0 (Bullet sums damping → "
                      "c): implicit, N·s/m; the LCP never pulls"),
        NativeMapping("mu", True, "foot lateralFriction = mu, plane 1 (Bullet multiplies → "
                      "mu): Coulomb box per lateral direction in the LCP"),
        NativeMapping("v_eps", False, "rigid Coulomb friction (LCP): no tanh regularization; "
                      "a stance foot sticks instead of creeping"),
        NativeMapping("restitution", True, "restitution = 0 on foot and plane (product → 0)"),
        NativeMapping("law", False, "Kelvin–Voigt only: contactStiffness/contactDamping is a "
                      "linear spring–damper, so law = hunt-crossley runs natively as "
                      "Kelvin–Voigt with the scenario's c; no d"),
    )

    @classmethod
    def engine_version(cls) -> str:
        try:
            ver = metadata.version("pybullet")
        except metadata.PackageNotFoundError:  # pragma: no cover - a source build
            ver = "unknown"
        return f"pybullet {ver} (API {pb.getAPIVersion()})"

    def __init__(self, setup: SimSetup) -> None:
        self._cid = -1
        self.setup = setup
        spec = setup.spec
        self.dt = float(setup.dt)
        self.mode = setup.mode
        self.s0 = spec.foot_offset
        cid = pb.connect(pb.DIRECT)
        if cid < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        self._cid = cid
        pb.setGravity(0.0, 0.0, -spec.gravity, physicsClientId=cid)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt, numSubSteps=0, numSolverIterations=SOLVER_ITERATIONS,
            solverResidualThreshold=RESIDUAL_THRESHOLD,
            contactSlop=0.0, useSplitImpulse=0, restitutionVelocityThreshold=0.0,
            erp=0.0, contactERP=0.0, frictionERP=0.0,  # stiffness/damping set the contact ERP
            enableConeFriction=0, deterministicOverlappingPairs=1,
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
        n_links = pb.getNumJoints(body, physicsClientId=cid)
        by_name = {
            pb.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j for j in range(n_links)
        }
        self.joints = [by_name[n] for n in JOINT_NAMES]  # state order
        # a link's index is its parent joint's: foot i is the child of ankle i
        self.feet = [by_name[n.replace("foot", "ankle")] for n in FOOT_LINKS]
        self.prescribed = self.joints[4:]
        for link in range(-1, n_links):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, restitution=0.0,
                              maxJointVelocity=_MAX_JOINT_VELOCITY, physicsClientId=cid)
        passive = self.joints[2:4] if setup.fixed_hip else self.joints[:4]
        pb.setJointMotorControlArray(body, passive, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * len(passive), physicsClientId=cid)
        self.plane = -1
        if self.mode == "native":
            self._build_ground()
        else:
            for link in range(-1, n_links):
                pb.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=cid)
        self._zero4 = [0.0] * 4
        self._force4 = [MOTOR_FORCE] * 4
        self._one4 = [1.0] * 4
        self._states: list | None = None
        self._grf = np.zeros((2, 2))

    def _build_ground(self) -> None:
        """The native-contact ground plane and the feet's contact parameters."""
        cid, spec, par = self._cid, self.setup.spec, self.setup.contact
        alpha = self.setup.ground.slope
        nx, nz = -math.sin(alpha), math.cos(alpha)
        r = spec.foot_radius
        shape = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=[0, 0, 1],
                                        physicsClientId=cid)
        # rotating (0, 0, 1) about +y by −α gives the ground normal (−sin α, 0, cos α)
        self.plane = pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=shape,
            basePosition=[-r * nx, 0.0, -r * nz],
            baseOrientation=pb.getQuaternionFromEuler([0.0, -alpha, 0.0]),
            physicsClientId=cid,
        )
        pb.changeDynamics(self.plane, -1, lateralFriction=1.0, restitution=0.0,
                          rollingFriction=0.0, spinningFriction=0.0,
                          contactStiffness=_RIGID, contactDamping=0.0, physicsClientId=cid)
        for link in self.feet:
            pb.changeDynamics(self.body, link, lateralFriction=par.mu, restitution=0.0,
                              rollingFriction=0.0, spinningFriction=0.0,
                              contactStiffness=par.k, contactDamping=par.c,
                              physicsClientId=cid)
        # only the feet have collision shapes; loadURDF leaves self-collision off

    # --- state --------------------------------------------------------------------------
    def _read(self) -> list:
        """The joint states after the last step, read from PyBullet once (lazily) and cached."""
        st = self._states
        if st is None:
            self._states = st = pb.getJointStates(self.body, self.joints,
                                                  physicsClientId=self._cid)
        return st

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        cid, body = self._cid, self.body
        for k, j in enumerate(self.joints):
            pb.resetJointState(body, j, float(q[k]), float(qd[k]), physicsClientId=cid)
        self._states = None
        if self.setup.fixed_hip:
            pb.setJointMotorControlArray(
                body, self.joints[:2], pb.POSITION_CONTROL,
                targetPositions=[float(q[0]), float(q[1])], targetVelocities=[0.0, 0.0],
                forces=[MOTOR_FORCE] * 2, positionGains=[1.0, 1.0], velocityGains=[1.0, 1.0],
                physicsClientId=cid,
            )

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        st = self._read()
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        # straight from the joint-state tuples
        jx, jz, jp0, jp1, jk0, jk1, ja0, ja1 = self._read()
        x, z, xd, zd = jx[0], jz[0], jx[1], jz[1]
        s0 = self.s0
        return feet_flat(x, z, jp0[0], jp1[0], s0 + jk0[0] + ja0[0], s0 + jk1[0] + ja1[0],
                         xd, zd, jp0[1], jp1[1], jk0[1] + ja0[1], jk1[1] + ja1[1])

    # --- stepping -----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        cid, body = self._cid, self.body
        if foot_forces is not None:
            g = self._grf
            g[:] = foot_forces
            (f0x, f0z), (f1x, f1z) = g.tolist()
            on0 = f0x != 0.0 or f0z != 0.0
            on1 = f1x != 0.0 or f1z != 0.0
            if on0 or on1:
                # the point PyBullet measures the torque arm from (docs/engines/pybullet.md)
                ls = pb.getLinkStates(body, self.feet, computeForwardKinematics=0,
                                      physicsClientId=cid)
                if on0:
                    pb.applyExternalForce(body, self.feet[0], (f0x, 0.0, f0z), ls[0][0],
                                          pb.WORLD_FRAME, physicsClientId=cid)
                if on1:
                    pb.applyExternalForce(body, self.feet[1], (f1x, 0.0, f1z), ls[1][0],
                                          pb.WORLD_FRAME, physicsClientId=cid)
        tp = target_pos.tolist() if isinstance(target_pos, np.ndarray) else list(target_pos)
        pb.setJointMotorControlArray(
            body, self.prescribed, pb.POSITION_CONTROL, targetPositions=tp,
            targetVelocities=self._zero4, forces=self._force4, positionGains=self._one4,
            velocityGains=self._one4, physicsClientId=cid,
        )
        pb.stepSimulation(physicsClientId=cid)
        self._states = None  # read on demand: a native-contact step needs no joint states

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-PyBullet loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: in shared mode the joint states, the foot state on plain floats, the shared
        law (its effective masses refreshed once per recorded sample, as the driver does) and
        ``applyExternalForce`` at the cached link position (as ``step``); the slide
        motors; ``stepSimulation``. No recording, no checks (the adapter's cached joint
        states are dropped: read again on demand).
        """

        cid, body, joints, prescribed = self._cid, self.body, self.joints, self.prescribed
        foot0, foot1 = self.feet
        feet = self.feet
        zero4, force4, one4 = self._zero4, self._force4, self._one4
        motors, step_sim = pb.setJointMotorControlArray, pb.stepSimulation
        control = pb.POSITION_CONTROL
        targets = targets_pos.tolist()
        if self.mode != "shared":
            for n in range(n_steps):
                motors(body, prescribed, control, targetPositions=targets[n],
                       targetVelocities=zero4, forces=force4, positionGains=one4,
                       velocityGains=one4, physicsClientId=cid)
                step_sim(physicsClientId=cid)
            self._states = None
            return
        bare = self.bare_law(n_steps, targets_pos, targets_vel)
        if bare is None:
            return
        law, every = bare
        force, update = law.force, law.update_state
        joint_states, link_states, apply = pb.getJointStates, pb.getLinkStates, pb.applyExternalForce
        world = pb.WORLD_FRAME
        s0, sin, cos = self.s0, math.sin, math.cos
        for n in range(n_steps):
            jx, jz, jp0, jp1, jk0, jk1, ja0, ja1 = joint_states(body, joints,
                                                                physicsClientId=cid)
            x, z, xd, zd = jx[0], jz[0], jx[1], jz[1]
            p0, pd0, p1, pd1 = jp0[0], jp0[1], jp1[0], jp1[1]
            if n % every == 0:
                update((x, z, p0, p1, jk0[0], jk1[0], ja0[0], ja1[0]))
            s, sd, sp, cp = s0 + jk0[0] + ja0[0], jk0[1] + ja0[1], sin(p0), cos(p0)
            t, td, sq, cq = s0 + jk1[0] + ja1[0], jk1[1] + ja1[1], sin(p1), cos(p1)
            f0x, f0z, _ = force(x + s * sp, z - s * cp, xd + sd * sp + s * cp * pd0,
                                zd - sd * cp + s * sp * pd0)
            f1x, f1z, _ = force(x + t * sq, z - t * cq, xd + td * sq + t * cq * pd1,
                                zd - td * cq + t * sq * pd1, 1)
            on0 = f0x != 0.0 or f0z != 0.0
            on1 = f1x != 0.0 or f1z != 0.0
            if on0 or on1:
                ls = link_states(body, feet, computeForwardKinematics=0, physicsClientId=cid)
                if on0:
                    apply(body, foot0, (f0x, 0.0, f0z), ls[0][0], world, physicsClientId=cid)
                if on1:
                    apply(body, foot1, (f1x, 0.0, f1z), ls[1][0], world, physicsClientId=cid)
            motors(body, prescribed, control, targetPositions=targets[n],
                   targetVelocities=zero4, forces=force4, positionGains=one4,
                   velocityGains=one4, physicsClientId=cid)
            step_sim(physicsClientId=cid)
        self._states = None

    def foot_grf(self) -> np.ndarray:
        if self.mode != "native":
            return self._grf.copy() if self.mode == "shared" else np.zeros((2, 2))
        grf = np.zeros((2, 2))
        foot0 = self.feet[0]
        for cp in pb.getContactPoints(self.body, self.plane, physicsClientId=self._cid):
            n, fn = cp[7], cp[9]  # normal on the plane, pointing at the foot
            f1, d1, f2, d2 = cp[10], cp[11], cp[12], cp[13]
            row = grf[0 if cp[3] == foot0 else 1]
            row[0] += fn * n[0] + f1 * d1[0] + f2 * d2[0]
            row[1] += fn * n[2] + f1 * d1[2] + f2 * d2[2]
        return grf

    def joint_forces(self) -> np.ndarray:
        st = self._read()
        return np.array([st[4][3], st[5][3], st[6][3], st[7][3]])

    def close(self) -> None:
        if self._cid >= 0:
            cid, self._cid = self._cid, -1
            try:
                pb.disconnect(physicsClientId=cid)
            except pb.error:  # already gone
                pass

    def __del__(self) -> None:  # a forgotten close() must not leak a client
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["PybulletEngine"]
