"""The tuner: search, then refine to a periodic orbit, then store the gait (TOML).

:func:`tune` is engine-agnostic. Without a seed it

1. draws candidate gaits in a box around the scenario's (Latin hypercube over the initial
   condition v0, v_sw, φ_sw, φ0 and those of T_step and A that are ``free``; the other fields
   as the scenario has them) and scores each by its one-step orbit residual |P(s) − s| (and
   the imposed conditions' errors) on the batch walker (a far better predictor of a nearby
   periodic orbit than steps walked: the orbits are unstable, so a random start walks 3–5
   steps whatever its distance to an orbit);
2. runs Levenberg–Marquardt shooting from the best seeds with ``free`` gait fields
   (default T_step and A) and the conditions ``impose`` puts on quantities of the step
   (:data:`~bipedbench.analysis.orbit.IMPOSABLE`, e.g. θ at touchdown) on the reference solver
   at rtol 1e-8 (smooth step map);
3. solves the square problem (gait fixed) in the target engine to ``tol`` — an unstable
   orbit needs its own engine's orbit to walk;
4. measures steps before fall from the orbit, and from the orbit pushed by 1e-9 … 1e-3 m/s
   (the relation of steps to start precision), and writes the gait file.

With ``seed`` (a stored gait file, or an :class:`~bipedbench.analysis.orbit.Orbit`) it starts
at step 3 from that orbit (how the engines are seeded from the reference), or at step 2 from
it when conditions are imposed (a new orbit near the seed's).

The gait file and its tables: :mod:`bipedbench.scenarios.gait_file`.
"""

from __future__ import annotations

import argparse
import math
import shlex
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bipedbench.analysis.orbit import Orbit, check_imposed, residual_batch, solve_orbit
from bipedbench.analysis.stepmap import StepMap, mid_stance_section
from bipedbench.core.state import PHI1
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import has_capability
from bipedbench.scenarios.control import Control
from bipedbench.scenarios.gait import Gait
from bipedbench.scenarios.gait_file import gait_path, load_gait
from bipedbench.scenarios.scenario import Scenario
from bipedbench.studies.tuning.tuned_gait import TuneResult, stored_orbit, write_gait

#: default contact damping of the tuned gaits: restitution 0 (the paper's Table 1)
RESTITUTION_ZERO_C = 1.0e4
SEED_BOX: dict[str, tuple[float, float]] = {
    "v0": (0.1, 0.9), "v_sw": (0.8, 3.5), "phi_sw": (-0.3, 0.3), "phi0": (-0.2, 0.2),
    "T_step": (0.6, 1.6), "A": (0.01, 0.06),
}
PUSHES = (1e-9, 1e-6, 1e-3)
#: the gait fields an orbit solve may free (the rest of the program; the initial condition
#: v0, v_sw, φ_sw, φ0 is the section state, solved with every orbit)
ORBIT_FREE = ("A", "T_step", "psi", "theta", "psi_knee")
INITIAL_FIELDS = ("v0", "v_sw", "phi_sw", "phi0")


def step_map_resolution(engine: str) -> float:
    """The smallest change of the section state ``engine``'s step map resolves (its adapter's
    optional ``step_map_resolution``, e.g. float32 rounding noise; 0: smooth to float64)."""
    from bipedbench.engines.registry import get_engine

    return float(getattr(get_engine(engine), "step_map_resolution", 0.0))


