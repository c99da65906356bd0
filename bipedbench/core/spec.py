"""The engine-agnostic biped: the paper's Table 1 as frozen, validated data.

Frame: sagittal plane, x forward, z up, origin on the ground line. A leg's angle φ is
measured from the downward vertical, positive when the foot is ahead of the hip. Each leg
is modelled as a thigh (upper half of the bar), a shank (lower half of the bar) on a
prismatic knee and a point foot on a prismatic ankle, all along the leg axis. With the
knee offset at zero the thigh and shank together are exactly the paper's bar.

Units: SI (kg, m, s, N); angles in radians.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

from bipedbench.core.config import nonnegative, num, positive, to_dict
from bipedbench.core.errors import SpecError
from bipedbench.core.terrain import Ground, Terrain


@dataclass(frozen=True)
class BipedSpec:
    """Masses, lengths and inertias of the biped."""

    torso_mass: float = num(28.3, positive(1e4, "kg"), "kg, point mass at the hip")
    leg_mass: float = num(7.85, positive(1e4, "kg"), "kg, uniform bar")
    leg_length: float = num(1.0, positive(100.0, "m"), "m, hip to leg end")
    leg_com: float = num(0.5, positive(100.0, "m"), "m, bar COM below the hip")
    foot_mass: float = num(1.2, positive(1e4, "kg"), "kg, point mass on the ankle slide")
    foot_offset: float = num(0.95, positive(100.0, "m"), "m, foot distance from the hip at neutral (s0)")
    leg_inertia: float = num(
        0.8549, positive(1e6, "kg m^2"), "kg m^2, about the point named by leg_inertia_about"
    )
    leg_inertia_about: str = field(
        default="leg+foot COM",
        metadata={"choices": ("leg+foot COM", "bar COM"),
                  "doc": "leg+foot COM: Table 1's inertia of the leg with its foot about their "
                         "combined COM at neutral; bar COM: the bar's own inertia"},
    )
    foot_radius: float = num(0.05, positive(1.0, "m"), "m, collision sphere for native contact")
    gravity: float = num(9.81, positive(100.0, "m/s^2"), "m/s^2")

    def __post_init__(self) -> None:
        if self.leg_com >= self.leg_length:
            raise SpecError("leg_com", self.leg_com, f"must be < leg_length ({self.leg_length:g} m)")
        if self.foot_offset > self.leg_length:
            raise SpecError(
                "foot_offset", self.foot_offset,
                f"must be <= leg_length ({self.leg_length:g} m): the foot sits inside the leg",
            )
        if self.bar_inertia <= 0:
            raise SpecError(
                "leg_inertia", self.leg_inertia,
                "leaves the bar a non-positive own inertia (parallel-axis terms exceed it)",
            )

    # --- derived quantities (never typed in) ---
    @property
    def leg_foot_com(self) -> float:
        """m, combined leg+foot COM below the hip at neutral length (c̄)."""
        return (self.leg_mass * self.leg_com + self.foot_mass * self.foot_offset) / (
            self.leg_mass + self.foot_mass
        )

    @property
    def bar_inertia(self) -> float:
        """kg m², the bar's own inertia about its COM: I_bar = I − m_l(c−c̄)² − m_f(s0−c̄)²."""
        if self.leg_inertia_about == "bar COM":
            return self.leg_inertia
        cb = self.leg_foot_com
        return (
            self.leg_inertia
            - self.leg_mass * (self.leg_com - cb) ** 2
            - self.foot_mass * (self.foot_offset - cb) ** 2
        )

    @property
    def half_bar_offset(self) -> float:
        """m, distance of the thigh's and the shank's COM from the bar's COM.

        L/4 (the two halves of a bar) when that leaves each half a positive own inertia;
        for a leg much more compact than a uniform bar (e.g. a point mass) the halves move
        to sqrt(I_bar / 2 m_l) so that each keeps I_bar/4 and together they are exact.
        """
        quarter = self.leg_length / 4.0
        if self.bar_inertia > self.leg_mass * quarter**2:
            return quarter
        return math.sqrt(self.bar_inertia / (2 * self.leg_mass))

    @property
    def half_bar_mass(self) -> float:
        return self.leg_mass / 2.0

    @property
    def half_bar_inertia(self) -> float:
        """kg m², own inertia of each half so that both together give I_bar exactly."""
        return (self.bar_inertia - self.leg_mass * self.half_bar_offset**2) / 2.0

    @property
    def thigh_com(self) -> float:
        """m, thigh COM below the hip."""
        return self.leg_com - self.half_bar_offset

    @property
    def shank_com(self) -> float:
        """m, shank COM below the hip at zero knee offset."""
        return self.leg_com + self.half_bar_offset

    @property
    def total_mass(self) -> float:
        return self.torso_mass + 2 * (self.leg_mass + self.foot_mass)

    @property
    def body_weight(self) -> float:
        """N, total weight (GRF is reported in units of this)."""
        return self.total_mass * self.gravity

    @property
    def leg_inertia_about_hip(self) -> float:
        """kg m², one leg with its foot at neutral about the hip (compound pendulum)."""
        return (
            self.bar_inertia
            + self.leg_mass * self.leg_com**2
            + self.foot_mass * self.foot_offset**2
        )

    def segments(self) -> tuple[tuple[str, float, float, float], ...]:
        """(name, mass kg, distance from hip at zero offsets m, own inertia kg m²) per leg body."""
        return (
            ("thigh", self.half_bar_mass, self.thigh_com, self.half_bar_inertia),
            ("shank", self.half_bar_mass, self.shank_com, self.half_bar_inertia),
            ("foot", self.foot_mass, self.foot_offset, 0.0),
        )


