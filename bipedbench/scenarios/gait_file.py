"""Tuned gait files: where they are, their TOML text, reading one back (a tuner writes them:
:mod:`bipedbench.studies.tuning.tuned_gait`).

A gait file is ``<scenario>-<engine>-<contact>.toml`` in the engine's gait folder
(:func:`engine_gaits_dir`: ``bipedbench/scenarios/data/gaits/`` for the built-ins, the plugin's
``gait_package`` for a plugin)::

    [gait]      the Gait fields, loadable into a Scenario (v0, v_sw, phi_sw, phi0: the
                orbit's section state expressed as the mid-stance initial condition)
    [contact]   the shared law's parameters the orbit was solved with
    [ground]    slope
    [orbit]     residual, multipliers_re, multipliers_im, max_multiplier, stable,
                steps_before_fall, steps_walked, push_steps (push m/s -> steps), section
                (7, named by section_names), q0, qd0 (full state at t = 0), scenario, engine, dt,
                contact, advance_m, theta_td_rad (θ at the other foot's touchdown, when
                measured), free and imposed (name -> {target, achieved}; with imposed
                conditions), command, ...

Units: SI (m, m/s, rad, rad/s, s), as in the scenario files.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from bipedbench.scenarios.control import Control
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.scenario import Scenario


def gaits_dir() -> Path:
    """The core package's folder of stored tuned gaits (the built-in engines')."""
    return Path(str(resources.files("bipedbench.scenarios") / "data" / "gaits"))


def engine_gaits_dir(engine: str) -> Path:
    """The folder of ``engine``'s stored tuned gaits: a plugin's own (the package its adapter
    names in ``gait_package``, shipped as package data), else the core package's."""
    from bipedbench.engines.registry import gait_package

    package = gait_package(engine)
    return gaits_dir() if package is None else Path(str(resources.files(package)))


def gait_path(scenario_name: str, engine: str, contact: str = "shared") -> Path:
    """The stored gait file of ``engine`` for a scenario and contact mode (it may not exist)."""
    return engine_gaits_dir(engine) / f"{scenario_name}-{engine}-{contact}.toml"


DESIGN_GAPS = "no-design.toml"  #: in a gait folder: combinations with no design that holds


def design_gap(scenario_name: str, engine: str, contact: str = "shared") -> str | None:
    """Why ``engine``'s stored ``scenario_name`` gait in ``contact`` mode has no step-to-step
    design that holds (the measurement, one line), or None when it is not listed.

    The list is the ``DESIGN_GAPS`` file of the engine's gait folder: one table per
    combination, named as its gait file's stem, with ``reason`` and ``command`` (what to run
    to measure it again).
    """
    entry = _design_gaps(engine_gaits_dir(engine)).get(f"{scenario_name}-{engine}-{contact}")
    return None if entry is None else str(entry["reason"])


def control_note(row: dict[str, Any]) -> str | None:
    """For a result row of an open-loop run: why its combination has no step-to-step design
    (:func:`design_gap`), else None. Read when the row is shown, so that a cached row says
    what the stored gaits say now."""
    if row.get("control") != "open loop" or not row.get("scenario"):
        return None
    try:
        return design_gap(str(row["scenario"]), str(row["engine"]), str(row["contact"]))
    except ModuleNotFoundError:  # a plugin's gait package that is gone
        return None


def design_gaps(folder: Path) -> dict[tuple[str, str, str], str]:
    """Every (scenario, engine, contact) listed in ``folder``'s ``DESIGN_GAPS`` file -> reason."""
    out = {}
    for stem, entry in _design_gaps(folder).items():
        scenario, engine, contact = stem.rsplit("-", 2)
        out[(scenario, engine, contact)] = str(entry["reason"])
    return out


def _design_gaps(folder: Path) -> dict[str, dict[str, Any]]:
    path = folder / DESIGN_GAPS
    return tomllib.loads(path.read_text()) if path.is_file() else {}


def _toml_safe(v: Any) -> Any:
    """``v`` as a TOML value: numpy to Python, a non-finite float as the string "nan" or "inf"."""
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else "inf")
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_toml_safe(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _toml_safe(x) for k, x in v.items()}
    raise TypeError(f"cannot write {type(v)} to TOML")


def gait_toml(tables: dict[str, dict[str, Any]], comments: Sequence[str] = ()) -> str:
    """A gait file's text: ``comments`` as leading ``#`` lines, then the tables (tomli_w)."""
    body = tomli_w.dumps({name: {k: _toml_safe(v) for k, v in table.items()}
                          for name, table in tables.items()})
    return "".join(f"# {c}\n" for c in comments) + ("\n" if comments else "") + body


def scenario_of(path: str | Path) -> str:
    """The built-in scenario a gait file ``<scenario>-<name…>.toml`` belongs to: the longest
    dash-separated prefix of its name that is one (``level-hc-mujoco-shared`` → ``level-hc``),
    else the first part (which :func:`load_gait` then reports as unknown)."""
    from bipedbench.scenarios.scenario import builtin_names

    parts, known = Path(path).stem.split("-"), set(builtin_names())
    return next(("-".join(parts[:k]) for k in range(len(parts), 0, -1)
                 if "-".join(parts[:k]) in known), parts[0])


def load_gait(path: str | Path, scenario: Scenario | None = None) -> tuple[Scenario, dict]:
    """A stored gait file applied to ``scenario`` (default: the scenario its ``[orbit]`` names,
    else the one its file name begins with).

    Returns (scenario with [gait], [contact], [ground] and [control] applied, the [orbit] table).
    The file's [ground] is a line; a scenario on another terrain keeps its own ground (the
    orbit start then stands on the terrain's piece under the origin).
    Start a run on the orbit with ``initial=(np.array(orbit["q0"]), np.array(orbit["qd0"]))``.
    """
    from bipedbench.core.config import build
    from bipedbench.core.errors import SpecError
    from bipedbench.core.spec import ContactParams, Ground
    from bipedbench.scenarios.scenario import load_scenario, read_gait_file

    path = Path(path)
    data = read_gait_file(path)
    if scenario is None:
        scenario = load_scenario(data.get("orbit", {}).get("scenario") or scenario_of(path))
    contact = data.get("contact", {})
    try:
        scen = replace(scenario, gait=build(Gait, data["gait"], "gait"),
                       contact=build(ContactParams, contact, "contact"),
                       ground=build(Ground, data.get("ground", {"slope": scenario.ground.slope}),
                                    "ground") if isinstance(scenario.ground, Ground)
                       else scenario.ground,
                       control=build(Control, data.get("control", {}), "control"))
    except SpecError as err:
        raise err.with_source(str(path)) from None
    return scen, data.get("orbit", {})


__all__ = ["engine_gaits_dir", "gait_path", "gait_toml", "gaits_dir", "load_gait", "scenario_of"]
