"""The passive compass-gait validation: every engine's periodic gait beside the published one.

:func:`run_compass_validation` (all engines, the stiffness sweep, the period-doubling routes,
the engines' own contacts, a JSON): its independent :class:`Piece` s (one engine's periodic gait
at one stiffness on the shared law or on its native contact, or its period-doubling route,
:mod:`bipedbench.studies.validation.compass_doubling`) run in the isolated
workers of :func:`bipedbench.runner.parallel.run_tasks` and are cached under ``OUT/compass/`` by the
hash of everything they depend on, each row judged against the published cycle and the spec's
rigid model (:func:`_judge`) or the published model's doubling slope (:func:`_judge_doubling`).
:func:`store_cycle_gaits` writes each engine's cycle as the gait file
``compass-gait-<engine>-shared.toml`` that ``run --gait auto`` starts on. The report section is
:func:`bipedbench.studies.validation.compass_report.compass_report_section`.
The rigid model is :mod:`bipedbench.studies.validation.rigid_compass`, the engines' step map and cycle
finder :mod:`bipedbench.studies.validation.compass_map`.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bipedbench.core.spec import spec_hash
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import entries, get_engine
from bipedbench.scenarios.scenario import Scenario, load_scenario
from bipedbench.studies.validation.compass_doubling import SETTINGS as DOUBLING_SETTINGS
from bipedbench.studies.validation.compass_doubling import engine_route, rigid_route
from bipedbench.studies.validation.compass_map import (
    FD_STEPS,
    HORIZON,
    find_engine_cycle,
    seed_section,
)
from bipedbench.studies.validation.compass_native import (
    CLEAR_FROM,
    CLEAR_UNTIL,
    CLEARANCE,
    NATIVE_DELTA_SCALE,
    NATIVE_FOOT_RADIUS,
)
from bipedbench.studies.validation.rigid_compass import (
    PUBLISHED,
    RigidCompass,
    RigidCycle,
    period_doubling_slope,
)

SCENARIO = "compass-gait"

#: registered engines left out of the default set, and why (``--engines`` still runs them)
LEFT_OUT = {"mjx": "~10× slower than MuJoCo per step-map evaluation (2.7 s against 0.27 s, "
                   "measured, after ~11 s of JIT compilation): --engines mjx runs it"}
#: N/m, the stiffness sweep (damping scaled with √k so the damping ratio stays the scenario's)
SWEEP_K = (1e5, 3e5, 1e6, 3e6, 1e7)
TOLERANCE = 0.005  #: relative, on step period and impact angle against the published cycle
POST_TOLERANCE = 0.02  #: relative, on the post-impact leg rates against the spec's rigid model
#: N/m, the stiffest contact at which dt = 1e-4 holds the engine's shared law on this gait
#: (measured: beyond it the periodic gait is lost); the sweep stops there
DT_HOLDS = {"drake": 3e6, "pymunk": 3e6}
#: relative, on an engine's period-doubling slope against the published rigid model's
DOUBLING_TOLERANCE = 0.02
RIGID = "rigid"  #: the engine name of the rigid model's period-doubling piece


def scenario_at(k: float, base: Scenario | None = None) -> Scenario:
    """The compass-gait scenario at stiffness k, damping scaled to keep its damping ratio."""
    base = base or load_scenario(SCENARIO)
    c = base.contact.c * math.sqrt(k / base.contact.k)
    return base.with_overrides({"contact.k": k, "contact.c": c})


#: settling iterations of the step map from the rigid model's seed, then chord-Newton steps
ITERATIONS = (8, 8)
#: relative cost of one step-map evaluation per engine (measured, 1 = MuJoCo): longest first
COST = {"reference": 0.7, "drake": 6.0, "pymunk": 3.5, "pybullet": 1.7, "dart": 1.3}
#: relative cost of a piece per kind (1 = one periodic gait); the rigid model's route is cheap
KIND_COST = {"doubling": 8.0, "native": 1.5}
#: the native map's settings (compass_native), part of a native piece's key
NATIVE_SETTINGS = {"clearance": (CLEARANCE, CLEAR_FROM, CLEAR_UNTIL),
                   "foot_radius": NATIVE_FOOT_RADIUS, "delta_scale": NATIVE_DELTA_SCALE}
#: the step map's definition (section, event location), part of every cached piece's key
MAP_VERSION = 4
CACHE_DIR = "compass"  #: under the --out folder: one JSON per piece, named by its key


@dataclass(frozen=True)
class Piece:
    """One independent piece of the validation: one engine's periodic gait and multipliers at
    one stiffness k (N/m), of kind "cycle" (the scenario's k) or "sweep" (another one), or on
    its own contact, kind "native" (k: the scenario's, which a compliant native contact takes),
    or its period-doubling route at k, kind "doubling" (engine ``RIGID``: the rigid model's)."""

    engine: str
    k: float
    kind: str

    def key(self, version: str) -> str:
        """The hash of everything the piece's result depends on (``version``: the engine's)."""
        import bipedbench

        solver = {"iterations": ITERATIONS, "horizon": HORIZON, "fd": FD_STEPS, "map": MAP_VERSION}
        if self.kind == "doubling":
            solver["doubling"] = DOUBLING_SETTINGS
        if self.kind == "native":
            solver["native"] = NATIVE_SETTINGS
        return spec_hash(scenario_at(self.k), self.engine, version, self.kind, solver,
                         bipedbench.__version__)

    def path(self, out_dir: Path, version: str) -> Path:
        return out_dir / CACHE_DIR / f"{self.engine}-{self.kind}-k{self.k:.0e}-{self.key(version)}.json"


def _task(piece: Piece) -> dict[str, Any]:
    """One piece, in a worker process: its result row (an engine fault is a row too)."""
    scen = scenario_at(piece.k)
    if piece.kind == "doubling":
        return _doubling_task(piece, scen)
    s0 = seed_section(RigidCompass.from_spec(scen.body, scen.ground.slope).limit_cycle(), scen)
    settle, newton = ITERATIONS
    contact = "native" if piece.kind == "native" else "shared"
    try:
        cyc = find_engine_cycle(piece.engine, scen, s0, settle=settle, newton=newton,
                                contact=contact)
        row = asdict(cyc)
        row["status"] = "ok" if cyc.converged else "not converged"
    except Exception as err:  # noqa: BLE001 - an engine fault is a result
        row = {"engine": piece.engine, "k": piece.k, "converged": False, "status": "failed",
               "reason": f"{type(err).__name__}: {err}"}
    row["c"] = scen.contact.c
    row["kind"] = piece.kind
    return row


def _doubling_task(piece: Piece, scen: Scenario) -> dict[str, Any]:
    """A period-doubling piece's row: the rigid model's route, or an engine's at scen."""
    try:
        if piece.engine == RIGID:
            spec = period_doubling_slope(model=lambda a: RigidCompass.from_spec(scen.body, a))[0]
            row = {"status": "ok", **rigid_route(), "spec_slope_deg": spec}
        else:
            row = engine_route(piece.engine, scen)
    except Exception as err:  # noqa: BLE001 - an engine fault is a result
        row = {"status": "failed", "reason": f"{type(err).__name__}: {err}"}
    return {**row, "engine": piece.engine, "k": piece.k, "kind": piece.kind}


def _load_piece(path: Path, piece: Piece) -> dict[str, Any] | None:
    """The cached row of ``piece`` at ``path``, or None to compute it."""
    from bipedbench.runner.cache import read_json

    row = read_json(path)
    ok = (isinstance(row, dict) and row.get("engine") == piece.engine and row.get("k") == piece.k
          and row.get("kind") == piece.kind and isinstance(row.get("status"), str))
    return row if ok else None


def _store_piece(path: Path, row: dict[str, Any]) -> None:
    """Cache a row (not one that failed of a transient cause); a full disk only warns."""
    from bipedbench.core.io import atomic_write
    from bipedbench.runner.cache import transient

    if transient(row):
        return
    try:
        atomic_write(path, lambda p: p.write_text(json.dumps(row, default=float)))
    except OSError as err:
        print(f"bipedbench: warning: not cached: {path}: {err.strerror or err}", file=sys.stderr)


def run_pieces(pieces: list[Piece], out_dir: Path, versions: dict[str, str], bar: Any,
               workers: int | None = None, force: bool = False) -> list[dict[str, Any]]:
    """Each piece's row, from its cache file or computed by the isolated-worker runner (longest
    first) and cached; in the order of ``pieces``."""
    from bipedbench.runner.parallel import run_tasks

    rows: list[dict[str, Any] | None] = [None] * len(pieces)
    paths = [p.path(out_dir, versions[p.engine]) for p in pieces]
    for i, (piece, path) in enumerate(zip(pieces, paths, strict=True)):
        rows[i] = None if force else _load_piece(path, piece)
        if rows[i] is not None:
            rows[i] = {**rows[i], "cached": True}
            bar.update()
    todo = sorted((i for i, r in enumerate(rows) if r is None),
                  key=lambda i: -COST.get(pieces[i].engine, 1.0) * KIND_COST.get(pieces[i].kind, 1.0))
    for j, status, value in run_tasks(_task, [(pieces[i],) for i in todo], workers):
        i = todo[j]
        if status == "ok":
            _store_piece(paths[i], value)
            rows[i] = {**value, "cached": False}
        else:  # the worker crashed or hung: the fault is the result (not cached)
            p = pieces[i]
            rows[i] = {"engine": p.engine, "k": p.k, "kind": p.kind, "converged": False,
                       "status": status, "reason": value, "cached": False}
        bar.update()
    return [r for r in rows if r is not None]


def multiplier_gap(row: dict[str, Any], rigid: RigidCycle) -> float | None:
    """The largest distance between the rigid model's Floquet multipliers and an engine's
    largest ones (each list ordered by modulus, then imaginary part), or None without them."""
    ms = [complex(*m) for m in row.get("multipliers") or []]
    if len(ms) < len(rigid.multipliers):
        return None

    def order(vs):
        return sorted(vs, key=lambda v: (-round(abs(v), 9), v.imag))

    ours = order(order(ms)[:len(rigid.multipliers)])
    return float(max(abs(a - b) for a, b in zip(ours, order(rigid.multipliers), strict=True)))


def _judge(row: dict[str, Any], published: RigidCycle, rigid: RigidCycle) -> dict[str, Any]:
    """``row`` with its differences from the published cycle (period, θ: relative), from the
    spec's rigid model (effective post-impact rates: relative; multipliers: absolute) and
    ``pass``."""
    for key, ref in (("period", published.period), ("theta", published.theta)):
        v = row.get(key)
        row[f"{key}_rel"] = (v / ref - 1) if isinstance(v, float) and math.isfinite(v) else None
    post = row.get("post_rates") or (math.nan, math.nan)
    rels = [v / r - 1 for v, r in zip(post, rigid.post[2:], strict=True)]
    row["post_rates_rel"] = [x if math.isfinite(x) else None for x in rels]
    row["multiplier_gap"] = multiplier_gap(row, rigid)
    within = [row.get("period_rel"), row.get("theta_rel")]
    row["pass"] = (bool(row.get("converged"))
                   and all(r is not None and abs(r) <= TOLERANCE for r in within)
                   and all(r is not None and abs(r) <= POST_TOLERANCE for r in row["post_rates_rel"]))
    return row


def _judge_doubling(row: dict[str, Any], rigid_deg: float | None) -> dict[str, Any]:
    """An engine's period-doubling ``row`` with its slope's difference from the published rigid
    model's (``slope_rel``, relative) and ``pass``: within ``DOUBLING_TOLERANCE`` and a
    period-two cycle found beyond it."""
    deg = row.get("slope_deg")
    row["slope_rel"] = deg / rigid_deg - 1 if deg is not None and rigid_deg else None
    row["pass"] = (row.get("status") == "ok" and row["slope_rel"] is not None
                   and abs(row["slope_rel"]) <= DOUBLING_TOLERANCE
                   and bool((row.get("period_two") or {}).get("converged")))
    return row


def native_engines(engines: list[str]) -> tuple[list[str], dict[str, str]]:
    """The engines (available ones) with a native contact, and the others -> why not."""
    have, skip = [], {}
    for name in engines:
        if Capability.NATIVE_CONTACT in get_engine(name).capabilities:
            have.append(name)
        else:
            skip[name] = ("no native contact: it runs the shared law only" if name == "reference"
                          else "the engine declares no native contact")
    return have, skip


def default_engines() -> tuple[list[str], dict[str, str]]:
    """The default engine set, from the engine registry (built-ins first, then plugins), and
    each registered engine left out of it -> why: those of ``LEFT_OUT`` and those whose step
    map resolves less than a converged cycle needs (``step_map_resolution`` above
    ``CONVERGED``, a float32 engine). An engine that does not load stays in the set (its row
    says unavailable)."""
    from bipedbench.studies.tuning.tune import step_map_resolution
    from bipedbench.studies.validation.compass_map import CONVERGED

    keep, out = [], {}
    for name, entry in entries().items():
        if name in LEFT_OUT or entry.conflict:
            out[name] = LEFT_OUT.get(name) or str(entry.conflict)
            continue
        try:
            res = step_map_resolution(name)
        except Exception:  # noqa: BLE001 - an unavailable engine is reported by its row
            res = 0.0
        if res > CONVERGED:
            out[name] = (f"its step map resolves {res:g} (step_map_resolution), above the "
                         f"{CONVERGED:g} residual of a converged cycle: --engines {name} runs it")
            continue
        keep.append(name)
    return keep, out


def available_engines(engines=None) -> list[str]:
    """The engines of ``engines`` (default: :func:`default_engines`) that load."""
    engines = default_engines()[0] if engines is None else engines
    out = []
    for name in engines:
        try:
            get_engine(name)
            out.append(name)
        except Exception:  # noqa: BLE001 - unavailable engines are skipped (and reported)
            pass
    return out


def run_compass_validation(engines=None, out_dir: str | Path = "reports",
                           sweep_k=SWEEP_K, sweep_engines=None, workers: int | None = None,
                           force: bool = False, progress: bool = True,
                           doubling: bool = False, native: bool = False) -> list[dict[str, Any]]:
    """The periodic passive gait in every engine at the scenario's stiffness (with
    multipliers), the stiffness sweep, the rigid model's period-doubling route, (``doubling``)
    every engine's at the scenario's stiffness and (``native``) every engine's gait on its own
    contact (engines without one get a "skipped" row with the reason); writes
    ``out_dir/compass.json``;
    returns the rows. Every piece is cached under ``out_dir/compass/`` by its key; ``force``
    recomputes them.

    Rows: one per (engine, k, kind) with ``kind`` "cycle" (the scenario's k), "sweep" (up to
    the engine's ``DT_HOLDS``) or "native", judged by :func:`_judge`, and "doubling" (engine
    ``RIGID`` first, then each engine judged by :func:`_judge_doubling`)."""
    from tqdm.auto import tqdm

    engines = list(default_engines()[0] if engines is None else engines)
    usable = available_engines(engines)
    versions = {RIGID: "model", **{e: get_engine(e).engine_version() for e in usable}}
    base = load_scenario(SCENARIO)
    published = RigidCompass.published(base.ground.slope).limit_cycle()
    rigid_spec = RigidCompass.from_spec(base.body, base.ground.slope).limit_cycle()
    k0 = base.contact.k
    swept = usable if sweep_engines is None else [x for x in sweep_engines if x in usable]
    ks = [k for k in sweep_k if k != k0]
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    pieces = [Piece(e, k0, "cycle") for e in usable]
    pieces += [Piece(e, k, "sweep") for e in swept for k in ks if k <= DT_HOLDS.get(e, math.inf)]
    pieces += [Piece(e, k0, "doubling") for e in (RIGID, *(usable if doubling else ()))]
    natives, no_native = native_engines(usable) if native else ([], {})
    pieces += [Piece(e, k0, "native") for e in natives]
    with tqdm(total=len(pieces), desc="validate compass", unit="piece",
              disable=not progress) as bar:
        rows = run_pieces(pieces, out_dir, versions, bar, workers, force)
    route = next((r for r in rows if r["kind"] == "doubling" and r["engine"] == RIGID), {})
    rows = [_judge(r, published, rigid_spec) if r["kind"] != "doubling"
            else r if r["engine"] == RIGID else _judge_doubling(r, route.get("slope_deg"))
            for r in rows]
    rows += [{"engine": e, "k": k0, "kind": "cycle", "status": "unavailable",
              "converged": False, "pass": False} for e in engines if e not in usable]
    rows += [{"engine": e, "k": k0, "kind": "native", "status": "skipped", "reason": why,
              "converged": False, "pass": False} for e, why in no_native.items()]
    out = {
        "scenario": SCENARIO, "published": PUBLISHED, "published_cycle": published.as_dict(),
        "rigid_spec_cycle": rigid_spec.as_dict(),
        "period_doubling": {k: route.get(k) for k in ("slope_deg", "cycle", "spec_slope_deg")},
        "contact": asdict(base.contact), "dt": base.dt, "tolerance": TOLERANCE,
        "doubling_tolerance": DOUBLING_TOLERANCE,
        "rows": rows, "wall_s": time.perf_counter() - t0,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "compass.json").write_text(json.dumps(out, indent=1, default=float))
    return rows

