"""How the spec's contact parameters map onto Box2D's native contact (rigid, impulses)."""

from __future__ import annotations

from bipedbench.engines.base import NativeMapping

#: one entry per contact parameter of the spec: whether Box2D's native contact can take it
NATIVE_MAPPING: tuple[NativeMapping, ...] = (
    NativeMapping(
        "k", False,
        "rigid contact (sequential impulses, non-penetration of the normal velocity): no "
        "stiffness; penetration beyond b2_linearSlop = 5 mm (a compile-time constant) is "
        "pushed out by the position pass at b2_baumgarte = 0.2 per step, smaller penetration "
        "stays; the circle touches the ground when the foot point reaches the ground line",
    ),
    NativeMapping(
        "c", False,
        "rigid contact: no damping; a touchdown stops the foot's normal velocity in one "
        "step (one inelastic impulse)",
    ),
    NativeMapping(
        "mu", True,
        "b2Fixture.friction = mu on the foot circles and on the ground box (Box2D mixes "
        "them as sqrt(mu·mu) = mu); exact Coulomb cone solved per contact point",
    ),
    NativeMapping(
        "v_eps", False,
        "exact Coulomb friction in the impulse solver: no tanh regularization, the stance "
        "foot sticks instead of creeping",
    ),
    NativeMapping(
        "restitution", True,
        "b2Fixture.restitution = 0 on feet and ground (Box2D mixes by max → 0)",
    ),
    NativeMapping(
        "law", False,
        "rigid contact: no normal law (Kelvin–Voigt or Hunt–Crossley); the closest is "
        "restitution 0",
    ),
)