@dataclass(frozen=True)
class ContactParams:
    """The shared contact law's parameters, also the target of native mapping."""

    k: float = num(2.0e5, positive(1e10, "N/m"), "N/m, normal stiffness")
    c: float = num(3.0e3, nonnegative(1e8, "N s/m"), "N s/m, normal damping")
    mu: float = num(0.9, nonnegative(10.0), "Coulomb friction coefficient")
    v_eps: float = num(0.01, positive(10.0, "m/s"), "m/s, tanh regularization of friction")
    touchdown: str = field(
        default="anywhere",
        metadata={"choices": ("anywhere", "ahead", "release"),
                  "doc": "anywhere: a foot touches down wherever it meets the ground; ahead: a "
                         "foot out of contact may touch down only once it is ahead of the other "
                         "foot along the ground (the compass gait's scuffing treatment); release: "
                         "ahead, and a foot's touchdown also releases the other foot, behind it, "
                         "from the ground (the rigid compass model's instant transfer of support: "
                         "the trailing foot takes no part in the heel strike)"},
    )
    law: str = field(
        default="kelvin-voigt",
        metadata={"choices": ("kelvin-voigt", "hunt-crossley"),
                  "doc": "normal law: kelvin-voigt F_n = max(0, k·δ − c·v_n); hunt-crossley "
                         "F_n = max(0, k·δ·(1 + d·δ̇)), δ̇ = −v_n (no force jump at touchdown; "
                         "c is then unused)"},
    )
    d: float = num(100.0, nonnegative(1e4, "s/m"),
                   "s/m, Hunt–Crossley dissipation (law = hunt-crossley): restitution ≈ 1/(d·v) "
                   "for d·v ≫ 1, 0.05 at the walk's 0.2 m/s touchdown")
    friction: str = field(
        default="explicit",
        metadata={"choices": ("explicit", "implicit"),
                  "doc": "how a fixed-step engine evaluates tanh(v_t/v_eps): explicit at the "
                         "start of the step (the stored orbits' setting; chatters when "
                         "μ·F_n·dt/(m_eff·v_eps) > 2), implicit at the slip velocity the step "
                         "ends with (through the foot's effective tangential mass and the other "
                         "forces' velocity change of the step before; stable for any dt); the "
                         "reference solves the continuous law either way"},
    )


def spec_hash(*parts: object) -> str:
    """A short stable hash of dataclasses/plain values (for provenance and caching)."""
    payload = json.dumps(
        [to_dict(p) if hasattr(p, "__dataclass_fields__") else p for p in parts],
        sort_keys=True, default=str,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


__all__ = ["BipedSpec", "ContactParams", "Ground", "Terrain", "spec_hash"]
