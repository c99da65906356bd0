"""Scenarios: a biped, a ground, a contact law, a gait and run settings, loaded from TOML.

A scenario file has top-level ``name``, ``description``, ``duration`` (s) and ``dt`` (s) and
the tables ``[body]`` (:class:`~bipedbench.core.spec.BipedSpec`), ``[ground]`` (a terrain of
:mod:`bipedbench.core.terrain`: ``slope = α`` for a line, or a registered ``kind``), ``[contact]``,
``[gait]`` and ``[control]`` (:class:`~bipedbench.scenarios.control.Control`: open loop, or
step-to-step feedback); every table is optional and defaults to the paper's values. Built-in scenarios
live in ``bipedbench/scenarios/data/NAME.toml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields, is_dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

from bipedbench.core.config import (
    build,
    check_value,
    load_toml,
    num,
    parse_override,
    positive,
    replace_path,
    vector,
    within,
)
from bipedbench.core.errors import NO_VALUE, SpecError
from bipedbench.core.spec import BipedSpec, ContactParams, Ground, Terrain
from bipedbench.core.state import NQ
from bipedbench.scenarios.control import Control
from bipedbench.scenarios.gait import Gait


@dataclass(frozen=True)
class Initial:
    """An explicit initial state (e.g. a point of a periodic orbit), in the order of
    :data:`bipedbench.core.state.Q_NAMES`; empty = the gait's mid-stance initial condition."""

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
    duration: float = num(10.0, positive(3600.0, "s"), "s, simulated time")
    dt: float = num(1e-4, within(1e-7, 1e-2, "s"), "s, engine time step")
    body: BipedSpec = field(default_factory=BipedSpec)
    ground: Terrain = field(default_factory=Ground)  #: any registered terrain (``kind``)
    contact: ContactParams = field(default_factory=ContactParams)
    gait: Gait = field(default_factory=Gait)
    initial: Initial = field(default_factory=Initial)
    push: float = num(0.0, within(-1.0, 1.0, "m/s"), "m/s, added to the hip's horizontal velocity at t = 0")
    control: Control = field(default_factory=Control)
    #: whether the default comparison also runs it with each engine's native contact (false for a
    #: study of the shared law that most native contacts cannot express)
    native_contact: bool = True
    gait_source: str = "scenario"  #: where the gait came from (a tuned gait file, or the scenario)
    #: one line when the engine runs a gait tuned in another engine (none of its own stored)
    gait_warning: str = ""

    def __post_init__(self) -> None:
        if self.dt > self.duration:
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
    data = load_toml(path, "scenario")
    data.setdefault("name", path.stem)
    return _with_cli_overrides(scenario_from_mapping(data, source), overrides)


#: fields of a scenario that a stored gait need not share with the scenario it was tuned for
_NOT_CONTENT = ("name", "description", "duration", "gait", "gait_source", "gait_warning", "push",
                "control")
#: the scenario fields a stored orbit start was solved for: a --set that changes one drops the start
_ORBIT_INPUTS = ("gait", "body", "contact", "ground")


def check_field(name: str, value: Any) -> Any:
    """``value`` checked by the rule of the Scenario number ``name`` (``duration``, ``dt``, or
    a table's ``contact.d``): one rule for a file, ``--set``, a flag and a gait file's orbit."""
    table, _, key = name.rpartition(".")
    owner = type(getattr(Scenario(), table)) if table else Scenario
    meta = next(f.metadata for f in fields(owner) if f.name == key)
    return check_value(name, value, float, meta)


def read_gait_file(path: Path) -> dict[str, Any]:
    """A gait file's tables, checked for shape (``[gait]`` a table, the ``[orbit]`` fields a run
    or a seed uses of the right type); the values are checked when applied."""
    data = load_toml(path, "--gait")
    source = str(path)
    if "gait" not in data:
        raise SpecError("gait", NO_VALUE, "missing: a gait file has a [gait] table", source)
    for table in ("gait", "contact", "ground", "orbit", "control"):
        if table in data and not isinstance(data[table], dict):
            raise SpecError(table, data[table], "must be a table", source)
    for key, value in data.get("orbit", {}).items():
        _check_orbit_field(key, value, source)
    return data


