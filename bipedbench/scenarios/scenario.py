"""Scenarios: a biped, a ground, a contact law, a gait and run settings, loaded from TOML.

A scenario file has top-level ``name``, ``description``, ``duration`` (s) and ``dt`` (s) and
the tables ``[body]`` (:class:`~bipedbench.spec.BipedSpec`), ``[ground]``, ``[contact]`` and
``[gait]``; every table is optional and defaults to the paper's values. Built-in scenarios
live in ``bipedbench/scenarios/data/NAME.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from bipedbench.config import build, load_toml, num, parse_override, replace_path, vector, within
from bipedbench.errors import SpecError
from bipedbench.scenarios.gait import Gait
from bipedbench.spec import BipedSpec, ContactParams, Ground
from bipedbench.state import NQ


@dataclass(frozen=True)
class Initial:
    """An explicit initial state (e.g. a point of a periodic orbit), in the order of
    :data:`bipedbench.state.Q_NAMES`; empty = the gait's mid-stance initial condition."""

    q: tuple[float, ...] = vector(NQ, "m, rad: x, z, phi0, phi1, knee0, knee1, ankle0, ankle1")
    qd: tuple[float, ...] = vector(NQ, "their rates")

    def __post_init__(self) -> None:
        if bool(self.q) != bool(self.qd):
            raise SpecError("q" if not self.q else "qd", list(self.q or self.qd),
                            "q and qd must be given together")


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs except the engine and the contact mode."""

    name: str = "custom"
    description: str = ""
    duration: float = num(10.0, within(0.0, 3600.0, "s"), "s, simulated time")
    dt: float = num(1e-4, within(1e-7, 1e-2, "s"), "s, engine time step")
    body: BipedSpec = field(default_factory=BipedSpec)
    ground: Ground = field(default_factory=Ground)
    contact: ContactParams = field(default_factory=ContactParams)
    gait: Gait = field(default_factory=Gait)
    initial: Initial = field(default_factory=Initial)
    gait_source: str = "scenario"  #: where the gait came from (a tuned gait file, or the scenario)

    def __post_init__(self) -> None:
        if self.duration > 0 and self.dt > self.duration:
            raise SpecError("dt", self.dt, f"must be <= duration ({self.duration:g} s)")

    def with_overrides(self, overrides: list[str] | dict[str, Any]) -> Scenario:
        """This scenario with dotted ``key=value`` overrides applied and revalidated."""
        items = overrides.items() if isinstance(overrides, dict) else map(parse_override, overrides)
        out = self
        for key, value in items:
            out = replace_path(out, key, value)
        return out


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in the package."""
    data = resources.files("bipedbench.scenarios") / "data"
    return sorted(p.name[:-5] for p in data.iterdir() if p.name.endswith(".toml"))


def scenario_from_mapping(data: dict[str, Any], source: str) -> Scenario:
    try:
        return build(Scenario, data)
    except SpecError as err:
        raise err.with_source(source) from None


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """A built-in scenario by name, or a TOML file by path, with ``--set`` overrides."""
    text = str(name_or_path)
    path = Path(text)
    if text in builtin_names():
        path = Path(str(resources.files("bipedbench.scenarios") / "data" / f"{text}.toml"))
        source = f"scenario {text}.toml"
    elif path.suffix == ".toml" or path.exists():
        source = f"scenario {path.name}"
    else:
        import difflib

        close = difflib.get_close_matches(text, builtin_names(), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise SpecError(
            "scenario", text, f"is neither a built-in ({', '.join(builtin_names())}) nor a file{hint}"
        )
    data = load_toml(path)
    data.setdefault("name", path.stem)
    return _with_cli_overrides(scenario_from_mapping(data, source), overrides)


def with_tuned_gait(scen: Scenario, engine: str, contact: str, gait: str = "auto") -> Scenario:
    """``scen`` with a stored tuned gait applied: its gait, contact law, orbit start state and dt.

    ``gait`` is ``auto`` (the package's gait for this scenario, engine and contact mode; else
    this engine's shared-contact gait; else the reference's; else the scenario's own), ``none``
    (the scenario's own gait) or the path of a gait TOML written by ``bipedbench tune``.
    Only built-in scenarios have stored gaits.
    """
    from bipedbench.tuning.tune import gait_path, load_gait

    if gait == "none":
        return scen
    if gait == "auto":
        candidates = [gait_path(scen.name, engine, contact), gait_path(scen.name, engine, "shared"),
                      gait_path(scen.name, "reference", "shared")]
        path = next((p for p in candidates if p.exists()), None)
        if path is None or scen.name not in builtin_names():
            return scen
    else:
        path = Path(gait)
        if not path.exists():
            raise SpecError("--gait", gait, "is not a file (use auto, none or a gait TOML)")
    try:
        tuned, orbit = load_gait(path, scen)
    except SpecError as err:
        raise err.with_source(f"gait {path.name}") from None
    changes: dict[str, Any] = {"gait_source": path.name}
    if orbit.get("q0") and orbit.get("qd0"):
        changes["initial"] = Initial(tuple(orbit["q0"]), tuple(orbit["qd0"]))
    if orbit.get("engine") == engine and engine != "reference" and orbit.get("dt"):
        changes["dt"] = float(orbit["dt"])  # the orbit is a fixed point of this time grid
    return replace(tuned, **changes)


def resolve_scenario(
    name_or_path: str | Path, overrides: list[str] | None = None, engine: str | None = None,
    contact: str = "shared", gait: str = "auto",
) -> Scenario:
    """The scenario a run uses: loaded, its tuned gait for ``engine`` applied, then ``--set``."""
    scen = load_scenario(name_or_path)
    if engine is not None:
        scen = with_tuned_gait(scen, engine, contact, gait)
    return _with_cli_overrides(scen, overrides)


def _with_cli_overrides(scen: Scenario, overrides: list[str] | None) -> Scenario:
    """``scen`` with ``--set`` overrides applied; a bad one is an error from ``--set``."""
    if not overrides:
        return scen
    try:
        return scen.with_overrides(overrides)
    except SpecError as err:
        raise err.with_source("--set") from None
