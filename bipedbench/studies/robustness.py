"""Push recovery and basins of attraction, per engine × scenario × contact mode.

Every run starts from the combination's stored gait and orbit start, with its step-to-step
feedback when it has one (:func:`~bipedbench.scenarios.scenario.resolve_scenario`), perturbed at
t = 0, the Poincaré section (mid-stance of leg 0), and lasts (``steps`` + ``SETTLE_STEPS``) ·
T_step seconds.

* **push**: ``Scenario.push`` (m/s, world frame, +ẋ forward) added to the hip's horizontal
  velocity; the impulse is ``body.total_mass`` × push (N s).
* **basin**: the section state s = (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1) of the stored start, with
  ẋ (m/s) and φ̇1 (the swing leg's rate, rad/s) changed by a grid of offsets, turned back into
  a full state by :meth:`~bipedbench.analysis.stepmap.StepMap.state` (slides on the program).

Each run is classified from its step table (:func:`~bipedbench.reports.metrics.analyze`,
labels of :mod:`bipedbench.reports.steps`: a step is ``steady`` when its section state is within
``ORBIT_TOL`` of the stored orbit start s*). ``steps_to_recover`` is the index of the first step
from which every later step is steady (None when the last step is not). The outcome is

* ``recovered``: the run ends ``walking``, ``steps_to_recover`` <= ``steps`` and at least
  ``TAIL_STEPS`` steady steps end it;
* ``stalled``: no forward step for ``STALL_STEP_PERIODS`` step periods (steps.py);
* ``fell``: the driver's fall (hip low, leg beyond its limit) or a non-finite state;
* ``transient``: still walking at the end, but not back on the orbit within ``steps`` steps;
* ``failed`` / ``timeout``: the engine raised, or the worker crashed or hung.

The largest recoverable push in each direction is found by bisection: from ``PUSH_START`` the
push doubles while it recovers (up to ``PUSH_CAP``), then the bracket [recovered, not
recovered] is halved until its width is at most ``rtol`` of its upper end. A combination
without feedback (open loop, see ``tests/test_control.py``) is run the same way: it falls from
the orbit start whatever the push, and is reported with push 0 and control ``open-loop``.

The basin's default axes (``XD_RANGE``, ``PHI1D_RANGE``) were measured on MuJoCo, level, shared
contact: the largest recoverable pushes are +0.0093 / −0.0125 m/s, and a φ̇1 offset of
±0.005 rad/s recovers while ±0.01 rad/s falls, so ±0.02 m/s × ±0.01 rad/s spans the basin's
edge (22 % of a 7 × 7 slice recovers). The pushes are of the order of ``ORBIT_TOL`` itself: a
walk that stays within it from step 0 on counts as recovered at once (``steps_to_recover`` 0).

Every run goes through :func:`bipedbench.runner.parallel.run_tasks` (isolated local workers, or Dask)
and is cached in ``OUT/stability/runs/`` under a key of the resolved scenario, engine version,
contact mode, perturbation and run length: an interrupted run resumes where it stopped.
``OUT/stability.parquet`` holds one row per run, ``OUT/stability_summary.parquet`` one row per
combination; an invocation replaces the rows of its own combinations and keeps the others', so
slices run separately (another grid, another engine) share the tables and the report.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

import bipedbench
from bipedbench.core.config import to_dict
from bipedbench.core.errors import SpecError
from bipedbench.core.io import atomic_write, safe_name
from bipedbench.core.spec import spec_hash
from bipedbench.engines.base import CONTACT_MODES
from bipedbench.engines.registry import describe_all, entries, get_engine
from bipedbench.reports.html import render_stability
from bipedbench.reports.metrics import analyze
from bipedbench.reports.stability import section as stability_section
from bipedbench.runner.cache import read_json, transient
from bipedbench.runner.parallel import default_workers, run_tasks
from bipedbench.scenarios.driver import BatchRollout, run
from bipedbench.scenarios.recording import Recording
from bipedbench.scenarios.scenario import Scenario, check_unique_names, read_gait_file, resolve_scenario
from bipedbench.studies.robustness_tables import ROW_COLUMNS, against_reference, merged, summarize

SETTLE_STEPS = 5  #: steps run beyond ``steps``, so that a recovered walk ends on steady steps
TAIL_STEPS = 3  #: steady steps a recovered run must end with
PUSH_START = 0.01  #: m/s, the first push tried
PUSH_CAP = 1.0  #: m/s, the largest push tried (Scenario.push's bound)
PUSH_FLOOR = 1e-4  #: m/s, a bracket below this ends the search: no push is recoverable
OUTCOMES = ("recovered", "transient", "stalled", "fell", "failed", "timeout")
XD_RANGE = 0.02  #: m/s, default half-width of the basin's ẋ axis (measured: see docstring)
PHI1D_RANGE = 0.01  #: rad/s, default half-width of the basin's φ̇1 axis (measured: see docstring)


@dataclass(frozen=True)
class Combo:
    """One engine × scenario × contact mode, its resolved scenario and stored multipliers."""

    engine: str
    contact: str
    scenario: Scenario
    version: str
    open_loop_max: float | None  #: ``[orbit].max_multiplier`` of its gait file
    design_open_loop_max: float | None  #: ``[control_design].open_loop_max`` (central differences)
    closed_loop_max: float | None  #: max |eig(A − B K)| of its design (None: open loop)

    @property
    def name(self) -> str:
        return f"{self.engine}-{self.scenario.name}-{self.contact}"


@dataclass(frozen=True)
class Run:
    """One perturbed run: a push (m/s) or a basin offset (Δẋ m/s, Δφ̇1 rad/s)."""

    combo: Combo
    kind: str  #: push | basin
    push: float = 0.0
    dxd: float = 0.0
    dphi1d: float = 0.0


def steps_to_recover(phases: list[str]) -> int | None:
    """The first step index from which every step is ``steady``; None if the last is not."""
    k = len(phases)
    while k and phases[k - 1] == "steady":
        k -= 1
    return k if k < len(phases) else None


def classify(rec: Recording, steps: int) -> dict[str, Any]:
    """Outcome, steps to recover and the run's status of one recording (module docstring)."""
    metrics, table = analyze(rec)
    status, reason = metrics["status"], metrics["reason"]
    first = steps_to_recover(list(table["phase"]))
    if status == "walking":
        ok = first is not None and first <= steps and len(table) - first >= TAIL_STEPS
        outcome = "recovered" if ok else "transient"
    elif str(reason or "").startswith("stalled"):
        outcome = "stalled"
    elif status in ("fell", "diverged"):
        outcome = "fell"
    else:
        outcome = "failed"
    return {"outcome": outcome, "steps_to_recover": first, "steps_total": len(table),
            "status": status, "reason": reason, "control": metrics["control"],
            "wall_s": rec.wall_s}


