"""pymunk 7 adapter: the model (:mod:`bipedbench.engines.pymunk_model`) stepped, its state read
back and the shared law's force applied where pymunk applies it (at the end of the step).

Frames and units: pymunk's x, y are our x, z; SI units throughout. Body rows are (angle rad,
x, y m, vx, vy m/s, w rad/s), in the model's insertion order.

How every part of the spec maps onto the engine, and why: ``docs/engines/pymunk.md``.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import lib

from bipedbench.core.state import NQ
from bipedbench.engines.base import AdapterBase, Capability, SimSetup
from bipedbench.engines.pymunk_model import (
    FOOT,
    NATIVE_MAPPING,
    NF,
    SHANK,
    STRIDE,
    THIGH,
    BodyRows,
    ContactImpulses,
    Legs,
    build,
    teardown,
)

#: the body rows as raw doubles (:meth:`PymunkEngine._snapshot`), decoded
_ROWS = struct.Struct(f"{NF}d")
#: from the raw rows: (x, y, vx, vy) of foot 0, then of foot 1
_FEET = struct.Struct(f"{(STRIDE * FOOT[0] + 1) * 8}x4d{(STRIDE * (FOOT[1] - FOOT[0]) - 4) * 8}x4d")
#: from the raw rows: the torso's (x, y, vx, vy); its (vx, vy)
_TORSO, _TORSO_V = struct.Struct("8x4d"), struct.Struct("24x2d")
#: byte offset of each leg's rows (thigh, shank, foot: consecutive) in the raw rows
_LEG_AT = tuple(8 * STRIDE * THIGH[i] for i in (0, 1))
#: from a leg's rows: the thigh's angle and w, the shank's and the foot's (x, y, vx, vy); the
#: thigh's w, the shank's and the foot's (vx, vy)
_LEG, _LEG_V = struct.Struct("d32xd8x4d16x4d"), struct.Struct("40xd24x2d32x2d")
#: from a leg's rows: the thigh's angle, the shank's and the foot's (vx, vy); those velocities
_LEG_JF, _LEG_JF_V = struct.Struct("d64x2d32x2d"), struct.Struct("72x2d32x2d")


class PymunkEngine(AdapterBase):
    """The biped in pymunk; every mapping: docs/engines/pymunk.md."""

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
        Capability.NATIVE_TERRAIN,
    })
    native_mapping = NATIVE_MAPPING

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
        self.legs = Legs.of(spec)
        self._rows = BodyRows()
        self._contacts = ContactImpulses() if self.native else None
        #: (F0x, F0z, F1x, F1z) N of the last step: the native contact's, the shared forces given
        self._grf = self._ext = (0.0, 0.0, 0.0, 0.0)
        q = np.zeros(NQ)
        q[1] = self.legs.s0  # hip above a foot at the origin
        self.set_state(q, np.zeros(NQ))

    # ------------------------------------------------------------------ model
    def _teardown(self) -> None:
        """Empty the current space before it is dropped (see :func:`.pymunk_model.teardown`)."""
        space = getattr(self, "space", None)
        if space is not None:
            teardown(space)

    def _build(self) -> None:
        """A fresh space with the biped (body positions are set by :meth:`set_state`)."""
        self._teardown()
        model = build(self.setup, self.legs)
        self.space = model.space
        self.bodies = model.bodies
        self.feet = model.feet
        self._sp = model.space._space
        # anchor setters' targets, in the order knee0, knee1, ankle0, ankle1
        self._slide_ptrs = model.slide_ptrs
        self._foot_ptrs = model.foot_ptrs
        self._foot_ids = model.foot_ids
        self._fill, self._rows_raw = self._rows.filler(self._sp)
        if self._contacts is not None:
            self._arbiters = (*self._contacts.reader(self._sp), *self._foot_ids, 1.0 / self.dt)
        #: what :meth:`step_flat` needs, bound once
        self._hot = (self.dt, self.legs.knee_base, self.legs.ankle_base, *self._slide_ptrs,
                     lib.cpPivotJointSetAnchorA, lib.cpBodySetForce, *self._foot_ptrs,
                     lib.cpSpaceStep, *self._fill, self._rows_raw)

    def _read(self) -> list[float]:
        """All bodies' (angle, x, y, vx, vy, w), flattened, 7 rows of 6."""
        return self._rows.read(self._sp)

    def _snapshot(self) -> bytes:
        """:meth:`_read`'s rows as raw doubles (:data:`_ROWS` decodes them): a copy of the batch
        buffer, which the per-step loop keeps instead of 42 float objects."""
        num, each, sp, fn, data = self._fill
        num[0] = 0
        each(sp, fn, data)
        return self._rows_raw[:]

    def _write(self, rows: list[float], velocities: bool = True) -> None:
        for k, b in enumerate(self.bodies):
            r = rows[STRIDE * k:STRIDE * (k + 1)]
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
        rows = [0.0] * NF
        rows[1:5] = x, z, vx, vz
        for i in (0, 1):
            phi, w = float(q[2 + i]), float(qd[2 + i])
            kn, kd = float(q[4 + i]), float(qd[4 + i])
            an, ad = float(q[6 + i]), float(qd[6 + i])
            ex, ez = math.sin(phi), -math.cos(phi)  # leg axis, hip -> foot
            px, pz = -ez, ex  # d(axis)/dphi
            for row, dist, rate, turns in (
                (THIGH[i], self.legs.c_thigh, 0.0, True),
                (SHANK[i], self.legs.c_shank + kn, kd, True),
                (FOOT[i], self.legs.s0 + kn + an, kd + ad, False),
            ):
                b = STRIDE * row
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
        self._new = self._old = _ROWS.pack(*rows)  # raw rows after / before the last step
        self._q0 = (q, qd)
        self._fresh = True
        self._grf = self._ext = (0.0, 0.0, 0.0, 0.0)
        self._jf = [math.nan] * 4  # no step taken yet

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state rebuilt from the bodies: slides projected on the thigh's axis.

        Velocities are the mean of the stored (mid-step) velocities before and after the
        last step; right after :meth:`set_state` both are the given ones.
        """
        new, old = self._new, self._old
        x, z, vnx, vnz = _TORSO.unpack_from(new)
        vox, voz = _TORSO_V.unpack_from(old)
        vx, vz = 0.5 * (vnx + vox), 0.5 * (vnz + voz)
        q = [x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        qd = [vx, vz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        c_shank, s0 = self.legs.c_shank, self.legs.s0
        for i, at in enumerate(_LEG_AT):
            phi, w, shx, shy, shvx, shvy, ftx, fty, ftvx, ftvy = _LEG.unpack_from(new, at)
            wo, shvxo, shvyo, ftvxo, ftvyo = _LEG_V.unpack_from(old, at)
            ex, ez = math.sin(phi), -math.cos(phi)
            kn = (shx - x) * ex + (shy - z) * ez - c_shank
            s = (ftx - x) * ex + (fty - z) * ez
            kd = (0.5 * (shvx + shvxo) - vx) * ex + (0.5 * (shvy + shvyo) - vz) * ez
            sd = (0.5 * (ftvx + ftvxo) - vx) * ex + (0.5 * (ftvy + ftvyo) - vz) * ez
            q[2 + i], qd[2 + i] = phi, 0.5 * (w + wo)
            q[4 + i], qd[4 + i] = kn, kd
            q[6 + i], qd[6 + i] = s - s0 - kn, sd - kd
        return np.array(q), np.array(qd)

    def foot_state_flat(self) -> tuple[float, ...]:
        """The feet as the next step's force will find them, as 8 plain floats (p0x, p0z, p1x,
        p1z, v0x, v0z, v1x, v1z; docs/engines/pymunk.md).

        pymunk applies a force in the kick at the END of the step, when each foot is at
        x + w·dt, already fixed by its stored velocity w = v(t + dt/2); so that position and
        that velocity are returned, and the shared law is evaluated where it acts. Right
        after :meth:`set_state` (the first step's half-kick acts at x0): the given state.
        """
        pax, paz, vax, vaz, pbx, pbz, vbx, vbz = _FEET.unpack_from(self._new)
        if self._fresh:
            return pax, paz, pbx, pbz, vax, vaz, vbx, vbz
        dt = self.dt
        return (pax + vax * dt, paz + vaz * dt, pbx + vbx * dt, pbz + vbz * dt,
                vax, vaz, vbx, vbz)

    # ------------------------------------------------------------------ stepping
    def _aim(self, targets: list[float]) -> None:
        """Put the four slide anchors at the given (knee0, knee1, ankle0, ankle1) offsets."""
        kb, ab = self.legs.knee_base, self.legs.ankle_base
        k0, k1, a0, a1 = self._slide_ptrs
        set_anchor = lib.cpPivotJointSetAnchorA
        set_anchor(k0, (0.0, -(kb + targets[0])))
        set_anchor(k1, (0.0, -(kb + targets[1])))
        set_anchor(a0, (0.0, -(ab + targets[2])))
        set_anchor(a1, (0.0, -(ab + targets[3])))

    def _half_step(self, target_pos: list[float], forces: tuple[float, ...] | None) -> None:
        """v(t0) -> v(t0 + dt/2): a dt/2 step that ends at x0, then x0 restored exactly."""
        rows = self._rows0
        h = 0.5 * self.dt
        back = list(rows)
        for b in range(0, NF, STRIDE):
            back[b] -= rows[b + 5] * h
            back[b + 1] -= rows[b + 3] * h
            back[b + 2] -= rows[b + 4] * h
        self._write(back)
        q0 = self._q0[0]
        self._aim([0.5 * (float(q0[4 + j]) + target_pos[j]) for j in range(4)])
        if forces is not None:
            set_force = lib.cpBodySetForce
            set_force(self._foot_ptrs[0], (forces[0], forces[1]))
            set_force(self._foot_ptrs[1], (forces[2], forces[3]))
        self.space.step(h)
        self._write(rows, velocities=False)
        self._new = self._snapshot()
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
            forces = ((0.0, 0.0, 0.0, 0.0) if foot_forces is None
                      else tuple(np.asarray(foot_forces, dtype=float).ravel().tolist()))
        self.step_flat(tp, tv, forces)

    def step_flat(self, tp: list[float], tv: list[float],
                  forces: tuple[float, float, float, float] | None) -> None:
        """:meth:`step` on plain floats (the driver's fast path): the slide targets ``tp`` m and
        ``tv`` m/s; in shared mode the foot forces (F0x, F0z, F1x, F1z) N, else None. With native
        contact it also reads the step's ground forces (:meth:`foot_grf`)."""
        if self._fresh:
            self._half_step(tp, forces)
        (dt, kb, ab, k0, k1, a0, a1, set_anchor, set_force, f0p, f1p, space_step,
         num, each, sp, fn, data, raw) = self._hot
        # the solve now fixes where the NEXT step ends: aim at the program at t + 2 dt
        # (what _aim does, inlined: this is the hot path)
        set_anchor(k0, (0.0, -(kb + (tp[0] + dt * tv[0]))))
        set_anchor(k1, (0.0, -(kb + (tp[1] + dt * tv[1]))))
        set_anchor(a0, (0.0, -(ab + (tp[2] + dt * tv[2]))))
        set_anchor(a1, (0.0, -(ab + (tp[3] + dt * tv[3]))))
        if forces is not None:
            f0x, f0z, f1x, f1z = self._ext = forces
            set_force(f0p, (f0x, f0z))
            set_force(f1p, (f1x, f1z))
        space_step(sp, dt)
        self._old = self._new
        num[0] = 0  # _snapshot, inlined
        each(sp, fn, data)
        self._new = raw[:]
        self._jf = None
        if not self.native:
            return
        # each foot's ground force: its arbiters' total impulse / dt (ContactImpulses.reader),
        # the arrays read element by element (a step has 0 to 2 arbiters; unpacking costs more)
        fnum, inum, each, sp, fn, data, imp, ids, cap, f0, f1, inv = self._arbiters
        fnum[0] = inum[0] = 0
        each(sp, fn, data)
        g0x = g0z = g1x = g1z = 0.0
        n = inum[0]
        if n >= cap:  # the arrays grew (moved): view them anew
            self._arbiters = (*self._contacts.reader(sp), f0, f1, inv)  # type: ignore[union-attr]
            imp, ids = self._arbiters[6:8]
        for k in range(0, n, 2):
            a = ids[k]  # total_impulse is the impulse on body a (a foot: circles sort first)
            if a == f0:
                g0x += inv * imp[k]
                g0z += inv * imp[k + 1]
            elif a == f1:
                g1x += inv * imp[k]
                g1z += inv * imp[k + 1]
            else:
                b = ids[k + 1]
                if b == f0:
                    g0x += -inv * imp[k]
                    g0z += -inv * imp[k + 1]
                elif b == f1:
                    g1x += -inv * imp[k]
                    g1z += -inv * imp[k + 1]
        self._grf = (g0x, g0z, g1x, g1z)

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-chipmunk loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: the four slide anchors aimed as in ``step``; in shared mode both feet's
        position and velocity from the batch body reader into its buffer (decoded in place;
        cheaper than ``cpBodyGetPosition``/``cpBodyGetVelocity``), the shared law at the
        end-of-step foot (as :meth:`foot_state`; its effective masses refreshed once per
        recorded sample from the bodies, as the driver does) and ``cpBodySetForce``; then
        ``cpSpaceStep``. The first step after :meth:`set_state` (its half step) and the last
        one go through :meth:`step` (the last one so that ``get_state`` has the body rows
        before and after it). No recording, no checks.
        """
        if n_steps <= 0:
            return
        law, every = None, 1
        if self.shared:
            bare = self.bare_law(n_steps, targets_pos, targets_vel)
            if bare is None:
                return
            law, every = bare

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
        kb, ab = self.legs.knee_base, self.legs.ankle_base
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
            force, update, state = law.force, law.update_state, self.get_state
            f0p, f1p = self._foot_ptrs
            set_force, feet, raw = lib.cpBodySetForce, _FEET.unpack_from, self._rows_raw
            num, each, sp, fn, data = self._fill
            for n in range(first, last):
                t0, t1, t2, t3 = tps[n]
                d0, d1, d2, d3 = tvs[n]
                set_anchor(k0, (0.0, -(kb + (t0 + dt * d0))))
                set_anchor(k1, (0.0, -(kb + (t1 + dt * d1))))
                set_anchor(a0, (0.0, -(ab + (t2 + dt * d2))))
                set_anchor(a1, (0.0, -(ab + (t3 + dt * d3))))
                num[0] = 0
                each(sp, fn, data)
                if n % every == 0:  # the sample's positions (get_state's q reads only _new)
                    self._new = raw[:]
                    update(state()[0])
                pax, pay, vax, vay, pbx, pby, vbx, vby = feet(raw)
                f0x, f0z, _ = force(pax + vax * dt, pay + vay * dt, vax, vay)
                f1x, f1z, _ = force(pbx + vbx * dt, pby + vby * dt, vbx, vby, 1)
                set_force(f0p, (f0x, f0z))
                set_force(f1p, (f1x, f1z))
                space_step(space, dt)
        self._new = self._snapshot()
        harness_step(last)

    def foot_grf(self) -> np.ndarray:
        """Ground force on each foot over the last step (shared: the forces given)."""
        return np.array(self._ext if self.shared else self._grf, dtype=float).reshape(2, 2)

    def foot_grf_flat(self) -> tuple[float, float, float, float]:
        """:meth:`foot_grf` as (F0x, F0z, F1x, F1z) N (the driver's fast path)."""
        return self._ext if self.shared else self._grf

    def joint_forces(self) -> np.ndarray:
        """Signed slide forces from the momentum balance of shank and foot over the step.

        Each step's constraint impulses act in its kick, i.e. at the step's end; the GRF of
        the same step (given or native) is the one they balance. NaN before any step.
        """
        if self._jf is not None:
            return np.array(self._jf)
        inv, g = 1.0 / self.dt, self.g
        new, old = self._new, self._old
        ext = self._ext if self.shared else self._grf if self.native else None
        out = [0.0, 0.0, 0.0, 0.0]
        mf, ms = self.legs.m_foot, self.legs.m_shank
        for i, at in enumerate(_LEG_AT):
            phi, svx, svy, fvx, fvy = _LEG_JF.unpack_from(new, at)
            svxo, svyo, fvxo, fvyo = _LEG_JF_V.unpack_from(old, at)
            ex, ez = math.sin(phi), -math.cos(phi)
            # the ankle's force on the foot
            fx = mf * (fvx - fvxo) * inv
            fz = mf * ((fvy - fvyo) * inv + g)
            if ext is not None:
                fx -= ext[2 * i]
                fz -= ext[2 * i + 1]
            # the knee's force on the shank (the ankle pulls the shank by -f)
            kx = ms * (svx - svxo) * inv + fx
            kz = ms * ((svy - svyo) * inv + g) + fz
            out[2 + i] = fx * ex + fz * ez
            out[i] = kx * ex + kz * ez
        self._jf = out
        return np.array(out)

    def close(self) -> None:
        self._teardown()
        self.space = None  # type: ignore[assignment]
        self._sp = None
        self.bodies = []
