"""Box2D (pybox2d 2.3.10) adapter: a third-party bipedbench engine registered by entry point only.

Box2D is 2D: its x, y are our x, z (y up); SI units; gravity (0, −g). Bodies from
:meth:`BipedSpec.segments` with their mass set directly (``massData``): a ``fixedRotation``
point-mass torso, per leg a thigh, a shank and a foot turned by φ (the foot's moment
:data:`FOOT_INERTIA` taken off the shank's, so the leg's inertia is exact). A passive revolute
hip; prismatic knee and ankle along the leg axis, each driven by its motor at
(target − slide)/dt (cap :data:`MAX_MOTOR_FORCE`); ``joint_forces()`` is the motor impulse / dt.

Box2D computes in float32, so each step the adapter (1) writes its float64 bodies into Box2D
relative to the torso (a co-moving Galilean frame), (2) lets Box2D solve the step and applies
the joint and contact impulses it reports to the float64 bodies (semi-implicit Euler, as Box2D
integrates), (3) rebuilds every body on its joints from the state q. Box2D's own position pass
runs only to push a native foot out of the ground beyond ``b2_linearSlop``.

Contact: ``shared``, no fixtures, the harness's force applied at the foot body's COM (the foot
point) over the step; ``native``, a circle of ``foot_radius`` per foot against a kinematic box
whose surface is the ground line shifted by −foot_radius, moved with the frame and re-placed
under the hip every step (rigid contact: :data:`~bipedbench_box2d.mapping.NATIVE_MAPPING`);
``off``, none. ``fixed_hip``: the torso is static where :meth:`set_state` put it. The
measurements behind these choices are in docs/engines/box2d.md.
"""

from __future__ import annotations

import math
from array import array
from importlib import metadata
from typing import ClassVar

import Box2D
import numpy as np
from bipedbench.core.state import NQ, X, Z
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup

from bipedbench_box2d.mapping import NATIVE_MAPPING

#: Gauss–Seidel velocity iterations per step (sequential impulses, warm-started): the joint
#: tree converges far below what matters (the slides track to ~2e-7 m)
VELOCITY_ITERATIONS = 30
#: the same with native contact: a rigid touchdown's impulse has to travel through the whole
#: chain within the step (100 leave the slides 9.7e-6 m off at impacts, 300 3.7e-6 m)
NATIVE_VELOCITY_ITERATIONS = 200
#: non-linear Gauss–Seidel position iterations of a step whose native contact needs them (they
#: stop early once every error is below b2_linearSlop)
POSITION_ITERATIONS = 10
#: kg m², the foot's own moment (taken off the shank's); the prismatic ankle turns it with the leg
FOOT_INERTIA = 1.0e-4
#: N, cap of the slide motors: far above any slide force, so they never saturate
MAX_MOTOR_FORCE = 1.0e9
#: m, half length and half thickness of the native ground box
GROUND_HALF_LENGTH = 2.5
GROUND_HALF_THICKNESS = 0.5
#: group index of the feet (fixtures of one negative group never collide with each other)
_FEET_GROUP = -1
#: body rows: torso, then per leg thigh, shank, foot; each row (x, y, angle, vx, vy, w)
_TORSO = 0
_THIGH = (1, 4)
_SHANK = (2, 5)
_FOOT = (3, 6)
_NB = 7
_NF = 6 * _NB  #: floats of all bodies' rows, flattened

# pybox2d's raw SWIG calls, bound once: its properties add a Python layer per call
_SET_TRANSFORM = Box2D._Box2D.b2Body___SetTransform
_SET_VELOCITY = Box2D._Box2D.b2Body___SetLinearVelocity
_SET_OMEGA = Box2D._Box2D.b2Body___SetAngularVelocity
_SET_MOTOR_SPEED = Box2D._Box2D.b2PrismaticJoint___SetMotorSpeed
_REACTION_FORCE = Box2D._Box2D.b2Joint_GetReactionForce
_REACTION_TORQUE = Box2D._Box2D.b2Joint_GetReactionTorque

