"""Batched rollouts: many starts of one scenario on one MJX model as one ``jax.vmap``-ed scan.

:func:`run_batch` does for N starts what N calls of :func:`bipedbench.scenarios.driver.run`
do, and returns N :class:`~bipedbench.scenarios.driver.Recording` of the same form (samples,
GRF, slide forces, per-window force extremes, located contact events, status and reason,
feedback log), so :func:`bipedbench.robustness.classify` and every report read them unchanged.

How it differs from the per-run driver:

* the shared law is evaluated in JAX (:mod:`bipedbench_mjx.law`) inside the scan, in float64
  (the driver evaluates :class:`bipedbench.contact.ContactLaw` in Python: the same equations,
  rounding may differ in the last bits);
* the engine steps run in chunks of at most :data:`CHUNK` steps, each one jitted call: a
  ``vmap`` over the runs of a ``lax.scan`` over the sample windows of a ``lax.scan`` over the
  engine steps; a chunk ends at each section (T_step), where the host calls each run's
  step-to-step feedback (``at_section``) and evaluates its joint program;
* the fall test runs on the host on each chunk's samples; a run that fell is still stepped
  (its results are cut at the fallen sample, as the driver's are) until every run has ended;
* ``wall_s`` of each recording is the batch's wall time divided by N.

Everything runs on JAX's default device: a GPU when JAX finds one (a CUDA build of jaxlib),
else the CPU.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from bipedbench.engines.base import SimSetup
from bipedbench.errors import Unsupported
from bipedbench.scenarios.control import SteppedProgram, StepToStep, section_dt
from bipedbench.scenarios.driver import (
    CONTACT_THRESHOLD_BW,
    FALL_HIP_HEIGHT,
    FALL_LEG_ANGLE,
    RECORD_DT,
    GrfDetail,
    Recording,
    fall_reason,
)
from bipedbench.scenarios.gait import JointProgram
from bipedbench.scenarios.scenario import Scenario
from bipedbench.state import NQ, PHI0, PHI1, X, Z

from bipedbench_mjx.adapter import MjxEngine, compiled, model_key
from bipedbench_mjx.jaxsetup import jax
from bipedbench_mjx.law import check_supported, feet, make_law
from bipedbench_mjx.step import make_step

CHUNK = 2000  #: engine steps per jitted call at most


@dataclass(frozen=True)
class ChunkKey:
    """What a compiled chunk function depends on."""

    setup: SimSetup
    every: int  #: engine steps per recorded sample


def _carry0(y0: np.ndarray) -> dict[str, jax.Array]:
    """The per-run state carried between chunks: engine state, each foot's previous normal force
    (N) and penetration (m), contact flag (−1 before the first step)."""
    n = len(y0)
    return {"y": jnp.asarray(y0), "pf": jnp.zeros((n, 2)), "pd": jnp.zeros((n, 2)),
            "on": jnp.full((n, 2), -1, jnp.int32)}


@functools.lru_cache(maxsize=8)
def chunk_fn(key: ChunkKey):
    """The jitted ``chunk(carry, n0, m, targets) -> (carry, out)`` of ``key``: steps n0 … n0+m−1
    (m ≤ CHUNK) of every run, ``targets`` (N, CHUNK, 4) the slide positions at the end of each
    step. A scan over the sample windows the chunk may touch (window w holds
    steps (n0 // every + w)·every …, those outside the chunk masked), each a scan over its
    ``every`` steps. ``out`` per run and window: the sample (its first step's state and force,
    when that step is in the chunk), the force extremes over its steps in the chunk, and per
    step and foot a contact-event candidate (time s, +1/−1, whether the force crossed)."""
    setup, every = key.setup, key.every
    model, _ = compiled(model_key(setup))
    step = make_step(model, setup.mode == "native", False)
    shared = setup.mode == "shared"
    law = make_law(setup.contact, setup.ground) if shared else None
    nq, adr = model.mj.nq, jnp.asarray(model.qadr)
    nx, nz = setup.ground.normal
    dt, s0 = setup.dt, setup.spec.foot_offset
    thr = CONTACT_THRESHOLD_BW * setup.spec.body_weight
    t_off = 0.0 if shared else 0.5 * dt

    def one_run(c, n0, m, targets):
        def engine_step(c, n):
            active = (n >= n0) & (n < n0 + m)
            y = c["y"]
            q, qd = y[adr], y[nq + adr]
            target = targets[jnp.clip(n - n0, 0, CHUNK - 1)]
            u = jnp.zeros(10).at[:4].set(target)
            if shared:
                pos, vel = feet(q, qd, s0)
                f, fn, pen = law(pos, vel)
                u = u.at[4:8].set(f.reshape(4))
            y1, out = step(y, u)
            if not shared:
                f = out[4:8].reshape(2, 2)
                fn = f[:, 0] * nx + f[:, 1] * nz
                pen = jnp.zeros(2)
            # contact events: the normal force crossing thr (the driver's _crossing)
            on, pf, pd = c["on"], c["pf"], c["pd"]
            now = fn > thr
            cross = active & (on >= 0) & (now != (on == 1))
            t_prev = (n - 1) * dt + t_off
            tc = t_prev + dt * (thr - pf) / jnp.where(fn != pf, fn - pf, 1.0)
            if shared:
                late = (fn > pf) & (pd <= 0.0) & (pen > 0.0)
                t0 = t_prev - dt * pd / jnp.where(pen != pd, pen - pd, 1.0)
                tc = jnp.where(late, jnp.maximum(tc, t0), tc)
            event = jnp.stack([tc, jnp.where(on == 1, -1.0, 1.0), cross.astype(float)], axis=1)
            c1 = {"y": jnp.where(active, y1, y), "on": jnp.where(active, now.astype(jnp.int32), on),
                  "pf": jnp.where(active, fn, pf), "pd": jnp.where(active, pen, pd)}
            inf = jnp.where(active, 0.0, jnp.inf)  # masks the extremes of inactive steps
            per_step = {"q": q, "qd": qd, "f": f.reshape(4), "jf": out[:4], "event": event,
                        "n_max": fn - inf, "n_min": fn + inf, "z_max": f[:, 1] - inf,
                        "z_min": f[:, 1] + inf, "active": active}
            return c1, per_step

        def window(c, first):
            c, s = jax.lax.scan(engine_step, c, first + jnp.arange(every))
            f = s["f"]
            grf = f[0] if shared else jnp.sum(jnp.where(s["active"][:, None], f, 0.0), 0) / every
            out = {"q": s["q"][0], "qd": s["qd"][0], "grf": grf, "jf": s["jf"][0],
                   "n_max": s["n_max"].max(0), "n_min": s["n_min"].min(0),
                   "z_max": s["z_max"].max(0), "z_min": s["z_min"].min(0), "event": s["event"]}
            return c, out

        def skip(c, first):  # a window wholly outside the chunk: no engine step
            nan, inf = jnp.full(NQ, jnp.nan), jnp.full(2, jnp.inf)
            return c, {"q": nan, "qd": nan, "grf": jnp.zeros(4), "jf": nan[:4], "n_max": -inf,
                       "n_min": inf, "z_max": -inf, "z_min": inf,
                       "event": jnp.zeros((every, 2, 3))}

        def maybe(c, w):
            first = (n0 // every + w) * every
            inside = (first + every > n0) & (first < n0 + m)  # not batched: a real branch
            return jax.lax.cond(inside, window, skip, c, first)

        return jax.lax.scan(maybe, c, jnp.arange(_windows(every)))

    return jax.jit(jax.vmap(one_run, in_axes=(0, None, None, 0)))


def _windows(every: int) -> int:
    """Sample windows a chunk of at most CHUNK steps can touch."""
    return CHUNK // every + 2


def _programs(scen: Scenario, n: int) -> tuple[list[JointProgram], list[dict]]:
    """Each run's joint program and ``Recording.settings`` (as :func:`driver.run` makes them)."""
    if scen.control.closed_loop:
        progs = [StepToStep(scen.gait, scen.body, scen.ground, scen.control) for _ in range(n)]
        return progs, [{"control": {"kind": scen.control.kind, "inputs": p.log}} for p in progs]
    prog = JointProgram(scen.gait, scen.body, scen.ground)
    return [prog] * n, [{} for _ in range(n)]


def _fallen(q: np.ndarray, ground) -> np.ndarray:
    """(k,) whether each sample's state counts as fallen or diverged (the driver's float test)."""
    nx, nz = ground.normal
    bad = ~np.all(np.isfinite(q), axis=1)
    with np.errstate(invalid="ignore"):
        bad |= q[:, X] * nx + q[:, Z] * nz < FALL_HIP_HEIGHT
        bad |= np.abs(q[:, PHI0]) > FALL_LEG_ANGLE
        bad |= np.abs(q[:, PHI1]) > FALL_LEG_ANGLE
    return bad


def run_batch(
    scenario: Scenario, contact: str, duration: float,
    initials: list[tuple[np.ndarray, np.ndarray]], record_dt: float = RECORD_DT,
) -> list[Recording]:
    """``[run("mjx", scenario, contact, duration=duration, initial=i) for i in initials]`` as
    one batched rollout (see the module docstring); falls stop a run as in the driver."""
    if contact == "shared":
        check_supported(scenario.contact)
    elif contact != "native":
        raise Unsupported(f"mjx batch: contact {contact!r} (shared or native)")
    wall0 = time.perf_counter()
    spec, ground = scenario.body, scenario.ground
    n_runs = len(initials)
    progs, settings = _programs(scenario, n_runs)
    every = max(1, int(round(record_dt / scenario.dt)))
    dt = scenario.dt
    stepped = isinstance(progs[0], SteppedProgram)
    if stepped:
        dt = section_dt(progs[0].period, dt, every, False)
    setup = SimSetup(spec, ground, scenario.contact, contact, dt)  # type: ignore[arg-type]
    model, _ = compiled(model_key(setup))
    nq, adr = model.mj.nq, model.qadr
    n_steps = int(round(duration / dt))
    n_rec = -(-n_steps // every)
    per = int(round(progs[0].period / dt)) if stepped else n_steps
    y0 = np.zeros((n_runs, 3 * nq))
    for i, (q0, qd0) in enumerate(initials):
        qd0 = np.array(qd0, float)
        qd0[X] += scenario.push
        y0[i, adr], y0[i, nq + adr] = q0, qd0
    out = {k: np.full((n_runs, n_rec) + s, np.nan) for k, s in
           (("q", (NQ,)), ("qd", (NQ,)), ("jf", (4,)), ("n_max", (2,)), ("n_min", (2,)),
            ("z_max", (2,)), ("z_min", (2,)))}
    out["grf"] = np.zeros((n_runs, n_rec, 4))
    events: list[list[tuple[float, int, float, int]]] = [[] for _ in range(n_runs)]
    end = np.full(n_runs, n_rec)  # samples kept per run (the driver's n_done)
    why: list[str | None] = [None] * n_runs
    fn = chunk_fn(ChunkKey(setup, every))
    carry = _carry0(y0)
    n0 = 0
    while n0 < n_steps and (end == n_rec).any():
        if stepped and n0 % per == 0:
            y = np.asarray(carry["y"])
            for i in np.flatnonzero(end == n_rec):
                progs[i].at_section(n0 // per, y[i, adr], y[i, nq + adr])
        n1 = min(n0 + CHUNK, n_steps, (n0 // per + 1) * per)
        t = (np.arange(n0, n0 + CHUNK) + 1) * dt
        if stepped:
            targets = np.stack([p.arrays(t)[0] for p in progs])
        else:
            targets = np.broadcast_to(progs[0].arrays(t)[0], (n_runs, CHUNK, 4))
        carry, b = fn(carry, n0, n1 - n0, jnp.asarray(targets))
        b = jax.tree_util.tree_map(np.asarray, b)
        w0, w1 = n0 // every, (n1 - 1) // every + 1
        span, k = slice(w0, w1), w1 - w0
        first_new = w0 if n0 % every == 0 else w0 + 1  # a window begun in the last chunk
        new = slice(first_new - w0, k)
        for name in ("q", "qd", "jf"):
            out[name][:, first_new:w1] = b[name][:, new]
        if contact == "shared":
            out["grf"][:, first_new:w1] = b["grf"][:, new]
        else:
            out["grf"][:, span] += b["grf"][:, :k]
        for name, op in (("n_max", np.fmax), ("n_min", np.fmin), ("z_max", np.fmax),
                         ("z_min", np.fmin)):
            out[name][:, span] = op(out[name][:, span], b[name][:, :k])
        for i, w, j, foot in zip(*np.nonzero(b["event"][..., 2]), strict=True):
            tc, sign, _ = b["event"][i, w, j, foot]
            events[i].append((tc, foot, sign, (w0 + w) * every + j))
        for i in np.flatnonzero(end == n_rec):
            bad = np.flatnonzero(_fallen(out["q"][i, first_new:w1], ground))
            for r in first_new + bad:
                reason = fall_reason(out["q"][i, r], ground)
                if reason is not None:
                    end[i], why[i] = r + 1, reason
                    break
        n0 = n1
    wall = (time.perf_counter() - wall0) / max(1, n_runs)
    return [_recording(scenario, contact, setup, every, n_steps, out, events[i], i, int(end[i]),
                       why[i], wall, settings[i]) for i in range(n_runs)]


def _recording(scen: Scenario, contact: str, setup: SimSetup, every: int, n_steps: int,
               out: dict[str, np.ndarray], events: list[tuple], i: int, n_done: int,
               reason: str | None, wall: float, settings: dict) -> Recording:
    """Run i of a batch as the driver records it, cut at its fallen sample ``n_done − 1``."""
    dt = setup.dt
    grf = out["grf"][i, :n_done].copy()
    jf = out["jf"][i, :n_done].copy()
    ext = {k: out[k][i, :n_done].copy() for k in ("n_max", "n_min", "z_max", "z_min")}
    last_step = n_steps
    if reason is not None:  # the driver stops before the fallen sample's steps
        last_step = (n_done - 1) * every
        grf[-1], jf[-1] = 0.0, np.nan
        for v in ext.values():
            v[-1] = np.nan
    elif contact == "native" and n_steps % every:
        grf[-1] *= every / (n_steps % every)  # the last interval was shorter
    ev = np.array(events, float).reshape(-1, 4)  # (t s, foot, ±1, engine step)
    t_end = float((n_done - 1) * every * dt + dt * every) if n_done else 0.0
    ev = ev[(ev[:, 3] < last_step) & (ev[:, 0] < t_end)]
    detail = GrfDetail(ext["n_max"], ext["n_min"], ext["z_max"], ext["z_min"],
                       np.array(sorted(map(tuple, ev[:, :3])), float).reshape(-1, 3),
                       CONTACT_THRESHOLD_BW * setup.spec.body_weight)
    return Recording(
        engine=MjxEngine.name, engine_version=MjxEngine.engine_version(), scenario=scen,
        contact=contact, dt=dt * every, engine_dt=dt, t=np.arange(n_done) * (dt * every),
        q=out["q"][i, :n_done].copy(), qd=out["qd"][i, :n_done].copy(),
        grf=grf.reshape(-1, 2, 2), joint_force=jf,
        status="walking" if reason is None else reason.partition(":")[0], reason=reason,
        wall_s=wall, settings=settings, detail=detail,
    )


__all__ = ["CHUNK", "run_batch"]