def run_one(engine: str, scen: Scenario, contact: str, duration: float,
            initial: tuple[np.ndarray, np.ndarray] | None, steps: int) -> dict[str, Any]:
    """One run in a worker: ``scen`` (its push included) from ``initial`` (None: its own start),
    classified."""
    rec = run(engine, scen, contact, duration=duration, initial=initial)
    return classify(rec, steps)


def run_batch_slice(engine: str, scen: Scenario, contact: str, duration: float,
                    initials: list[tuple[np.ndarray, np.ndarray]], steps: int) -> list[dict[str, Any]]:
    """Many basin cells of one combination in a worker, as one batched rollout of an adapter
    that offers it (:class:`~bipedbench.scenarios.driver.BatchRollout`), each classified."""
    recs = get_engine(engine).run_batch(scen, contact, duration, initials)
    return [classify(rec, steps) for rec in recs]


def _multipliers(engine: str, scen: Scenario) -> tuple[float | None, float | None, float | None]:
    """(orbit max |λ|, design open-loop max |λ|, closed-loop max |λ|) of the scenario's gait."""
    from bipedbench.scenarios.gait_file import engine_gaits_dir

    path = engine_gaits_dir(engine) / scen.gait_source
    data = read_gait_file(path) if path.is_file() and path.suffix == ".toml" else {}
    mult = scen.control.multipliers() if scen.control.closed_loop else []
    closed = float(mult[0]) if len(mult) else None
    return (data.get("orbit", {}).get("max_multiplier"),
            data.get("control_design", {}).get("open_loop_max"), closed)


