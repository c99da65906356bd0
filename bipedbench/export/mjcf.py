"""MJCF (MuJoCo XML) export of the biped, generated from the spec: used by the MuJoCo adapter
and by ``bipedbench export --format mjcf``.

Model (x forward, z up, y out of the sagittal plane; MuJoCo ≥ 3.13 for the ``discrete``
integrator):

* ``hip``: the torso point mass on two world slides ``x`` (axis +x) and ``z`` (axis +z), so
  that their values are world coordinates; with ``fixed_hip`` the slides are omitted and the
  hip is welded to the world at ``hip_pos``.
* per leg i: ``thigh{i}`` on the hinge ``phi{i}`` at the hip, axis −y (rotating (0, 0, −s)
  about −y by φ gives s·(sin φ, −cos φ): a positive angle puts the foot ahead); ``shank{i}``
  on the slide ``knee{i}`` and ``foot{i}`` (s0 from the hip) on the slide ``ankle{i}``, both
  along the leg axis (0, 0, −1) of the leg frame, positive = longer. Bodies carry the spec's
  masses and own inertias (the half-bar inertia about the two transverse axes x and y).
* MuJoCo refuses a moving body without inertia, so the point masses (torso, feet) and the bars
  about their own axis get :data:`POINT_INERTIA` (1e-11 kg m²): the torso body never rotates,
  a foot adds 1e-11 kg m² to a leg of 0.85 kg m², and planar motion never spins a bar.
* no joint damping, stiffness, armature, friction loss or limits: the hips are passive.
* prescribed slides: a joint ``<equality>`` per slide (``eq_knee0``, …), ``slide = a0`` with a0
  = ``mjModel.eq_data[i, 0]`` set to the target before each step. Under the ``discrete``
  integrator the row's spring is evaluated at the end of the step; with a direct ``solref`` of
  stiffness 1e4/h² (per unit mass), zero damping and impedance 0.9999 (MuJoCo's maximum), each
  step lands the slide on its target to ~1e-11 m while the row force carries the real load.
  (A ``pid`` position servo tracks as well, but its gain enters the discrete integrator's
  effective metric, which then also scales the contact regulariser: the native contact would
  be as stiff as the servo and depend on the configuration. Equality rows stay out of it.)
* contact: every geom has ``contype = conaffinity = 0``. In ``native`` mode two explicit
  ``<pair>`` elements (floor plane, foot sphere of ``spec.foot_radius``) are the only
  collisions, parameterised by :func:`native_contact_params`, and two ``contact`` sensors
  (``reduce="netforce"``, world frame) report the force of the floor on each foot. The floor is
  tilted by the slope and shifted by −radius along its normal, so the sphere's penetration is the
  shared law's δ of the foot point. In ``shared`` and ``off`` mode the contact flag is off.
* solver options are all written out (nothing left to MuJoCo's defaults that matters):
  Newton, tolerance 1e-12, elliptic cone, impratio (native: sets the friction slope), no
  noslip, refsafe off (rows as authored), warmstart on (reset by ``mj_resetData``), margin and
  gap 0, sleep off, diagexact off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bipedbench.core.spec import BipedSpec, ContactParams, Ground, Terrain

#: kg m², own inertia given to point masses (MuJoCo needs a positive inertia on moving bodies)
POINT_INERTIA = 1e-11
#: h²·stiffness of the slide equality rows (dimensionless: how many times over one step the
#: row's spring would remove its violation)
SLIDE_STIFFNESS_STEPS = 1e4
#: time constant of the exported (``portable``) slide rows in time steps: MuJoCo's smallest
#: safe value (refsafe), stable under every integrator
PORTABLE_SLIDE_TIMECONST_STEPS = 2.0
#: impedance of the slide equality rows (MuJoCo's maximum, mjMAXIMP)
SLIDE_IMPEDANCE = 0.9999
#: impedance of the native foot contact rows (MuJoCo's minimum, mjMINIMP)
CONTACT_IMPEDANCE = 1e-4
SOLVER_ITERATIONS = 100
SOLVER_TOLERANCE = 1e-12
#: prescribed slides, in the order of bipedbench.core.state.PRESCRIBED and of the equality rows
SLIDES = ("knee0", "knee1", "ankle0", "ankle1")
LEGS = ("0", "1")


@dataclass(frozen=True)
class NativeContact:
    """MuJoCo settings of the native foot contact, and the law they realise."""

    inv_weight: float  #: 1/kg, Â: MuJoCo's approximate diagonal of a floor–foot row
    solref: tuple[float, float]  #: (−stiffness, −damping), direct format
    solreffriction: tuple[float, float]  #: (0, −damping) of the friction rows
    solimp: tuple[float, float, float, float, float]
    friction: float  #: tangential Coulomb coefficient
    impratio: float  #: option impratio: sets the friction rows' viscous slope
    k: float  #: N/m realised
    c: float  #: N s/m realised on the normal velocity
    c_friction: float  #: N s/m, viscous slope of the friction force inside the cone


def native_contact_params(
    contact: ContactParams, body_weight: float, inv_weight: float, dt: float
) -> NativeContact:
    """MuJoCo parameters of the native foot contact for the spec's (k, c, μ, v_eps).

    Normal row. A soft MuJoCo row obeys R·f = a_ref − a (a = (v⁺ − v)/h, the row's
    acceleration over the step) with R = Â·(1 − d)/d, a_ref = −b·v − k'·r and, in the direct
    ``solref`` format at constant impedance d, b = damping/d, k' = stiffness/d; the
    ``discrete`` integrator evaluates a_ref at the end of the step (v⁺, r⁺). Altogether

        f·(1 − d) = (stiffness·δ⁺ − damping·v_n⁺)/Â − (d/(Â·h))·(v_n⁺ − v_n)

    so with d = 1e-4 (MuJoCo's minimum) f is a backward-Euler Kelvin–Voigt force with
    k = stiffness/Â [N/m] and c = damping/Â [N s/m], up to 1e-4 relative and a 2.8e-4 kg
    added mass. Â is not the configuration-dependent inverse effective mass of the row but
    the compiler's approximation frozen at qpos0 (``body_invweight0`` of the foot, 0.360 1/kg
    for the default spec: the bare foot on its slide), a model constant, so
    solref = (−k·Â, −c·Â) realises the shared law's N/m and N s/m. (This holds because no
    term enters the discrete integrator's effective metric: a servo would rescale Â.) The
    cone keeps f ≥ 0: the contact never pulls, as in the shared law.

    Friction rows (elliptic cone, condim 3) have no position term and their regulariser is
    the normal row's (after the end-of-step folding) divided by ``impratio``; with a
    friction damping so large that its reference is "stop within the step", the force inside
    the cone is viscous, f_t = −c_t·v_t⁺ with c_t = impratio·(c + h·k + d/(h·Â))/(1 − d),
    capped at |f_t| ≤ μ·f_n (measured to 2e-5). The tanh law's slope at v_t = 0, μ·F_n/v_eps,
    grows with the load; ``impratio`` is set so that c_t matches it at F_n = body weight.
    While sliding, the soft cone projects the friction demand onto the cone in the
    regulariser's metric, which raises the normal force above k·δ − c·v_n (the larger
    impratio, the more): a difference from the shared law that no setting removes.
    """
    d = CONTACT_IMPEDANCE
    h = dt
    c_fric = contact.mu * body_weight / contact.v_eps
    per_impratio = (contact.c + h * contact.k + d / (h * inv_weight)) / (1.0 - d)
    return NativeContact(
        inv_weight=inv_weight,
        solref=(-contact.k * inv_weight, -contact.c * inv_weight),
        solreffriction=(0.0, -max(c_fric, contact.c) * inv_weight),
        solimp=(d, d, 0.001, 0.5, 2.0),
        friction=contact.mu,
        impratio=c_fric / per_impratio,
        k=contact.k,
        c=contact.c,
        c_friction=c_fric,
    )


def _f(v: float) -> str:
    return repr(float(v))


def _v(*vals: float) -> str:
    return " ".join(_f(v) for v in vals)


#: m, half thickness of a terrain piece's floor box (its top face is the contact surface)
FLOOR_BOX_HALF_THICKNESS = 0.5


def _floor_name(k: int) -> str:
    return "floor" if k == 0 else f"floor{k}"


def _floor_geoms(ground: Terrain, r: float) -> list[str]:
    """The floor's geoms, their surface the terrain shifted by −r (the foot sphere's radius)
    along each piece's normal, so the sphere's penetration is the foot point's δ: a plane for a
    straight ground, else one box per piece."""
    if ground.straight:
        nx, nz = ground.normal
        # plane normal = R_y(θ)·(0, 0, 1) = (sin θ, 0, cos θ) = (−sin α, 0, cos α) for θ = −α
        return [f'    <geom name="floor" type="plane" size="0 0 1" pos="{_v(-r * nx, 0, -r * nz)}" '
                f'euler="{_v(0, -ground.slope, 0)}" rgba="0.8 0.8 0.8 1" group="0"/>']
    return [f'    <geom name="{_floor_name(k)}" type="box" '
            f'size="{_v(b.half_length, 1.0, b.half_thickness)}" pos="{_v(b.cx, 0, b.cz)}" '
            f'euler="{_v(0, -b.angle, 0)}" rgba="0.8 0.8 0.8 1" group="0"/>'
            for k, b in enumerate(ground.slabs(r, FLOOR_BOX_HALF_THICKNESS))]


def to_mjcf(
    spec: BipedSpec,
    ground: Terrain,
    mode: str = "shared",
    dt: float = 1e-4,
    fixed_hip: bool = False,
    *,
    contact: ContactParams | None = None,
    hip_pos: tuple[float, float] | None = None,
    native: NativeContact | None = None,
    portable: bool = False,
) -> str:
    """The MJCF text of the biped for contact ``mode`` ("shared", "native" or "off").

    ``contact`` (default: the defaults of :class:`~bipedbench.core.spec.ContactParams`) is the law
    the native contact is mapped from; ``hip_pos`` (x, z) is where a fixed hip is welded
    (default: hanging clear of the ground); ``native`` overrides the derived native settings.
    ``portable`` (the ``bipedbench export`` file) writes the slide rows in MuJoCo's standard
    solref (:data:`PORTABLE_SLIDE_TIMECONST_STEPS`·dt, damping ratio 1), stable under every
    integrator, instead of the harness's direct rows, which are stable under ``discrete`` only.
    The text loads with ``mujoco.MjModel.from_xml_string`` (native mode compiles a probe
    model to read Â, so it needs MuJoCo; the other modes do not).
    """
    if mode not in ("shared", "native", "off"):
        raise ValueError(f"mode = {mode!r}: must be 'shared', 'native' or 'off'")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}: must be a finite number > 0")
    contact = ContactParams() if contact is None else contact
    if mode == "native" and native is None:
        native = native_contact_params(
            contact, spec.body_weight, foot_inv_weight(spec, dt, fixed_hip), dt
        )
    s0, r, L = spec.foot_offset, spec.foot_radius, spec.leg_length
    if hip_pos is None:
        hip_pos = (0.0, L + 2 * r) if fixed_hip else (0.0, 0.0)
    (_, m_half, c_thigh, i_half), (_, _, c_shank, _), (_, m_foot, _, _) = spec.segments()
    eps = POINT_INERTIA
    eq_solref = ((PORTABLE_SLIDE_TIMECONST_STEPS * dt, 1.0) if portable
                 else (-SLIDE_STIFFNESS_STEPS / (dt * dt), 0.0))
    eq_solimp = (SLIDE_IMPEDANCE, SLIDE_IMPEDANCE, 0.001, 0.5, 2.0)

    out: list[str] = []
    w = out.append
    w(f'<mujoco model="bipedbench_biped_{mode}{"_fixed_hip" if fixed_hip else ""}">')
    w("  <!-- generated by bipedbench.export.mjcf from a BipedSpec; regenerate, do not edit."
      " Drive the prescribed slides by setting mjModel.eq_data[i, 0] (equalities eq_knee0,"
      " eq_knee1, eq_ankle0, eq_ankle1) to the slide targets before each mj_step. -->")
    if portable:
        w(f"  <!-- slide rows: standard solref ({_v(*eq_solref)}), stable under every integrator"
          " (discrete, Euler, RK4, implicit, implicitfast); the slides lag their targets by"
          " ~1e-4 m under load. bipedbench's own MuJoCo model uses the direct solref"
          f" ({_v(-SLIDE_STIFFNESS_STEPS / (dt * dt), 0.0)}) under the discrete integrator"
          " (to ~1e-11 m), which diverges within a millisecond under any other integrator. -->")
    w('  <compiler angle="radian" autolimits="true" inertiafromgeom="false" '
      'balanceinertia="false" boundmass="0" boundinertia="0"/>')
    w(f'  <option timestep="{_f(dt)}" integrator="discrete" gravity="0 0 {_f(-spec.gravity)}" '
      f'cone="elliptic" impratio="{_f(native.impratio if native else 1.0)}" solver="Newton" '
      f'iterations="{SOLVER_ITERATIONS}" '
      f'tolerance="{_f(SOLVER_TOLERANCE)}" ls_iterations="50" noslip_iterations="0" '
      'o_margin="0">')
    w(f'    <flag contact="{"enable" if mode == "native" else "disable"}" equality="enable" '
      'refsafe="disable" warmstart="enable" gravity="enable" sleep="disable" '
      'override="disable" diagexact="disable"/>')
    w("  </option>")
    w("  <default>")
    w('    <joint damping="0" stiffness="0" armature="0" frictionloss="0" limited="false"/>')
    w('    <geom contype="0" conaffinity="0" margin="0" gap="0" group="1"/>')
    w("  </default>")
    w("  <worldbody>")
    floors = _floor_geoms(ground, r)
    for line in floors:
        w(line)
    hx, hz = hip_pos
    w(f'    <body name="hip" pos="{_v(hx, 0, hz)}">')
    if not fixed_hip:
        w('      <joint name="x" type="slide" axis="1 0 0"/>')
        w('      <joint name="z" type="slide" axis="0 0 1"/>')
    w(f'      <inertial pos="0 0 0" mass="{_f(spec.torso_mass)}" '
      f'diaginertia="{_v(eps, eps, eps)}"/>')
    w('      <geom name="torso" type="sphere" size="0.06" rgba="0.2 0.3 0.8 1"/>')
    for leg in LEGS:
        rgba = "0.8 0.3 0.2 1" if leg == "0" else "0.2 0.7 0.3 1"
        w(f'      <body name="thigh{leg}">')
        w(f'        <joint name="phi{leg}" type="hinge" pos="0 0 0" axis="0 -1 0"/>')
        w(f'        <inertial pos="{_v(0, 0, -c_thigh)}" mass="{_f(m_half)}" '
          f'diaginertia="{_v(i_half, i_half, eps)}"/>')
        w(f'        <geom name="thigh{leg}" type="capsule" fromto="{_v(0, 0, 0, 0, 0, -L / 2)}" '
          f'size="0.02" rgba="{rgba}"/>')
        w(f'        <body name="shank{leg}">')
        w(f'          <joint name="knee{leg}" type="slide" axis="0 0 -1"/>')
        w(f'          <inertial pos="{_v(0, 0, -c_shank)}" mass="{_f(m_half)}" '
          f'diaginertia="{_v(i_half, i_half, eps)}"/>')
        w(f'          <geom name="shank{leg}" type="capsule" '
          f'fromto="{_v(0, 0, -L / 2, 0, 0, -L)}" size="0.015" rgba="{rgba}"/>')
        w(f'          <body name="foot{leg}" pos="{_v(0, 0, -s0)}">')
        w(f'            <joint name="ankle{leg}" type="slide" axis="0 0 -1"/>')
        w(f'            <inertial pos="0 0 0" mass="{_f(m_foot)}" '
          f'diaginertia="{_v(eps, eps, eps)}"/>')
        w(f'            <geom name="foot{leg}" type="sphere" size="{_f(r)}" rgba="{rgba}"/>')
        w("          </body>")
        w("        </body>")
        w("      </body>")
    w("    </body>")
    w("  </worldbody>")
    if mode == "native":
        assert native is not None
        w("  <contact>")
        for leg in LEGS:
            for k in range(len(floors)):
                floor = _floor_name(k)
                w(f'    <pair name="{floor}_foot{leg}" geom1="{floor}" geom2="foot{leg}" condim="3" '
                  f'friction="{_v(native.friction, native.friction, 0, 0, 0)}" '
                  f'solref="{_v(*native.solref)}" solreffriction="{_v(*native.solreffriction)}" '
                  f'solimp="{_v(*native.solimp)}" margin="0" gap="0"/>')
        w("  </contact>")
    w("  <equality>")
    for joint in SLIDES:
        w(f'    <joint name="eq_{joint}" joint1="{joint}" polycoef="0 0 0 0 0" '
          f'solref="{_v(*eq_solref)}" solimp="{_v(*eq_solimp)}"/>')
    w("  </equality>")
    if mode == "native":
        w("  <sensor>")
        # the floor geoms are the world body's only ones: body1="world" sums their forces
        source = 'geom1="floor"' if len(floors) == 1 else 'body1="world"'
        for leg in LEGS:
            w(f'    <contact name="grf{leg}" {source} geom2="foot{leg}" data="force" '
              'reduce="netforce"/>')
        w("  </sensor>")
    if not fixed_hip:
        w("  <keyframe>")  # standing: legs vertical, feet at the origin on the ground line
        w(f'    <key name="stand" qpos="{_v(0, s0, 0, 0, 0, 0, 0, 0)}"/>')
        w("  </keyframe>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def foot_inv_weight(spec: BipedSpec, dt: float = 1e-4, fixed_hip: bool = False) -> float:
    """1/kg, Â of a floor–foot contact row: ``body_invweight0`` of a foot (the floor's is 0).

    Read from a compiled probe of the same bodies (MuJoCo is imported here, lazily). It is a
    model constant, computed by the compiler at qpos0, the same for both feet (0.360 1/kg for
    the default spec; 0.359 with the hip fixed).
    """
    import mujoco

    model = mujoco.MjModel.from_xml_string(to_mjcf(spec, Ground(), "shared", dt, fixed_hip))
    return float(model.body_invweight0[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                                         "foot0"), 0])


__all__ = [
    "CONTACT_IMPEDANCE", "NativeContact", "POINT_INERTIA", "SLIDES", "foot_inv_weight",
    "native_contact_params", "to_mjcf",
]