# --- seeding ---------------------------------------------------------------------------------
def seed_search(scenario: Scenario, n: int = 2000, box: dict | None = None, seed: int = 0,
                free: tuple[str, ...] = ("T_step", "A"), keep: int = 8,
                n_per_step: int = 2000, impose: dict[str, float] | None = None
                ) -> list[tuple[float, np.ndarray, Gait]]:
    """Candidates scored by their one-step residual (the imposed conditions' errors included)
    on the batch walker, best first. Only the initial condition and the ``free`` fields of
    the box are drawn; the others keep the scenario's values."""
    box = {k: v for k, v in (box or SEED_BOX).items() if k in INITIAL_FIELDS or k in free}
    rng = np.random.default_rng(seed)
    keys = list(box)
    u = (np.argsort(rng.random((len(keys), n)), axis=1).T + rng.random((n, len(keys)))) / n
    rows = [{k: float(box[k][0] + u[i, j] * (box[k][1] - box[k][0])) for j, k in enumerate(keys)}
            for i in range(n)]
    gaits = [replace(scenario.gait, **r) for r in rows]
    S = np.array([mid_stance_section(scenario, g) for g in gaits])
    mp = StepMap("batch", scenario, n_per_step=n_per_step,
                 touchdown="theta_td" in (impose or {}))
    Z = np.hstack([S, [[getattr(g, k) for k in free] for g in gaits]])
    errs = np.full(n, np.inf)
    for i in range(0, n, 250):
        F, qty, ok = residual_batch(mp, Z[i:i + 250], free, impose=impose)
        e = np.linalg.norm(F, axis=1)
        errs[i:i + 250] = np.where(ok & (qty["advance"] > 0.1), e, np.inf)
    order = np.argsort(errs)[:keep]
    return [(float(errs[i]), S[i], gaits[i]) for i in order if math.isfinite(errs[i])]


# --- measuring -------------------------------------------------------------------------------
def walk_from(engine: str, scenario: Scenario, q0, qd0, contact: str = "shared",
              max_steps: int = 30, dt: float | None = None) -> tuple[int, bool, Any]:
    """Steps walked from (q0, qd0) at clock 0 within max_steps + 2 periods; (steps, fell, rec)."""
    from bipedbench.reports.metrics import compute_metrics
    from bipedbench.scenarios.driver import run

    dur = (max_steps + 2) * scenario.gait.T_step
    rec = run(engine, scenario, contact, dt=dt, duration=dur, initial=(q0, qd0))
    m = compute_metrics(rec)
    return int(m["steps_total"]), m["status"] in ("fell", "diverged"), rec


def gait_from_section(mp: StepMap, s: np.ndarray, gait: Gait) -> Gait:
    """The orbit's section state written as the gait law's mid-stance initial condition."""
    q, qd = mp.state(s)
    jp, jv, _ = mp.program(0.0)
    s1 = mp.scenario.body.foot_offset + jp[1] + jp[3]
    sd1 = jv[1] + jv[3]
    v_sw = qd[0] + sd1 * math.sin(q[PHI1]) + s1 * math.cos(q[PHI1]) * qd[PHI1]
    return replace(gait, v0=float(qd[0]), v_sw=float(v_sw), phi_sw=float(q[PHI1]),
                   phi0=float(q[2]))


