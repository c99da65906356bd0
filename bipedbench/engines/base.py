"""The adapter contract: what every engine (built-in or plugin) implements.

An adapter is built from a :class:`SimSetup` (the spec, the ground, the contact law and
mode, dt). The gait driver then only ever calls:

* ``set_state(q, qd)`` / ``get_state()``: the full planar state, see :mod:`bipedbench.core.state`;
* ``foot_state()``: world positions and velocities of both point feet, (2, 2) each: the
  state at which the engine will apply the next step's foot forces (the current state for
  most engines; pymunk, which applies forces at the end of its position update, reports the
  end-of-step position and the mid-step velocity);
* ``step(target_pos, target_vel, foot_forces)``: advance by one ``dt``; the four prescribed
  slides (knee0, knee1, ankle0, ankle1) must reach ``target_pos`` (m) with ``target_vel``
  (m/s) at the end of the step ("infinite-gain position control"); in ``shared`` contact
  mode ``foot_forces`` (2, 2) is the ground force on each foot (N, world x, z), to be held
  constant over the step; in the other modes it is ``None``;
* ``foot_grf()``: the ground force on each foot over the last step (N, world x, z);
* ``joint_forces()``: the force each prescribed slide exerted over the last step (N,
  positive pushing the outer body away from the hip);
* ``close()``.

Optional methods (the driver and the benchmark use them when present; "n/a" otherwise):

* ``foot_state_lag``: a class attribute, the time of ``foot_state()`` after the start of the
  step, in steps (default 0; pymunk's end-of-step position: 1). The driver times the shared
  force, and with it the contact events, by it.

* ``gait_package``: a class attribute, the importable package whose folder holds the
  engine's tuned gait files ``<scenario>-<engine>-<contact>.toml`` (a plugin ships them as
  package data). The harness looks a run's gait up there and ``bipedbench tune`` /
  ``bipedbench control --write`` write there; without it, the core package's
  ``bipedbench/scenarios/data/gaits/`` (see :func:`bipedbench.engines.registry.gait_package`).
* ``step_map_resolution``: a class attribute, the smallest change of the section state the
  engine's step map resolves (rounding noise of a float32 engine; default 0). ``bipedbench
  tune`` takes its finite differences (100×) and its orbit tolerance (10×) above it.
* ``step_cost``: a class attribute, the CPU time of one of the engine's steps on this model
  relative to a MuJoCo step (default 1). ``compare`` starts the costliest trials first, so that
  its workers finish together.
* ``foot_state_flat()``: the numbers of ``foot_state()`` as a tuple of 8 plain Python
  floats ``(p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z)``, bit-identical to it. The stepped
  driver then evaluates the shared law without building and unpacking two arrays per step
  (about 1 µs of a 5–10 µs engine step).
* ``step_flat(target_pos, target_vel, foot_forces)`` and ``foot_grf_flat()``: ``step`` and
  ``foot_grf()`` on plain floats (the targets as lists of 4, the forces as (F0x, F0z, F1x,
  F1z) N), bit-identical to them (:class:`FlatStep`): the stepped driver then builds no small
  arrays per step.
* ``bare_loop(n_steps, targets_pos, targets_vel)``: advance ``n_steps`` steps from the
  current state in the tightest loop the engine's raw API allows, doing the same work as
  ``step`` (the targets, in ``shared`` mode the shared law of
  :class:`bipedbench.core.contact.ContactLaw` evaluated on the engine's foot state each step and
  applied) but nothing else: no recording, no checks, no metrics. ``targets_pos`` and
  ``targets_vel`` are ``(n_steps, 4)`` arrays, row n for the end of step n (as the driver
  passes them). Must end in the same state as the driver's loop would (``get_state()``
  after it is bit-identical to the driver's sample at that step); the floor that
  ``bipedbench bench`` measures the harness against.

:class:`AdapterBase` holds the defaults: the optional class attributes at their defaults,
``foot_state()`` built from ``foot_state_flat()``, and a ``close()`` that releases nothing. An
adapter may inherit it or define everything itself; the driver needs only the methods above.

With ``SimSetup.fixed_hip`` the hip stays where ``set_state`` put it and its velocity is zero
whatever ``qd`` said (adapters may reject a non-zero hip velocity).

Frames: x forward, z up (a 2D engine with y up maps z to its y). Angles from the downward
vertical, positive with the foot ahead of the hip.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np

from bipedbench.core.contact import ContactLaw, sample_every
from bipedbench.core.spec import BipedSpec, ContactParams, Terrain

ContactMode = Literal["shared", "native", "off"]
CONTACT_MODES: tuple[str, ...] = ("shared", "native")


class Capability:
    """Names of the features an adapter can declare (gz-physics style)."""

    SHARED_CONTACT = "shared_contact"  #: accepts external foot forces (the shared law)
    NATIVE_CONTACT = "native_contact"  #: has its own foot-ground contact
    NATIVE_COMPLIANT = "native_compliant"  #: native contact takes a stiffness in N/m
    #: native contact on any terrain's pieces (without it, native contact on a straight ground only)
    NATIVE_TERRAIN = "native_terrain"
    NO_CONTACT = "no_contact"  #: can run with contact off (free fall)
    FIXED_HIP = "fixed_hip"  #: can pin the hip to the world (pendulum checks)
    JOINT_FORCES = "joint_forces"  #: reports the prescribed slides' forces
    NATIVE_2D = "native_2d"  #: a 2D engine (no plane constraint needed)
    CONTINUOUS = "continuous"  #: integrates a whole program at once (``simulate``)
    DETERMINISTIC = "deterministic"  #: identical runs are bit-identical


def terrain_unsupported(cls: type, setup: SimSetup) -> str | None:
    """Why adapter ``cls`` cannot run ``setup``'s ground in its contact mode, or None: a native
    contact without ``native_terrain`` builds a straight ground only."""
    if (setup.mode == "native" and not setup.ground.straight
            and Capability.NATIVE_TERRAIN not in cls.capabilities):
        return (f"engine '{cls.name}': its native contact builds a straight ground only, not "
                f"{setup.ground.describe()} (run it in shared contact)")
    return None


def mode_capability(mode: str) -> str:
    """The capability a contact mode needs."""
    return {
        "shared": Capability.SHARED_CONTACT,
        "native": Capability.NATIVE_CONTACT,
        "off": Capability.NO_CONTACT,
    }[mode]


@dataclass(frozen=True)
class SimSetup:
    """What an adapter is built from. Units SI."""

    spec: BipedSpec
    ground: Terrain
    contact: ContactParams
    mode: ContactMode = "shared"
    dt: float = 1e-4
    fixed_hip: bool = False


@dataclass(frozen=True)
class NativeMapping:
    """How one contact parameter of the spec maps onto an engine's native contact."""

    parameter: str  #: k, c, mu, v_eps or restitution
    expressed: bool  #: whether the engine can take it
    how: str  #: the engine setting it became, or why it cannot


