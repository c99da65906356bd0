"""Grounds: a terrain is a continuous piecewise-linear profile z = h(x) in the sagittal plane.

A terrain class gives its :meth:`Terrain.pieces`, each a straight piece (a point on it, its
unit normal) valid from its left end ``x_from`` up to the next piece's. Everything else
(height, normal and tangent at a point, a foot's penetration, the hip's height for the fall
test) follows from the pieces, so one class is all a new ground needs; the shared contact law
and the reference solver take any terrain, an engine's native contact a terrain when it
declares ``native_terrain`` (else only a straight ground). Walks start at x = 0, so a profile
must pass through the origin.

The *nominal* direction (:attr:`Terrain.slope`, :attr:`Terrain.normal`,
:attr:`Terrain.tangent`) is the piece under the origin: the gait's section, the touchdown
rule's "ahead", step lengths and the reports' normal force are taken along it.

Frame: x forward, z up (m); slopes in rad, positive uphill towards +x.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, ClassVar, NamedTuple

from bipedbench.core.config import num, vector, within
from bipedbench.core.errors import SpecError

#: rad, the steepest piece a terrain may have (the fall test and the gaits assume a walkable ground)
MAX_PIECE_SLOPE = 0.5


class Piece(NamedTuple):
    """One straight piece of a profile: valid for x ≥ ``x_from`` (m) up to the next piece's;
    (x0, z0) m a point on it; (nx, nz) its unit normal, pointing out of the ground."""

    x_from: float
    x0: float
    z0: float
    nx: float
    nz: float


class Slab(NamedTuple):
    """A box under one piece of a terrain, for an engine's native ground: centre (cx, cz) m,
    half length along the piece and half thickness along its normal (m), the piece's slope
    ``angle`` (rad); unit tangent (cos, sin) and normal (−sin, cos) of the angle."""

    cx: float
    cz: float
    half_length: float
    half_thickness: float
    angle: float


@dataclass(frozen=True)
class Terrain(ABC):
    """A ground profile (see the module docstring). Subclasses are frozen dataclasses whose
    fields are the scenario's ``[ground]`` keys, registered under ``kind`` by
    :func:`register_terrain`."""

    kind: ClassVar[str] = ""

    @classmethod
    def table_class(cls, path: str, data: Mapping[str, Any]) -> tuple[type[Terrain], dict[str, Any]]:
        """The class and keys of a ``[ground]`` table (:func:`resolve_table`)."""
        return resolve_table(path, data)

    @property
    def table_tag(self) -> dict[str, str]:
        """What a ``[ground]`` table names besides the fields: its ``kind`` (none for a line)."""
        return {} if self.kind == Ground.kind else {"kind": self.kind}

    @abstractmethod
    def pieces(self) -> tuple[Piece, ...]:
        """The profile's straight pieces, left to right, the first from x = −inf."""

    @cached_property
    def _pieces(self) -> tuple[Piece, ...]:
        return self.pieces()

    @property
    def straight(self) -> bool:
        """Whether the profile is one straight line (every engine's native ground)."""
        return len(self._pieces) == 1

    def piece_at(self, x: float) -> Piece:
        """The piece under world x (m)."""
        pieces = self._pieces
        for piece in reversed(pieces):
            if x >= piece.x_from:
                return piece
        return pieces[0]

    def frame_lookup(self) -> Callable[[float], tuple[float, float, float, float]]:
        """A function of world x (m) giving the piece under it as (x0, z0, nx, nz), for hot
        loops: a constant for a straight ground."""
        if self.straight:
            p = self._pieces[0]
            line = (p.x0, p.z0, p.nx, p.nz)
            return lambda x: line
        return lambda x: self.piece_at(x)[1:]  # type: ignore[return-value]

    def height(self, x: float) -> float:
        """m, ground z at world x."""
        p = self.piece_at(x)
        return p.z0 - (x - p.x0) * p.nx / p.nz

    def normal_at(self, x: float) -> tuple[float, float]:
        """Unit normal (x, z) of the piece under world x, pointing out of the ground."""
        p = self.piece_at(x)
        return p.nx, p.nz

    def tangent_at(self, x: float) -> tuple[float, float]:
        """Unit tangent (x, z) of the piece under world x, pointing forward."""
        p = self.piece_at(x)
        return p.nz, -p.nx

    def penetration(self, px: float, pz: float) -> float:
        """m, the depth of point (px, pz) below the piece under px, along its normal
        (positive inside the ground)."""
        p = self.piece_at(px)
        return -((px - p.x0) * p.nx + (pz - p.z0) * p.nz)

    @property
    def slope(self) -> float:
        """rad, the nominal slope (the piece under the origin)."""
        p = self.piece_at(0.0)
        return math.atan2(-p.nx, p.nz) + 0.0  # + 0.0: a level piece reads 0, not −0

    @property
    def normal(self) -> tuple[float, float]:
        """The nominal unit normal (x, z)."""
        return self.normal_at(0.0)

    @property
    def tangent(self) -> tuple[float, float]:
        """The nominal unit tangent (x, z)."""
        return self.tangent_at(0.0)

    def slabs(self, offset: float, half_thickness: float, reach: float = 1.0e3) -> list[Slab]:
        """One box per piece, its top face the piece shifted by −``offset`` (m, e.g. a foot
        sphere's radius, so the sphere's penetration is the foot point's δ) along the piece's
        normal; the first and last boxes reach ``reach`` m beyond the inner vertices."""
        inner = [p.x_from for p in self._pieces[1:]] or [0.0]
        ends = [inner[0] - reach, *inner, inner[-1] + reach]  # m, the boxes' ends in x
        depth = offset + half_thickness
        out = []
        for p, lo, hi in zip(self._pieces, ends, ends[1:], strict=False):
            xm = 0.5 * (lo + hi)
            zm = p.z0 - (xm - p.x0) * p.nx / p.nz
            out.append(Slab(xm - depth * p.nx, zm - depth * p.nz, 0.5 * (hi - lo) / p.nz,
                            half_thickness, math.atan2(-p.nx, p.nz)))
        return out

    def flat_table(self) -> list[float]:
        """The pieces as numbers for compiled code: [n, then x_from, x0, z0, nx, nz per piece]."""
        out = [float(len(self._pieces))]
        for p in self._pieces:
            out.extend(p)
        return out

    def describe(self) -> str:
        """One line for reports and errors."""
        return f"{self.kind or type(self).__name__} ({len(self._pieces)} pieces)"


