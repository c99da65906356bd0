"""The ``bipedbench`` command line.

Bad input exits with status 2 and one line on stderr naming the field and the rule.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bipedbench import argtypes as at
from bipedbench.engines.base import CONTACT_MODES
from bipedbench.errors import BipedbenchError, SpecError
from bipedbench.scenarios import DEFAULT_SCENARIOS

if TYPE_CHECKING:
    from bipedbench.scenarios.scenario import Scenario

_positive_float = at.positive_float
_positive_int = at.positive_int
ENGINE_HELP = "registered engine (see `bipedbench engines`) or package.module:Class (default: %(default)s)"


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="level", help="built-in name (level, slope) or a TOML path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. gait.v0=0.6 (repeatable)")


def _engine_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", type=at.engine("--engine"), default="reference", help=ENGINE_HELP)


def _contact_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--contact", choices=CONTACT_MODES, default="shared",
                   help="shared (the one contact law, applied by the harness) or native (the "
                        "engine's own contact; default: %(default)s)")


def _contacts_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--contact", type=at.choice_list("--contact", CONTACT_MODES),
                   default="shared,native", metavar="MODES",
                   help="comma-separated contact modes: shared, native (default: %(default)s)")


def _time_args(p: argparse.ArgumentParser, dt: bool = True) -> None:
    if dt:
        p.add_argument("--dt", type=at.scenario_field("--dt", "dt"), default=None,
                       help="s (scenario's if unset)")
    p.add_argument("--duration", type=at.scenario_field("--duration", "duration"), default=None,
                   help="s (scenario's if unset)")


def _gait_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gait", type=at.gait_choice(), default="auto",
                   help="auto (the tuned gait stored for the engine), reference (the reference's "
                        "stored gait and orbit start, for every engine), none (the scenario's own) "
                        "or a gait TOML from `bipedbench tune`")


def _workers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_positive_int("--workers"), default=None,
                   help="worker processes (default: all cores)")


def _parallel_args(p: argparse.ArgumentParser) -> None:
    _workers_arg(p)
    p.add_argument("--executor", type=at.executor(), default="local", help="local or dask (default: local)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (with --executor dask)")
    p.add_argument("--timeout", type=_positive_float("--timeout"), default=900.0,
                   help="s per trial before it is killed and reported as timeout")
    p.add_argument("--force", action="store_true", help="recompute trials found in the cache")


def cmd_engines(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import describe, entries

    infos = [describe(name) for name in entries()]
    if args.json:
        print(json.dumps(infos, indent=2))
        return 0
    rows = [("NAME", "SOURCE", "VERSION")]
    rows += [(i["name"], i["source"], i["version"] if i["available"] else f"unavailable ({i['reason']})")
             for i in infos]
    width = [max(len(r[c]) for r in rows) for c in (0, 1)]
    for name, source, state in rows:
        print(f"{name:<{width[0]}}  {source:<{width[1]}}  {state}")
    return 0


def _captured(fn, kwargs: dict) -> tuple[int, str, str | None]:
    """``fn(**kwargs)`` with its stdout kept: (exit status, what it printed, a bipedbench error)."""
    import contextlib
    import io

    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return fn(**kwargs), buf.getvalue(), None
    except BipedbenchError as err:
        return 2, buf.getvalue(), str(err)


def _isolated(what: str, fn, **kwargs) -> int:
    """Run a command's engine work in a worker process: an adapter that segfaults, aborts or
    exits ends the command with one line naming it, not silently."""
    from bipedbench.parallel import run_isolated

    status, value = run_isolated(_captured, (fn, kwargs))
    if status != "ok":
        print(f"bipedbench: error: {what}: {value}", file=sys.stderr)
        return 1
    code, text, error = value
    sys.stdout.write(text)
    if error is not None:
        raise BipedbenchError(error)
    return code


def _check_times(scen: Scenario, duration: float | None, dt: float | None) -> None:
    """``--duration`` and ``--dt`` against each other and the scenario's (dt <= duration), before
    anything runs."""
    d = scen.duration if duration is None else duration
    h = scen.dt if dt is None else dt
    if h > d:
        if dt is not None:
            raise SpecError("--dt", h, f"must be <= the duration ({d:g} s)")
        raise SpecError("--duration", d, f"must be >= the time step dt ({h:g} s)")


def cmd_run(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.parallel import run_isolated
    from bipedbench.scenarios.scenario import resolve_scenario
    from bipedbench.trial import clear_trial_files, run_trial, save_trial

    get_entry(args.engine)  # unknown engine -> error before anything runs
    scen = resolve_scenario(args.scenario, args.overrides, args.engine, args.contact, args.gait)
    _check_times(scen, args.duration, args.dt)
    status, value = run_isolated(run_trial, (args.engine, scen, args.contact, args.dt, args.duration),
                                 args.timeout)
    row, rec = value if status == "ok" else ({
        "engine": args.engine, "scenario": scen.name, "contact": args.contact, "status": status,
        "reason": value}, None)
    if rec is not None and scen.name == "compass-gait":
        from bipedbench.validation.compass_run import run_fields

        row.update(run_fields(rec))
    if args.out:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            clear_trial_files(out)  # no file of an earlier run beside this one
            save_trial(out, row, rec)
        except OSError as err:
            raise BipedbenchError(f"--out: cannot write {out}: {err.strerror or err}") from err
    if args.json:
        print(json.dumps(row))
    else:
        for key, value in row.items():
            print(f"{key:>24}: {value}")
    return 0 if row["status"] not in ("failed", "timeout", "unavailable", "unsupported") else 1


def cmd_export(args: argparse.Namespace) -> int:
    from bipedbench.scenarios.scenario import load_scenario

    scen = load_scenario(args.scenario, args.overrides)
    if args.format == "mjcf":
        from bipedbench.export.mjcf import to_mjcf

        text = to_mjcf(scen.body, scen.ground, "native", scen.dt, contact=scen.contact, portable=True)
    else:
        from bipedbench.export.urdf import to_urdf

        text = to_urdf(scen.body)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {args.format} to {out}")
    print(EXPORT_NOTES[args.format])
    return 0


EXPORT_NOTES = {
    "mjcf": "note: drive the prescribed slides through mjModel.eq_data (see the comment in the "
            "file); its slide rows are stable under every integrator and lag their targets by "
            "~1e-4 m under load (bipedbench's own model tracks exactly, under integrator=discrete only)",
    "urdf": "note: in PyBullet load it with flags=p.URDF_USE_INERTIA_FROM_FILE and "
            "useFixedBase=True: without the flag PyBullet derives the inertias from the collision "
            "shapes (zero for the thighs and shanks) and the legs' inertia about the hip comes out ~4 % low",
}


def cmd_compare(args: argparse.Namespace) -> int:
    from bipedbench.compare import compare
    from bipedbench.scenarios.scenario import load_scenario

    for name in args.scenarios.split(","):
        _check_times(load_scenario(name, args.overrides), args.duration, None)
    return compare(
        engines=args.engines, scenarios=args.scenarios, contacts=args.contact,
        out=Path(args.out), duration=args.duration, overrides=args.overrides,
        workers=args.workers, csv=args.csv, force=args.force, timeout=args.timeout,
        executor=args.executor, scheduler=args.scheduler, gait=args.gait,
    )


def _seeded_overrides(args: argparse.Namespace, scen: Scenario) -> tuple[dict | None, dict | None]:
    """The ``--set contact.*`` and ``--set gait.*`` values to apply over a ``--seed`` gait's
    own (checked on ``scen``, which has them applied); a ``--set gait.*`` with a seed is
    refused unless conditions are imposed (then the seed's gait is a start, not the gait)."""
    from bipedbench.config import parse_override
    from bipedbench.errors import NO_VALUE, SpecError

    if not args.seed:
        return None, None
    items = [parse_override(o) for o in args.overrides or []]
    for key, _ in items:
        if key.startswith("gait.") and not args.impose:
            raise SpecError(f"--set {key}", NO_VALUE, "the gait of a --seed run is the seed "
                                                      "orbit's: drop --seed to tune from the "
                                                      "scenario's gait, or --impose conditions")
    contact = {k.partition(".")[2]: v for k, v in items if k.startswith("contact.")} or None
    gait = {f: getattr(scen.gait, f) for f in (k.partition(".")[2] for k, _ in items
                                               if k.startswith("gait."))} or None
    return contact, gait


def _imposed(args: argparse.Namespace, free: tuple[str, ...]) -> dict[str, float]:
    """``--impose`` as name -> target, checked against ``--free`` and ``--objective``."""
    from bipedbench.errors import NO_VALUE, SpecError

    impose: dict[str, float] = {}
    for name, value in args.impose:
        if name in impose:
            raise SpecError("--impose", name, "is imposed twice")
        impose[name] = value
    if impose and args.objective != "orbit":
        raise SpecError("--impose", NO_VALUE, "needs --objective orbit")
    if len(impose) > len(free):
        raise SpecError("--impose", ",".join(impose), f"{len(impose)} condition(s) need at least "
                        f"as many --free fields (free: {','.join(free)})")
    return impose


def _impose_item(text: str) -> tuple[str, float]:
    """One ``--impose NAME=VALUE``: an imposable quantity of the step and its target."""
    import math

    from bipedbench.tuning.orbit import IMPOSABLE, MIN_ADVANCE

    name, sep, raw = (t.strip() for t in text.partition("="))
    try:
        if not sep or name not in IMPOSABLE:
            raise SpecError("--impose", text, f"must be NAME=VALUE with NAME one of "
                                              f"{', '.join(IMPOSABLE)}")
        try:
            value = float(raw)
        except ValueError:
            raise SpecError(f"--impose {name}", raw, "must be a number") from None
        lo, hi, unit = (MIN_ADVANCE, 5.0, "m") if name == "advance" else (0.0, 1.0, "rad")
        if not (math.isfinite(value) and lo < value < hi):
            raise SpecError(f"--impose {name}", raw, f"must be in ({lo}, {hi}) {unit}")
    except SpecError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return name, value


def cmd_tune(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.scenarios.scenario import load_scenario
    from bipedbench.tuning.tune import ORBIT_FREE, tune

    get_entry(args.engine)
    if args.objective == "stability":
        _imposed(args, ())
        return _tune_stability(args)
    free = tuple(args.free.split(",")) if args.free else ("T_step", "A")
    for f in free:
        if f not in ORBIT_FREE:
            raise SpecError("--free", f, f"must be among the program's fields "
                                         f"({', '.join(ORBIT_FREE)}) with --objective orbit")
    impose = _imposed(args, free)
    scen = load_scenario(args.scenario, args.overrides)
    command = "bipedbench " + " ".join(sys.argv[1:]) if sys.argv[1:] else None
    engine_free = tuple(f for f in (args.engine_free or "").split(",") if f)
    contact, gait = _seeded_overrides(args, scen)
    res = tune(args.engine, scen, args.contact, seed=args.seed, out=args.out or "default",
               n_candidates=args.candidates, rng_seed=args.rng_seed, command=command,
               engine_free=engine_free, contact_overrides=contact, free=free, impose=impose,
               gait_overrides=gait, workers=args.workers)
    orbit = res.orbit
    achieved = "".join(f", {k} {v:.6g} (imposed {impose[k]:.6g})"
                       for k, v in orbit.achieved().items())
    print(f"wrote {res.path}: residual {orbit.residual:.2e}, largest |multiplier| "
          f"{max(abs(m) for m in orbit.multipliers):.3f}, steps before fall "
          f"{res.steps_before_fall}{achieved}")
    return 0


def _tune_stability(args: argparse.Namespace) -> int:
    """``tune --objective stability``: from the engine's stored orbit, the gait (fields
    ``--free``) whose orbit has the smallest largest |Floquet multiplier|."""
    from bipedbench.errors import SpecError
    from bipedbench.scenarios.scenario import resolve_scenario
    from bipedbench.tuning.stability import stability_search, write_stable_gait

    scen = resolve_scenario(args.scenario, args.overrides, args.engine, args.contact)
    free = tuple(f for f in (args.free or "A,T_step,psi").split(",") if f)
    try:
        res = stability_search(args.engine, scen, args.contact, free, args.budget)
    except ValueError as err:
        raise SpecError("--free", ",".join(free), str(err)) from None
    print(res.summary())
    out = Path(args.out) if args.out else Path(f"{scen.name}-{args.engine}-{args.contact}-stable.toml")
    print(f"wrote {write_stable_gait(res, out)}")
    return 0


def cmd_control(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.tuning.control import design_and_check

    get_entry(args.engine)
    _, walks = design_and_check(args.scenario, args.engine, args.contact, args.duration,
                                args.push, args.write, args.input_scale)
    return 0 if all(w[1] == "walking" and w[3] == w[2] for w in walks) else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.sweeps import run_sweep

    get_entry(args.engine)
    if args.gait is not None and args.name != "step-length":
        raise SpecError("--gait", args.gait, "applies to the step-length sweep only")
    result = run_sweep(args.name, args.engine, args.points, args.workers, Path(args.out),
                       gait=args.gait)
    for row in result["rows"]:
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in row.items()))
    print(f"wrote {Path(args.out) / 'sweeps' / (args.name + '.json')} "
          "(the next `bipedbench compare --out` on that folder plots it)")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from bipedbench.validation.compass import ENGINES, compass_report_section, run_compass_validation

    engines = args.engines.split(",") if args.engines else ENGINES
    rows = run_compass_validation(engines, Path(args.out), workers=args.workers, force=args.force)
    section = compass_report_section(rows)
    print(section["title"])
    print(" | ".join(section["header"]))
    for r in section["rows"]:
        print(" | ".join(str(v) for v in r))
    print(f"wrote {Path(args.out) / 'compass.json'} (the next `bipedbench compare --out` on that "
          "folder shows it)")
    failed = [r for r in rows if r.get("kind") == "cycle" and r.get("status") != "unavailable"
              and not r.get("pass")]
    return 0 if not failed else 1


def _builtin_scenarios() -> list[str]:
    from bipedbench.scenarios.scenario import builtin_names

    return builtin_names()


def cmd_check_engine(args: argparse.Namespace) -> int:
    from bipedbench.conformance import check_engine
    from bipedbench.engines.registry import get_engine

    get_engine(args.engine)  # unknown or unavailable -> error before anything runs
    return _isolated(f"check-engine {args.engine}", check_engine, name=args.engine,
                     contacts=args.contact, as_json=args.json, friction=args.friction,
                     law=args.law, d=args.d)


def cmd_bench(args: argparse.Namespace) -> int:
    from bipedbench.bench import run_bench

    return _isolated(
        f"bench (engines: {args.engines or 'all'})", run_bench,
        engines=args.engines, contacts=args.contact, steps=args.steps, reps=args.reps,
        as_json=args.json, rollout=args.rollout, sweep=args.sweep, sweep_trials=args.sweep_trials,
        sweep_engine=args.sweep_engine, sweep_duration=args.sweep_duration,
        workers=args.workers,
    )


def cmd_stability(args: argparse.Namespace) -> int:
    from bipedbench import robustness

    robustness.stability(engines=args.engines, scenarios=args.scenarios, contacts=args.contact,
                         out=Path(args.out), workers=args.workers, timeout=args.timeout,
                         executor=args.executor, scheduler=args.scheduler, grid=args.grid,
                         steps=args.steps, basin=args.basin,
                         xd_range=args.xd_range or robustness.XD_RANGE,
                         phi1d_range=args.phi1d_range or robustness.PHI1D_RANGE,
                         rtol=args.rtol, force=args.force,
                         command="bipedbench " + " ".join(sys.argv[1:]))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = at.OneLineParser(prog="bipedbench", description=__doc__.splitlines()[0].replace("``", ""))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=at.OneLineParser)

    p = sub.add_parser("engines", help="list the registered engines and their availability")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_engines)

    p = sub.add_parser("run", help="run one scenario on one engine")
    _engine_arg(p)
    _scenario_args(p)
    _contact_arg(p)
    _time_args(p)
    p.add_argument("--out", type=at.out_dir(), default=None,
                   help="folder for trajectory.parquet and result.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--timeout", type=_positive_float("--timeout"), default=900.0,
                   help="s before the run is killed and reported as timeout")
    _gait_arg(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("tune", help="find a gait that walks and refine it to a periodic orbit")
    _engine_arg(p)
    _scenario_args(p)
    _contact_arg(p)
    p.add_argument("--seed", type=at.gait_file("--seed", seed=True), default=None,
                   help="a gait TOML to start from (e.g. the reference's); default: a random search")
    p.add_argument("--candidates", type=_positive_int("--candidates"), default=2000,
                   help="random starts of the search")
    p.add_argument("--rng-seed", type=int, default=0)
    p.add_argument("--engine-free", type=at.gait_fields("--engine-free"), default=None, metavar="FIELDS",
                   help="gait fields left free in the engine's own solve, e.g. T_step (lets a "
                        "fixed-step engine's time grid slide past a touchdown)")
    p.add_argument("--objective", choices=("orbit", "stability"), default="orbit",
                   help="orbit: a periodic orbit (default); stability: from the stored orbit, the "
                        "gait whose orbit has the smallest largest |Floquet multiplier|")
    p.add_argument("--free", type=at.gait_fields("--free"), default=None, metavar="FIELDS",
                   help="gait fields solved for with the orbit in the reference (default T_step,A; "
                        "a field left out is held at the scenario's or --set value); --objective "
                        "stability: the gait fields searched (default A,T_step,psi)")
    p.add_argument("--impose", type=_impose_item, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="a condition on one step of the orbit, one more equation (so one more "
                        "--free field): theta_td (rad, half the inter-leg angle at the other "
                        "foot's touchdown) or advance (m, step length); repeatable")
    _workers_arg(p)
    p.add_argument("--budget", type=_positive_int("--budget"), default=30,
                   help="--objective stability: candidate orbits solved (default 30)")
    p.add_argument("--out", type=at.out_file(), default=None,
                   help="gait TOML to write (default: the engine's gait folder, a plugin's own; with "
                        "--objective stability SCENARIO-ENGINE-CONTACT-stable.toml here)")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("control", help="design step-to-step feedback for a stored gait, check it "
                                       "by walking, store it")
    _engine_arg(p)
    p.add_argument("--scenario", default="level", choices=_builtin_scenarios(),
                   help="a built-in scenario with stored gaits")
    _contact_arg(p)
    p.add_argument("--duration", type=_positive_float("--duration"), default=120.0,
                   help="s, length of each check walk (default 120)")
    p.add_argument("--push", type=float, default=1e-3,
                   help="m/s added to ẋ at t = 0 in the second check walk (default 1e-3)")
    p.add_argument("--input-scale", type=_positive_float("--input-scale"), default=None,
                   help="m, the LQR's input weight: the ankle change that costs as much as a "
                        "1-2 cm, 5-10 cm/s deviation (default 2e-3; 1e-2 on the slope)")
    p.add_argument("--write", action="store_true",
                   help="store the design in the package's gait file when both walks hold")
    p.set_defaults(func=cmd_control)

    p = sub.add_parser("export", help="write the biped as MJCF or URDF")
    p.add_argument("--format", choices=("mjcf", "urdf"), required=True)
    p.add_argument("--out", type=at.out_file(), required=True, help="the file to write")
    _scenario_args(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("compare", help="run every engine on the scenarios and tabulate")
    p.add_argument("--engines", type=at.engine_list("--engines"), default=None,
                   help="comma-separated (default: all available)")
    p.add_argument("--scenarios", type=at.name_list("--scenarios"), default=DEFAULT_SCENARIOS,
                   help="comma-separated built-in names or TOML paths (default: %(default)s; "
                        "level-hc runs with the shared law only)")
    _contacts_arg(p)
    _time_args(p, dt=False)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field of every scenario (repeatable)")
    p.add_argument("--out", type=at.out_dir(), default="reports", help="report folder (default: %(default)s)")
    p.add_argument("--csv", action="store_true", help="also write results.csv")
    _gait_arg(p)
    _parallel_args(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("bench", help="harness vs bare-engine steps/s per engine and contact mode")
    p.add_argument("--engines", type=at.engine_list("--engines"), default=None,
                   help="comma-separated (default: all registered)")
    _contacts_arg(p)
    p.add_argument("--steps", type=_positive_int("--steps"), default=20_000,
                   help="engine steps per timed run (default 20000 = 2 s at dt 1e-4)")
    p.add_argument("--reps", type=_positive_int("--reps"), default=3,
                   help="interleaved repetitions, best kept (default 3)")
    p.add_argument("--rollout", action="store_true",
                   help="also time MuJoCo's batched mujoco.rollout (native contact)")
    p.add_argument("--sweep", action="store_true",
                   help="also time a sweep of short trials with 1 and --workers workers")
    p.add_argument("--sweep-trials", type=_positive_int("--sweep-trials"), default=16)
    p.add_argument("--sweep-engine", type=at.engine("--sweep-engine"), default="mujoco",
                   help="engine of the sweep timing (default: %(default)s)")
    p.add_argument("--sweep-duration", type=_positive_float("--sweep-duration"), default=3.0,
                   help="s of simulated time per sweep trial")
    p.add_argument("--workers", type=_positive_int("--workers"), default=2,
                   help="workers of the parallel sweep (compared with 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sweep", help="the paper's step-length (Fig. 4) or slope (Fig. 7) sweep")
    p.add_argument("name", choices=("step-length", "slope"))
    _engine_arg(p)
    p.add_argument("--points", type=_positive_int("--points"), default=9,
                   help="points of the sweep (default: %(default)s)")
    p.add_argument("--gait", type=at.gait_file("--gait"), default=None, metavar="FILE",
                   help="step-length: the level gait TOML whose clock is scaled (default: the "
                        "reference's stored level gait)")
    _workers_arg(p)
    p.add_argument("--out", type=at.out_dir(), default="reports", help="report folder (default: %(default)s)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("validate", help="reproduce a published result: the passive compass gait")
    p.add_argument("name", choices=("compass",))
    p.add_argument("--engines", type=at.engine_list("--engines"), default=None,
                   help="comma-separated (default: all)")
    _workers_arg(p)
    p.add_argument("--out", type=at.out_dir(), default="reports", help="report folder (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="recompute the pieces cached under OUT/compass/")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("stability", help="push recovery and basin-of-attraction slices per engine, "
                                         "scenario and contact mode")
    p.add_argument("--engines", type=at.engine_list("--engines"), default=None,
                   help="comma-separated (default: all available)")
    p.add_argument("--scenarios", type=at.name_list("--scenarios"), default="level,slope",
                   help="comma-separated built-in names or TOML paths (default: %(default)s)")
    _contacts_arg(p)
    p.add_argument("--out", type=at.out_dir(), default="reports", help="report folder (default: %(default)s)")
    p.add_argument("--grid", type=_positive_int("--grid"), default=21,
                   help="basin cells per axis (default: %(default)s)")
    p.add_argument("--steps", type=_positive_int("--steps"), default=10,
                   help="steps within which a perturbed walk must be back on its orbit "
                        "(default: %(default)s)")
    p.add_argument("--basin", action=argparse.BooleanOptionalAction, default=True,
                   help="run the basin slices (default: yes)")
    p.add_argument("--xd-range", type=_positive_float("--xd-range"), default=None,
                   help="m/s, half-width of the basin's hip-velocity axis (default: 0.02, where "
                        "a MuJoCo level walk still recovers)")
    p.add_argument("--phi1d-range", type=_positive_float("--phi1d-range"), default=None,
                   help="rad/s, half-width of the basin's swing-leg-rate axis (default: 0.01)")
    p.add_argument("--rtol", type=_positive_float("--rtol"), default=0.01,
                   help="relative width at which the push bisection stops (default: %(default)s)")
    _parallel_args(p)
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser("check-engine", help="run the conformance suite on one adapter")
    p.add_argument("engine", type=at.engine("engine"), help="registered name or package.module:Class")
    _contacts_arg(p)
    p.add_argument("--friction", choices=("explicit", "implicit"), default="explicit",
                   help="how a fixed-step engine applies the shared law's friction (default explicit)")
    p.add_argument("--law", choices=("kelvin-voigt", "hunt-crossley"), default="kelvin-voigt",
                   help="the shared law's normal force (default kelvin-voigt)")
    p.add_argument("--d", type=at.scenario_field("--d", "contact.d"), default=None, metavar="S/M",
                   help="--law hunt-crossley: its dissipation d (default the law's 100 s/m)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_check_engine)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except BipedbenchError as err:  # bad input (SpecError, UsageError, UnknownEngine, ...)
        print(f"bipedbench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bipedbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
