"""The ``bipedbench`` command line.

Bad input exits with status 2 and one line on stderr naming the field and the rule.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bipedbench.errors import BipedbenchError, SpecError


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be a number") from None
        if not value > 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be a finite number > 0")
        return value
    return parse


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="level", help="built-in name (level, slope) or a TOML path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. gait.v0=0.6 (repeatable)")


def _gait_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gait", default="auto",
                   help="auto (the tuned gait stored for the engine), none (the scenario's own) "
                        "or a gait TOML from `bipedbench tune`")


def _parallel_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--executor", choices=("local", "dask"), default="local")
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
    for info in infos:
        state = info["version"] if info["available"] else f"unavailable ({info['reason']})"
        print(f"{info['name']:<10} {info['source']:<10} {state}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.scenarios.scenario import resolve_scenario
    from bipedbench.trial import run_trial, save_trial

    get_entry(args.engine)  # unknown engine -> error before anything runs
    scen = resolve_scenario(args.scenario, args.overrides, args.engine, args.contact, args.gait)
    row, rec = run_trial(args.engine, scen, args.contact, args.dt, args.duration)
    if args.out:
        save_trial(Path(args.out), row, rec)
    if args.json:
        print(json.dumps(row))
    else:
        for key, value in row.items():
            print(f"{key:>24}: {value}")
    return 0 if row["status"] not in ("failed", "unavailable", "unsupported") else 1


def cmd_export(args: argparse.Namespace) -> int:
    from bipedbench.scenarios.scenario import load_scenario

    scen = load_scenario(args.scenario, args.overrides)
    if args.format == "mjcf":
        from bipedbench.export.mjcf import to_mjcf

        text = to_mjcf(scen.body, scen.ground, "native", scen.dt, contact=scen.contact)
    else:
        from bipedbench.export.urdf import to_urdf

        text = to_urdf(scen.body)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {args.format} to {out}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from bipedbench.compare import compare

    return compare(
        engines=args.engines, scenarios=args.scenarios, contacts=args.contact,
        out=Path(args.out), duration=args.duration, overrides=args.overrides,
        workers=args.workers, csv=args.csv, force=args.force, timeout=args.timeout,
        executor=args.executor, scheduler=args.scheduler, gait=args.gait,
    )


def cmd_tune(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.scenarios.scenario import load_scenario
    from bipedbench.tuning.tune import tune

    get_entry(args.engine)
    scen = load_scenario(args.scenario, args.overrides)
    command = "bipedbench " + " ".join(sys.argv[1:]) if sys.argv[1:] else None
    free = tuple(f for f in (args.engine_free or "").split(",") if f)
    res = tune(args.engine, scen, args.contact, seed=args.seed, out=args.out or "default",
               n_candidates=args.candidates, rng_seed=args.rng_seed, command=command,
               engine_free=free)
    orbit = res.orbit
    print(f"wrote {res.path}: residual {orbit.residual:.2e}, largest |multiplier| "
          f"{max(abs(m) for m in orbit.multipliers):.3f}, steps before fall {res.steps_before_fall}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.sweeps import run_sweep

    get_entry(args.engine)
    result = run_sweep(args.name, args.engine, args.points, args.workers, Path(args.out))
    for row in result["rows"]:
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in row.items()))
    print(f"wrote {Path(args.out) / 'sweeps' / (args.name + '.json')} "
          "(the next `bipedbench compare --out` on that folder plots it)")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from bipedbench.validation.compass import ENGINES, compass_report_section, run_compass_validation

    engines = args.engines.split(",") if args.engines else ENGINES
    rows = run_compass_validation(engines, Path(args.out), workers=args.workers)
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


def cmd_check_engine(args: argparse.Namespace) -> int:
    from bipedbench.conformance import check_engine

    return check_engine(args.engine, contacts=args.contact, as_json=args.json)


def _positive_int(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be an integer") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be an integer >= 1")
        return value
    return parse


def cmd_bench(args: argparse.Namespace) -> int:
    from bipedbench.bench import run_bench

    return run_bench(
        engines=args.engines, contacts=args.contact, steps=args.steps, reps=args.reps,
        as_json=args.json, rollout=args.rollout, sweep=args.sweep, sweep_trials=args.sweep_trials,
        sweep_engine=args.sweep_engine, sweep_duration=args.sweep_duration,
        workers=args.workers,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bipedbench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("engines", help="list the registered engines and their availability")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_engines)

    p = sub.add_parser("run", help="run one scenario on one engine")
    p.add_argument("--engine", default="reference")
    _scenario_args(p)
    p.add_argument("--contact", choices=("shared", "native"), default="shared")
    p.add_argument("--dt", type=_positive_float("--dt"), default=None, help="s (scenario's if unset)")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None, help="s")
    p.add_argument("--out", default=None, help="folder for trajectory.parquet and result.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _gait_arg(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("tune", help="find a gait that walks and refine it to a periodic orbit")
    p.add_argument("--engine", default="reference")
    _scenario_args(p)
    p.add_argument("--contact", choices=("shared", "native"), default="shared")
    p.add_argument("--seed", default=None,
                   help="a gait TOML to start from (e.g. the reference's); default: a random search")
    p.add_argument("--candidates", type=int, default=2000, help="random starts of the search")
    p.add_argument("--rng-seed", type=int, default=0)
    p.add_argument("--engine-free", default=None, metavar="FIELDS",
                   help="gait fields left free in the engine's own solve, e.g. T_step (lets a "
                        "fixed-step engine's time grid slide past a touchdown)")
    p.add_argument("--out", default=None,
                   help="gait TOML to write (default: the package's data/gaits/ file)")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("export", help="write the biped as MJCF or URDF")
    p.add_argument("--format", choices=("mjcf", "urdf"), required=True)
    p.add_argument("--out", required=True)
    _scenario_args(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("compare", help="run every engine on the scenarios and tabulate")
    p.add_argument("--engines", default=None, help="comma-separated (default: all available)")
    p.add_argument("--scenarios", default="level,slope")
    p.add_argument("--contact", default="shared,native")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default="reports")
    p.add_argument("--csv", action="store_true", help="also write results.csv")
    _gait_arg(p)
    _parallel_args(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("bench", help="harness vs bare-engine steps/s per engine and contact mode")
    p.add_argument("--engines", default=None, help="comma-separated (default: all registered)")
    p.add_argument("--contact", default="shared,native")
    p.add_argument("--steps", type=_positive_int("--steps"), default=20_000,
                   help="engine steps per timed run (default 20000 = 2 s at dt 1e-4)")
    p.add_argument("--reps", type=_positive_int("--reps"), default=3,
                   help="interleaved repetitions, best kept (default 3)")
    p.add_argument("--rollout", action="store_true",
                   help="also time MuJoCo's batched mujoco.rollout (native contact)")
    p.add_argument("--sweep", action="store_true",
                   help="also time a sweep of short trials with 1 and --workers workers")
    p.add_argument("--sweep-trials", type=_positive_int("--sweep-trials"), default=16)
    p.add_argument("--sweep-engine", default="mujoco")
    p.add_argument("--sweep-duration", type=_positive_float("--sweep-duration"), default=3.0,
                   help="s of simulated time per sweep trial")
    p.add_argument("--workers", type=_positive_int("--workers"), default=2,
                   help="workers of the parallel sweep (compared with 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sweep", help="the paper's step-length (Fig. 4) or slope (Fig. 7) sweep")
    p.add_argument("name", choices=("step-length", "slope"))
    p.add_argument("--engine", default="reference")
    p.add_argument("--points", type=int, default=9)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default="reports")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("validate", help="reproduce a published result: the passive compass gait")
    p.add_argument("name", choices=("compass",))
    p.add_argument("--engines", default=None, help="comma-separated (default: all)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default="reports")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("check-engine", help="run the conformance suite on one adapter")
    p.add_argument("engine", help="registered name or package.module:Class")
    p.add_argument("--contact", default="shared,native")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_check_engine)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except SpecError as err:
        print(f"bipedbench: error: {err}", file=sys.stderr)
        return 2
    except BipedbenchError as err:
        print(f"bipedbench: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
