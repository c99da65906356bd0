"""MJCF (MuJoCo XML) export of the biped, generated from the spec: used by the MuJoCo adapter
and by ``bipedbench export --format mjcf``.

Model (x forward, z up, y out of the sagittal plane):

* ``hip``: the torso point mass on two world slides ``x`` (axis +x) and ``z`` (axis +z); with
  ``fixed_hip`` the slides are omitted and the hip is welded to the world at ``hip_pos``.
* per leg i: ``thigh{i}`` on the hinge ``phi{i}`` at the hip, axis −y (so that a positive angle
  puts the foot ahead of the hip: rotating (0, 0, −s) about −y by φ gives s·(sin φ, −cos φ));
  ``shank{i}`` on the slide ``knee{i}`` and ``foot{i}`` (at s0 from the hip) on the slide
  ``ankle{i}``, both along the leg axis (0, 0, −1) in the leg frame, positive = longer. Bodies
  carry the spec's masses and own inertias (about the leg-normal axis y and the other
  transverse axis x; 1e-11 kg m² about the bar axis, which planar motion never excites).
* the point masses (torso, feet) get an own inertia of :data:`POINT_INERTIA` (1e-11 kg m²),
  because MuJoCo refuses a moving body with zero inertia; the torso never rotates (its body
  has only slides) and the foot's adds 1e-11 kg m² to a leg of 0.85 kg m² (1e-11 relative).
* each prescribed slide is driven by a ``pid`` actuator (position setpoint, no velocity
  feedback) with a gain so high (h²·kp = :data:`SERVO_METRIC` kg) that under the ``discrete``
  integrator, which treats actuator position gains implicitly, the slide lands on its
  setpoint to ~f/kp (≈1e-11 m) every step while carrying its real load.
* no joint damping, stiffness, armature or friction loss; no limits.
* contact: every geom has ``contype = conaffinity = 0``. In ``native`` mode two explicit
  ``<pair>`` elements (floor, foot sphere of ``spec.foot_radius``) are the only collisions, with
  the mapping of :func:`native_contact_params`; two ``contact`` sensors (``reduce="netforce"``,
  world frame) report the force of the floor on each foot. The floor plane is tilted by the
  ground slope and shifted by −radius along its normal, so that the sphere's penetration equals
  the shared law's δ of the foot point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from bipedbench.spec import BipedSpec, ContactParams, Ground

#: kg m², own inertia given to point masses (MuJoCo needs a positive inertia on moving bodies)
POINT_INERTIA = 1e-11
#: kg, h²·kp of the slide servos: the servo's share of the effective (discrete) metric
SERVO_METRIC = 1e5
#: constraint impedance of the native foot contact (MuJoCo's minimum, mjMINIMP)
CONTACT_IMPEDANCE = 1e-4
#: Newton solver settings (native contact)
SOLVER_ITERATIONS = 100
SOLVER_TOLERANCE = 1e-12
LEG_NAMES = ("0", "1")


def servo_gain(dt: float) -> float:
    """N/m, kp of the slide servos for time step ``dt``."""
    return SERVO_METRIC / (dt * dt)


@dataclass(frozen=True)
class NativeContact:
    """MuJoCo contact settings for the native mode, and the N/m law they realise."""

    inv_weight: float  #: 1/kg, MuJoCo's frozen approximate diagonal Â of a foot contact row
    solref: tuple[float, float]  #: (−stiffness, −damping) direct format, per unit Â⁻¹
    solreffriction: tuple[float, float]  #: (0, −damping) of the friction rows
    solimp: tuple[float, float, float, float, float]
    friction: float
    k: float  #: N/m realised: stiffness / Â
    c: float  #: N s/m realised: damping / Â
    c_friction: float  #: N s/m, slope of the friction force below the cone


def native_contact_params(
    contact: ContactParams, body_weight: float, inv_weight: float
) -> NativeContact:
    """The foot contact's MuJoCo parameters for the spec's (k, c, μ, v_eps).

    MuJoCo's force on a soft contact row is f = (a_ref − a0)/(A + R) with a_ref = −b·v − k'·r,
    R = Â·(1 − d)/d, and, in the direct ``solref`` format with constant impedance d,
    k' = stiffness/d, b = damping/d. With d → 0 (here MuJoCo's minimum 1e-4) R ≫ A and
    f → (stiffness·δ − damping·v_n − d·a0)/Â. Â is not the configuration-dependent A but
    the compiler's approximate diagonal frozen at qpos0, a constant of the model: so
    stiffness = k·Â and damping = c·Â give the shared law's N/m and N s/m, up to relative
    errors of order d·A/Â and a force of d·a0/Â (≈0.05 N at rest).

    Friction rows (elliptic cone, no position term) are a viscous damper capped by the cone:
    f_t = −(damping_f/Â)·v_t with |f_t| ≤ μ·f_n. The tanh law's slope at v_t = 0 is μ·F_n/v_eps,
    which grows with the load; the damper is matched to it at F_n = body weight.
    """
    d = CONTACT_IMPEDANCE
    c_fric = contact.mu * body_weight / contact.v_eps
    return NativeContact(
        inv_weight=inv_weight,
        solref=(-contact.k * inv_weight, -contact.c * inv_weight),
        solreffriction=(0.0, -c_fric * inv_weight),
        solimp=(d, d, 0.001, 0.5, 2.0),
        friction=contact.mu,
        k=contact.k,
        c=contact.c,
        c_friction=c_fric,
    )


def _f(v: float) -> str:
    return repr(float(v))


def _v(*vals: float) -> str:
    return " ".join(_f(v) for v in vals)


def to_mjcf(
    spec: BipedSpec,
    ground: Ground,
    mode: str = "shared",
    dt: float = 1e-4,
    fixed_hip: bool = False,
    *,
    contact: ContactParams | None = None,
    hip_pos: tuple[float, float] | None = None,
    native: NativeContact | None = None,
) -> str:
    """The MJCF text of the biped for contact ``mode`` ("shared", "native" or "off").

    ``contact`` (default: the spec's defaults) sets the native contact law; ``hip_pos`` (x, z)
    is where a fixed hip is welded (default: standing height above the origin). ``native``
    overrides the computed native contact settings (the adapter passes the ones it derived).
    The returned model loads with ``mujoco.MjModel.from_xml_string``.
    """
    if mode not in ("shared", "native", "off"):
        raise ValueError(f"mode = {mode!r}: must be 'shared', 'native' or 'off'")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}: must be a finite number > 0")
    contact = ContactParams() if contact is None else contact
    if mode == "native" and native is None:
        native = native_contact_params(contact, spec.body_weight, foot_inv_weight(spec, dt))
    s0 = spec.foot_offset
    r = spec.foot_radius
    alpha = ground.slope
    nx, nz = ground.normal
    if hip_pos is None:
        hip_pos = (0.0, spec.leg_length + 2 * r) if fixed_hip else (0.0, 0.0)
    kp = servo_gain(dt)
    (_, m_half, c_thigh, i_half), (_, _, c_shank, _), (_, m_foot, _, _) = spec.segments()
    eps = POINT_INERTIA

    out: list[str] = []
    w = out.append
    w(f'<mujoco model="bipedbench_biped_{mode}">')
    w("  <!-- generated by bipedbench.export.mjcf from the spec; do not edit -->")
    w('  <compiler angle="radian" autolimits="true" inertiafromgeom="false" '
      'balanceinertia="false" boundmass="0" boundinertia="0"/>')
    contact_flag = "enable" if mode == "native" else "disable"
    w(f'  <option timestep="{_f(dt)}" integrator="discrete" gravity="0 0 {_f(-spec.gravity)}" '
      f'cone="elliptic" impratio="1" solver="Newton" iterations="{SOLVER_ITERATIONS}" '
      f'tolerance="{_f(SOLVER_TOLERANCE)}" ls_iterations="50" noslip_iterations="0" '
      f'o_margin="0">')
    w(f'    <flag contact="{contact_flag}" refsafe="disable" warmstart="enable" '
      'gravity="enable" energy="enable" sleep="disable" override="disable"/>')
    w("  </option>")
    w("  <default>")
    w('    <joint damping="0" stiffness="0" armature="0" frictionloss="0" limited="false"/>')
    w('    <geom contype="0" conaffinity="0" margin="0" gap="0" density="0" group="1"/>')
    w("  </default>")
    w("  <worldbody>")
    # plane normal = R_y(θ)·(0, 0, 1) = (sin θ, 0, cos θ) = (−sin α, 0, cos α) for θ = −α;
    # shifted by −r along n so that the sphere's penetration is the foot point's δ
    w(f'    <geom name="floor" type="plane" size="0 0 1" pos="{_v(-r * nx, 0, -r * nz)}" '
      f'euler="{_v(0, -alpha, 0)}" rgba="0.8 0.8 0.8 1" group="0"/>')
    hx, hz = hip_pos
    w(f'    <body name="hip" pos="{_v(hx, 0, hz)}">')
    if not fixed_hip:
        w('      <joint name="x" type="slide" axis="1 0 0"/>')
        w('      <joint name="z" type="slide" axis="0 0 1"/>')
    w(f'      <inertial pos="0 0 0" mass="{_f(spec.torso_mass)}" diaginertia="{_v(eps, eps, eps)}"/>')
    w('      <geom name="torso" type="sphere" size="0.06" rgba="0.2 0.3 0.8 1"/>')
    half = spec.leg_length / 2
    for leg in LEG_NAMES:
        rgba = "0.8 0.3 0.2 1" if leg == "0" else "0.2 0.7 0.3 1"
        w(f'      <body name="thigh{leg}">')
        w(f'        <joint name="phi{leg}" type="hinge" pos="0 0 0" axis="0 -1 0"/>')
        w(f'        <inertial pos="{_v(0, 0, -c_thigh)}" mass="{_f(m_half)}" '
          f'diaginertia="{_v(i_half, i_half, eps)}"/>')
        w(f'        <geom name="thigh{leg}" type="capsule" fromto="{_v(0, 0, 0, 0, 0, -half)}" '
          f'size="0.02" rgba="{rgba}"/>')
        w(f'        <body name="shank{leg}">')
        w(f'          <joint name="knee{leg}" type="slide" axis="0 0 -1"/>')
        w(f'          <inertial pos="{_v(0, 0, -c_shank)}" mass="{_f(m_half)}" '
          f'diaginertia="{_v(i_half, i_half, eps)}"/>')
        w(f'          <geom name="shank{leg}" type="capsule" '
          f'fromto="{_v(0, 0, -half, 0, 0, -spec.leg_length)}" size="0.015" rgba="{rgba}"/>')
        w(f'          <body name="foot{leg}" pos="{_v(0, 0, -s0)}">')
        w(f'            <joint name="ankle{leg}" type="slide" axis="0 0 -1"/>')
        w(f'            <inertial pos="0 0 0" mass="{_f(m_foot)}" diaginertia="{_v(eps, eps, eps)}"/>')
        w(f'            <geom name="foot{leg}" type="sphere" size="{_f(r)}" rgba="{rgba}"/>')
        w("          </body>")
        w("        </body>")
        w("      </body>")
    w("    </body>")
    w("  </worldbody>")
    if mode == "native":
        assert native is not None
        w("  <contact>")
        for leg in LEG_NAMES:
            w(f'    <pair name="floor_foot{leg}" geom1="floor" geom2="foot{leg}" condim="3" '
              f'friction="{_v(native.friction, native.friction, 0, 0, 0)}" '
              f'solref="{_v(*native.solref)}" solreffriction="{_v(*native.solreffriction)}" '
              f'solimp="{_v(*native.solimp)}" margin="0" gap="0"/>')
        w("  </contact>")
    w("  <actuator>")
    for joint in ("knee0", "knee1", "ankle0", "ankle1"):
        w(f'    <pid name="{joint}" joint="{joint}" input="pos" kp="{_f(kp)}" kv="0" '
          'ctrllimited="false" forcelimited="false"/>')
    w("  </actuator>")
    if not fixed_hip:
        # standing: legs vertical, feet at the origin on the ground line (δ = 0)
        w("  <keyframe>")
        w(f'    <key name="stand" qpos="{_v(0, s0, 0, 0, 0, 0, 0, 0)}"/>')
        w("  </keyframe>")
    if mode == "native":
        w("  <sensor>")
        for leg in LEG_NAMES:
            w(f'    <contact name="grf{leg}" geom1="floor" geom2="foot{leg}" data="force" '
              'reduce="netforce"/>')
        w("  </sensor>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def foot_inv_weight(spec: BipedSpec, dt: float) -> float:
    """1/kg, MuJoCo's approximate diagonal Â of a floor–foot contact row in this model.

    Compiled from a probe model (MuJoCo imported here, lazily, so the text export above
    needs no engine); Â is a model constant (computed at qpos0), the same for both feet.
    """
    import mujoco

    probe = to_mjcf(spec, Ground(), "shared", dt, native=None)
    model = mujoco.MjModel.from_xml_string(probe)
    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "foot0")
    return float(model.body_invweight0[foot, 0])


__all__ = [
    "NativeContact", "POINT_INERTIA", "SERVO_METRIC", "foot_inv_weight",
    "native_contact_params", "servo_gain", "to_mjcf",
]