try:
    _BOX2D_VERSION = metadata.version("box2d")
except metadata.PackageNotFoundError:  # a source build
    _BOX2D_VERSION = Box2D.__version__


class Box2dEngine(AdapterBase):
    """The biped in Box2D; see the module docstring for every mapping."""

    name: ClassVar[str] = "box2d"
    #: the package whose folder holds this engine's tuned gaits (package data)
    gait_package: ClassVar[str] = "bipedbench_box2d.gaits"
    #: the step map's float32 noise (m, rad, m/s, rad/s on the section state, measured: a start
    #: changed by 1e-8 moves the next section by ~2e-7, by 1e-6 smoothly): what ``tune``'s
    #: differences and tolerance stay above
    step_map_resolution: ClassVar[float] = 1.0e-7
    step_cost: ClassVar[float] = 4.0  #: a 20 s compare trial: 7-9 s against MuJoCo's ~2 s
    capabilities: ClassVar[frozenset[str]] = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.NATIVE_2D,
        Capability.DETERMINISTIC,
    })
    native_mapping: ClassVar[tuple[NativeMapping, ...]] = NATIVE_MAPPING

    def __init__(self, setup: SimSetup) -> None:
        if setup.mode not in ("shared", "native", "off"):
            raise ValueError(f"mode = {setup.mode!r}: must be 'shared', 'native' or 'off'")
        self.setup = setup
        spec = setup.spec
        self.dt = float(setup.dt)
        self._h32 = array("f", [self.dt])[0]  #: the step Box2D takes (its float32 of dt)
        self._shared = setup.mode == "shared"
        self._native = setup.mode == "native"
        self._fixed = setup.fixed_hip
        self._iterations = NATIVE_VELOCITY_ITERATIONS if self._native else VELOCITY_ITERATIONS
        (_, self._m_thigh, self._c_thigh, i_half), (_, self._m_shank, self._c_shank, _), \
            (_, self._m_foot, self._s0, _) = spec.segments()
        if not 0.0 < FOOT_INERTIA < i_half:
            raise ValueError(f"the shank's own moment {i_half:g} kg m² must exceed FOOT_INERTIA")
        self._i_half = i_half
        masses = (0.0 if self._fixed else spec.torso_mass, self._m_thigh, self._m_shank, self._m_foot,
                  self._m_thigh, self._m_shank, self._m_foot)
        inertias = (0.0, i_half, i_half - FOOT_INERTIA, FOOT_INERTIA,
                    i_half, i_half - FOOT_INERTIA, FOOT_INERTIA)
        #: per body: 1/m and 1/I (0 for the static or non-rotating torso), gravity's Δv per step
        self._inv_mass = [1.0 / m if m else 0.0 for m in masses]
        self._inv_inertia = [1.0 / i if i else 0.0 for i in inertias]
        self._dv_gravity = [-spec.gravity * self.dt if m else 0.0 for m in masses]
        self._world: Box2D.b2World | None = None
        self._rows: list[float] = [0.0] * _NF
        self._grf = [[0.0, 0.0], [0.0, 0.0]]
        self._jf = [math.nan] * 4
        q = np.zeros(NQ)
        q[Z] = self._s0  # hip above a foot at the origin
        self.set_state(q, np.zeros(NQ))

    @classmethod
    def engine_version(cls) -> str:
        return f"box2d {_BOX2D_VERSION}"

    # --- model -------------------------------------------------------------------------
    def _build(self) -> None:
        """A fresh world with the biped in its neutral pose (every step writes the bodies)."""
        spec, contact = self.setup.spec, self.setup.contact
        world = Box2D.b2World(gravity=(0.0, -float(spec.gravity)), doSleep=False)
        world.warmStarting = True
        world.continuousPhysics = False
        world.subStepping = False
        if self._fixed:
            torso = world.CreateStaticBody(position=(0.0, 0.0))
        else:
            torso = world.CreateDynamicBody(position=(0.0, 0.0), fixedRotation=True)
            torso.massData = Box2D.b2MassData(mass=spec.torso_mass, center=(0.0, 0.0), I=0.0)
        bodies, hips, slides, feet = [torso], [], [], []
        for _leg in (0, 1):
            thigh = self._leg_body(world, self._c_thigh, self._m_thigh, self._i_half)
            shank = self._leg_body(world, self._c_shank, self._m_shank, self._i_half - FOOT_INERTIA)
            foot = self._leg_body(world, self._s0, self._m_foot, FOOT_INERTIA)
            bodies += [thigh, shank, foot]
            feet.append(foot)
            hips.append(world.CreateRevoluteJoint(
                bodyA=torso, bodyB=thigh, localAnchorA=(0.0, 0.0), localAnchorB=(0.0, self._c_thigh),
                collideConnected=False))
            knee = self._slide(world, thigh, shank, self._c_shank - self._c_thigh)
            ankle = self._slide(world, shank, foot, self._s0 - self._c_shank)
            slides.append((knee, ankle))
        if self._native:
            for foot in feet:
                foot.CreateCircleFixture(radius=spec.foot_radius, density=0.0,
                                         friction=contact.mu, restitution=0.0,
                                         groupIndex=_FEET_GROUP)
                # creating a fixture of zero density keeps the mass data, checked here
                if abs(foot.mass - self._m_foot) > 1e-6:
                    raise RuntimeError("Box2D reset the foot's mass")
            ground = world.CreateKinematicBody(position=(0.0, 0.0))
            top = -spec.foot_radius - Box2D.b2_polygonRadius
            ground.CreatePolygonFixture(
                box=(GROUND_HALF_LENGTH, GROUND_HALF_THICKNESS, (0.0, top - GROUND_HALF_THICKNESS), 0.0),
                density=0.0, friction=contact.mu, restitution=0.0)
            self._ground = ground
        self._world = world
        self._bodies = bodies
        self._feet = feet
        #: (joint, body A row, body B row), per leg hip, knee, ankle
        self._joint_bodies = tuple(
            (j, a, b) for i in (0, 1) for j, a, b in (
                (hips[i], _TORSO, _THIGH[i]), (slides[i][0], _THIGH[i], _SHANK[i]),
                (slides[i][1], _SHANK[i], _FOOT[i])))
        # order knee0, knee1, ankle0, ankle1 (the driver's targets)
        self._slides = (slides[0][0], slides[1][0], slides[0][1], slides[1][1])

    def _leg_body(self, world: Box2D.b2World, below_hip: float, mass: float, inertia: float):
        body = world.CreateDynamicBody(position=(0.0, -below_hip), angle=0.0)
        body.massData = Box2D.b2MassData(mass=mass, center=(0.0, 0.0), I=inertia)
        return body

    @staticmethod
    def _slide(world: Box2D.b2World, inner, outer, below_inner: float):
        """A prismatic joint along the leg axis (local −y, outward), anchored at ``outer``'s COM:
        its translation is the slide's offset; driven by its motor."""
        return world.CreatePrismaticJoint(
            bodyA=inner, bodyB=outer, localAnchorA=(0.0, -below_inner), localAnchorB=(0.0, 0.0),
            localAxisA=(0.0, -1.0), referenceAngle=0.0, enableMotor=True,
            maxMotorForce=MAX_MOTOR_FORCE, motorSpeed=0.0, enableLimit=False,
            collideConnected=False)

    # --- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Rebuild the world (no warm start or contact of an earlier run leaks into the next)
        and place every body from (q, qd) exactly (in float64)."""
        q = np.array(q, dtype=float)
        qd = np.array(qd, dtype=float)
        if self._fixed and (qd[X] != 0.0 or qd[Z] != 0.0):
            raise ValueError("fixed_hip: the pinned hip cannot have a velocity")
        self._build()
        self._q, self._qd = q.tolist(), qd.tolist()
        self._rows = self._body_rows(self._q, self._qd)
        self._grf = [[0.0, 0.0], [0.0, 0.0]]
        self._jf = [math.nan] * 4

    def _body_rows(self, q: list[float], qd: list[float]) -> list[float]:
        """Every body's (x, z, angle, vx, vz, ω) in float64 for the state (q, qd), flattened:
        the bodies exactly on their joints."""
        x, z, vx, vz = q[X], q[Z], qd[X], qd[Z]
        rows = [0.0] * _NF
        rows[0:6] = x, z, 0.0, vx, vz, 0.0
        for i in (0, 1):
            phi, w = q[2 + i], qd[2 + i]
            kn, kd, an, ad = q[4 + i], qd[4 + i], q[6 + i], qd[6 + i]
            ex, ez = math.sin(phi), -math.cos(phi)  # leg axis, hip -> foot
            for row, dist, rate in ((_THIGH[i], self._c_thigh, 0.0),
                                    (_SHANK[i], self._c_shank + kn, kd),
                                    (_FOOT[i], self._s0 + kn + an, kd + ad)):
                k = 6 * row
                rows[k:k + 6] = (x + dist * ex, z + dist * ez, phi,
                                 vx + rate * ex - dist * w * ez, vz + rate * ez + dist * w * ex, w)
        return rows

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state read from the float64 bodies (see :meth:`_project`)."""
        return np.array(self._q), np.array(self._qd)

    def _project(self) -> None:
        """(q, qd) read from the float64 bodies — the hip is the torso, φ the thigh's angle, each
        slide its body's position (and velocity) relative to the hip along the thigh's axis —
        and the bodies' positions rebuilt from q, back on their joints (their velocities,
        consistent with the step's start configuration as Box2D solved them, stay)."""
        r = self._rows
        x, z, vx, vz = r[0], r[1], r[3], r[4]
        q = [x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        qd = [vx, vz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        c_thigh, c_shank, s0 = self._c_thigh, self._c_shank, self._s0
        r[2] = 0.0
        for i in (0, 1):
            th, sh, ft = 6 * _THIGH[i], 6 * _SHANK[i], 6 * _FOOT[i]
            phi = r[th + 2]
            ex, ez = math.sin(phi), -math.cos(phi)
            kn = (r[sh] - x) * ex + (r[sh + 1] - z) * ez - c_shank
            s = (r[ft] - x) * ex + (r[ft + 1] - z) * ez
            kd = (r[sh + 3] - vx) * ex + (r[sh + 4] - vz) * ez
            sd = (r[ft + 3] - vx) * ex + (r[ft + 4] - vz) * ez
            q[2 + i], qd[2 + i] = phi, r[th + 5]
            q[4 + i], qd[4 + i] = kn, kd
            q[6 + i], qd[6 + i] = s - s0 - kn, sd - kd
            d = c_shank + kn
            r[th:th + 2] = x + c_thigh * ex, z + c_thigh * ez
            r[sh:sh + 3] = x + d * ex, z + d * ez, phi
            r[ft:ft + 3] = x + s * ex, z + s * ez, phi
        self._q, self._qd = q, qd

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        r = self._rows
        a, b = 6 * _FOOT[0], 6 * _FOOT[1]
        return r[a], r[a + 1], r[b], r[b + 1], r[a + 3], r[a + 4], r[b + 3], r[b + 4]

    # --- stepping ----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        dt = self.dt
        r = self._rows
        ox, oz, fvx, fvz = r[0], r[1], r[3], r[4]  # the frame: the torso's position and velocity
        # exactly what Box2D will hold
        frame = (ox, oz, 0.0, fvx, fvz, 0.0) * _NB
        held = array("f", [v - o for v, o in zip(r, frame, strict=True)])
        h = held.tolist()
        set_transform, set_velocity, set_omega = _SET_TRANSFORM, _SET_VELOCITY, _SET_OMEGA
        for body, b in zip(self._bodies, range(0, _NF, 6), strict=True):
            set_transform(body, (h[b], h[b + 1]), h[b + 2])
            set_velocity(body, (h[b + 3], h[b + 4]))
            set_omega(body, h[b + 5])
        if self._native:
            self._place_ground(ox, oz, fvx, fvz)
        tp = target_pos.tolist() if isinstance(target_pos, np.ndarray) else list(target_pos)
        for joint, target, now in zip(self._slides, tp, self._q[4:], strict=True):
            _SET_MOTOR_SPEED(joint, (target - now) / dt)
        dvx = [0.0] * _NB
        dvz = self._dv_gravity[:]
        if self._shared:
            (f0x, f0z), (f1x, f1z) = np.asarray(foot_forces, dtype=float).tolist()
            self._feet[0].ApplyForceToCenter((f0x, f0z), True)
            self._feet[1].ApplyForceToCenter((f1x, f1z), True)
            self._grf = [[f0x, f0z], [f1x, f1z]]
            hm = dt / self._m_foot
            dvx[_FOOT[0]] += f0x * hm
            dvz[_FOOT[0]] += f0z * hm
            dvx[_FOOT[1]] += f1x * hm
            dvz[_FOOT[1]] += f1z * hm
        passes = POSITION_ITERATIONS if self._foot_sinks() else 0
        self._world.Step(dt, self._iterations, passes)
        px_, pz_, ang_ = self._joint_impulses()
        if self._native:
            self._contact_impulses(px_, pz_, ang_)
        out = r[:]
        inv_m, inv_i = self._inv_mass, self._inv_inertia
        for k in range(_NB):
            b = 6 * k
            vx = r[b + 3] + dvx[k] + px_[k] * inv_m[k]
            vz = r[b + 4] + dvz[k] + pz_[k] * inv_m[k]
            w = r[b + 5] + ang_[k] * inv_i[k]
            out[b:b + 6] = r[b] + dt * vx, r[b + 1] + dt * vz, r[b + 2] + dt * w, vx, vz, w
        if passes:
            change = self._position_pass_change(held)
            for j in range(_NF):
                out[j] += change[j]
        self._rows = out
        self._project()

    def _joint_impulses(self) -> tuple[list[float], list[float], list[float]]:
        """Each body's impulse (N s, world x, z) and angular impulse (N m s) from the joints over
        the last step, as Box2D solved them, applied at the float64 anchors.

        A joint's ``GetReactionForce(1)`` is its impulse P on body B (−P on A) at B's anchor,
        ``GetReactionTorque(1)`` its angular impulse; a prismatic slide's motor impulse is P
        along the axis (positive pushing the outer body out), kept for :meth:`joint_forces`.
        """
        r = self._rows
        px_, pz_, ang_ = [0.0] * _NB, [0.0] * _NB, [0.0] * _NB
        motor = []
        for joint, a, b in self._joint_bodies:
            f = _REACTION_FORCE(joint, 1.0)
            px, pz, ang = f.x, f.y, _REACTION_TORQUE(joint, 1.0)
            ka, kb = 6 * a, 6 * b
            if a == _TORSO:  # the hip: B's anchor is the torso point, c_thigh up the thigh
                arm_a = 0.0
                arm_b = (r[0] - r[kb]) * pz - (r[1] - r[kb + 1]) * px
            else:  # a slide: B's anchor is its COM; the force acts on A there too
                arm_a = (r[kb] - r[ka]) * pz - (r[kb + 1] - r[ka + 1]) * px
                arm_b = 0.0
                phi = r[ka + 2]
                motor.append(math.sin(phi) * px - math.cos(phi) * pz)
            px_[a] -= px
            pz_[a] -= pz
            px_[b] += px
            pz_[b] += pz
            ang_[a] -= arm_a + ang
            ang_[b] += arm_b + ang
        inv = 1.0 / self.dt
        # per leg knee, ankle -> knee0, knee1, ankle0, ankle1
        self._jf = [motor[0] * inv, motor[2] * inv, motor[1] * inv, motor[3] * inv]
        return px_, pz_, ang_

    def _contact_impulses(self, px_: list[float], pz_: list[float], ang_: list[float]) -> None:
        """Add each foot's contact impulse of the last step (normal and friction, Box2D's
        manifold impulses) at its contact point; the foot's GRF is that impulse / dt.

        A foot touches only the ground's top face, whose normal is the ground's (pybox2d's
        ``worldManifold`` returns a dangling copy, so it is not read); Box2D's tangent is
        cross(normal, 1) = (n_z, −n_x), the forward tangent. Box2D's contact point lies
        between the circle's surface and the face: foot − (radius + d/2)·n, d the foot point's
        height above the ground line.
        """
        grf = [[0.0, 0.0], [0.0, 0.0]]
        nx, nz = self.setup.ground.normal
        radius = self.setup.spec.foot_radius
        r = self._rows
        for i, foot in enumerate(self._feet):
            row = _FOOT[i]
            d = r[6 * row] * nx + r[6 * row + 1] * nz
            arm = -(radius + 0.5 * d)
            for edge in foot.contacts:
                c = edge.contact
                if not c.touching:
                    continue
                # the impulse acts on fixture B along the normal from A to B
                sign = 1.0 if c.fixtureB.body.type == Box2D.b2_dynamicBody else -1.0
                for point in c.manifold.points:
                    jn, jt = sign * point.normalImpulse, sign * point.tangentImpulse
                    px, pz = jn * nx + jt * nz, jn * nz - jt * nx
                    px_[row] += px
                    pz_[row] += pz
                    ang_[row] += arm * (nx * pz - nz * px)
                    grf[i][0] += px
                    grf[i][1] += pz
        inv = 1.0 / self.dt
        self._grf = [[g * inv for g in foot] for foot in grf]

    def _position_pass_change(self, held: array) -> list[float]:
        """What Box2D's position pass moved each body by in the last step (x, z, angle; 0 for
        the velocities): the bodies read back minus Box2D's own c += h·v, replayed exactly in
        float32 (a float64 product or sum of two float32 is exact; rounding it to float32 is
        the float32 operation)."""
        change = [0.0] * _NF
        for k, body in enumerate(self._bodies):
            p, v = body.position, body.linearVelocity
            b = 6 * k
            step = array("f", (self._h32 * v.x, self._h32 * v.y, self._h32 * body.angularVelocity))
            moved = array("f", (held[b] + step[0], held[b + 1] + step[1], held[b + 2] + step[2]))
            change[b:b + 3] = p.x - moved[0], p.y - moved[1], body.angle - moved[2]
        return change

    def _foot_sinks(self) -> bool:
        """Whether a native foot is deeper than ``b2_linearSlop`` in the ground: the only error
        Box2D's position pass is run for (the joints need none, see the module docstring)."""
        if not self._native:
            return False
        nx, nz = self.setup.ground.normal
        r, slop = self._rows, Box2D.b2_linearSlop
        return any(-(r[6 * f] * nx + r[6 * f + 1] * nz) > slop for f in _FOOT)

    def _place_ground(self, ox: float, oz: float, fvx: float, fvz: float) -> None:
        """The ground body under the hip (its point of the ground line nearest the hip), in the
        torso's frame, moving at −V."""
        ground = self.setup.ground
        tx, tz = ground.tangent
        along = ox * tx + oz * tz
        self._ground.transform = ((along * tx - ox, along * tz - oz), ground.slope)
        self._ground.linearVelocity = (-fvx, -fvz)
        self._ground.angularVelocity = 0.0

    def foot_grf(self) -> np.ndarray:
        """Ground force on each foot over the last step (shared: the forces given)."""
        return np.array(self._grf)

    def joint_forces(self) -> np.ndarray:
        """Each slide motor's impulse of the last step / dt (N, + pushing the outer body out)."""
        return np.array(self._jf)

    def close(self) -> None:
        self._world = None
        self._bodies = []
        self._feet = []
        self._slides = ()


__all__ = ["Box2dEngine"]