def combos(engines: list[str], scenarios: list[str], contacts: list[str]) -> list[Combo]:
    """The combinations to run (the reference has shared contact only), resolved and checked."""
    out = []
    for s in scenarios:
        for e in engines:
            for c in contacts:
                if e == "reference" and c != "shared":
                    continue
                scen = resolve_scenario(s, None, e, c)
                out.append(Combo(e, c, scen, get_engine(e).engine_version(), *_multipliers(e, scen)))
    return out


def duration_for(scen: Scenario, steps: int) -> float:
    """s, the length of every run: (steps + SETTLE_STEPS) step periods."""
    return (steps + SETTLE_STEPS) * scen.gait.T_step


#: Scenario fields a run does not depend on (messages), left out of its cache key
NOT_IN_KEY = ("gait_warning",)


def run_key(r: Run, steps: int) -> str:
    """The cache key of a run: what it depends on, hashed like compare's trials."""
    c = r.combo
    scen = {k: v for k, v in to_dict(c.scenario).items() if k not in NOT_IN_KEY}
    return spec_hash(scen, c.engine, c.version, c.contact, bipedbench.__version__, r.kind,
                     r.push, r.dxd, r.dphi1d, steps, SETTLE_STEPS)


def run_path(out: Path, r: Run, steps: int) -> Path:
    safe = safe_name(f"{r.combo.name}-{r.kind}")
    return out / "stability" / "runs" / f"{safe}-{run_key(r, steps)}.json"


def _cached(path: Path) -> dict[str, Any] | None:
    data = read_json(path)
    ok = isinstance(data, dict) and data.get("outcome") in OUTCOMES and \
        isinstance(data.get("steps_total"), int)
    return data if ok else None


def basin_initial(c: Combo, dxd: float, dphi1d: float) -> tuple[np.ndarray, np.ndarray]:
    """The full start state of a basin cell: the stored start's section state, ẋ and φ̇1 offset."""
    from bipedbench.analysis.stepmap import StepMap

    sm = StepMap(c.engine, c.scenario, c.contact)
    ini = c.scenario.initial
    if not ini.q:
        raise SpecError("scenario", c.scenario.name, f"{c.name} has no stored orbit start: "
                        f"no section to perturb ({c.scenario.gait_source})")
    s = sm.section(np.array(ini.q), np.array(ini.qd))
    s[3] += dxd
    s[6] += dphi1d
    return sm.state(s)


