"""The paper's two sweeps, run in parallel trials.

* ``step-length`` (Fig. 4): the step length θ (half the inter-leg angle at touchdown) is set
  by the clock: the swing foot lands when the kick-and-sink program makes it longest, T_step/3
  after mid-stance, and the step length is about v·T_step. So a tuned level gait (the
  reference's, or ``gait=FILE``) is run from mid-stance with T_step, v0 and v_sw all scaled by
  0.8× … 1.3×, which spans θ ≈ 0.18–0.39 rad, and each first touchdown is classified by the
  swing leg's angular velocity at that instant relative to its largest forward value in the
  swing: still swinging forward (ratio > 0.25) = **scuffing** (it touched down before the
  swing's end), already swinging back (ratio < −0.05) = **flip-back**, otherwise **normal**
  (touchdown at the swing's end).
* ``slope`` (Fig. 7): α from −0.2 to 0.2 rad at θ = 0.27 rad with the knee program on: the
  basic motion's nominal A and T_step against α (the paper computed Fig. 7 from the basic
  movement), beside the tuned values: the reference's slope orbit continued in α by
  pseudo-arclength with A solved at a constant step length (:mod:`bipedbench.studies.tuning.family`,
  with its largest |Floquet multiplier|) and every engine's stored orbits.

Each point runs in its own worker process; with ``batch`` (``bipedbench sweep --batch``) the
step-length points run as one batched rollout of an engine offering
:class:`~bipedbench.runner.batching.BatchScenarios` (mjx), in one worker, and give the same rows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bipedbench.core.errors import Unsupported
from bipedbench.core.spec import BipedSpec
from bipedbench.core.state import PHI1
from bipedbench.engines.registry import get_engine
from bipedbench.runner.batching import batch_unavailable
from bipedbench.runner.parallel import Outcome, run_tasks
from bipedbench.scenarios.driver import CONTACT_THRESHOLD_BW, Recording, run
from bipedbench.scenarios.scenario import Initial, Scenario, load_scenario, with_tuned_gait

SCUFF_RATIO = 0.25
FLIP_RATIO = -0.05
SWEEPS = ("step-length", "slope")
STEP_LENGTH_RECORD_DT = 1e-4  #: s, the step-length runs' sampling
POINT_TIMEOUT = 900.0  #: s, per point


def classify_touchdown(rate_ratio: float | None) -> str:
    """scuffing / normal / flip-back from φ̇_swing at touchdown over its largest forward value."""
    if rate_ratio is None or not math.isfinite(rate_ratio):
        return "no touchdown"
    if rate_ratio > SCUFF_RATIO:
        return "scuffing"
    if rate_ratio < FLIP_RATIO:
        return "flip-back"
    return "normal"


def _step_length_scenario(scale: float, gait_file: str = "auto") -> Scenario:
    """One step (1.5·T_step s from mid-stance) of a level gait with its clock scaled by
    ``scale``: the reference's stored level gait, or ``gait_file`` (a gait TOML, its contact
    law included)."""
    base = with_tuned_gait(load_scenario("level"), "reference", "shared", gait_file)
    g = base.gait
    gait = replace(g, T_step=g.T_step * scale, v0=g.v0 * scale, v_sw=g.v_sw * scale)
    return replace(base, name=f"x{scale:.3f}", gait=gait, duration=1.5 * gait.T_step,
                   initial=Initial(),
                   gait_source=f"{base.gait_source}, T_step, v0, v_sw x{scale:.3f}")


def _step_length_row(engine: str, scale: float, scen: Scenario, rec: Recording) -> dict[str, Any]:
    """The swing foot's first touchdown in ``rec`` (a run of :func:`_step_length_scenario`):
    step length θ (rad), phase (of T_step) and φ̇_swing ratio, classified."""
    nx, nz = scen.ground.normal
    fn = rec.grf[:, 1, 0] * nx + rec.grf[:, 1, 1] * nz
    on = np.flatnonzero(fn > CONTACT_THRESHOLD_BW * scen.body.body_weight)
    row: dict[str, Any] = {"engine": engine, "T_step": scen.gait.T_step, "T_scale": scale}
    rate = rec.qd[:, PHI1]
    ratio = None
    if len(on):
        i = int(on[0])
        peak = float(np.max(rate[: i + 1]))
        ratio = float(rate[i] / peak) if peak > 0 else None
        row.update(theta=float(abs(rec.q[i, PHI1] - rec.q[i, PHI1 - 1]) / 2),
                   touchdown_phase=float(rec.t[i] / scen.gait.T_step), rate_ratio=ratio)
    else:
        row.update(theta=None, touchdown_phase=None, rate_ratio=None)
    row["pattern"] = row["label"] = classify_touchdown(ratio)
    return row


def _step_length_point(engine: str, scale: float, gait_file: str = "auto") -> dict[str, Any]:
    """The row of one step-length point, run on its own."""
    scen = _step_length_scenario(scale, gait_file)
    rec = run(engine, scen, "shared", stop_on_fall=False, record_dt=STEP_LENGTH_RECORD_DT)
    return _step_length_row(engine, scale, scen, rec)


def _step_length_batch(engine: str, scales: list[float],
                       gait_file: str = "auto") -> list[dict[str, Any]] | str:
    """The rows of all step-length points as one batched rollout of ``engine``
    (:class:`~bipedbench.runner.batching.BatchScenarios`), or why the engine refused them."""
    scens = [_step_length_scenario(x, gait_file) for x in scales]
    try:
        recs = get_engine(engine).run_batch_scenarios(
            scens, "shared", [s.duration for s in scens], None,
            record_dt=STEP_LENGTH_RECORD_DT, stop_on_fall=False)
    except Unsupported as err:
        return str(err)
    return [_step_length_row(engine, x, s, r) for x, s, r in zip(scales, scens, recs, strict=True)]


def _slope_point(engine: str, alpha: float, theta: float = 0.27) -> dict[str, Any]:
    """The basic motion's nominal A (m) and T_step (s) at slope α (rad); the label says how
    the symmetric landing was found, or why there is none."""
    from bipedbench.studies.tuning.basic_motion import STANCE_TOL, nominal_gait

    try:
        nominal = nominal_gait(BipedSpec(), theta, alpha)
    except RuntimeError as err:
        return {"engine": "basic motion", "slope": alpha, "theta": theta, "A": None,
                "T_step": None, "label": str(err)}
    how = nominal["how"]
    stance = how["landing_stance_angle_rad"]
    return {"engine": "basic motion", "slope": alpha, "theta": theta, "A": nominal["A"],
            "T_step": nominal["T_step"], "v_launch": how["launch_speed_mps"],
            "label": f"launch {how['launch_speed_mps']:.3f} m/s, lands at φ_sw "
                     f"{how['landing_swing_angle_rad']:.3f} / φ_st {stance:.3f} rad"
                     f"{'' if abs(stance + theta) < STANCE_TOL else ' (stance leg short of −θ)'}"}


def _tuned_slope_points() -> list[dict[str, Any]]:
    """Tuned A and T_step by slope: the reference's slope family, then every stored gait.

    The family (:mod:`bipedbench.studies.tuning.family`) is the slope orbit continued in α with
    T_step held and A solved at a constant step length, in arclength order (its line turns
    at the fold); the stored gaits are each engine's own level and slope orbits.
    """
    from bipedbench.scenarios.gait_file import gaits_dir, load_gait
    from bipedbench.studies.tuning.family import stored_family

    family = stored_family()
    fam_rows = []
    for r in (family or {}).get("rows", []):
        scuff = len(r["swing_contacts_s"]) > 1
        fam_rows.append({"engine": "tuned family (reference)", "slope": r["slope"],
                         "theta": family["theta"], "A": r["A"], "T_step": r["T_step"],
                         "max_multiplier": r["max_multiplier"], "arclength": r["arclength"],
                         "label": f"residual {r['residual']:.0e}, max|λ| "
                                  f"{r['max_multiplier']:.2f}"
                                  f"{', swing foot scuffs' if scuff else ''}"})
    rows = []
    paths = [p for name in ("level", "slope") for p in gaits_dir().glob(f"{name}-*-shared.toml")]
    for path in sorted(paths):
        scen, orbit = load_gait(path)
        if orbit.get("converged"):
            rows.append({"engine": f"tuned ({orbit.get('engine', '?')})",
                         "slope": scen.ground.slope, "theta": scen.gait.theta, "A": scen.gait.A,
                         "T_step": scen.gait.T_step, "max_multiplier": orbit.get("max_multiplier"),
                         "label": path.name})
    return fam_rows + sorted(rows, key=lambda r: (r["engine"], r["slope"]))


def _check_sweep_args(points: int, workers: int | None, out: Path | None) -> None:
    """Refuse a sweep of no points, no workers or an unwritable ``out`` before it runs."""
    from bipedbench.core.errors import SpecError

    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise SpecError("points", points, "must be an integer >= 1")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SpecError("workers", workers, "must be an integer >= 1")
    if out is not None:
        from bipedbench.core.io import check_out_dir

        check_out_dir(out, "out")


def _batch_refused(name: str, engine: str) -> str | None:
    """Why ``sweep NAME --batch`` runs per point after all, or None when it batches."""
    if name == "slope":
        return ("its points are the basic motion's nominal gaits, computed without an engine: "
                "nothing to batch")
    return batch_unavailable(engine)


def _batched(name: str, tasks: list[tuple]) -> list[Outcome] | None:
    """All step-length ``tasks`` as one batched rollout in one worker process (JAX's threads
    stay out of this one, which forks), as per-point outcomes; None (after a printed note)
    when the engine refused the members."""
    engine, gait_file = tasks[0][0], tasks[0][2]
    print(f"sweep {name}: {len(tasks)} points as one batched rollout", flush=True)
    [(_, status, value)] = list(run_tasks(_step_length_batch,
                                          [(engine, [t[1] for t in tasks], gait_file)], 1,
                                          POINT_TIMEOUT * len(tasks)))
    if status == "ok" and isinstance(value, str):
        print(f"sweep {name} --batch: {value}: running per point", flush=True)
        return None
    return [(i, status, value[i] if status == "ok" else value) for i in range(len(tasks))]


def run_sweep(name: str, engine: str = "reference", points: int = 9, workers: int | None = None,
              out: Path | None = None, gait: str | None = None,
              batch: bool = False) -> dict[str, Any]:
    """Run one sweep; returns (and writes to ``out/sweeps/NAME.json``) its plot-ready table.

    ``gait``: the step-length sweep's base gait, a gait TOML (default: the reference's stored
    level gait). ``batch``: all points as one batched rollout when the engine offers
    :class:`~bipedbench.runner.batching.BatchScenarios` (same rows; a printed note says when it
    cannot, and the points run one per worker)."""
    _check_sweep_args(points, workers, out)
    if name == "step-length":
        xs = np.linspace(0.8, 1.3, points)
        tasks = [(engine, float(x), gait or "auto") for x in xs]
        fn, x_name, ys = _step_length_point, "theta", ["rate_ratio", "touchdown_phase", "T_step"]
    elif name == "slope":
        xs = np.linspace(-0.2, 0.2, points)
        tasks = [(engine, float(x)) for x in xs]
        fn, x_name, ys = _slope_point, "slope", ["A", "T_step", "max_multiplier"]
    else:
        from bipedbench.core.errors import SpecError

        raise SpecError("sweep", name, f"must be one of {', '.join(SWEEPS)}")
    outcomes: Iterable[Outcome] | None = None
    if batch:
        refused = _batch_refused(name, engine)
        if refused is not None:
            print(f"sweep {name} --batch: {refused}: running per point", flush=True)
        else:
            outcomes = _batched(name, tasks)
    if outcomes is None:
        outcomes = tqdm(run_tasks(fn, tasks, workers, timeout=POINT_TIMEOUT), total=len(tasks),
                        desc=f"sweep {name}", unit="point", leave=False)
    rows: list[dict[str, Any]] = [{} for _ in tasks]
    for index, status, value in outcomes:
        rows[index] = value if status == "ok" else {
            "engine": engine, x_name: tasks[index][1], "label": f"{status}: {value}"}
    if name == "slope":
        rows += _tuned_slope_points()
    result = {"name": name, "x": x_name, "y": ys, "rows": rows}
    if out is not None:
        from bipedbench.core.io import atomic_write

        path = Path(out) / "sweeps" / f"{name}.json"
        atomic_write(path, lambda p: p.write_text(json.dumps(result, indent=1, default=str)))
    return result


def _stored_sweep(path: Path) -> dict[str, Any]:
    """One sweep file, checked for what the report plots (raises OSError, ValueError)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if not (isinstance(data, dict) and isinstance(data.get("name"), str)
            and isinstance(data.get("x"), str) and isinstance(data.get("y"), list)
            and all(isinstance(y, str) for y in data["y"]) and isinstance(data.get("rows"), list)
            and all(isinstance(r, dict) for r in data["rows"])):
        raise ValueError("not a sweep: needs name, x, y (names) and rows (objects)")
    return data


def stored_sweeps(out: Path) -> tuple[dict[str, Any], dict[Path, str]]:
    """The sweeps written under ``out/sweeps`` by earlier ``bipedbench sweep`` runs, and why
    each file there that is not a readable sweep could not be used."""
    found, broken = {}, {}
    for path in sorted((Path(out) / "sweeps").glob("*.json")):
        try:
            data = _stored_sweep(path)
        except (OSError, ValueError) as err:
            broken[path] = f"{type(err).__name__}: {err}"
            continue
        found[data["name"]] = data
    return found, broken
