"""A tuner's result: what it found, written as a gait file (the tables of
:mod:`bipedbench.scenarios.gait_file`), and a stored gait's orbit read back as an :class:`Orbit`."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from bipedbench.analysis.orbit import Orbit
from bipedbench.analysis.stepmap import NS, SECTION_NAMES, StepMap
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_toml
from bipedbench.scenarios.scenario import Scenario


@dataclass
class TuneResult:
    """What :func:`~bipedbench.studies.tuning.tune.tune` found: what :func:`write_gait` stores."""

    scenario: Scenario  #: the scenario with the tuned gait (and contact) in it
    orbit: Orbit
    engine: str
    contact: str
    dt: float
    steps_before_fall: int | None  #: from the orbit's state (None: did not fall in max_steps)
    steps_walked: int
    push_steps: dict[float, int] = field(default_factory=dict)
    path: Path | None = None
    command: str = ""
    log: list[str] = field(default_factory=list)
    initial: tuple[np.ndarray, np.ndarray] | None = None  #: (q0, qd0) on the orbit at t = 0

    @property
    def gait(self) -> Gait:
        return self.scenario.gait


def write_gait(res: TuneResult, path: str | Path) -> Path:
    """Write a tuned gait file (see the module docstring for the tables)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sc, o = res.scenario, res.orbit
    mp = StepMap(res.engine, sc, res.contact)
    q0, qd0 = mp.state(o.s) if res.initial is None else res.initial
    orbit = {
        "scenario": sc.name, "engine": res.engine, "contact": res.contact, "dt": res.dt,
        "residual": o.residual, "converged": o.converged,
        "multipliers_re": [float(m.real) for m in o.multipliers],
        "multipliers_im": [float(m.imag) for m in o.multipliers],
        "max_multiplier": o.max_multiplier, "stable": o.stable,
        "steps_before_fall": res.steps_before_fall if res.steps_before_fall is not None else -1,
        "steps_walked": res.steps_walked,
        "push_mps": [float(k) for k in res.push_steps],
        "push_steps": [int(v) for v in res.push_steps.values()],
        "advance_m": o.advance,
        **({"theta_td_rad": o.theta_td} if math.isfinite(o.theta_td) else {}),
        **({"free": list(o.free), "imposed": {k: {"target": v, "achieved": o.quantity(k)}
                                               for k, v in o.imposed.items()}}
           if o.imposed else {}),
        "section_names": list(SECTION_NAMES), "section": [float(x) for x in o.s],
        "q0": [float(x) for x in q0], "qd0": [float(x) for x in qd0],
        "command": res.command,
    }
    tables = {"gait": asdict(sc.gait), "contact": asdict(sc.contact),
              "ground": {"slope": sc.ground.slope}, "orbit": orbit}
    comments = [f"tuned gait: scenario {sc.name}, engine {res.engine}, {res.contact} contact",
                f"regenerate: {res.command}"]
    path.write_text(gait_toml(tables, comments), encoding="utf-8")
    return path


def stored_orbit(scenario: Scenario, orbit: dict) -> Orbit:
    """A gait file's ``[orbit]`` table (from :func:`load_gait`) as an :class:`Orbit` for
    ``scenario``'s gait; the Jacobian is not stored (identity)."""
    mult = np.array(orbit.get("multipliers_re", [])) + 1j * np.array(orbit.get("multipliers_im", []))
    imposed = {k: float(v["target"]) for k, v in orbit.get("imposed", {}).items()}
    return Orbit(s=np.array(orbit["section"]), gait=scenario.gait, residual=orbit["residual"],
                 multipliers=mult, jacobian=np.eye(NS), advance=orbit.get("advance_m", 0.0),
                 converged=bool(orbit.get("converged", True)), iterations=0,
                 engine=orbit["engine"], free=tuple(orbit.get("free", ())),
                 theta_td=float(orbit.get("theta_td_rad", math.nan)), imposed=imposed)


__all__ = ["TuneResult", "stored_orbit", "write_gait"]