@dataclass
class Runner:
    """Runs batches of :class:`Run` through ``run_tasks``, from the cache when it can."""

    out: Path
    steps: int
    workers: int
    timeout: float | None
    executor: str
    scheduler: str | None
    force: bool = False
    batched: bool = False  #: basin cells of a BatchRollout engine as one batched rollout each
    ran: int = 0  #: runs computed (not from the cache)
    rows: list[dict[str, Any]] = field(default_factory=list)

    def batch(self, runs: list[Run], desc: str = "runs") -> list[dict[str, Any]]:
        """The result rows of ``runs``, in order (progress on stderr as ``desc``)."""
        results: list[dict[str, Any] | None] = [None] * len(runs)
        todo = []
        for i, r in enumerate(runs):
            hit = None if self.force else _cached(run_path(self.out, r, self.steps))
            if hit is not None:
                results[i] = {**hit, "cached": True}
            else:
                todo.append(i)
        slices = self._slices(runs, todo)
        in_slices = {i for group in slices.values() for i in group}
        todo = [i for i in todo if i not in in_slices]
        tasks = []
        for i in todo:
            r = runs[i]
            scen = replace(r.combo.scenario, push=r.push)
            initial = basin_initial(r.combo, r.dxd, r.dphi1d) if r.kind == "basin" else None
            tasks.append((r.combo.engine, scen, r.combo.contact,
                          duration_for(scen, self.steps), initial, self.steps))
        self.ran += len(tasks) + sum(map(len, slices.values()))
        outcomes = run_tasks(run_one, tasks, self.workers, self.timeout, self.executor,
                             self.scheduler)
        done = ((todo[j], status, value) for j, status, value in outcomes)
        for i, status, value in itertools.chain(
                tqdm(done, total=len(tasks), desc=desc, unit="run", disable=not tasks),
                self._batched(runs, slices)):
            if status == "ok":
                res = value
                if not transient(res):
                    atomic_write(run_path(self.out, runs[i], self.steps),
                                 lambda p, v=res: p.write_text(json.dumps(v)))
            else:
                res = {"outcome": status, "steps_to_recover": None, "steps_total": 0,
                       "status": status, "reason": value, "control": None, "wall_s": None}
            results[i] = {**res, "cached": False}
        rows = [self._row(r, res) for r, res in zip(runs, results, strict=True)]
        self.rows += rows
        return rows

    def _slices(self, runs: list[Run], todo: list[int]) -> dict[str, list[int]]:
        """With ``batched``: the basin cells to run as one rollout per combination (engines
        that offer :class:`~bipedbench.scenarios.driver.BatchRollout`), by combination name."""
        out: dict[str, list[int]] = {}
        for i in todo if self.batched else []:
            r = runs[i]
            if r.kind == "basin" and isinstance(get_engine(r.combo.engine), BatchRollout):
                out.setdefault(r.combo.name, []).append(i)
        return out

    def _batched(self, runs: list[Run], slices: dict[str, list[int]]):
        """(run index, status, result) of each cell of ``slices``, one worker per slice."""
        for group in slices.values():
            c = runs[group[0]].combo
            initials = [basin_initial(c, runs[i].dxd, runs[i].dphi1d) for i in group]
            scen = replace(c.scenario, push=0.0)  # as run_one's basin cells
            task = (c.engine, scen, c.contact, duration_for(scen, self.steps), initials, self.steps)
            timeout = None if self.timeout is None else self.timeout * len(group)
            print(f"basin slice {c.name}: {len(group)} runs as one batched rollout", flush=True)
            [(_, status, value)] = list(run_tasks(run_batch_slice, [task], 1, timeout,
                                                  self.executor, self.scheduler))
            for k, i in enumerate(group):
                yield i, status, value[k] if status == "ok" else value

    def _row(self, r: Run, res: dict[str, Any] | None) -> dict[str, Any]:
        assert res is not None
        c = r.combo
        return {"engine": c.engine, "scenario": c.scenario.name, "contact": c.contact,
                "kind": r.kind, "push_mps": r.push,
                "impulse_ns": c.scenario.body.total_mass * r.push, "dxd_mps": r.dxd,
                "dphi1d_radps": r.dphi1d, **res,
                "duration_s": duration_for(c.scenario, self.steps), "key": run_key(r, self.steps)}


@dataclass
class PushSearch:
    """Bisection for the largest recoverable push in one direction (sign +1 forward, −1 back)."""

    combo: Combo
    sign: int
    rtol: float
    lo: float = 0.0  #: m/s, largest push magnitude that recovered
    hi: float | None = None  #: m/s, smallest that did not
    lo_steps: int | None = None  #: steps to recover at ``lo``
    runs: int = 0

    def next(self) -> float | None:
        """The next push magnitude to try (m/s), or None when the search is done."""
        if self.hi is None:
            nxt = PUSH_START if self.lo == 0 else 2 * self.lo
            return None if self.lo >= PUSH_CAP else min(nxt, PUSH_CAP)
        if self.hi < PUSH_FLOOR or self.hi - self.lo <= self.rtol * self.hi:
            return None
        return 0.5 * (self.lo + self.hi)

    def update(self, value: float, row: dict[str, Any]) -> None:
        self.runs += 1
        if row["outcome"] == "recovered":
            self.lo, self.lo_steps = value, row["steps_to_recover"]
        else:
            self.hi = value


def push_searches(runner: Runner, cs: list[Combo], rtol: float) -> list[PushSearch]:
    """Bisect every combination's forward and backward push, all searches a round at a time."""
    searches = [PushSearch(c, s, rtol) for c in cs for s in (1, -1)]
    for rnd in itertools.count(1):
        active = [(s, v) for s in searches if (v := s.next()) is not None]
        if not active:
            break
        rows = runner.batch([Run(s.combo, "push", push=s.sign * v) for s, v in active],
                            f"push bisection, round {rnd}")
        for (s, v), row in zip(active, rows, strict=True):
            s.update(v, row)
    return searches


