"""pymunk 7 adapter (2D natively: pymunk's x, y are our x, z; SI units throughout).

Bodies, built from :meth:`BipedSpec.segments` in code: the torso (a point mass: infinite
moment, so it never rotates), per leg a thigh and a shank (each half the bar's mass with
``half_bar_inertia`` about its own COM) and a foot (a point mass: infinite moment). A leg
body's local −y axis is the leg axis, so its pymunk angle is the leg angle φ.

Joints (all pymunk constraints, ``error_bias = 0`` = full position correction every step,
``max_bias = max_force = ∞``):

* hip: ``PivotJoint(torso, thigh)`` at the torso point: passive, frictionless.
* knee: ``PivotJoint(thigh, shank)`` whose anchor on the thigh sits on the leg axis at the
  prescribed distance and is moved every step, plus ``GearJoint(thigh, shank, 0, 1)``
  holding the shank's angle to the thigh's: together a prescribed prismatic slide.
* ankle: ``PivotJoint(shank, foot)`` at the foot point, anchor on the shank's axis at the
  prescribed distance; no rotary constraint, so the leg turns freely about the foot (the
  foot's infinite moment is harmless: the pivot acts at its COM and exerts no torque).

Time stepping. ``space.step(dt)`` first moves every body with its current velocity, then
solves the velocity constraints at the new positions ("drift, then kick"). Read as
leapfrog, the velocity pymunk stores is the mid-step velocity v(t + dt/2), which makes the
scheme second order (exact in free fall) instead of first. So the adapter

* reports v(t_n) as the mean of the stored velocities before and after the last step;
* turns the state given to :meth:`set_state` into mid-step velocities with a half step
  (dt/2) taken from x0 − v0·dt/2 on the first :meth:`step`, whose forces it reuses;
* aims each slide's anchor at the program one step later than the driver's target,
  l(t_{n+2}) ≈ target_pos + target_vel·dt: the positions a step ends at were fixed by the
  previous step's velocities, so that is the value the current solve controls (aimed at
  target_pos itself, the slides lag by one step: 3.3e-5 m off on the slope walk; aimed as
  here, 2e-8 m).

Where the shared law is evaluated. A force set on a body acts only in the kick at the END
of the step, when every body is at x_{n+1} = x_n + w·dt (already fixed by the stored
velocity w = v(t_n + dt/2)). So :meth:`foot_state` returns that end-of-step foot position
and w, not the foot at t_n: the law is evaluated where and when pymunk applies it.
Evaluated at t_n instead (the foot of :meth:`get_state`), the force would act one step
late, and with the stiff regularized friction of a loaded stance foot (μ·F_n/v_eps ≈ 4e4
N·s/m on a few kg, a time constant ~dt) the delay makes the scheme ring: 0.67 mm of hip
deviation from the reference after 1 s at dt = 1e-4 and no clean first order in dt
(0.88/0.67/0.41 mm at 2e-4/1e-4/5e-5 s), against 0.81/0.34/0.18 mm with the end-of-step
evaluation, the same as MuJoCo, PyBullet and DART in the same check. (So a recorded
shared-mode GRF sample is the law at the foot one dt after the sample's state.)

Settings for SI at dt ~ 1e-4 instead of pymunk's 60 Hz game defaults: solver
``iterations`` = :data:`ITERATIONS` (:data:`NATIVE_ITERATIONS` with native contact; more for
needle-like leg halves, :func:`solver_iterations`),
``damping`` = 1 (none), sleeping off (``sleep_time_threshold`` = ∞),
``SolverMode.BASELINE`` (the reproducible scalar solver), ``collision_slop`` =
:data:`COLLISION_SLOP`, ``collision_bias`` from :data:`PENETRATION_TAU`. Forces set on a
body are cleared by every step (checked), so the foot force is set before each step.
:meth:`set_state` rebuilds the space, so no warm-start impulse or contact cache of an
earlier run leaks into the next (determinism; ~1 ms).

Per step the adapter talks to pymunk's C library directly (``pymunk._chipmunk_cffi.lib``:
``cpSpaceStep``, ``cpPivotJointSetAnchorA``, ``cpBodySetForce`` and the iterators behind
``pymunk.batch``, on the objects' ``_space``/``_body``/``_constraint`` handles): pymunk's
Python properties cost ~3 µs a call, which would triple the per-step overhead.

* Shared contact: no collision shapes at all; the given ground force is the foot body's
  ``force`` (its COM is the foot point).
* Native contact: a ``Circle`` of ``foot_radius`` on each foot (both in one shape group, so
  the feet never touch each other) against a static thick ``Segment`` whose surface is the
  ground line shifted by −foot_radius along its normal. pymunk's contact is rigid
  (inelastic impulses, penetration removed by pseudo-velocities): no stiffness, no damping.
  The pseudo-velocity moves only the foot; the ankle joint then pulls it back with a real
  velocity, so a fast penetration correction becomes real motion (with a 2 ms time
  constant the initial static sink of the stance foot launched the walker): hence the
  slow :data:`PENETRATION_TAU`.
  Friction is Coulomb with the product of both shapes' coefficients (foot μ, ground 1);
  elasticity 0 on both. GRF: each foot's arbiters' ``total_impulse`` / dt (the impulse on
  the foot).
* Joint forces: pymunk only reports constraint impulse magnitudes, so the signed slide
  forces come from each body's momentum balance over the step: the ankle's impulse on the
  foot is m_f·Δv − m_f·g·dt − (external + contact impulse), the knee's on the shank is
  m_s·Δv − m_s·g·dt + (the ankle's impulse on the foot), each projected on the leg axis
  (+ = pushing the outer body away from the hip) and divided by dt.
* ``fixed_hip``: the torso becomes a kinematic body at rest where :meth:`set_state` put
  it (its given velocity is ignored and reported as 0).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pmbatch
from pymunk._chipmunk_cffi import ffi, lib

from bipedbench.engines.base import Capability, NativeMapping, SimSetup
from bipedbench.state import NQ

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
_STRIDE = 6  #: floats per body row: angle, x, y, vx, vy, w
_ARB_FIELDS = (
    pmbatch.ArbiterFields.BODY_A_ID | pmbatch.ArbiterFields.BODY_B_ID
    | pmbatch.ArbiterFields.TOTAL_IMPULSE
)
# body rows in the space (insertion order): torso, then per leg thigh, shank, foot
_TORSO = 0
_THIGH = (1, 4)
_SHANK = (2, 5)
_FOOT = (3, 6)
_NB = 7
_NF = _NB * _STRIDE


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


class PymunkEngine:
    """The biped in pymunk; see the module docstring for every mapping."""

    name = "pymunk"
    #: foot_state() is the end-of-step position: the shared force acts one dt after the step's start
    foot_state_lag = 1.0
    capabilities = frozenset({
        Capability.SHARED_CONTACT,
        Capability.NATIVE_CONTACT,
        Capability.NO_CONTACT,
        Capability.FIXED_HIP,
        Capability.JOINT_FORCES,
        Capability.NATIVE_2D,
        Capability.DETERMINISTIC,
    })
    native_mapping = (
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

    @classmethod
    def engine_version(cls) -> str:
        return f"pymunk {pymunk.version} (chipmunk {pymunk.chipmunk_version})"

    def __init__(self, setup: SimSetup) -> None:
        self.setup = setup
        spec = setup.spec
        self.dt = float(setup.dt)
        self.g = float(spec.gravity)
        self.native = setup.mode == "native"
        self.shared = setup.mode == "shared"
        (_, m_thigh, c_thigh, i_half), (_, m_shank, c_shank, _), (_, m_foot, s0, _) = (
            spec.segments()
        )
        self.m_thigh, self.m_shank, self.m_foot = m_thigh, m_shank, m_foot
        self.i_half = i_half
        self.c_thigh, self.c_shank, self.s0 = c_thigh, c_shank, s0
        #: distance of the knee anchor below the thigh COM at zero knee offset (thigh frame)
        self.knee_base = c_shank - c_thigh
        #: distance of the foot below the shank COM at zero ankle offset (shank frame)
        self.ankle_base = s0 - c_shank
        # batch readers (pymunk.batch's iterators, called directly): one record and its
        # arrays each, allocated once and freed with the adapter
        self._bfloat = ffi.gc(lib.pmFloatArrayNew(_NF), lib.pmFloatArrayFree)
        self._bint = ffi.gc(lib.pmIntArrayNew(0), lib.pmIntArrayFree)
        self._bdata = ffi.new("pmBatchedData *")
        self._bdata.fields = _BODY_FIELDS.value
        self._bdata.floatArray = self._bfloat
        self._bdata.intArray = self._bint
        self._bfn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
        self._afloat = ffi.gc(lib.pmFloatArrayNew(8), lib.pmFloatArrayFree)
        self._aint = ffi.gc(lib.pmIntArrayNew(8), lib.pmIntArrayFree)
        self._adata = ffi.new("pmBatchedData *")
        self._adata.fields = _ARB_FIELDS.value
        self._adata.floatArray = self._afloat
        self._adata.intArray = self._aint
        self._afn = ffi.addressof(lib, "pmSpaceArbiterIteratorFuncBatched")
        self._grf = [[0.0, 0.0], [0.0, 0.0]]
        self._ext = [[0.0, 0.0], [0.0, 0.0]]  # shared foot forces of the last step
        q = np.zeros(NQ)
        q[1] = s0  # hip above a foot at the origin
        self.set_state(q, np.zeros(NQ))

    # ------------------------------------------------------------------ model
    def _teardown(self) -> None:
        """Empty the current space (shapes, constraints, bodies) before it is dropped.

        Left to pymunk's finalizer, freeing a used space while its bodies are still
        referenced elsewhere aborted the process ("Cannot remove a body that was not added
        to the space", Munk2D cpSpace.c) in some runs; emptied explicitly it never did.
        """
        space = getattr(self, "space", None)
        if space is not None:
            space.remove(*space.shapes, *space.constraints, *space.bodies)

    def _build(self) -> None:
        """A fresh space with the biped (body positions are set by :meth:`set_state`)."""
        self._teardown()
        setup = self.setup
        space = pymunk.Space()
        space.gravity = (0.0, -self.g)
        space.damping = 1.0
        space.iterations = solver_iterations(
            setup.spec, NATIVE_ITERATIONS if self.native else ITERATIONS)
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
            thigh = pymunk.Body(self.m_thigh, self.i_half)
            shank = pymunk.Body(self.m_shank, self.i_half)
            foot = pymunk.Body(self.m_foot, _INF)
            space.add(thigh, shank, foot)
            bodies += [thigh, shank, foot]
            hip = pymunk.PivotJoint(torso, thigh, (0.0, 0.0), (0.0, self.c_thigh))
            knee = pymunk.PivotJoint(thigh, shank, (0.0, -self.knee_base), (0.0, 0.0))
            gear = pymunk.GearJoint(thigh, shank, 0.0, 1.0)
            ankle = pymunk.PivotJoint(shank, foot, (0.0, -self.ankle_base), (0.0, 0.0))
            for c in (hip, knee, gear, ankle):
                c.error_bias = 0.0
                c.max_bias = _INF
                c.max_force = _INF
                c.collide_bodies = False
                space.add(c)
            feet.append(foot)
            slides.append((knee, ankle))
        if self.native:
            flt = pymunk.ShapeFilter(group=_FEET_GROUP)
            for foot in feet:
                circle = pymunk.Circle(foot, setup.spec.foot_radius)
                circle.friction = setup.contact.mu
                circle.elasticity = 0.0
                circle.filter = flt
                space.add(circle)
            nx, nz = setup.ground.normal
            tx, tz = setup.ground.tangent
            off = setup.spec.foot_radius + GROUND_HALF_THICKNESS
            cx, cz = -off * nx, -off * nz
            half = GROUND_HALF_LENGTH
            ground = pymunk.Segment(space.static_body, (cx - half * tx, cz - half * tz),
                                    (cx + half * tx, cz + half * tz), GROUND_HALF_THICKNESS)
            ground.friction = 1.0
            ground.elasticity = 0.0
            space.add(ground)
        self.space = space
        self.bodies = bodies
        self.feet = feet
        self._sp = space._space
        # anchor setters' targets, in the order knee0, knee1, ankle0, ankle1
        self._slide_ptrs = (slides[0][0]._constraint, slides[1][0]._constraint,
                            slides[0][1]._constraint, slides[1][1]._constraint)
        self._foot_ptrs = (feet[0]._body, feet[1]._body)
        self._foot_ids = (feet[0].id, feet[1].id)

    def _read(self) -> list[float]:
        """All bodies' (angle, x, y, vx, vy, w), flattened, 7 rows of 6."""
        fa = self._bfloat
        fa.num = 0
        lib.cpSpaceEachBody(self._sp, self._bfn, self._bdata)
        return ffi.unpack(fa.arr, _NF)

    def _write(self, rows: list[float], velocities: bool = True) -> None:
        for k, b in enumerate(self.bodies):
            r = rows[_STRIDE * k:_STRIDE * (k + 1)]
            b.angle = r[0]
            b.position = (r[1], r[2])
            if velocities:
                b.velocity = (r[3], r[4])
                b.angular_velocity = r[5]

    # ------------------------------------------------------------------ state
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Rebuild the space and place every body from (q, qd) exactly."""
        q = np.array(q, dtype=float)
        qd = np.array(qd, dtype=float)
        if self.setup.fixed_hip:
            qd[0] = qd[1] = 0.0
        self._build()
        x, z, vx, vz = (float(v) for v in (q[0], q[1], qd[0], qd[1]))
        rows = [0.0] * _NF
        rows[1:5] = x, z, vx, vz
        for i in (0, 1):
            phi, w = float(q[2 + i]), float(qd[2 + i])
            kn, kd = float(q[4 + i]), float(qd[4 + i])
            an, ad = float(q[6 + i]), float(qd[6 + i])
            ex, ez = math.sin(phi), -math.cos(phi)  # leg axis, hip -> foot
            px, pz = -ez, ex  # d(axis)/dphi
            for row, dist, rate, turns in (
                (_THIGH[i], self.c_thigh, 0.0, True),
                (_SHANK[i], self.c_shank + kn, kd, True),
                (_FOOT[i], self.s0 + kn + an, kd + ad, False),
            ):
                b = _STRIDE * row
                rows[b] = phi if turns else 0.0
                rows[b + 1] = x + dist * ex
                rows[b + 2] = z + dist * ez
                rows[b + 3] = vx + rate * ex + dist * w * px
                rows[b + 4] = vz + rate * ez + dist * w * pz
                rows[b + 5] = w if turns else 0.0
        self._write(rows)
        if self._read() != rows:  # the batch reader walks the bodies in insertion order
            raise RuntimeError("pymunk's batch body order differs from the insertion order")
        self._rows0 = rows  # the state at t0; its half step is pending
        self._new = rows
        self._old = rows
        self._q0 = (q, qd)
        self._fresh = True
        self._ext = [[0.0, 0.0], [0.0, 0.0]]
        self._grf = [[0.0, 0.0], [0.0, 0.0]]
        self._jf = [math.nan] * 4  # no step taken yet

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state rebuilt from the bodies: slides projected on the thigh's axis.

        Velocities are the mean of the stored (mid-step) velocities before and after the
        last step; right after :meth:`set_state` both are the given ones.
        """
        p, o = self._new, self._old
        x, z = p[1], p[2]
        vx, vz = 0.5 * (p[3] + o[3]), 0.5 * (p[4] + o[4])
        q = [x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        qd = [vx, vz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        c_shank, s0 = self.c_shank, self.s0
        for i in (0, 1):
            th, sh, ft = _STRIDE * _THIGH[i], _STRIDE * _SHANK[i], _STRIDE * _FOOT[i]
            phi = p[th]
            ex, ez = math.sin(phi), -math.cos(phi)
            kn = (p[sh + 1] - x) * ex + (p[sh + 2] - z) * ez - c_shank
            s = (p[ft + 1] - x) * ex + (p[ft + 2] - z) * ez
            kd = ((0.5 * (p[sh + 3] + o[sh + 3]) - vx) * ex
                  + (0.5 * (p[sh + 4] + o[sh + 4]) - vz) * ez)
            sd = ((0.5 * (p[ft + 3] + o[ft + 3]) - vx) * ex
                  + (0.5 * (p[ft + 4] + o[ft + 4]) - vz) * ez)
            q[2 + i], qd[2 + i] = phi, 0.5 * (p[th + 5] + o[th + 5])
            q[4 + i], qd[4 + i] = kn, kd
            q[6 + i], qd[6 + i] = s - s0 - kn, sd - kd
        return np.array(q), np.array(qd)

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The feet as the next step's force will find them (see the module docstring).

        pymunk applies a force in the kick at the END of the step, when each foot is at
        x + w·dt, already fixed by its stored velocity w = v(t + dt/2); so that position and
        that velocity are returned, and the shared law is evaluated where it acts. Right
        after :meth:`set_state` (the first step's half-kick acts at x0): the given state.
        """
        out = np.array(self.foot_state_flat()).reshape(2, 2, 2)  # one allocation for both
        return out[0], out[1]

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        p = self._new
        a, b = _STRIDE * _FOOT[0], _STRIDE * _FOOT[1]
        vax, vaz, vbx, vbz = p[a + 3], p[a + 4], p[b + 3], p[b + 4]
        if self._fresh:
            return p[a + 1], p[a + 2], p[b + 1], p[b + 2], vax, vaz, vbx, vbz
        dt = self.dt
        return (p[a + 1] + vax * dt, p[a + 2] + vaz * dt, p[b + 1] + vbx * dt,
                p[b + 2] + vbz * dt, vax, vaz, vbx, vbz)

    # ------------------------------------------------------------------ stepping
    def _aim(self, targets: list[float]) -> None:
        """Put the four slide anchors at the given (knee0, knee1, ankle0, ankle1) offsets."""
        kb, ab = self.knee_base, self.ankle_base
        k0, k1, a0, a1 = self._slide_ptrs
        set_anchor = lib.cpPivotJointSetAnchorA
        set_anchor(k0, (0.0, -(kb + targets[0])))
        set_anchor(k1, (0.0, -(kb + targets[1])))
        set_anchor(a0, (0.0, -(ab + targets[2])))
        set_anchor(a1, (0.0, -(ab + targets[3])))

    def _half_step(self, target_pos: list[float], forces: list | None) -> None:
        """v(t0) -> v(t0 + dt/2): a dt/2 step that ends at x0, then x0 restored exactly."""
        rows = self._rows0
        h = 0.5 * self.dt
        back = list(rows)
        for b in range(0, _NF, _STRIDE):
            back[b] -= rows[b + 5] * h
            back[b + 1] -= rows[b + 3] * h
            back[b + 2] -= rows[b + 4] * h
        self._write(back)
        q0 = self._q0[0]
        self._aim([0.5 * (float(q0[4 + j]) + target_pos[j]) for j in range(4)])
        if forces is not None:
            set_force = lib.cpBodySetForce
            set_force(self._foot_ptrs[0], forces[0])
            set_force(self._foot_ptrs[1], forces[1])
        self.space.step(h)
        self._write(rows, velocities=False)
        self._new = self._read()
        self._fresh = False

    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        ndarray = np.ndarray
        tp = (target_pos.tolist() if type(target_pos) is ndarray
              else np.asarray(target_pos, dtype=float).tolist())
        tv = (target_vel.tolist() if type(target_vel) is ndarray
              else np.asarray(target_vel, dtype=float).tolist())
        forces = None
        if self.shared:
            forces = ([[0.0, 0.0], [0.0, 0.0]] if foot_forces is None
                      else foot_forces.tolist() if type(foot_forces) is ndarray
                      else np.asarray(foot_forces, dtype=float).tolist())
        if self._fresh:
            self._half_step(tp, forces)
        dt = self.dt
        # the solve now fixes where the NEXT step ends: aim at the program at t + 2 dt
        # (what _aim does, inlined: this is the hot path)
        kb, ab = self.knee_base, self.ankle_base
        k0, k1, a0, a1 = self._slide_ptrs
        set_anchor = lib.cpPivotJointSetAnchorA
        set_anchor(k0, (0.0, -(kb + (tp[0] + dt * tv[0]))))
        set_anchor(k1, (0.0, -(kb + (tp[1] + dt * tv[1]))))
        set_anchor(a0, (0.0, -(ab + (tp[2] + dt * tv[2]))))
        set_anchor(a1, (0.0, -(ab + (tp[3] + dt * tv[3]))))
        if forces is not None:
            set_force = lib.cpBodySetForce
            set_force(self._foot_ptrs[0], forces[0])
            set_force(self._foot_ptrs[1], forces[1])
            self._ext = forces
        lib.cpSpaceStep(self._sp, dt)
        self._old = self._new
        self._new = self._read()
        self._jf = None
        if self.native:
            self._read_contacts()

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-chipmunk loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: the four slide anchors aimed as in ``step``; in shared mode both feet's
        position and velocity from ``cpBodyGetPosition``/``cpBodyGetVelocity``, the shared
        law at the end-of-step foot (as :meth:`foot_state`; its effective masses refreshed
        once per recorded sample from the bodies, as the driver does) and ``cpBodySetForce``; then
        ``cpSpaceStep``. The first step after :meth:`set_state` (its half step) and the last
        one go through :meth:`step` (the last one so that ``get_state`` has the body rows
        before and after it). No recording, no checks.
        """
        from bipedbench.contact import ContactLaw, sample_every

        if n_steps <= 0:
            return
        setup = self.setup
        law = ContactLaw(setup.contact, setup.ground, setup.dt, setup.spec) if self.shared else None
        every = sample_every(setup.dt)  # the law's per-sample update, as in the driver
        if law is not None and law.gated:  # the stateful touchdown rule: the law's own entry
            law.drive(self, targets_pos[:n_steps], targets_vel[:n_steps], every)
            return

        def harness_step(n: int) -> None:
            forces = None
            if law is not None:
                if n % every == 0:
                    law.update_state(self.get_state()[0])
                forces = np.zeros((2, 2))
                law.feet(*self.foot_state(), forces)
            self.step(targets_pos[n], targets_vel[n], forces)

        tps, tvs = targets_pos.tolist(), targets_vel.tolist()
        first, last = 0, n_steps - 1
        if self._fresh:  # the half step
            harness_step(0)
            first = 1
        if first > last:
            return
        dt, space = self.dt, self._sp
        kb, ab = self.knee_base, self.ankle_base
        k0, k1, a0, a1 = self._slide_ptrs
        set_anchor, space_step = lib.cpPivotJointSetAnchorA, lib.cpSpaceStep
        if not self.shared:
            for n in range(first, last):
                t0, t1, t2, t3 = tps[n]
                d0, d1, d2, d3 = tvs[n]
                set_anchor(k0, (0.0, -(kb + (t0 + dt * d0))))
                set_anchor(k1, (0.0, -(kb + (t1 + dt * d1))))
                set_anchor(a0, (0.0, -(ab + (t2 + dt * d2))))
                set_anchor(a1, (0.0, -(ab + (t3 + dt * d3))))
                space_step(space, dt)
        else:
            force, update, read, state = law.force, law.update_state, self._read, self.get_state
            f0p, f1p = self._foot_ptrs
            get_pos, get_vel, set_force = lib.cpBodyGetPosition, lib.cpBodyGetVelocity, \
                lib.cpBodySetForce
            for n in range(first, last):
                t0, t1, t2, t3 = tps[n]
                d0, d1, d2, d3 = tvs[n]
                set_anchor(k0, (0.0, -(kb + (t0 + dt * d0))))
                set_anchor(k1, (0.0, -(kb + (t1 + dt * d1))))
                set_anchor(a0, (0.0, -(ab + (t2 + dt * d2))))
                set_anchor(a1, (0.0, -(ab + (t3 + dt * d3))))
                if n % every == 0:  # the sample's positions (get_state's q reads only _new)
                    self._new = read()
                    update(state()[0])
                pa, va, pb, vb = get_pos(f0p), get_vel(f0p), get_pos(f1p), get_vel(f1p)
                vax, vay, vbx, vby = va.x, va.y, vb.x, vb.y
                f0x, f0z, _ = force(pa.x + vax * dt, pa.y + vay * dt, vax, vay)
                f1x, f1z, _ = force(pb.x + vbx * dt, pb.y + vby * dt, vbx, vby, 1)
                set_force(f0p, (f0x, f0z))
                set_force(f1p, (f1x, f1z))
                space_step(space, dt)
        self._new = self._read()
        harness_step(last)

    def _read_contacts(self) -> None:
        """Each foot's contact impulse of the last step / dt (the arbiters' total impulse)."""
        fa, ia = self._afloat, self._aint
        fa.num = 0
        ia.num = 0
        lib.cpSpaceEachCachedArbiter(self._sp, self._afn, self._adata)
        g0x = g0z = g1x = g1z = 0.0
        n = ia.num // 2
        if n:
            ids = ffi.unpack(ia.arr, 2 * n)
            imp = ffi.unpack(fa.arr, 2 * n)
            f0, f1 = self._foot_ids
            inv = 1.0 / self.dt
            for k in range(n):
                a, b = ids[2 * k], ids[2 * k + 1]
                # total_impulse is the impulse on body a (a foot: circles sort first)
                if a == f0 or a == f1:
                    sign = inv
                elif b == f0 or b == f1:
                    a, sign = b, -inv
                else:
                    continue
                if a == f0:
                    g0x += sign * imp[2 * k]
                    g0z += sign * imp[2 * k + 1]
                else:
                    g1x += sign * imp[2 * k]
                    g1z += sign * imp[2 * k + 1]
        self._grf = [[g0x, g0z], [g1x, g1z]]

    def foot_grf(self) -> np.ndarray:
        """Ground force on each foot over the last step (shared: the forces given)."""
        return np.array(self._ext if self.shared else self._grf, dtype=float)

    def joint_forces(self) -> np.ndarray:
        """Signed slide forces from the momentum balance of shank and foot over the step.

        Each step's constraint impulses act in its kick, i.e. at the step's end; the GRF of
        the same step (given or native) is the one they balance. NaN before any step.
        """
        if self._jf is not None:
            return np.array(self._jf)
        inv, g = 1.0 / self.dt, self.g
        p, o = self._new, self._old
        ext = self._ext if self.shared else self._grf if self.native else None
        out = [0.0, 0.0, 0.0, 0.0]
        mf, ms = self.m_foot, self.m_shank
        for i in (0, 1):
            phi = p[_STRIDE * _THIGH[i]]
            ex, ez = math.sin(phi), -math.cos(phi)
            ft, sh = _STRIDE * _FOOT[i], _STRIDE * _SHANK[i]
            # the ankle's force on the foot
            fx = mf * (p[ft + 3] - o[ft + 3]) * inv
            fz = mf * ((p[ft + 4] - o[ft + 4]) * inv + g)
            if ext is not None:
                fx -= ext[i][0]
                fz -= ext[i][1]
            # the knee's force on the shank (the ankle pulls the shank by -f)
            kx = ms * (p[sh + 3] - o[sh + 3]) * inv + fx
            kz = ms * ((p[sh + 4] - o[sh + 4]) * inv + g) + fz
            out[2 + i] = fx * ex + fz * ez
            out[i] = kx * ex + kz * ez
        self._jf = out
        return np.array(out)

    def close(self) -> None:
        self._teardown()
        self.space = None  # type: ignore[assignment]
        self._sp = None
        self.bodies = []
