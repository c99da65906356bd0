"""The biped as a pymunk 7 model: bodies, joints, solver settings, native contact shapes, and
batched readers of the bodies and the contacts.

Frames and units: pymunk's x, y are our x, z (the walker's plane); SI units throughout.

How every part of the spec maps onto the engine, and why: ``docs/engines/pymunk.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import pymunk
import pymunk.batch as pmbatch
from pymunk._chipmunk_cffi import ffi, lib

from bipedbench.core.spec import BipedSpec, Terrain
from bipedbench.engines.base import NativeMapping, SimSetup

#: velocity-solver (Gauss–Seidel, warm-started) iterations per step without native contact:
#: the joint tree converges far below what matters here (the slides track to ~4e-8 m;
#: 100 iterations change a 1 s walk by < 1e-7 m)
ITERATIONS = 20
#: m r²/I of a leg half per extra solver iteration (see :func:`solver_iterations`)
RATIO_PER_ITERATION = 25.0
#: iterations with native contact: a rigid touchdown's large impulse has to travel through
#: the whole chain within the step; 20 leave the slides up to 2.8e-5 m off at impacts, 100
#: keep them within 7.2e-6 m
NATIVE_ITERATIONS = 100
#: m, contact penetration pymunk leaves uncorrected (0 makes a resting contact chatter:
#: it touches one step and floats the next)
COLLISION_SLOP = 1.0e-6
#: s, time constant with which native contact removes penetration beyond the slop
PENETRATION_TAU = 0.05
#: m, half thickness of the native ground segment (its centre line lies this far below
#: the contact surface, so a foot cannot tunnel through it)
GROUND_HALF_THICKNESS = 1.0
#: m, half length of the native ground segment along the ground
GROUND_HALF_LENGTH = 1.0e3
#: shape group of the feet (shapes of one group never collide with each other)
_FEET_GROUP = 1

_INF = float("inf")
_BODY_FIELDS = (
    pmbatch.BodyFields.ANGLE | pmbatch.BodyFields.POSITION | pmbatch.BodyFields.VELOCITY
    | pmbatch.BodyFields.ANGULAR_VELOCITY
)
STRIDE = 6  #: floats per body row: angle, x, y, vx, vy, w
_ARB_FIELDS = (
    pmbatch.ArbiterFields.BODY_A_ID | pmbatch.ArbiterFields.BODY_B_ID
    | pmbatch.ArbiterFields.TOTAL_IMPULSE
)
#: body rows in the space (insertion order): torso, then per leg thigh, shank, foot
TORSO = 0
THIGH = (1, 4)
SHANK = (2, 5)
FOOT = (3, 6)
_NB = 7
NF = _NB * STRIDE  #: floats of all body rows

#: how pymunk's native contact maps the shared law's parameters
NATIVE_MAPPING = (
    NativeMapping("k", False, "rigid contact (inelastic impulses): no stiffness; "
                  f"penetration beyond collision_slop = {COLLISION_SLOP:g} m is removed "
                  f"by pseudo-velocities with time constant {PENETRATION_TAU:g} s "
                  "(collision_bias = exp(-1/tau))"),
    NativeMapping("c", False, "rigid contact: no damping (an impact stops the normal "
                  "velocity within a step or a few)"),
    NativeMapping("mu", True, "Shape.friction = mu on the foot circles, 1 on the ground "
                  "segment (pymunk multiplies them → mu); exact Coulomb"),
    NativeMapping("v_eps", False, "exact Coulomb friction in the impulse solver: no tanh "
                  "regularization, the stance foot sticks instead of creeping"),
    NativeMapping("restitution", True, "Shape.elasticity = 0 on feet and ground "
                  "(multiplied → 0)"),
    NativeMapping("law", False, "rigid contact: no normal law (Kelvin–Voigt or "
                  "Hunt–Crossley); the closest is elasticity 0"),
)


def solver_iterations(spec, base: int) -> int:
    """Gauss–Seidel iterations for this spec: ``base``, more for needle-like leg halves.

    A leg half is a rigid body whose own inertia I can be tiny next to m r², r its COM's
    lever to the hip or the foot (compass-gait: I = 2.5e-5 kg m², m r² = 0.62 kg m²,
    ratio 2.5e4; the paper's biped: ratio 3). An impulse across the leg at the hip pivot
    or the foot then mostly spins the half, and the whole leg's rotation has to be
    assembled over many sweeps, roughly ∝ the ratio: at 20 iterations the compass spec
    diverged within 1 ms of stance (a leg at 1.5 rad after 9 steps), 100 diverged later,
    300 ran with the step map still 3e-4 rad/s off the converged one (and noisy enough
    that the cycle search barely converged), 1000, 3000 and 10000 gave the same step
    to 1e-5. So ``ceil(ratio / RATIO_PER_ITERATION)`` (988 for the compass), never below
    ``base``.
    """
    (_, m1, c1, i1), (_, m2, c2, i2), (_, _, s0, _) = spec.segments()
    ratio = max(m1 * c1 * c1 / i1, m2 * (s0 - c2) ** 2 / i2)
    return max(int(base), math.ceil(ratio / RATIO_PER_ITERATION))


@dataclass(frozen=True)
class Legs:
    """A leg's bodies from :meth:`BipedSpec.segments`: masses kg, inertia kg m², lengths m along
    the leg axis from the hip."""

    m_thigh: float
    m_shank: float
    m_foot: float
    i_half: float  #: each half's inertia about its own COM
    c_thigh: float  #: thigh COM
    c_shank: float  #: shank COM at zero knee offset
    s0: float  #: foot at zero slide offsets
    #: distance of the knee anchor below the thigh COM at zero knee offset (thigh frame)
    knee_base: float
    #: distance of the foot below the shank COM at zero ankle offset (shank frame)
    ankle_base: float

    @classmethod
    def of(cls, spec: BipedSpec) -> Legs:
        (_, m_thigh, c_thigh, i_half), (_, m_shank, c_shank, _), (_, m_foot, s0, _) = (
            spec.segments()
        )
        return cls(m_thigh, m_shank, m_foot, i_half, c_thigh, c_shank, s0,
                   c_shank - c_thigh, s0 - c_shank)


@dataclass
class Model:
    """A built space and the handles the adapter drives it by."""

    space: pymunk.Space
    bodies: list[pymunk.Body]  #: in row order (:data:`TORSO`, :data:`THIGH`, …)
    feet: list[pymunk.Body]
    #: the chipmunk constraints of the slide anchors: knee0, knee1, ankle0, ankle1
    slide_ptrs: tuple[Any, Any, Any, Any]
    foot_ptrs: tuple[Any, Any]  #: the feet's chipmunk bodies
    foot_ids: tuple[int, int]  #: the feet's body ids (as the arbiters name them)


def build(setup: SimSetup, legs: Legs) -> Model:
    """A fresh space with the biped (body positions are set by the adapter)."""
    native = setup.mode == "native"
    space = pymunk.Space()
    space.gravity = (0.0, -float(setup.spec.gravity))
    space.damping = 1.0
    space.iterations = solver_iterations(
        setup.spec, NATIVE_ITERATIONS if native else ITERATIONS)
    space.sleep_time_threshold = _INF
    space.solver_mode = pymunk.SolverMode.BASELINE
    space.collision_slop = COLLISION_SLOP
    space.collision_bias = math.exp(-1.0 / PENETRATION_TAU)
    if setup.fixed_hip:
        torso = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    else:
        torso = pymunk.Body(setup.spec.torso_mass, _INF)
    space.add(torso)
    bodies = [torso]
    feet, slides = [], []
    for _leg in (0, 1):
        thigh = pymunk.Body(legs.m_thigh, legs.i_half)
        shank = pymunk.Body(legs.m_shank, legs.i_half)
        foot = pymunk.Body(legs.m_foot, _INF)
        space.add(thigh, shank, foot)
        bodies += [thigh, shank, foot]
        hip = pymunk.PivotJoint(torso, thigh, (0.0, 0.0), (0.0, legs.c_thigh))
        knee = pymunk.PivotJoint(thigh, shank, (0.0, -legs.knee_base), (0.0, 0.0))
        gear = pymunk.GearJoint(thigh, shank, 0.0, 1.0)
        ankle = pymunk.PivotJoint(shank, foot, (0.0, -legs.ankle_base), (0.0, 0.0))
        for c in (hip, knee, gear, ankle):
            c.error_bias = 0.0
            c.max_bias = _INF
            c.max_force = _INF
            c.collide_bodies = False
            space.add(c)
        feet.append(foot)
        slides.append((knee, ankle))
    if native:
        flt = pymunk.ShapeFilter(group=_FEET_GROUP)
        for foot in feet:
            circle = pymunk.Circle(foot, setup.spec.foot_radius)
            circle.friction = setup.contact.mu
            circle.elasticity = 0.0
            circle.filter = flt
            space.add(circle)
        for shape in _ground_shapes(space.static_body, setup.ground, setup.spec.foot_radius):
            shape.friction = 1.0
            shape.elasticity = 0.0
            space.add(shape)
    return Model(space, bodies, feet,
                 (slides[0][0]._constraint, slides[1][0]._constraint,
                  slides[0][1]._constraint, slides[1][1]._constraint),
                 (feet[0]._body, feet[1]._body), (feet[0].id, feet[1].id))


def _ground_shapes(static: pymunk.Body, ground: Terrain, radius: float) -> list[pymunk.Shape]:
    """The native ground's static shapes, their surface the terrain shifted by −``radius``
    (m, the foot circle's) along each piece's normal: one thick segment for a line, else one
    quadrilateral :data:`GROUND_HALF_THICKNESS` × 2 deep per piece (:meth:`Terrain.slabs`)."""
    half, thick = GROUND_HALF_LENGTH, GROUND_HALF_THICKNESS
    if ground.straight:
        nx, nz = ground.normal
        tx, tz = ground.tangent
        off = radius + thick
        cx, cz = -off * nx, -off * nz
        return [pymunk.Segment(static, (cx - half * tx, cz - half * tz),
                               (cx + half * tx, cz + half * tz), thick)]
    shapes: list[pymunk.Shape] = []
    for b in ground.slabs(radius, thick, half):
        (tx, tz), (nx, nz) = (math.cos(b.angle), math.sin(b.angle)), (-math.sin(b.angle),
                                                                     math.cos(b.angle))
        shapes.append(pymunk.Poly(static, [
            (b.cx + u * b.half_length * tx + v * b.half_thickness * nx,
             b.cz + u * b.half_length * tz + v * b.half_thickness * nz)
            for u, v in ((-1, 1), (1, 1), (1, -1), (-1, -1))]))
    return shapes


def teardown(space: pymunk.Space) -> None:
    """Empty a space (shapes, constraints, bodies) before it is dropped.

    Left to pymunk's finalizer, freeing a used space while its bodies are still referenced
    elsewhere aborted the process ("Cannot remove a body that was not added to the space",
    Munk2D cpSpace.c) in some runs; emptied explicitly it never did.
    """
    space.remove(*space.shapes, *space.constraints, *space.bodies)


class _Batched:
    """One of pymunk.batch's iterators, called directly: its record and arrays, allocated once
    and freed with the reader."""

    def __init__(self, fields, n_float: int, n_int: int, iterator: str) -> None:
        self._float = ffi.gc(lib.pmFloatArrayNew(n_float), lib.pmFloatArrayFree)
        self._int = ffi.gc(lib.pmIntArrayNew(n_int), lib.pmIntArrayFree)
        self._data = ffi.new("pmBatchedData *")
        self._data.fields = fields.value
        self._data.floatArray = self._float
        self._data.intArray = self._int
        self._fn = ffi.addressof(lib, iterator)

    def counts(self) -> tuple[memoryview, memoryview]:
        """The float and the int array's (num, max), as memoryviews: cheaper to set than cdata."""
        return (memoryview(ffi.buffer(self._float, 8)).cast("i"),
                memoryview(ffi.buffer(self._int, 8)).cast("i"))

    def elements(self) -> tuple[memoryview, memoryview, int]:
        """The float and the int array's elements, as memoryviews (cheaper to index than cdata),
        and the smaller max. A walk that ends with num below that has not moved the elements
        (pmFloatArrayPush and pmIntArrayPush grow an array by a push at num = max − 1); one that
        does needs them viewed anew."""
        fa, ia = self._float, self._int
        return (memoryview(ffi.buffer(fa.arr, 8 * fa.max)).cast("d"),
                memoryview(ffi.buffer(ia.arr, 8 * ia.max)).cast("Q"), min(fa.max, ia.max))


class BodyRows(_Batched):
    """All bodies' (angle, x, y, vx, vy, w) by pymunk.batch's body iterator."""

    def __init__(self) -> None:
        # room for every body the walk meets (the space's static body too) without growing
        super().__init__(_BODY_FIELDS, 2 * NF, 0, "pmSpaceBodyGetIteratorFuncBatched")

    def read(self, sp) -> list[float]:
        """The rows of the chipmunk space ``sp``, flattened: 7 rows of :data:`STRIDE`."""
        fa = self._float
        fa.num = 0
        lib.cpSpaceEachBody(sp, self._fn, self._data)
        return ffi.unpack(fa.arr, NF)

    def filler(self, sp) -> tuple:
        """What the adapter's per-step snapshot binds once: (the float array's (num, max), the
        body walk, ``sp``, the iterator, its record) and the array's first NF doubles as a buffer
        (never reallocated: it has room for twice the rows): walking refills it, copying the
        buffer snapshots the rows."""
        return (self.counts()[0], lib.cpSpaceEachBody, sp, self._fn, self._data), \
            ffi.buffer(self._float.arr, 8 * NF)


#: arbiter records the contact reader has room for before its arrays grow (a foot has one
#: arbiter per ground shape it touched within pymunk's collision persistence)
_ARBITERS = 32


class ContactImpulses(_Batched):
    """Each foot's ground force over the last step by pymunk.batch's arbiter iterator."""

    def __init__(self) -> None:
        super().__init__(_ARB_FIELDS, 2 * _ARBITERS, 2 * _ARBITERS,
                         "pmSpaceArbiterIteratorFuncBatched")

    def reader(self, sp) -> tuple:
        """What the adapter's per-step contact read binds once: the float array's and the int
        array's (num, max), the arbiter walk, ``sp``, the iterator, its record, the float
        array's elements (each arbiter's total impulse on its body a: a foot, circles sort
        first), the int array's (the two bodies' ids) and the num below which these two are
        valid (:meth:`_Batched.elements`; at or above it, call :meth:`reader` again)."""
        fnum, inum = self.counts()
        imp, ids, cap = self.elements()
        return (fnum, inum, lib.cpSpaceEachCachedArbiter, sp, self._fn, self._data, imp, ids,
                cap)