@runtime_checkable
class EngineAdapter(Protocol):
    """The adapter contract (see the module docstring)."""

    name: ClassVar[str]
    capabilities: ClassVar[frozenset[str]]
    native_mapping: ClassVar[tuple[NativeMapping, ...]]

    def __init__(self, setup: SimSetup) -> None: ...

    @classmethod
    def engine_version(cls) -> str: ...

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None: ...

    def get_state(self) -> tuple[np.ndarray, np.ndarray]: ...

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]: ...

    def step(
        self, target_pos: np.ndarray, target_vel: np.ndarray, foot_forces: np.ndarray | None
    ) -> None: ...

    def foot_grf(self) -> np.ndarray: ...

    def joint_forces(self) -> np.ndarray: ...

    def close(self) -> None: ...


@runtime_checkable
class FlatFeet(Protocol):
    """An adapter with the optional ``foot_state_flat()`` (the driver's fast path)."""

    def foot_state_flat(self) -> tuple[float, ...]: ...


@runtime_checkable
class FlatStep(Protocol):
    """An adapter with the optional plain-float step (the stepped driver's fast path):
    ``step_flat(target_pos, target_vel, foot_forces)`` is ``step`` with the targets as lists of
    4 floats (m, m/s) and the shared foot forces as (F0x, F0z, F1x, F1z) N (None outside shared
    mode); ``foot_grf_flat()`` is ``foot_grf()`` as (F0x, F0z, F1x, F1z) N. Both are
    bit-identical to the array forms and spare the driver two arrays per step."""

    def step_flat(self, target_pos: list[float], target_vel: list[float],
                  foot_forces: tuple[float, float, float, float] | None) -> None: ...

    def foot_grf_flat(self) -> tuple[float, float, float, float]: ...


@runtime_checkable
class BareLoop(Protocol):
    """An adapter with the optional ``bare_loop()`` (the floor ``bipedbench bench`` measures)."""

    def bare_loop(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray) -> None: ...


@runtime_checkable
class ContactSwitches(Protocol):
    """A continuous engine that reports its contact events and the force peaks after
    touchdowns: (t s, foot, "on" | "off" | "peak", (F_x, F_z) N) each."""

    def contact_switches(self) -> list[tuple[float, int, str, tuple[float, float]]]: ...


class AdapterBase:
    """Defaults an adapter inherits (see the module docstring): the optional class attributes,
    ``foot_state()`` from the adapter's ``foot_state_flat()`` and an empty ``close()``. An
    adapter whose feet are not read as 8 floats overrides ``foot_state()`` instead."""

    native_mapping: ClassVar[tuple[NativeMapping, ...]] = ()
    foot_state_lag: ClassVar[float] = 0.0  #: steps after a step's start that foot_state() is at
    step_map_resolution: ClassVar[float] = 0.0  #: smallest section change the step map resolves
    step_cost: ClassVar[float] = 1.0  #: a step's CPU time relative to MuJoCo's on this model

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Both feet's world positions (2, 2) m and velocities (2, 2) m/s (row = foot)."""
        out = np.array(self.foot_state_flat()).reshape(2, 2, 2)  # type: ignore[attr-defined]
        return out[0], out[1]

    def close(self) -> None:
        """Release the engine's resources (nothing here)."""

    def bare_law(self, n_steps: int, targets_pos: np.ndarray, targets_vel: np.ndarray):
        """For a ``bare_loop`` in shared mode: (the shared law, engine steps per recorded
        sample), its effective masses to be refreshed at that interval as the driver does; or
        None when the law's stateful touchdown rule has run the whole loop already, through its
        two-foot entry point :meth:`~bipedbench.core.contact.ContactLaw.drive`."""
        setup = self.setup  # type: ignore[attr-defined]
        law = ContactLaw(setup.contact, setup.ground, setup.dt, setup.spec)
        every = sample_every(setup.dt)
        if law.gated:
            law.drive(self, targets_pos[:n_steps], targets_vel[:n_steps], every)
            return None
        return law, every
