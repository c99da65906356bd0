"""The engines' compass-gait cycles as stored gait files: the start of a walk on each engine's
cycle (a continuous run from its touchdown section state to mid-swing) and the tables of
``compass-gait-<engine>-shared.toml``, which ``run --scenario compass-gait`` starts on.

    python -m bipedbench.studies.validation.compass_gaits OUT   # after `validate compass --out OUT`
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from bipedbench.core.state import PHI0, PHI1, X, Z
from bipedbench.scenarios.scenario import Scenario, load_scenario
from bipedbench.studies.validation.compass import SCENARIO, scenario_at
from bipedbench.studies.validation.compass_map import SECTION, EngineCompassMap

#: steps of a continuous run from an engine's cycle before a stored gait's start, and the steps
#: after it whose mean period is the gait's clock: a run's touchdowns fall between the engine's
#: time steps, so its period is its own (~dt/2 longer than the step map's, measured)
GAIT_SETTLE, GAIT_AVERAGE = 4, 24
GAIT_COMMAND = ("bipedbench validate compass --out reports && "
                "python -m bipedbench.studies.validation.compass_gaits reports")


def touchdown_times(rec: Any, normal: np.ndarray) -> list[tuple[float, int]]:
    """(t s, foot) of every sample where a foot's normal force becomes positive, in order."""
    fn = rec.grf @ normal
    return sorted((float(rec.t[i]), leg) for leg in (0, 1)
                  for i in np.nonzero((fn[1:, leg] > 0) & (fn[:-1, leg] <= 0))[0] + 1)


def walk_start(engine: str, scen: Scenario, s: np.ndarray, period: float,
               steps: int = GAIT_SETTLE, average: int = GAIT_AVERAGE
               ) -> tuple[float, np.ndarray, np.ndarray]:
    """Where a run on an engine's cycle starts: a continuous run from the cycle's section state
    s (``period`` s per step), ``steps`` steps in, at mid-swing after a touchdown of leg 1 (a
    point of the engine's time grid). Returns the run's mean step period over the ``average``
    steps after it (s) and that (q, qd)."""
    from bipedbench.scenarios.driver import run

    mp = EngineCompassMap(engine, scen)
    rec = run(engine, scen, "shared", initial=mp.state(s),
              duration=(steps + average + 3) * period, stop_on_fall=False, record_dt=scen.dt)
    tds = touchdown_times(rec, mp.n)
    start = steps + 1 - steps % 2  # leg 1's touchdowns are the odd ones (t = 0's is not listed)
    if len(tds) <= start + average:
        raise RuntimeError(f"{engine} left its compass-gait cycle: {rec.status} {rec.reason}")
    mean = (tds[start + average][0] - tds[start][0]) / average
    i = int(np.searchsorted(rec.t, tds[start][0] + 0.5 * mean))
    return mean, rec.q[i], rec.qd[i]


def cycle_gait_tables(row: dict[str, Any], scen: Scenario | None = None,
                      steps: tuple[int, int] = (GAIT_SETTLE, GAIT_AVERAGE)) -> dict[str, dict[str, Any]]:
    """A gait file's tables (``bipedbench tune``'s format) for one engine's cycle row: the
    scenario's passive gait with T_step = the engine's step period (the clock of the per-step
    table's section: the legs' lengths do not move), its contact law and ground, and an [orbit]
    that starts at mid-swing on the cycle (:func:`walk_start` with ``steps``);
    ``touchdown_section`` is the cycle's section state of :class:`EngineCompassMap`."""
    scen = scen or scenario_at(row["k"])
    period, q0, qd0 = walk_start(row["engine"], scen, np.array(row["s"]), row["period"], *steps)
    nx, nz = scen.ground.normal
    mult = [complex(*m) for m in row.get("multipliers") or []]
    orbit = {
        "engine": row["engine"], "contact": "shared", "dt": scen.dt,
        "residual": row["residual"], "converged": bool(row["converged"]),
        "multipliers_re": [m.real for m in mult], "multipliers_im": [m.imag for m in mult],
        "max_multiplier": row["max_multiplier"], "stable": bool(row["max_multiplier"] < 1),
        "period_s": period, "theta_rad": row["theta"], "advance_m": row["step_length"],
        "section_names": ["h", "phi0", "phi1", "xd", "zd", "phi0d", "phi1d"],
        "section": [float(q0[X] * nx + q0[Z] * nz), *map(float, q0[[PHI0, PHI1]]),
                    *map(float, qd0[[X, Z, PHI0, PHI1]])],
        "touchdown_section_names": list(SECTION), "touchdown_section": [float(v) for v in row["s"]],
        "q0": [float(v) for v in q0], "qd0": [float(v) for v in qd0], "command": GAIT_COMMAND,
    }
    return {"gait": {**asdict(scen.gait), "T_step": period}, "contact": asdict(scen.contact),
            "ground": {"slope": scen.ground.slope}, "orbit": orbit}


def store_cycle_gaits(rows: list[dict[str, Any]], folder: Path | None = None,
                      steps: tuple[int, int] = (GAIT_SETTLE, GAIT_AVERAGE)) -> list[Path]:
    """Write ``compass-gait-<engine>-shared.toml`` for every converged cycle row at the
    scenario's stiffness (into the package's gait folder by default; ``steps`` as in
    :func:`cycle_gait_tables`); returns the paths."""
    from bipedbench.scenarios.gait_file import gait_toml, gaits_dir

    base = load_scenario(SCENARIO)
    folder = folder or gaits_dir()
    paths = []
    for row in rows:
        if row.get("kind") != "cycle" or not row.get("converged") or row.get("k") != base.contact.k:
            continue
        path = folder / f"{SCENARIO}-{row['engine']}-shared.toml"
        comments = [f"passive compass-gait cycle: engine {row['engine']}, shared contact "
                    "(touchdown section; bipedbench.studies.validation.compass_gaits)",
                    f"regenerate: {GAIT_COMMAND}"]
        path.write_text(gait_toml(cycle_gait_tables(row, base, steps), comments), encoding="utf-8")
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> None:
    """Store the cycles of a finished ``bipedbench validate compass --out OUT`` as gait files."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bipedbench.studies.validation.compass_gaits",
                                     description=main.__doc__)
    parser.add_argument("out", type=Path, help="the --out folder of the finished validation")
    found = parser.parse_args(argv).out / "compass.json"
    if not found.is_file():
        parser.error(f"{found}: no such file (run `bipedbench validate compass --out` first)")
    for written in store_cycle_gaits(json.loads(found.read_text())["rows"]):
        print(f"wrote {written}")


if __name__ == "__main__":
    main()