_ORBIT_NUMBERS = ("dt", "residual", "advance_m", "max_multiplier")
_ORBIT_LISTS = ("q0", "qd0", "section", "multipliers_re", "multipliers_im")


def _check_orbit_field(key: str, value: Any, source: str) -> None:
    """One ``[orbit]`` field a run or a seed reads, of the right type (others are notes)."""
    def number(v: Any) -> bool:
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

    if key in _ORBIT_NUMBERS and not number(value):
        raise SpecError(f"orbit.{key}", value, "must be a finite number", source)
    if key in _ORBIT_LISTS and not (isinstance(value, list) and all(number(v) for v in value)):
        raise SpecError(f"orbit.{key}", value, "must be a list of finite numbers", source)
    if key in ("engine", "contact") and not isinstance(value, str):
        raise SpecError(f"orbit.{key}", value, "must be a string", source)


def _content_mismatch(scen: Scenario, builtin: str, data: dict[str, Any]) -> str | None:
    """Where ``scen`` differs from what the stored gait ``data`` of ``builtin`` was tuned for
    (its ground, contact law, body and the built-in's non-gait settings); None if nowhere."""
    base = load_scenario(builtin)
    want = {f.name: getattr(base, f.name) for f in fields(Scenario) if f.name not in _NOT_CONTENT}
    want["contact"] = build(ContactParams, data.get("contact", {}))
    want["ground"] = build(*Ground.table_class("ground", data.get("ground", {"slope": base.ground.slope})))
    for key, tuned in want.items():
        have = getattr(scen, key)
        if have != tuned:
            return f"{key}{_first_difference(have, tuned)}"
    return None


def _first_difference(have: Any, tuned: Any) -> str:
    """The first field of two dataclasses that differs, as ``.name = have, tuned for x``."""
    if is_dataclass(have) and type(have) is type(tuned):
        for f in fields(have):
            if getattr(have, f.name) != getattr(tuned, f.name):
                return f".{f.name} = {getattr(have, f.name)!r}, tuned for {getattr(tuned, f.name)!r}"
    return f" = {have!r}, tuned for {tuned!r}"


def _stored_gait_for(scen: Scenario, engine: str, contact: str) -> tuple[Path | None, str]:
    """The package's tuned gait that fits ``scen`` by content (its path), else None and why not.

    Candidates: the built-in of the scenario's name first, then the others; each built-in's
    gait for this engine and contact, else this engine's shared-contact gait, else the
    reference's.
    """
    from bipedbench.scenarios.gait_file import gait_path

    names = builtin_names()
    order = ([scen.name] if scen.name in names else []) + [n for n in names if n != scen.name]
    why = "no stored gait for this scenario"
    for name in order:
        candidates = [gait_path(name, engine, contact), gait_path(name, engine, "shared"),
                      gait_path(name, "reference", "shared")]
        path = next((p for p in candidates if p.exists()), None)
        if path is None:
            continue
        mismatch = _content_mismatch(scen, name, read_gait_file(path))
        if mismatch is None:
            return path, ""
        if name == scen.name:
            why = f"{path.name} does not fit: {mismatch}"
    return None, why


def with_tuned_gait(scen: Scenario, engine: str, contact: str, gait: str = "auto") -> Scenario:
    """``scen`` with a stored tuned gait applied: its gait, contact law, orbit start state and dt.

    ``gait`` is ``auto`` (the package's gait tuned for this scenario's content, see
    :func:`_stored_gait_for`; else the scenario's own, with ``gait_source`` saying why),
    ``reference`` (the reference's stored gait and orbit start, whatever the engine: every
    engine on the same gait, open loop), ``none`` (the scenario's own gait) or the path of a gait TOML
    written by ``bipedbench tune``.
    """
    from bipedbench.scenarios.gait_file import load_gait

    if gait == "none":
        return scen
    if gait in ("auto", "reference"):
        owner = (engine, contact) if gait == "auto" else ("reference", "shared")
        path, why = _stored_gait_for(scen, *owner)
        if path is None:
            return replace(scen, gait_source=f"scenario (own gait: {why})")
    else:
        path = Path(gait)
        if not path.exists():
            raise SpecError("--gait", gait, "is not a file (use auto, none or a gait TOML)")
    source = str(path)
    try:
        tuned, orbit = load_gait(path, scen)
    except SpecError as err:
        raise (err if err.source else err.with_source(source)) from None
    changes: dict[str, Any] = {"gait_source": path.name}
    owner = orbit.get("engine")
    if gait == "auto" and owner and owner != engine:
        changes["gait_warning"] = borrowed_gait_warning(engine, scen.name, contact, owner, path.name)
    if gait == "reference" or (orbit.get("engine"), orbit.get("contact", "shared")) != (engine,
                                                                                     contact):
        # feedback is designed on one engine's own step map; the same gait runs open loop
        changes["control"] = Control()
    if orbit.get("q0") or orbit.get("qd0"):
        try:
            changes["initial"] = build(Initial, {"q": orbit.get("q0", []), "qd": orbit.get("qd0", [])})
        except SpecError as err:
            raise SpecError(f"orbit.{err.field}", err.value, err.rule, source) from None
    if orbit.get("engine") == engine and engine != "reference" and orbit.get("dt"):
        # the orbit is a fixed point of this time grid
        try:
            changes["dt"] = check_field("dt", orbit["dt"])
        except SpecError as err:
            raise SpecError("orbit.dt", err.value, err.rule, source) from None
    return replace(tuned, **changes)


