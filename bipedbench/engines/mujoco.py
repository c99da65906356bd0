"""MuJoCo adapter (MuJoCo 4, ``discrete`` integrator, one MjModel/MjData per adapter): the
model of :func:`bipedbench.export.mjcf.to_mjcf`, its slides held by joint equality rows, the
shared law's forces in ``xfrc_applied``, native contact by floor–foot pairs.

How every part of the spec maps onto the engine, and why: ``docs/engines/mujoco.md``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import mujoco
import numpy as np

from bipedbench.core.errors import Unsupported
from bipedbench.core.state import NQ, Q_NAMES, X, Z, feet_flat
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup
from bipedbench.export.mjcf import (
    CONTACT_IMPEDANCE,
    SLIDES,
    NativeContact,
    foot_inv_weight,
    native_contact_params,
    to_mjcf,
)


class MujocoEngine(AdapterBase):
    """The biped in MuJoCo; every mapping: docs/engines/mujoco.md."""

    name: ClassVar[str] = "mujoco"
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
            "pair solref[0] = −k·Â with solimp d0 = d_width = 1e-4 (MuJoCo's minimum "
            "impedance). Direct solref is a stiffness per unit (approximate) effective mass, "
            "but as d → 0 the row force tends to (stiffness·δ − damping·v_n)/Â, and Â is the "
            "compiler's approximate diagonal frozen at qpos0 (body_invweight0 of the foot: "
            "0.360 1/kg for the default spec, 0.359 with a fixed hip; diagexact off), a model "
            "constant, not the configuration's effective mass: so this is k in N/m (measured "
            "static stiffness 2.0003e5 for 2e5). Evaluated at the end of the step (discrete "
            "integrator: backward-Euler Kelvin–Voigt); refsafe off so the row is as authored; "
            "geom/pair margin and gap 0 (contact only when penetrating). Holds only because "
            "nothing enters the integrator's effective metric (slides are equality rows, no "
            "servo gains, joint damping or armature): those would rescale Â.",
        ),
        NativeMapping(
            "c", True,
            "pair solref[1] = −c·Â (same conversion as k): N s/m on the normal velocity at the "
            "end of the step; the unilateral cone keeps the normal force ≥ 0 (never pulls), as "
            "the shared law's max(0, ·)",
        ),
        NativeMapping(
            "mu", True,
            "pair friction = (mu, mu, 0, 0, 0), condim 3, elliptic cone: Coulomb limit "
            "|F_t| ≤ mu·F_n. Acts at the sphere's contact point, foot_radius below the foot "
            "point and rolling with the leg: the tangential force has a lever arm s + r about "
            "the hip and the slip velocity is v_foot,t + r·dφ/dt (the shared law: s and v_foot,t). "
            "Not expressible: while sliding, MuJoCo's soft cone projects the friction demand "
            "onto the cone in the regulariser's metric, which raises the normal force above "
            "k·δ − c·v_n (the swing foot scuffing in at 1.5 m/s: 5.2 kN on the first step vs "
            "1.7 kN for the shared law; impratio 1 would give 3.0 kN but let a stance foot creep "
            "at cm/s, see v_eps)",
        ),
        NativeMapping(
            "v_eps", False,
            "no tanh: inside the cone the friction rows are a viscous damper, "
            "F_t = −c_t·v_t (end of step), c_t = impratio·(c + h·k + d/(h·Â)); impratio is set "
            "so that c_t = mu·BW/v_eps, the tanh law's slope at v_t = 0 for F_n = body weight "
            "(other loads: same slope, so stiffer than tanh below BW, softer above; saturation "
            "at |v_t| = mu·F_n/c_t, linear-then-capped instead of tanh); solreffriction damping "
            "≫ 1/h so the rows' reference is 'stop within the step'",
        ),
        NativeMapping(
            "restitution", True,
            "no coefficient: the impact follows from the same spring–damper and the "
            "unilateral cone, as in the shared law (refsafe off: no row is replaced by "
            "MuJoCo's zero-restitution row)",
        ),
        NativeMapping(
            "law", False,
            "Kelvin–Voigt only: the soft constraint's reference acceleration is linear in δ and "
            "v_n (solref = (−k, −c)), so law = hunt-crossley has no native counterpart and the "
            "native contact runs the Kelvin–Voigt law with the scenario's c; no d",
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
                setup.contact, spec.body_weight, foot_inv_weight(spec, setup.dt, setup.fixed_hip),
                setup.dt,
            )
        self.xml = to_mjcf(
            spec, setup.ground, setup.mode, setup.dt, setup.fixed_hip,
            contact=setup.contact, native=self.native,
        )
        m = mujoco.MjModel.from_xml_string(self.xml)
        d = mujoco.MjData(m)
        self.model, self.data = m, d
        self._s0 = spec.foot_offset

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        first = 2 if self._fixed else 0
        self._first = first
        self._qadr = np.array([m.jnt_qposadr[jid(n)] for n in Q_NAMES[first:]], dtype=np.intp)
        self._vadr = np.array([m.jnt_dofadr[jid(n)] for n in Q_NAMES[first:]], dtype=np.intp)
        layout = [2, 5, 3, 6, 4, 7] if not self._fixed else [0, 3, 1, 4, 2, 5]
        layout = ([0, 1] + layout) if not self._fixed else layout
        if self._qadr.tolist() != layout or self._vadr.tolist() != layout:
            raise RuntimeError(f"unexpected MuJoCo qpos layout {self._qadr.tolist()}")
        self._slide_qadr = np.array([m.jnt_qposadr[jid(n)] for n in SLIDES], dtype=np.intp)
        for i, n in enumerate(SLIDES):
            eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"eq_{n}")
            if eq != i or m.eq_obj1id[eq] != jid(n) or m.eq_obj2id[eq] != -1:
                raise RuntimeError(f"MuJoCo equality order broken at {n}")
        if self._native_mode:
            foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "foot0")
            got = m.body_invweight0[foot, 0]
            if abs(got - self.native.inv_weight) > 1e-12 * got:
                raise RuntimeError(f"MuJoCo foot invweight {got} != probe {self.native.inv_weight}")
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
        self._target = m.eq_data[:, 0]  # view: a0 of each slide's equality row
        if not np.shares_memory(self._target, m.eq_data):
            raise RuntimeError("MuJoCo eq_data view is not a view")
        self._grf = np.zeros((2, 2))
        self._hip = np.zeros(2)
        self.set_state(np.zeros(NQ), np.zeros(NQ))
        eq_rows = d.efc_type[:4].tolist(), d.efc_id[:4].tolist()
        if eq_rows != ([int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)] * 4, [0, 1, 2, 3]):
            raise RuntimeError(f"MuJoCo slide rows are not efc rows 0-3: {eq_rows}")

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
        self._target[:] = d.qpos[self._slide_qadr]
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

    def foot_state_flat(self) -> tuple[float, ...]:
        """``foot_state()`` as 8 plain floats (p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)."""
        # same kinematics as bipedbench.core.state.foot_kinematics, on plain floats (fast);
        # MuJoCo's own xpos would be one step stale after mj_step
        d = self.data
        if self._fixed:
            x, z = self._hip.tolist()
            xd = zd = 0.0
            p0, k0, a0, p1, k1, a1 = d.qpos.tolist()
            pd0, kd0, ad0, pd1, kd1, ad1 = d.qvel.tolist()
        else:
            x, z, p0, k0, a0, p1, k1, a1 = d.qpos.tolist()
            xd, zd, pd0, kd0, ad0, pd1, kd1, ad1 = d.qvel.tolist()
        s0 = self._s0
        return feet_flat(x, z, p0, p1, s0 + k0 + a0, s0 + k1 + a1,
                         xd, zd, pd0, pd1, kd0 + ad0, kd1 + ad1)

    # --- stepping ----------------------------------------------------------------------
    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None:
        self._target[:] = target_pos
        if self._shared:
            self._xfrc[:] = foot_forces  # kept by MuJoCo: it is also foot_grf()
        mujoco.mj_step(self.model, self.data)

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None:
        """The tightest raw-MuJoCo loop of the same work as ``step`` (the speed benchmark's floor).

        Per step: the slide targets into ``eq_data``, in shared mode the foot state from
        qpos/qvel on plain floats, the shared law on it (its effective masses refreshed once
        per recorded sample, as the driver does) and the forces into ``xfrc_applied``, then
        ``mj_step``. No recording, no checks, no per-step copies.
        """
        if self._fixed:
            raise Unsupported("bare_loop: not for a fixed hip (the bench runs free walkers)")
        m, d = self.model, self.data
        mj_step = mujoco.mj_step
        target = self._target
        if not self._shared:
            for n in range(n_steps):
                target[:] = targets_pos[n]
                mj_step(m, d)
            return
        bare = self.bare_law(n_steps, targets_pos, targets_vel)
        if bare is None:
            return
        law, every = bare
        force, update = law.force, law.update_state
        qpos, qvel, xfrc = d.qpos, d.qvel, self._xfrc
        s0, sin, cos = self._s0, math.sin, math.cos
        for n in range(n_steps):
            x, z, p0, k0, a0, p1, k1, a1 = qpos.tolist()
            if n % every == 0:
                update((x, z, p0, p1, k0, k1, a0, a1))
            xd, zd, pd0, kd0, ad0, pd1, kd1, ad1 = qvel.tolist()
            s, sd, sp, cp = s0 + k0 + a0, kd0 + ad0, sin(p0), cos(p0)
            t, td, sq, cq = s0 + k1 + a1, kd1 + ad1, sin(p1), cos(p1)
            f0 = force(x + s * sp, z - s * cp, xd + sd * sp + s * cp * pd0,
                       zd - sd * cp + s * sp * pd0)
            f1 = force(x + t * sq, z - t * cq, xd + td * sq + t * cq * pd1,
                       zd - td * cq + t * sq * pd1, 1)
            xfrc[0, 0], xfrc[0, 1], xfrc[1, 0], xfrc[1, 1] = f0[0], f0[1], f1[0], f1[1]
            target[:] = targets_pos[n]
            mj_step(m, d)

    def foot_grf(self) -> np.ndarray:
        if self._native_mode:
            return self._sensor.copy()
        if self._shared:
            return self._xfrc.copy()  # the forces given to the last step (zero after set_state)
        return self._grf.copy()

    def joint_forces(self) -> np.ndarray:
        return self.data.efc_force[0:4].copy()

    def close(self) -> None:
        self.model = None  # type: ignore[assignment]
        self.data = None  # type: ignore[assignment]
        self._xfrc = self._target = self._sensor = None  # type: ignore[assignment]


__all__ = ["CONTACT_IMPEDANCE", "MujocoEngine"]
