"""Drake (pydrake) adapter: a third-party bipedbench engine registered by entry point only; a
discrete ``MultibodyPlant`` (time step = dt) in Drake's x–z plane, its slides held by SAP's
in-plant PD controllers.

How every part of the spec maps onto the engine, and why: ``docs/engines/drake.md``.
"""

from __future__ import annotations

import contextlib
import logging
import math
from importlib import metadata
from typing import ClassVar

import numpy as np
from bipedbench.core.errors import Unsupported
from bipedbench.core.state import NQ, Q_NAMES, X, Z
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    HalfSpace,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ApplyMultibodyPlantConfig,
    CoulombFriction,
    ExternallyAppliedSpatialForce,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    default_model_instance,
)
from pydrake.systems.framework import DiagramBuilder

try:
    _DRAKE_VERSION = metadata.version("drake")
except metadata.PackageNotFoundError:  # a source build of pydrake
    _DRAKE_VERSION = "unknown"

#: PD gains of the prescribed slides (N/m, N s/m): far above what SAP keeps, so SAP clamps
#: them to its near-rigid limit (the stiffest constraint it solves)
KP = 1e14
KD = 1e10
SLIDES = ("knee0", "knee1", "ankle0", "ankle1")


#: m, half thickness of a terrain piece's ground box (native contact on a profile)
GROUND_SLAB_HALF_THICKNESS = 0.5