@dataclass(frozen=True)
class Ground(Terrain):
    """The ground line through the origin at slope α (rad, positive uphill towards +x)."""

    kind: ClassVar[str] = "line"

    slope: float = num(0.0, within(-MAX_PIECE_SLOPE, MAX_PIECE_SLOPE, "rad"),  # type: ignore[assignment]
                       "rad, uphill positive")

    def pieces(self) -> tuple[Piece, ...]:
        nx, nz = self.normal
        return (Piece(-math.inf, 0.0, 0.0, nx, nz),)

    @property
    def normal(self) -> tuple[float, float]:
        """Unit normal (x, z), pointing out of the ground."""
        return (-math.sin(self.slope), math.cos(self.slope))

    @property
    def tangent(self) -> tuple[float, float]:
        """Unit tangent (x, z), pointing forward along the ground."""
        return (math.cos(self.slope), math.sin(self.slope))

    def height(self, x: float) -> float:
        """m, ground z at world x."""
        return x * math.tan(self.slope)

    def describe(self) -> str:
        return f"line at slope {self.slope:g} rad"


@dataclass(frozen=True)
class Polyline(Terrain):
    """The profile through the vertices (x_i, z_i) (m), extended straight beyond the first and
    the last; it must pass through the origin."""

    kind: ClassVar[str] = "polyline"

    x: tuple[float, ...] = vector(None, "m, the vertices' x, increasing")
    z: tuple[float, ...] = vector(None, "m, the vertices' heights")

    def __post_init__(self) -> None:
        if len(self.x) < 2:
            raise SpecError("x", list(self.x), "must list at least 2 vertices")
        if len(self.z) != len(self.x):
            raise SpecError("z", list(self.z), f"must have one height per x ({len(self.x)})")
        for a, b in zip(self.x, self.x[1:], strict=False):
            if not b > a:
                raise SpecError("x", list(self.x), "must increase strictly")
        for i, (a, b) in enumerate(zip(self.x, self.x[1:], strict=False)):
            angle = math.atan2(self.z[i + 1] - self.z[i], b - a)
            if abs(angle) > MAX_PIECE_SLOPE:
                raise SpecError("z", list(self.z), f"piece {i} rises at {angle:.3f} rad, beyond "
                                f"±{MAX_PIECE_SLOPE} rad")
        if abs(self.height(0.0)) > 1e-12:
            raise SpecError("z", list(self.z), "the profile must pass through the origin "
                            "(walks start at x = 0)")

    def pieces(self) -> tuple[Piece, ...]:
        out = []
        for i in range(len(self.x) - 1):
            dx, dz = self.x[i + 1] - self.x[i], self.z[i + 1] - self.z[i]
            length = math.hypot(dx, dz)
            out.append(Piece(-math.inf if i == 0 else self.x[i], self.x[i], self.z[i],
                             -dz / length, dx / length))
        return tuple(out)


_TERRAINS: dict[str, type[Terrain]] = {}


#: what a terrain's fields may not be called (the line's ``slope`` is its nominal slope)
RESERVED = frozenset(name for name in dir(Terrain) if not name.startswith("__"))


def register_terrain(cls: type[Terrain]) -> type[Terrain]:
    """Make ``cls`` loadable as ``[ground] kind = "<cls.kind>"`` (usable as a decorator)."""
    if not cls.kind:
        raise ValueError(f"{cls.__name__} needs a class attribute 'kind'")
    shadowed = sorted({f.name for f in fields(cls)} & RESERVED - ({"slope"} if cls is Ground
                                                                  else set()))
    if shadowed:
        raise ValueError(f"{cls.__name__}: field(s) {', '.join(shadowed)} would shadow the "
                         "terrain's own attributes (rename them)")
    _TERRAINS[cls.kind] = cls
    return cls


register_terrain(Ground)
register_terrain(Polyline)


def terrain_kinds() -> list[str]:
    """The registered terrain kinds."""
    return sorted(_TERRAINS)


def resolve_table(path: str, data: Mapping[str, Any]) -> tuple[type[Terrain], dict[str, Any]]:
    """The terrain class a ``[ground]`` table names by ``kind`` (default ``line``) and the
    table's other keys."""
    rest = dict(data)
    kind = rest.pop("kind", Ground.kind)
    if kind not in _TERRAINS:
        raise SpecError(f"{path}.kind" if path else "kind", kind,
                        f"unknown terrain (known: {', '.join(terrain_kinds())})")
    return _TERRAINS[kind], rest