def basin_runs(c: Combo, grid: int, xd_range: float, phi1d_range: float) -> list[Run]:
    """The grid × grid basin cells of one combination (ẋ offsets × φ̇1 offsets)."""
    xs = np.linspace(-xd_range, xd_range, grid) if grid > 1 else np.zeros(1)
    ps = np.linspace(-phi1d_range, phi1d_range, grid) if grid > 1 else np.zeros(1)
    return [Run(c, "basin", dxd=float(x), dphi1d=float(p)) for p in ps for x in xs]


def stability(
    engines: str | None = None, scenarios: str = "level,slope", contacts: str = "shared,native",
    out: Path = Path("reports"), workers: int | None = None, timeout: float | None = 900.0,
    executor: str = "local", scheduler: str | None = None, grid: int = 21, steps: int = 10,
    basin: bool = True, xd_range: float = XD_RANGE, phi1d_range: float = PHI1D_RANGE,
    rtol: float = 0.01, force: bool = False, command: str = "", batch: bool = False,
) -> tuple[pd.DataFrame, pd.DataFrame, Runner]:
    """Run the push searches and basin slices; write the tables and the stand-alone page
    ``OUT/stability.html`` (``command``: the command line it names); return (runs, summary,
    runner). ``batch``: each basin slice of an engine offering
    :class:`~bipedbench.scenarios.driver.BatchRollout` runs as one batched rollout."""
    t0 = time.perf_counter()
    out = Path(out)
    names = engines.split(",") if engines else list(entries())
    infos = describe_all(names)
    skipped = {n: i["reason"] for n, i in infos.items() if not i["available"]}
    scen_names = [s for s in scenarios.split(",") if s]
    modes = [c for c in contacts.split(",") if c]
    for c in modes:
        if c not in CONTACT_MODES:
            raise SpecError("--contact", c, f"must be among {', '.join(CONTACT_MODES)}")
    check_unique_names(scen_names)
    for name, value in (("--xd-range", xd_range), ("--phi1d-range", phi1d_range)):
        if not (math.isfinite(value) and value >= 0):
            raise SpecError(name, value, "must be a finite number >= 0")
    if not 0 < rtol < 1:
        raise SpecError("--rtol", rtol, "must be in (0, 1)")
    cs = combos([n for n in names if n not in skipped], scen_names, modes)
    if basin:
        for c in cs:
            basin_initial(c, 0.0, 0.0)  # every basin has a section to perturb, before any run
    runner = Runner(out, steps, workers or default_workers(), timeout, executor, scheduler, force,
                    batch)
    searches = push_searches(runner, cs, rtol)
    if basin:
        runner.batch([r for c in cs for r in basin_runs(c, grid, xd_range, phi1d_range)],
                     "basin slices")
    runs = merged(out / "stability.parquet", pd.DataFrame(runner.rows, columns=ROW_COLUMNS))
    summary = merged(out / "stability_summary.parquet", summarize(cs, searches, runner.rows, steps))
    summary = against_reference(summary, runs)
    atomic_write(out / "stability.parquet", lambda p: runs.to_parquet(p, index=False))
    atomic_write(out / "stability_summary.parquet", lambda p: summary.to_parquet(p, index=False))
    html = render_stability(stability_section(out), command)
    atomic_write(out / "stability.html", lambda p: p.write_text(html, encoding="utf-8"))
    with pd.option_context("display.width", 240, "display.max_columns", 30):
        print(summary.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for name, reason in skipped.items():
        print(f"skipped {name}: {reason}")
    n = len(runner.rows)
    print(f"{n} runs ({runner.ran} computed, {n - runner.ran} from the cache); "
          f"wrote {out / 'stability.parquet'} and {out / 'stability.html'}; "
          f"wall time {time.perf_counter() - t0:.1f} s")
    return runs, summary, runner


__all__ = ["OUTCOMES", "Combo", "PushSearch", "Run", "Runner", "basin_initial", "basin_runs",
           "classify", "combos", "run_batch_slice", "run_one", "stability", "steps_to_recover"]