def borrowed_gait_warning(engine: str, scenario: str, contact: str, owner: str, file: str) -> str:
    """The one-line warning of a run on a gait tuned in another engine."""
    return (f"{engine} has no tuned gait for {scenario} ({contact} contact): it runs {owner}'s "
            f"{file}, whose periodic orbit is not one of {engine}'s (tune one: bipedbench tune "
            f"--engine {engine} --scenario {scenario} --contact {contact})")


_WARNED: set[str] = set()  #: warnings printed in this process


def _warn_once(message: str) -> None:
    """``message`` on stderr as a bipedbench warning, once per process."""
    if message not in _WARNED:
        _WARNED.add(message)
        print(f"bipedbench: warning: {message}", file=sys.stderr)


def resolve_scenario(
    name_or_path: str | Path, overrides: list[str] | None = None, engine: str | None = None,
    contact: str = "shared", gait: str = "auto",
) -> Scenario:
    """The scenario a run uses: loaded, its tuned gait for ``engine`` applied, then ``--set``.

    An override that changes the gait, body, contact or ground a stored orbit start was solved
    for drops that start: the run starts from the gait law with the user's values.
    """
    scen = load_scenario(name_or_path)
    if engine is None:
        return _with_cli_overrides(scen, overrides)
    tuned = with_tuned_gait(scen, engine, contact, gait)
    if tuned.gait_warning:
        _warn_once(tuned.gait_warning)
    out = _with_cli_overrides(tuned, overrides)
    changed = [k for k in _ORBIT_INPUTS if getattr(out, k) != getattr(tuned, k)]
    if changed and tuned.initial.q and out.initial == tuned.initial:
        out = replace(out, initial=Initial(), gait_source=f"{tuned.gait_source} with --set "
                      f"{', '.join(changed)} (started from the gait law, not the stored orbit)")
    if changed and tuned.control.closed_loop and out.control == tuned.control:
        out = replace(out, control=Control(), gait_source=f"{out.gait_source}; open loop: the "
                      "stored feedback was designed for the stored orbit")
    return out


def check_unique_names(scenarios: list[str], overrides: list[str] | None = None) -> None:
    """Refuse a comparison whose scenarios share a name: a trial is named by engine, scenario
    name and contact mode, so two scenarios of one name would overwrite each other's results."""
    if not scenarios:
        raise SpecError("--scenarios", "", "must name at least one scenario")
    seen: dict[str, str] = {}
    for given in scenarios:
        name = load_scenario(given, overrides).name
        if name in seen:
            raise SpecError("--scenarios", ",".join(scenarios),
                            f"'{seen[name]}' and '{given}' are both named '{name}' (trial names must "
                            "be unique: give one file another name, or drop --set name)")
        seen[name] = given


def _with_cli_overrides(scen: Scenario, overrides: list[str] | None) -> Scenario:
    """``scen`` with ``--set`` overrides applied; a bad one is an error from ``--set``."""
    if not overrides:
        return scen
    try:
        return scen.with_overrides(overrides)
    except SpecError as err:
        raise err.with_source("--set") from None