# --- the tuner -------------------------------------------------------------------------------
def tune(engine: str, scenario: Scenario, contact: str = "shared",
         seed_gait: Gait | None = None, seed: str | Path | Orbit | None = None,
         free: tuple[str, ...] = ("T_step", "A"), n_candidates: int = 2000, n_seeds: int = 4,
         tol: float = 1e-10, max_steps: int = 30, out: str | Path | None = None,
         restitution_zero: bool = True, rng_seed: int = 0, verbose: bool = True,
         command: str | None = None, max_iter: int = 20,
         contact_overrides: dict[str, Any] | None = None,
         engine_free: tuple[str, ...] = (), impose: dict[str, float] | None = None,
         gait_overrides: dict[str, Any] | None = None,
         workers: int | None = None) -> TuneResult:
    """Search, then refine to a periodic orbit in ``engine``, then write the gait file.

    ``scenario``: a Scenario (its ground, knee program, ψ and r are kept). ``seed_gait``
    centres the seed search on that gait; ``seed`` (a gait file or an Orbit) skips the
    search and starts shooting from that orbit. ``free``: gait fields solved for with the
    orbit in the reference (step 2), fixed afterwards. ``restitution_zero`` sets the shared
    law's damping to 1e4 N s/m (see the module notes). ``out``: the file to write (default:
    none; pass ``"default"`` for ``<scenario>-<engine>-<contact>.toml`` in the engine's own
    gait folder, :func:`~bipedbench.scenarios.gait_file.engine_gaits_dir`).
    ``contact_overrides`` (e.g. ``{"v_eps": 0.05}``) changes the shared law's parameters
    after the seed file's ``[contact]`` is applied (to re-solve an orbit for a new law).
    ``engine_free`` (e.g. ``("T_step",)``): gait fields left free in step 3 too, at the
    scenario's number of steps per period (dt = T_step / N follows T_step, so the time grid
    slides continuously past the touchdown) instead of trying several N with the gait fixed.
    ``impose`` (e.g. ``{"theta_td": 0.32}``): conditions on quantities of one step
    (:data:`~bipedbench.analysis.orbit.IMPOSABLE`) solved for in step 2 (with a ``seed`` too),
    one free field each; a field held at a value is a field not in ``free``. The gait is fixed
    in step 3, so there they hold to the difference between the maps; the file records the
    targets and the values achieved on the final orbit. ``gait_overrides``: gait fields set on
    the seed's gait before step 2 (with ``impose`` and a ``seed`` only). ``workers``: processes
    of the Jacobians (default: all cores).
    """
    impose = dict(impose or {})
    check_imposed(impose, free)
    log: list[str] = []

    def say(msg: str) -> None:
        log.append(msg)
        if verbose:
            print(msg, flush=True)

    def shoot(mp: StepMap, s: np.ndarray, desc: str, **kw: Any) -> Orbit:
        """:func:`solve_orbit` with a progress bar of its iterations (and the residual)."""
        with tqdm(total=kw.get("max_iter", 40), desc=desc, unit="it", leave=False,
                  disable=not verbose) as bar:
            def tick(it: int, z: np.ndarray, err: float) -> None:
                bar.update(1)
                bar.set_postfix_str(f"residual {err:.1e}")
            return solve_orbit(mp, s, callback=tick, workers=workers, **kw)

    t0 = time.time()
    if restitution_zero and scenario.contact.c < RESTITUTION_ZERO_C:
        scenario = replace(scenario, contact=replace(scenario.contact, c=RESTITUTION_ZERO_C))
    orbit: Orbit | None = None
    if seed is not None:
        if isinstance(seed, Orbit):
            orbit = seed
        else:
            scen_s, info = load_gait(seed, scenario)
            scenario = scen_s
            orbit = stored_orbit(scen_s, info)
        scenario = replace(scenario, gait=orbit.gait)
        say(f"seeded from {orbit.engine} orbit (residual {orbit.residual:.1e})")
        if contact_overrides:
            scenario = replace(scenario, contact=replace(scenario.contact, **contact_overrides))
            say(f"contact overrides {contact_overrides}")
        if gait_overrides:
            if not impose:
                raise ValueError("gait_overrides need imposed conditions (a seed is an orbit)")
            scenario = replace(scenario, gait=replace(scenario.gait, **gait_overrides))
            say(f"gait overrides {gait_overrides}")
        if impose:
            mp = StepMap("reference", scenario, contact, rtol=1e-8)
            orbit = shoot(mp, orbit.s, "reference, from the seed", free=free, tol=1e-9,
                          max_iter=30, impose=impose)
            say(f"  LM from the seed, free {free}, imposed {impose}: residual "
                f"{orbit.residual:.2e}, achieved {orbit.achieved()}")
            scenario = replace(scenario, gait=orbit.gait)
    else:
        if contact_overrides:
            scenario = replace(scenario, contact=replace(scenario.contact, **contact_overrides))
        base = scenario if seed_gait is None else replace(scenario, gait=seed_gait)
        cands = seed_search(base, n_candidates, seed=rng_seed, free=free, keep=n_seeds,
                            impose=impose)
        say(f"seed search: {n_candidates} candidates, best one-step residuals "
            f"{[round(c[0], 3) for c in cands]}")
        best: Orbit | None = None
        for err, s0, g in cands:
            mp = StepMap("reference", replace(base, gait=g), contact, rtol=1e-8)
            o = shoot(mp, s0, f"reference, from seed {err:.3f}", free=free, tol=1e-9,
                      max_iter=30, impose=impose)
            say(f"  LM from seed {err:.3f}: residual {o.residual:.2e}, step {o.advance:.3f} m, "
                f"θ_td {o.theta_td:.4f} rad, max|mult| {o.max_multiplier:.3f}")
            if best is None or o.residual < best.residual:
                best = o
            if o.converged:
                break
        assert best is not None
        orbit = best
        scenario = replace(base, gait=orbit.gait)
    # step 3: the square problem in the target engine
    mp = StepMap(engine, scenario, contact)
    # fixed-step engines apply the contact force from the step's start state, so their
    # step map jumps (by ~1e-4) where a touchdown or lift-off moves across one time step:
    # when the smooth piece's fixed point lies across such a jump, move the time grid
    # (dt = T_step / N for another N, shifting the grid's phase at touchdown) and retry.
    # an engine whose step map is noisy below some level (float32) gets differences and a
    # tolerance above it
    resolution = step_map_resolution(engine)
    stepped = not has_capability(engine, Capability.CONTINUOUS)  #: on a time grid, slides lag
    h = max(1e-8, 100.0 * resolution) if stepped else 1e-6
    tol = max(tol, 10.0 * resolution)
    final = None
    n0 = max(1, round(scenario.gait.T_step / scenario.dt))
    if engine_free:
        # slides started where the engine has them in a continuous walk (StepMap notes)
        mp0 = StepMap(engine, scenario, contact).calibrate_slides(orbit.s)
        o = shoot(mp0, orbit.s, f"{engine}, {'+'.join(engine_free)} free", free=tuple(engine_free),
                  tol=tol, max_iter=max_iter, h=h)
        scenario = replace(scenario, gait=o.gait)
        mp = mp0.with_gait_obj(o.gait)  # dt = T_step / round(T_step / scenario.dt)
        say(f"{engine}: free {tuple(engine_free)}, dt = T_step/{round(mp.T / mp.dt)}: residual "
            f"{o.residual:.1e}, " + ", ".join(f"{k} {getattr(o.gait, k) - getattr(orbit.gait, k):+.3e}"
                                              for k in engine_free))
        final = o
    for k in ((0, 1, 2, -1, 3, -2, 5, 7) if stepped else (0,)) if final is None else ():
        dt_k = scenario.gait.T_step / (n0 + k) if stepped else None
        mp_k = StepMap(engine, scenario, contact, dt=dt_k)
        s_start = orbit.s if final is None else final.s
        if stepped:  # slides started where the walk has them (StepMap notes)
            mp_k.calibrate_slides(s_start)
        desc = f"{engine}, dt = T_step/{n0 + k}" if dt_k else engine
        o = shoot(mp_k, s_start, desc, free=(), tol=tol,
                  max_iter=max_iter, h=h)
        if stepped:
            say(f"{engine}: dt = T_step/{n0 + k}: residual {o.residual:.1e}")
        if final is None or o.residual < final.residual:
            final, mp = o, mp_k
        if o.converged:
            break
    assert final is not None
    # the step's quantities on the final orbit (θ at touchdown measured once)
    at = mp.with_touchdown().step(final.s)
    final = replace(final, advance=at.advance, theta_td=at.theta_td, imposed=impose,
                    free=tuple(free) if impose else final.free)
    say(f"{engine}: orbit residual {final.residual:.2e} in {final.iterations} iterations, "
        f"multipliers |.| {np.round(np.abs(final.multipliers[:3]), 4)}, step "
        f"{final.advance:.4f} m, θ_td {final.theta_td:.4f} rad"
        + (f", imposed {impose} achieved {final.achieved()}" if impose else ""))
    # open loop: a seed file's [control] was designed on the seed engine's orbit
    scen_final = replace(scenario, gait=gait_from_section(mp, final.s, final.gait), control=Control())
    q0, qd0 = mp.state(final.s)
    steps, fell, _ = walk_from(engine, scen_final, q0, qd0, contact, max_steps, mp.dt)
    say(f"{engine}: walks {steps} steps from the orbit ({'fell' if fell else 'still walking'})")
    pushes = {}
    for dv in PUSHES:
        qdp = qd0.copy()
        qdp[0] += dv
        pushes[dv] = walk_from(engine, scen_final, q0, qdp, contact, max_steps, mp.dt)[0]
    say(f"{engine}: steps after a push of ẋ by {pushes}")
    cmd = command or (f"bipedbench tune --engine {shlex.quote(engine)} --scenario "
                      f"{shlex.quote(scenario.name)} --contact {contact}")
    res = TuneResult(scen_final, final, engine, contact, mp.dt, steps if fell else None, steps,
                     pushes, None, cmd, log, initial=(q0, qd0))
    if out is not None:
        path = gait_path(scenario.name, engine, contact) if str(out) == "default" else Path(out)
        write_gait(res, path)
        res.path = path
        say(f"wrote {path} ({time.time() - t0:.0f} s)")
    return res


