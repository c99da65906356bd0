"""DART (dartpy 6.20) adapter: the model built in code as a ``dartpy.dynamics.Skeleton`` in
DART's x–y plane (DART y = our z, up), its slides velocity actuators, native contact by DART's
LCP.

How every part of the spec maps onto the engine, and why: ``docs/engines/dart.md``.
"""

from __future__ import annotations

import math

import dartpy
import numpy as np

from bipedbench.core.state import NQ, feet_flat
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup

#: kg m², the moment given to point masses (torso, foot): DART warns on zero moments
POINT_INERTIA = 1e-6
#: m, ground box size along DART (x, y = our z, z = lateral); its top face is the ground
GROUND_BOX = (200.0, 1.0, 2.0)

_dyn = dartpy.dynamics



def _rot_z(angle: float) -> np.ndarray:
    """R_z(angle): DART's sagittal plane is its x–y plane, y up."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

class DartEngine(AdapterBase):
    """The biped in DART."""

    name = "dart"
    capabilities = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.DETERMINISTIC,
        Capability.NATIVE_TERRAIN,
    })
    native_mapping = (
        NativeMapping("k", False, "rigid LCP contact (BoxedLcpConstraintSolver): no stiffness"),
        NativeMapping("c", False, "rigid LCP contact: no damping; a touchdown is one "
                                  "inelastic impulse (GRF spikes of 1e2-1e3 BW over one "
                                  "step) and penetration is removed by DART's internal "
                                  "error reduction (not settable from dartpy)"),
        NativeMapping("mu", True, "DynamicsAspect.setFrictionCoeff(mu) on foot spheres and "
                                  "ground (DART takes the min of the two: = mu, measured)"),
        NativeMapping("v_eps", False, "exact Coulomb friction in the boxed LCP (a sliding "
                                      "foot has |F_t| = mu F_n): no regularization"),
        NativeMapping("restitution", True, "DynamicsAspect.setRestitutionCoeff(0) on foot "
                                           "spheres and ground"),
        NativeMapping("law", False, "rigid contact: no normal law (Kelvin–Voigt or "
                      "Hunt–Crossley); the closest is restitution 0"),
    )

    @classmethod
    def engine_version(cls) -> str:
        return f"dartpy {dartpy.__version__}"

    def __init__(self, setup: SimSetup) -> None:
        self.setup = setup
        spec = setup.spec
        self.dt = float(setup.dt)
        self._inv_dt = 1.0 / self.dt
        self._s0 = spec.foot_offset
        self._mode = setup.mode

        skel = _dyn.Skeleton("biped")
        root, torso = skel.createTranslationalJoint2DAndBodyNodePair()
        root.setXYPlane()  # the only plane whose Jacobian is right in dartpy 6.20
        root.setName("root")
        torso.setName("torso")
        torso.setInertia(_point_inertia(spec.torso_mass, np.zeros(3)))
        down = np.array([0.0, -1.0, 0.0])  # down the leg at zero angle (DART −y)

        thighs, shanks, feet = [], [], []
        self._hips, self._knees, self._ankles = [], [], []
        for i in (0, 1):
            j, b = skel.createRevoluteJointAndBodyNodePair(torso)
            j.setName(f"hip{i}")
            j.setAxis(np.array([0.0, 0.0, 1.0]))  # R_z(φ)·(0, −1) = (sin φ, −cos φ)
            b.setName(f"thigh{i}")
            b.setInertia(_inertia(spec.half_bar_mass, -spec.thigh_com, spec.half_bar_inertia))
            thighs.append(b)
            self._hips.append(j)
        for i in (0, 1):
            j, b = skel.createPrismaticJointAndBodyNodePair(thighs[i])
            j.setName(f"knee{i}")
            j.setAxis(down)
            b.setName(f"shank{i}")
            b.setInertia(
                _inertia(spec.half_bar_mass, -spec.shank_com, spec.half_bar_inertia - POINT_INERTIA)
            )
            shanks.append(b)
            self._knees.append(j)
        for i in (0, 1):
            j, b = skel.createPrismaticJointAndBodyNodePair(shanks[i])
            j.setName(f"ankle{i}")
            j.setAxis(down)
            # the foot frame at the foot point: joint frame s0 down the leg from the hip
            tf = j.getTransformFromParentBodyNode()
            tf.set_translation(spec.foot_offset * down)
            j.setTransformFromParentBodyNode(tf)
            b.setName(f"foot{i}")
            b.setInertia(_point_inertia(spec.foot_mass, np.zeros(3)))
            feet.append(b)
            self._ankles.append(j)

        for j in (root, *self._hips):
            j.setActuatorType(_dyn.ActuatorType.PASSIVE)
            for k in range(j.getNumDofs()):
                j.setDampingCoefficient(k, 0.0)
                j.setCoulombFriction(k, 0.0)
                j.setSpringStiffness(k, 0.0)
            j.setLimitEnforcement(False)
        for j in (*self._knees, *self._ankles):
            j.setActuatorType(_dyn.ActuatorType.VELOCITY)
            j.setDampingCoefficient(0, 0.0)
            j.setCoulombFriction(0, 0.0)
            j.setSpringStiffness(0, 0.0)
            j.setLimitEnforcement(False)
        if setup.fixed_hip:
            # a kinematic root commanded to zero velocity pins the hip where set_state put it
            root.setActuatorType(_dyn.ActuatorType.VELOCITY)
        skel.disableSelfCollisionCheck()  # the two foot spheres pass each other in the plane
        self._root = root
        self._skel = skel
        self._feet = feet
        # the (x, z) command slots of the root stay 0: PASSIVE ignores them, a fixed hip
        # (VELOCITY) is held at zero velocity; the hips' slots (PASSIVE) are ignored
        self._cmd = np.zeros(NQ)
        self._cmd_tail = self._cmd[4:]  # a view: the slides' velocity commands

        world = dartpy.simulation.World("bipedbench")
        opts = world.getDeactivationOptions()
        opts.mEnabled = False
        world.setDeactivationOptions(opts)
        world.setGravity(np.array([0.0, -spec.gravity, 0.0]))
        world.addSkeleton(skel)
        world.setTimeStep(self.dt)
        self._world = world

        #: shank0, shank1, foot0, foot1 when joint forces must come from body wrenches
        self._slide_bodies = (*shanks, *feet) if self._mode == "native" else None
        self._grf = (0.0, 0.0, 0.0, 0.0)  #: native: (F0x, F0z, F1x, F1z) N of the last step
        self._grf_valid = True
        #: shared mode: the foot forces (F0x, F0z, F1x, F1z) N of the last step
        self._given: tuple[float, ...] | None = None
        self._foot_names: dict[str, int] = {}
        #: collision object -> the foot (0, 1) its shape is, or None (ground), as met
        self._object_legs: dict = {}
        #: the feet's and the ground's ShapeNode wrappers, held so that dartpy (pybind11) hands
        #: these same objects back from ``CollisionObject.getShapeFrame()``: ``foot_grf`` then
        #: tells the feet by identity (a ``getName()`` costs ~4 µs, a whole engine step ~10)
        self._foot_nodes: list = []
        self._ground_node = None
        if self._mode == "native":
            self._build_native_contact(spec)
        elif self._mode not in ("shared", "off"):
            raise ValueError(f"unknown contact mode '{self._mode}'")
        self._f3 = [np.zeros(3), np.zeros(3)]
        #: what :meth:`step_flat` needs, bound once
        self._hot = (skel.getPositions, skel.setCommands, world.step, feet[0].setExtForce,
                     feet[1].setExtForce, *self._f3, self._cmd, self._inv_dt,
                     self._mode == "off")
        self._q: np.ndarray | None = None
        self._qd: np.ndarray | None = None

    # --- model pieces ---
    def _build_native_contact(self, spec) -> None:
        mu = self.setup.contact.mu
        for i, foot in enumerate(self._feet):
            node = foot.createShapeNode(_dyn.SphereShape(spec.foot_radius), f"foot{i}_sphere")
            node.createCollisionAspect()
            dynamics = node.createDynamicsAspect()
            dynamics.setFrictionCoeff(mu)
            dynamics.setRestitutionCoeff(0.0)
            self._foot_names[f"foot{i}_sphere"] = i
            self._foot_nodes.append(node)
        ground = _dyn.Skeleton("ground")
        weld, body = ground.createWeldJointAndBodyNodePair()
        if self.setup.ground.straight:
            alpha = self.setup.ground.slope
            nx, nz = -math.sin(alpha), math.cos(alpha)
            half = GROUND_BOX[1] / 2.0
            # top face through -r·n (native penetration of the sphere = δ of the foot point)
            centre = -(spec.foot_radius + half) * np.array([nx, nz, 0.0])
            tf = weld.getTransformFromParentBodyNode()
            tf.set_rotation(_rot_z(alpha))
            tf.set_translation(centre)
            weld.setTransformFromParentBodyNode(tf)
            boxes = [(GROUND_BOX, None)]
        else:  # one box per piece, its top face the piece shifted by −r
            slabs = self.setup.ground.slabs(spec.foot_radius, GROUND_BOX[1] / 2.0)
            boxes = [((2.0 * b.half_length, 2.0 * b.half_thickness, GROUND_BOX[2]), b)
                     for b in slabs]
        for k, (size, slab) in enumerate(boxes):
            node = body.createShapeNode(_dyn.BoxShape(np.array(size)),
                                        "ground_box" if k == 0 else f"ground_box{k}")
            if slab is not None:
                tf = node.getRelativeTransform()
                tf.set_rotation(_rot_z(slab.angle))
                tf.set_translation(np.array([slab.cx, slab.cz, 0.0]))
                node.setRelativeTransform(tf)
            if k == 0:
                self._ground_node = node
            node.createCollisionAspect()
            dynamics = node.createDynamicsAspect()
            dynamics.setFrictionCoeff(mu)
            dynamics.setRestitutionCoeff(0.0)
        ground.setMobile(False)
        self._world.addSkeleton(ground)

    # --- contract ---
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        self._skel.setPositions(np.asarray(q, dtype=float))
        self._skel.setVelocities(np.asarray(qd, dtype=float))
        self._q = self._qd = None

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd = self._state()
        return q.copy(), qd.copy()

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state after the last step, read from DART once and cached (not to be mutated)."""
        if self._q is None:
            self._q = self._skel.getPositions()
            self._qd = self._skel.getVelocities()
        return self._q, self._qd  # type: ignore[return-value]

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        q, qd = self._state()
        x, z, p0, p1, k0, k1, a0, a1 = q.tolist()
        vx, vz, w0, w1, kd0, kd1, ad0, ad1 = qd.tolist()
        s0 = self._s0
        return feet_flat(x, z, p0, p1, s0 + k0 + a0, s0 + k1 + a1,
                         vx, vz, w0, w1, kd0 + ad0, kd1 + ad1)

    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        tp = (target_pos.tolist() if isinstance(target_pos, np.ndarray)
              else [float(v) for v in target_pos])
        self.step_flat(tp, [], None if foot_forces is None
                       else tuple(np.asarray(foot_forces, dtype=float).ravel().tolist()))

    def step_flat(self, tp: list[float], tv: list[float],
                  forces: tuple[float, float, float, float] | None) -> None:
        """:meth:`step` on plain floats (the driver's fast path): the slide targets ``tp`` m
        (``tv`` unused: the velocity actuators close each step on the position); in shared mode
        the foot forces (F0x, F0z, F1x, F1z) N, else None."""
        get_q, set_commands, world_step, set_f0, set_f1, f0, f1, cmd, inv, off = self._hot
        q = self._q if self._q is not None else get_q()  # velocities not needed
        _, _, _, _, k0, k1, a0, a1 = q.tolist()
        t0, t1, t2, t3 = tp
        # (target − position)/dt, on floats
        cmd[4], cmd[5], cmd[6], cmd[7] = (t0 - k0) * inv, (t1 - k1) * inv, (t2 - a0) * inv, \
            (t3 - a1) * inv
        set_commands(cmd)
        self._given = forces
        if forces is not None:
            f0[0], f0[1], f1[0], f1[1] = forces
            # world-frame force at the foot body's origin, which is the foot point and its COM
            set_f0(f0)
            set_f1(f1)
        world_step(False)
        self._q = self._qd = None
        self._grf_valid = forces is not None or off

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-dartpy loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: positions (and in shared mode velocities) from the skeleton, the slides'
        velocity commands, in shared mode the foot state on plain floats, the shared law (its
        effective masses refreshed once per recorded sample, as the driver does) and
        ``setExtForce`` on each foot; ``world.step(False)``. No recording, no checks;
        ``foot_grf``/``joint_forces`` are not kept up to date.
        """

        skel, world = self._skel, self._world
        get_q, get_qd, set_cmd, world_step = (skel.getPositions, skel.getVelocities,
                                              skel.setCommands, world.step)
        cmd, inv = self._cmd, self._inv_dt
        targets = targets_pos.tolist()
        if self._mode != "shared":
            for n in range(n_steps):
                _, _, _, _, k0, k1, a0, a1 = get_q().tolist()
                t0, t1, t2, t3 = targets[n]
                cmd[4], cmd[5], cmd[6], cmd[7] = (t0 - k0) * inv, (t1 - k1) * inv, \
                    (t2 - a0) * inv, (t3 - a1) * inv
                set_cmd(cmd)
                world_step(False)
            self._q = self._qd = None
            return
        bare = self.bare_law(n_steps, targets_pos, targets_vel)
        if bare is None:
            return
        law, every = bare
        force, update = law.force, law.update_state
        f0, f1 = self._f3
        set0, set1 = self._feet[0].setExtForce, self._feet[1].setExtForce
        s0, sin, cos = self._s0, math.sin, math.cos
        for n in range(n_steps):
            x, z, p0, p1, k0, k1, a0, a1 = q = get_q().tolist()
            if n % every == 0:
                update(q)
            vx, vz, w0, w1, kd0, kd1, ad0, ad1 = get_qd().tolist()
            t0, t1, t2, t3 = targets[n]
            cmd[4], cmd[5], cmd[6], cmd[7] = (t0 - k0) * inv, (t1 - k1) * inv, \
                (t2 - a0) * inv, (t3 - a1) * inv
            set_cmd(cmd)
            s, sd, sp, cp = s0 + k0 + a0, kd0 + ad0, sin(p0), cos(p0)
            t, td, sq, cq = s0 + k1 + a1, kd1 + ad1, sin(p1), cos(p1)
            f0[0], f0[1], _ = force(x + s * sp, z - s * cp, vx + sd * sp + s * cp * w0,
                                    vz - sd * cp + s * sp * w0)
            f1[0], f1[1], _ = force(x + t * sq, z - t * cq, vx + td * sq + t * cq * w1,
                                    vz - td * cq + t * sq * w1, 1)
            set0(f0)
            set1(f1)
            world_step(False)
        self._q = self._qd = None

    def foot_grf(self) -> np.ndarray:
        return np.array(self.foot_grf_flat()).reshape(2, 2)

    def foot_grf_flat(self) -> tuple[float, float, float, float]:
        """:meth:`foot_grf` as (F0x, F0z, F1x, F1z) N (the driver's fast path)."""
        if self._given is not None:  # shared: the forces given to the last step
            return self._given
        if not self._grf_valid:
            self._grf_valid = True
            legs = self._object_legs
            g0x = g0z = g1x = g1z = 0.0
            for contact in self._world.getLastCollisionResult().getContacts():
                fx, fz, _ = contact.force.tolist()  # on the body of collisionObject1, world
                obj = contact.collisionObject1
                leg = legs[obj] if obj in legs else self._object_leg(obj)
                if leg is None:  # object 1 is the ground: the force on object 2 is −force
                    obj = contact.collisionObject2
                    leg = legs[obj] if obj in legs else self._object_leg(obj)
                    if leg is None:
                        continue
                    fx, fz = -fx, -fz
                if leg == 0:
                    g0x += fx
                    g0z += fz
                else:
                    g1x += fx
                    g1z += fz
            self._grf = (g0x, g0z, g1x, g1z)
        return self._grf

    def _object_leg(self, obj) -> int | None:
        """The foot (0, 1) whose shape collision object ``obj`` holds, or None; remembered.

        Only the feet and the ground have shapes and self-collision is off, so a contact is
        foot–ground. The feet's ShapeNodes are told by identity (dartpy hands back the
        wrappers held in ``_foot_nodes``), a shape not held by its name.
        """
        frame = obj.getShapeFrame()
        foot0, foot1 = self._foot_nodes
        leg = (0 if frame is foot0 else 1 if frame is foot1 else None if frame is self._ground_node
               else self._foot_names.get(frame.getName()))
        self._object_legs[obj] = leg
        return leg

    def joint_forces(self) -> np.ndarray:
        """Forces of (knee0, knee1, ankle0, ankle1) over the last step, N, + = lengthening.

        Without contact constraints a kinematic joint's ``getForce`` is the force it
        exerted. With native contact it misses the constraint part (it stays that of the
        unconstrained forward dynamics), so the force is read from the wrench the joint
        transmits to its child body (``getBodyForce``, child frame, which DART does update
        with the constraint impulse / dt): its component along the slide axis (child −y).
        """
        if self._slide_bodies is None:
            return self._skel.getForces()[4:]
        return np.array([-body.getBodyForce().item(4) for body in self._slide_bodies])

    def close(self) -> None:
        self._world.removeAllSkeletons()


def _inertia(mass: float, com_y: float, moment: float) -> _dyn.Inertia:
    """A body with its COM on the leg axis at DART y = com_y and moment I (about DART z)."""
    return _dyn.Inertia(mass, np.array([0.0, com_y, 0.0]), np.diag([moment, moment, moment]))


def _point_inertia(mass: float, com: np.ndarray) -> _dyn.Inertia:
    return _dyn.Inertia(mass, com, POINT_INERTIA * np.eye(3))


__all__ = ["DartEngine"]
