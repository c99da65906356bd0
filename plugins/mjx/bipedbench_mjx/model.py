"""The MJX model: the MuJoCo adapter's MJCF (:func:`bipedbench.export.mjcf.to_mjcf`), compiled by
MuJoCo, changed where MJX 4.2 cannot run it as is, and put on the JAX device in float64 (the
package turns ``jax_enable_x64`` on).

Changes to the compiled ``MjModel`` (everything else, bodies, joints, equality rows, contact
pairs, sensors and solver options, is the MuJoCo adapter's):

* integrator ``euler`` (semi-implicit Euler): MJX has no ``discrete`` integrator.
* the slide equality rows: direct solref (−d/h², −d/h), d = their impedance 0.9999, so the
  row's reference acceleration is a_ref = −(q − target)/h² − q̇/h, the acceleration that lands
  the slide on its target at the end of the Euler step (q⁺ = q + h·q̇⁺). The discrete
  integrator's rows (1e4/h², evaluated at the end of the step) are unstable under Euler.
* shared and off mode: ``cone`` pyramidal. There are no contacts (the cone is irrelevant), and
  MJX 4.2's elliptic-cone solver indexes an empty contact list with a float array.
* native mode: the friction rows re-derived for Euler (:func:`euler_native_params`), and no
  ``contact`` sensors (MJX 4.2 has no net-force reduction): the step sums the contact rows'
  forces itself (:mod:`bipedbench_mjx.step`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np
from bipedbench.core.state import Q_NAMES
from bipedbench.engines.base import SimSetup
from bipedbench.export.mjcf import (
    SLIDES,
    NativeContact,
    foot_inv_weight,
    native_contact_params,
    to_mjcf,
)

from bipedbench_mjx.jaxsetup import mjx


def euler_native_params(setup: SimSetup) -> NativeContact:
    """The MuJoCo adapter's native contact settings with the friction rows made for Euler.

    Normal row: the same direct solref (−k·Â, −c·Â) at impedance d = 1e-4; under Euler its
    reference is taken at the start of the step, so the row force is the explicit
    Kelvin–Voigt f = (k·δ − c·v_n)/(1 − d) (the shared law's form) plus an added mass d/Â.
    Friction rows: solreffriction damping d/h, so their reference is a_ref = −v_t/h ("stop
    within the step"), and R = Â(1 − d)/(d·impratio); the force inside the cone is then the
    viscous f_t = −c_t·v_t⁺ with c_t = impratio·d/(h·Â·(1 − d)); ``impratio`` makes c_t the
    tanh law's slope μ·BW/v_eps at body weight.
    """
    spec, h = setup.spec, setup.dt
    base = native_contact_params(setup.contact, spec.body_weight,
                                 foot_inv_weight(spec, h, setup.fixed_hip), h)
    d = base.solimp[1]
    return dataclasses.replace(
        base,
        solreffriction=(0.0, -d / h),
        impratio=base.c_friction * h * base.inv_weight * (1.0 - d) / d,
    )


def to_euler(m: mujoco.MjModel, setup: SimSetup) -> None:
    """Change the MuJoCo adapter's compiled model ``m`` in place to the Euler integrator with
    deadbeat slide rows, and the pyramidal cone without contact (the module docstring)."""
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    if setup.mode != "native":
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    h = setup.dt
    for i, name in enumerate(SLIDES):
        eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"eq_{name}")
        if eq != i:
            raise RuntimeError(f"MJCF equality order broken at {name}")
        d = m.eq_solimp[eq, 1]
        m.eq_solref[eq] = (-d / (h * h), -d / h)


@dataclass(frozen=True)
class MjxModel:
    """The compiled model and the addresses the adapter needs."""

    mj: mujoco.MjModel  #: the host model (the MuJoCo adapter's, changed as the module says)
    mx: mjx.Model  #: the same on the JAX device
    qadr: np.ndarray  #: qpos (= qvel) address of each joint of Q_NAMES present (6 with a fixed hip)
    feet: tuple[int, int]  #: body ids of foot0, foot1 (their COM is the foot point)
    foot_geoms: tuple[int, int]  #: geom ids of the foot spheres
    hip: int  #: body id of the hip (moved by set_state when it is welded)
    native: NativeContact | None


def build(setup: SimSetup) -> MjxModel:
    """The MJX model of ``setup`` (see the module docstring)."""
    native = euler_native_params(setup) if setup.mode == "native" else None
    xml = to_mjcf(setup.spec, setup.ground, setup.mode, setup.dt, setup.fixed_hip,
                  contact=setup.contact, native=native)
    mjspec = mujoco.MjSpec.from_string(xml)
    for sensor in list(mjspec.sensors):
        mjspec.delete(sensor)
    m = mjspec.compile()
    to_euler(m, setup)

    def ident(kind: mujoco.mjtObj, name: str) -> int:
        return mujoco.mj_name2id(m, kind, name)

    joints = Q_NAMES[2:] if setup.fixed_hip else Q_NAMES
    qadr = np.array([m.jnt_qposadr[ident(mujoco.mjtObj.mjOBJ_JOINT, n)] for n in joints], np.intp)
    vadr = np.array([m.jnt_dofadr[ident(mujoco.mjtObj.mjOBJ_JOINT, n)] for n in joints], np.intp)
    if not np.array_equal(qadr, vadr) or m.nq != m.nv or m.nq != len(joints):
        raise RuntimeError(f"unexpected MuJoCo qpos layout {qadr.tolist()}")
    feet = tuple(ident(mujoco.mjtObj.mjOBJ_BODY, f"foot{i}") for i in (0, 1))
    geoms = tuple(ident(mujoco.mjtObj.mjOBJ_GEOM, f"foot{i}") for i in (0, 1))
    return MjxModel(m, mjx.put_model(m), qadr, feet, geoms,  # type: ignore[arg-type]
                    ident(mujoco.mjtObj.mjOBJ_BODY, "hip"), native)


__all__ = ["MjxModel", "build", "euler_native_params", "to_euler"]
