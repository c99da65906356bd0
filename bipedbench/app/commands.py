"""The ``bipedbench`` subcommands: each ``cmd_*`` runs one parsed command line and returns its
exit status (:mod:`bipedbench.app.cli` builds the parser).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bipedbench.core.errors import BipedbenchError, NoDesign, SpecError

if TYPE_CHECKING:
    from bipedbench.scenarios.scenario import Scenario


def cmd_engines(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import describe_all, entries

    infos = list(describe_all(entries()).values())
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
    from bipedbench.runner.parallel import run_isolated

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
    from bipedbench.runner.parallel import run_isolated
    from bipedbench.runner.trial import clear_trial_files, run_trial, save_trial
    from bipedbench.scenarios.gait_file import control_note
    from bipedbench.scenarios.scenario import resolve_scenario

    get_entry(args.engine)  # unknown engine -> error before anything runs
    scen = resolve_scenario(args.scenario, args.overrides, args.engine, args.contact, args.gait)
    _check_times(scen, args.duration, args.dt)
    status, value = run_isolated(run_trial, (args.engine, scen, args.contact, args.dt, args.duration),
                                 args.timeout)
    row, rec = value if status == "ok" else ({
        "engine": args.engine, "scenario": scen.name, "contact": args.contact, "status": status,
        "reason": value}, None)
    if rec is not None and scen.name == "compass-gait":
        from bipedbench.studies.validation.compass_run import run_fields

        row.update(run_fields(rec))
    note = control_note(row)  # why an open-loop combination has no feedback design
    if note:
        row["control_note"] = note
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
    from bipedbench.app.compare import compare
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
    from bipedbench.core.config import parse_override
    from bipedbench.core.errors import NO_VALUE, SpecError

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
    from bipedbench.core.errors import NO_VALUE, SpecError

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




def cmd_tune(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.scenarios.scenario import load_scenario
    from bipedbench.studies.tuning.tune import ORBIT_FREE, tune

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
    from bipedbench.core.errors import SpecError
    from bipedbench.scenarios.scenario import resolve_scenario
    from bipedbench.studies.tuning.stability import stability_search, write_stable_gait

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
    from bipedbench.studies.tuning.control import design_and_check

    get_entry(args.engine)
    try:
        _, walks = design_and_check(args.scenario, args.engine, args.contact, args.duration,
                                    args.push, args.write, args.input_scale, args.fd_scale,
                                    args.free_inputs)
    except NoDesign as err:
        print(f"bipedbench: control: no design for {args.scenario}, {args.engine}, "
              f"{args.contact} contact: {err}", file=sys.stderr)
        return 1
    return 0 if all(w[1] == "walking" and w[3] == w[2] for w in walks) else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from bipedbench.engines.registry import get_entry
    from bipedbench.studies.sweeps import run_sweep

    get_entry(args.engine)
    if args.gait is not None and args.name != "step-length":
        raise SpecError("--gait", args.gait, "applies to the step-length sweep only")
    result = run_sweep(args.name, args.engine, args.points, args.workers, Path(args.out),
                       gait=args.gait, batch=args.batch)
    for row in result["rows"]:
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in row.items()))
    print(f"wrote {Path(args.out) / 'sweeps' / (args.name + '.json')} "
          "(the next `bipedbench compare --out` on that folder plots it)")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from bipedbench.studies.validation.compass import default_engines, run_compass_validation
    from bipedbench.studies.validation.compass_report import compass_report_section

    if args.engines:
        engines = args.engines.split(",")
    else:
        engines, left_out = default_engines()
        for name, why in left_out.items():
            print(f"not in the default engine set: {name}: {why}")
    rows = run_compass_validation(engines, Path(args.out), workers=args.workers, force=args.force,
                                  doubling=args.doubling, native=args.native)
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
    from bipedbench.app.conformance import check_engine
    from bipedbench.engines.registry import get_engine

    get_engine(args.engine)  # unknown or unavailable -> error before anything runs
    return _isolated(f"check-engine {args.engine}", check_engine, name=args.engine,
                     contacts=args.contact, as_json=args.json, friction=args.friction,
                     law=args.law, d=args.d)


def cmd_bench(args: argparse.Namespace) -> int:
    from bipedbench.app.bench import run_bench

    return _isolated(
        f"bench (engines: {args.engines or 'all'})", run_bench,
        engines=args.engines, contacts=args.contact, steps=args.steps, reps=args.reps,
        as_json=args.json, rollout=args.rollout, sweep=args.sweep, sweep_trials=args.sweep_trials,
        sweep_engine=args.sweep_engine, sweep_duration=args.sweep_duration,
        workers=args.workers,
    )


def cmd_stability(args: argparse.Namespace) -> int:
    from bipedbench.studies import robustness

    robustness.stability(engines=args.engines, scenarios=args.scenarios, contacts=args.contact,
                         out=Path(args.out), workers=args.workers, timeout=args.timeout,
                         executor=args.executor, scheduler=args.scheduler, grid=args.grid,
                         steps=args.steps, basin=args.basin,
                         xd_range=args.xd_range or robustness.XD_RANGE,
                         phi1d_range=args.phi1d_range or robustness.PHI1D_RANGE,
                         rtol=args.rtol, force=args.force, batch=args.batch,
                         command="bipedbench " + " ".join(sys.argv[1:]))
    return 0
