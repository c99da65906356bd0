"""The ``bipedbench`` command line.

Bad input exits with status 2 and one line on stderr naming the field and the rule.
"""

from __future__ import annotations

import argparse
import sys

from bipedbench.app import argtypes as at
from bipedbench.app.commands import (
    cmd_bench,
    cmd_check_engine,
    cmd_compare,
    cmd_control,
    cmd_engines,
    cmd_export,
    cmd_run,
    cmd_stability,
    cmd_sweep,
    cmd_tune,
    cmd_validate,
)
from bipedbench.core.errors import BipedbenchError
from bipedbench.engines.base import CONTACT_MODES
from bipedbench.scenarios import DEFAULT_SCENARIOS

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


def _builtin_scenarios() -> list[str]:
    from bipedbench.scenarios.scenario import builtin_names

    return builtin_names()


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
    p.add_argument("--impose", type=at.impose_item, action="append", default=[],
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
    p.add_argument("--fd-scale", type=_positive_float("--fd-scale"), default=1.0,
                   help="factor on the Jacobian's central-difference steps (default 1: 1e-4 "
                        "m or rad, 1e-3 m/s or rad/s, 2e-4 m on the inputs)")
    p.add_argument("--free-inputs", type=_positive_int("--free-inputs"), default=0, metavar="N",
                   help="first move the orbit start by N Newton steps with the ankle's A and psi "
                        "free (default 0)")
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
    p.add_argument("--batch", action="store_true",
                   help="run all points as one batched rollout in one worker, for an engine that "
                        "offers it (mjx); otherwise a note and one worker per point (the default)")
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
    p.add_argument("--doubling", action="store_true",
                   help="also continue every engine's cycle in slope to its period doubling "
                        "(~5 min more of CPU per engine; default: the cycles and the stiffness sweep)")
    p.add_argument("--native", action="store_true",
                   help="also find every engine's cycle on its own (native) contact, reported "
                        "beside the shared-law rows (~1 min more of CPU; default: off)")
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
    p.add_argument("--batch", action="store_true",
                   help="run each basin slice of an engine with a batched rollout (mjx) as one "
                        "batched rollout in one worker (default: one worker per run)")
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