class _DropHalfSpaceWarning(logging.Filter):
    """Drops Drake's notice that a rigid half-space takes no part in deformable contact."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "half spaces are not currently supported for deformable" not in record.getMessage()


@contextlib.contextmanager
def _without_halfspace_warning():
    logger, flt = logging.getLogger("drake"), _DropHalfSpaceWarning()
    logger.addFilter(flt)
    try:
        yield
    finally:
        logger.removeFilter(flt)


def _point(mass: float) -> SpatialInertia:
    return SpatialInertia.MakeFromCentralInertia(mass, [0.0, 0.0, 0.0], RotationalInertia(0.0, 0.0, 0.0))


def _rod(mass: float, below_hip: float, inertia: float) -> SpatialInertia:
    return SpatialInertia.MakeFromCentralInertia(
        mass, [0.0, 0.0, -below_hip], RotationalInertia(inertia, inertia, 0.0)
    )


class DrakeEngine(AdapterBase):
    """The biped as a discrete Drake MultibodyPlant; every mapping: docs/engines/drake.md."""

    name: ClassVar[str] = "drake"
    #: a 20 s compare trial: 22-31 s against MuJoCo's ~2 s (its SAP discrete update)
    step_cost: ClassVar[float] = 12.0
    capabilities: ClassVar[frozenset[str]] = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NATIVE_COMPLIANT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.DETERMINISTIC,
        Capability.NATIVE_TERRAIN,
    })
    native_mapping: ClassVar[tuple[NativeMapping, ...]] = (
        NativeMapping(
            "k", True,
            "point contact (ContactModel.kPoint): point_contact_stiffness = 2k on the foot "
            "sphere and on the ground half-space (Drake combines stiffnesses in series, so the "
            "pair's stiffness is exactly k, N/m); penetration of the sphere = δ of the foot "
            "point (half-space shifted by −foot_radius along its normal)",
        ),
        NativeMapping(
            "c", True,
            "law = kelvin-voigt: the SAP approximation's linear dissipation, "
            "F_n = (k·δ − τ·k·v_n)₊ with relaxation_time τ = c/(2k) on both geometries (Drake "
            "adds the two): exactly the spec's c (N s/m), never pulling; evaluated implicitly "
            "at the end of the step",
        ),
        NativeMapping(
            "mu", True,
            "CoulombFriction(mu, mu) on both geometries (Drake combines 2·μ1·μ2/(μ1+μ2) = mu); "
            "only the dynamic coefficient is used by SAP",
        ),
        NativeMapping(
            "v_eps", False,
            "SAP regularizes friction itself from the numerics (no stiction tolerance, no tanh): "
            "a near-Coulomb cone |F_t| ≤ mu·F_n with a tiny automatic slip; the spec's v_eps "
            "has no counterpart",
        ),
        NativeMapping(
            "restitution", True,
            "no separate coefficient: the impact follows from the same spring–damper and the "
            "unilateral normal force, as in the shared law",
        ),
        NativeMapping(
            "law", True,
            "law = hunt-crossley: the lagged approximation (discrete_contact_approximation = "
            "'lagged', SAP-family) with hunt_crossley_dissipation = d on both geometries "
            "(combined weighted by stiffness: d), F_n = k·δ·(1 + d·δ̇)₊; a free drop's "
            "restitution matches the law's closed form to 1e-4",
        ),
    )

    def __init__(self, setup: SimSetup) -> None:
        if setup.mode not in ("shared", "native", "off"):
            raise ValueError(f"mode = {setup.mode!r}: must be 'shared', 'native' or 'off'")
        with _without_halfspace_warning():
            self._build(setup)

    def _build(self, setup: SimSetup) -> None:
        self.setup = setup
        spec = setup.spec
        self._shared = setup.mode == "shared"
        self._native = setup.mode == "native"
        self._fixed = setup.fixed_hip
        self._s0 = spec.foot_offset
        config = MultibodyPlantConfig(
            time_step=setup.dt, discrete_contact_approximation=self._approximation(setup),
            contact_model="point", use_sampled_output_ports=True,
        )
        if self._native:
            builder = DiagramBuilder()
            plant, scene_graph = AddMultibodyPlant(config, builder)
        else:
            plant = MultibodyPlant(setup.dt)
            ApplyMultibodyPlantConfig(config, plant)
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -spec.gravity])
        world = plant.world_frame()
        carrier = plant.AddRigidBody("hip_x", SpatialInertia.Zero())
        torso = plant.AddRigidBody("torso", _point(spec.torso_mass))
        joints = {
            "x": plant.AddJoint(PrismaticJoint("x", world, carrier.body_frame(), [1.0, 0.0, 0.0],
                                               damping=0.0)),
            "z": plant.AddJoint(PrismaticJoint("z", carrier.body_frame(), torso.body_frame(),
                                               [0.0, 0.0, 1.0], damping=0.0)),
        }
        seg = {n: (m, d, inertia) for n, m, d, inertia in spec.segments()}
        feet = []
        for i in (0, 1):
            thigh = plant.AddRigidBody(f"thigh{i}", _rod(*seg["thigh"]))
            shank = plant.AddRigidBody(f"shank{i}", _rod(*seg["shank"]))
            foot = plant.AddRigidBody(f"foot{i}", _point(spec.foot_mass))
            feet.append(foot)
            joints[f"phi{i}"] = plant.AddJoint(RevoluteJoint(
                f"phi{i}", torso.body_frame(), thigh.body_frame(), [0.0, -1.0, 0.0], 0.0))
            joints[f"knee{i}"] = plant.AddJoint(PrismaticJoint(
                f"knee{i}", thigh.body_frame(), shank.body_frame(), [0.0, 0.0, -1.0], damping=0.0))
            base = plant.AddFrame(FixedOffsetFrame(
                f"ankle_base{i}", shank.body_frame(), RigidTransform([0.0, 0.0, -spec.foot_offset])))
            joints[f"ankle{i}"] = plant.AddJoint(PrismaticJoint(
                f"ankle{i}", base, foot.body_frame(), [0.0, 0.0, -1.0], damping=0.0))
        for n in SLIDES:
            act = plant.AddJointActuator(f"slide_{n}", joints[n])
            act.set_controller_gains(PdControllerGains(p=KP, d=KD))
        if self._native:
            spheres = self._add_contact_geometry(plant, feet)
        plant.Finalize()
        if self._native:  # the feet touch only the ground (the spheres overlap at mid-stance)
            scene_graph.collision_filter_manager().Apply(
                CollisionFilterDeclaration().ExcludeWithin(GeometrySet(spheres)))
        if plant.num_positions() != NQ or plant.num_velocities() != NQ:
            raise RuntimeError(f"unexpected Drake plant size {plant.num_positions()}")
        order = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices()]
        if tuple(order) != SLIDES:
            raise RuntimeError(f"unexpected Drake actuator order {order}")
        self._qi = np.array([joints[n].position_start() for n in Q_NAMES], dtype=np.intp)
        self._vi = np.array([NQ + joints[n].velocity_start() for n in Q_NAMES], dtype=np.intp)
        self.plant = plant
        if self._native:
            self._root = builder.Build()
            self._root_ctx = self._root.CreateDefaultContext()
            self._ctx = plant.GetMyMutableContextFromRoot(self._root_ctx)
        else:
            self._root = plant
            self._root_ctx = self._ctx = plant.CreateDefaultContext()
        ctx = self._ctx
        self._root_joints = (joints["x"], joints["z"])
        self._des_port = plant.get_desired_state_input_port(default_model_instance())
        self._des = np.zeros(8)
        self._des_port.FixValue(ctx, self._des)
        self._actuation_port = plant.get_net_actuation_output_port()
        self._force_port = plant.get_applied_spatial_force_input_port()
        self._applied = []
        for foot in feet:
            f = ExternallyAppliedSpatialForce()
            f.body_index = foot.index()
            f.p_BoBq_B = np.zeros(3)
            f.F_Bq_W = SpatialForce(np.zeros(3), np.zeros(3))
            self._applied.append(f)
        self._force_port.FixValue(ctx, self._applied)
        self._foot_of_body = {int(foot.index()): i for i, foot in enumerate(feet)}
        self._contact_port = plant.get_contact_results_output_port()
        self._zero3 = np.zeros(3)
        self._grf = np.zeros((2, 2))
        self.set_state(np.zeros(NQ), np.zeros(NQ))

    @staticmethod
    def _approximation(setup: SimSetup) -> str:
        """SAP (linear Kelvin–Voigt dissipation) or, for a native Hunt–Crossley law, Drake's
        lagged approximation of it (the SAP-family model whose dissipation is Hunt–Crossley's d)."""
        native_hc = setup.mode == "native" and setup.contact.law == "hunt-crossley"
        return "lagged" if native_hc else "sap"

    def _material(self) -> ProximityProperties:
        """One geometry's contact material. Both geometries of a pair carry it: Drake combines
        stiffnesses in series (2k ‖ 2k = k), relaxation times by sum (c/2k + c/2k = c/k) and
        Hunt–Crossley dissipations weighted by stiffness (d, d → d)."""
        contact = self.setup.contact
        props = ProximityProperties()
        hc = contact.law == "hunt-crossley"
        AddContactMaterial(properties=props, point_stiffness=2.0 * contact.k,
                           friction=CoulombFriction(contact.mu, contact.mu),
                           dissipation=contact.d if hc else None)
        if not hc:
            props.AddProperty("material", "relaxation_time", 0.5 * contact.c / contact.k)
        return props

    def _add_contact_geometry(self, plant: MultibodyPlant, feet: list) -> list:
        spec, ground = self.setup.spec, self.setup.ground
        spheres = []
        for foot in feet:
            spheres.append(plant.RegisterCollisionGeometry(
                foot, RigidTransform(), Sphere(spec.foot_radius), f"{foot.name()}_sphere",
                self._material()))
        r = spec.foot_radius
        if ground.straight:
            nx, nz = ground.normal
            pose = HalfSpace.MakePose(np.array([nx, 0.0, nz]), np.array([-r * nx, 0.0, -r * nz]))
            plant.RegisterCollisionGeometry(plant.world_body(), pose, HalfSpace(), "ground",
                                            self._material())
            return spheres
        for k, b in enumerate(ground.slabs(r, GROUND_SLAB_HALF_THICKNESS)):
            # R_y(−angle) turns x onto the piece's tangent (cos, 0, sin)
            pose = RigidTransform(RotationMatrix.MakeYRotation(-b.angle), [b.cx, 0.0, b.cz])
            plant.RegisterCollisionGeometry(
                plant.world_body(), pose, Box(2 * b.half_length, 2.0, 2 * b.half_thickness),
                f"ground{k}", self._material())
        return spheres

    @classmethod
    def engine_version(cls) -> str:
        return f"drake {_DRAKE_VERSION}"

    # --- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if self._fixed and (qd[X] != 0.0 or qd[Z] != 0.0):
            raise ValueError("fixed_hip: the pinned hip cannot have a velocity")
        x = np.empty(2 * NQ)
        x[self._qi] = q
        x[self._vi] = qd
        ctx = self._ctx
        # back to the default context first: clears the sampled outputs (last step's contact
        # results and actuation) and any joint lock, so every set_state starts afresh
        self._root.SetDefaultContext(self._root_ctx)
        self.plant.SetPositionsAndVelocities(ctx, x)
        if self._fixed:
            for j in self._root_joints:
                j.Lock(ctx)
        self._des[:4] = q[4:]
        self._des[4:] = qd[4:]
        self._des_port.FixValue(ctx, self._des)
        self._grf[:] = 0.0

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.plant.GetPositionsAndVelocities(self._ctx)
        return x[self._qi], x[self._vi]

    def foot_state_flat(self) -> tuple[float, ...]:
        """(p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z): bipedbench.core.state.foot_kinematics on
        plain floats (the plant's foot frames agree)."""
        x = self.plant.GetPositionsAndVelocities(self._ctx)
        hx, hz, p0, p1, k0, k1, a0, a1 = x[self._qi].tolist()
        xd, zd, pd0, pd1, kd0, kd1, ad0, ad1 = x[self._vi].tolist()
        s0 = self._s0
        s, sd = s0 + k0 + a0, kd0 + ad0
        sp, cp = math.sin(p0), math.cos(p0)
        t, td = s0 + k1 + a1, kd1 + ad1
        sq, cq = math.sin(p1), math.cos(p1)
        return (hx + s * sp, hz - s * cp, hx + t * sq, hz - t * cq,
                xd + sd * sp + s * cp * pd0, zd - sd * cp + s * sp * pd0,
                xd + td * sq + t * cq * pd1, zd - td * cq + t * sq * pd1)

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-Drake loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: the slide targets into the desired-state port, in shared mode the foot state
        from the plant's state on plain floats, the shared law on it (its effective masses
        refreshed once per recorded sample, as the driver does) and the two spatial forces into
        the applied-force port, then the discrete update. No recording, no checks.
        """
        if self._fixed:
            raise Unsupported("bare_loop: not for a fixed hip (the bench runs free walkers)")
        root, root_ctx, ctx, des = self._root, self._root_ctx, self._ctx, self._des
        advance, fix_des = root.ExecuteForcedEvents, self._des_port.FixValue
        if not self._shared:
            for n in range(n_steps):
                des[:4] = targets_pos[n]
                des[4:] = targets_vel[n]
                fix_des(ctx, des)
                advance(root_ctx, False)
            return
        bare = self.bare_law(n_steps, targets_pos, targets_vel)
        if bare is None:
            return
        law, every = bare
        force, update, flat = law.force, law.update_state, self.foot_state_flat
        get, qi = self.plant.GetPositionsAndVelocities, self._qi
        fix_force, applied, zero, array = self._force_port.FixValue, self._applied, self._zero3, np.array
        f0, f1 = applied
        for n in range(n_steps):
            if n % every == 0:
                update(get(ctx)[qi])
            p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z = flat()
            fx0, fz0, _ = force(p0x, p0z, v0x, v0z, 0)
            fx1, fz1, _ = force(p1x, p1z, v1x, v1z, 1)
            des[:4] = targets_pos[n]
            des[4:] = targets_vel[n]
            fix_des(ctx, des)
            f0.F_Bq_W = SpatialForce(zero, array((fx0, 0.0, fz0)))
            f1.F_Bq_W = SpatialForce(zero, array((fx1, 0.0, fz1)))
            fix_force(ctx, applied)
            advance(root_ctx, False)

    # --- stepping ----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        ctx = self._ctx
        des = self._des
        des[:4] = target_pos
        des[4:] = target_vel
        self._des_port.FixValue(ctx, des)
        if self._shared:
            zero = self._zero3
            f0, f1 = self._applied
            (fx0, fz0), (fx1, fz1) = foot_forces.tolist()
            f0.F_Bq_W = SpatialForce(zero, np.array((fx0, 0.0, fz0)))
            f1.F_Bq_W = SpatialForce(zero, np.array((fx1, 0.0, fz1)))
            self._force_port.FixValue(ctx, self._applied)
            self._grf[0] = fx0, fz0
            self._grf[1] = fx1, fz1
        self._root.ExecuteForcedEvents(self._root_ctx, False)

    def foot_grf(self) -> np.ndarray:
        if not self._native:
            return self._grf.copy()
        grf = np.zeros((2, 2))
        results = self._contact_port.Eval(self._ctx)
        feet = self._foot_of_body
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            f = info.contact_force()  # on body B, world frame
            b = feet.get(int(info.bodyB_index()))
            if b is not None:  # the ground is body A
                grf[b, 0] += f[0]
                grf[b, 1] += f[2]
            else:  # the foot is body A: the ground's force on it is −f
                a = feet[int(info.bodyA_index())]
                grf[a, 0] -= f[0]
                grf[a, 1] -= f[2]
        return grf

    def joint_forces(self) -> np.ndarray:
        return np.array(self._actuation_port.Eval(self._ctx), dtype=float)

    def close(self) -> None:
        self.plant = self._root = self._ctx = self._root_ctx = None  # type: ignore[assignment]


__all__ = ["DrakeEngine"]