__all__ = ["INITIAL_FIELDS", "ORBIT_FREE", "RESTITUTION_ZERO_C", "seed_search",
           "step_map_resolution", "tune", "walk_from"]


def _main_args(args: list[str]) -> dict[str, Any]:
    """:func:`main`'s arguments checked: the scenario, the engine, the seed file, the
    shared-law overrides (numbers) and ``engine_free`` (gait numbers); else a SpecError."""
    from dataclasses import fields

    from bipedbench.app.argtypes import UsageError, gait_fields, gait_file
    from bipedbench.core.errors import SpecError
    from bipedbench.core.spec import ContactParams
    from bipedbench.engines.registry import get_entry
    from bipedbench.scenarios.scenario import load_scenario

    if len(args) < 2:
        raise SpecError("arguments", " ".join(args),
                        "must be SCENARIO ENGINE [SEED_GAIT_TOML] [FIELD=VALUE ...]")
    get_entry(args[1])
    rest = [a for a in args[2:] if "=" not in a]
    over = dict(a.split("=", 1) for a in args[2:] if "=" in a)
    if len(rest) > 1:
        raise SpecError("SEED_GAIT_TOML", " ".join(rest), "must be one file")
    engine_free = over.pop("engine_free", "")
    known = [f.name for f in fields(ContactParams) if f.type in (float, "float")]
    contact: dict[str, float] = {}
    for key, text in over.items():
        if key not in known:
            raise SpecError(key, text, f"must be engine_free or a shared-law field ({', '.join(known)})")
        try:
            contact[key] = float(text)
        except ValueError:
            raise SpecError(key, text, "must be a number") from None
    try:
        seed = gait_file("SEED_GAIT_TOML", seed=True)(rest[0]) if rest else None
        free = gait_fields("engine_free")(engine_free).split(",") if engine_free else []
    except argparse.ArgumentTypeError as err:
        raise UsageError(str(err)) from None
    return {"scenario": load_scenario(args[0]), "engine": args[1], "seed": seed,
            "contact_overrides": contact or None, "engine_free": tuple(free)}


def main(argv: list[str] | None = None) -> int:
    """``python -m bipedbench.studies.tuning.tune SCENARIO ENGINE [SEED_GAIT_TOML] [FIELD=VALUE ...]``
    (the recorded regeneration command until the CLI's ``bipedbench tune`` wraps :func:`tune`).
    ``FIELD=VALUE`` overrides a shared-law parameter (e.g. ``v_eps=0.05``) after the seed;
    ``engine_free=T_step`` sets :func:`tune`'s ``engine_free``. Bad arguments: one line, status 2."""
    import sys

    from bipedbench.core.errors import BipedbenchError

    args = sys.argv[1:] if argv is None else argv
    try:
        kw = _main_args(args)
    except BipedbenchError as err:
        print(f"bipedbench.studies.tuning.tune: error: {err}", file=sys.stderr)
        return 2
    tune(kw.pop("engine"), kw.pop("scenario"), out="default",
         command=f"python -m bipedbench.studies.tuning.tune {' '.join(args)}", **kw)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
