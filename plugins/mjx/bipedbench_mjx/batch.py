"""Batched rollouts: many runs on one MJX model structure as one ``jax.vmap``-ed scan.

:func:`run_batch` does for N starts of one scenario what N calls of
:func:`bipedbench.scenarios.driver.run` do, and :func:`run_batch_scenarios` the same for N
scenarios (members differing in gait, control, duration, start, slope, contact parameters:
:mod:`bipedbench_mjx.members`). Both return N :class:`~bipedbench.scenarios.driver.Recording`
of the driver's form (samples, GRF, slide forces, per-window force extremes, located contact
events, status and reason, feedback log), so :func:`bipedbench.studies.robustness.classify` and every
report read them unchanged.

How it differs from the per-run driver:

* the shared law is evaluated in JAX (:mod:`bipedbench_mjx.law`) inside the scan, in float64
  (the driver evaluates :class:`bipedbench.core.contact.ContactLaw` in Python: the same equations,
  rounding may differ in the last bits);
* the engine steps run in chunks of at most :data:`CHUNK` steps, each one jitted call: a
  ``vmap`` over the runs of a ``lax.scan`` over the sample windows of a ``lax.scan`` over the
  engine steps; a chunk ends at each member's section (T_step) and end, where the host calls
  the run's step-to-step feedback (``at_section``) and evaluates the joint programs; the model
  numbers, law terms and engine step that differ between members are vmapped over;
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
from bipedbench.core.spec import Ground
from bipedbench.core.state import NQ, PHI0, PHI1, X, Z
from bipedbench.engines.base import SimSetup
from bipedbench.scenarios.driver import (
    CONTACT_THRESHOLD_BW,
    FALL_HIP_HEIGHT,
    FALL_LEG_ANGLE,
    RECORD_DT,
    GrfDetail,
    Recording,
    fall_reason,
)
from bipedbench.scenarios.scenario import Scenario

from bipedbench_mjx.adapter import MjxEngine, compiled, model_key
from bipedbench_mjx.jaxsetup import jax
from bipedbench_mjx.law import feet, shared_law
from bipedbench_mjx.members import Members, Start, members
from bipedbench_mjx.step import make_model_step

CHUNK = 2000  #: engine steps per jitted call at most


@dataclass(frozen=True)
class ChunkKey:
    """What a compiled chunk function depends on."""

    setup: SimSetup  #: the first member's model key (the model's structure)
    every: int  #: engine steps per recorded sample
    batched: tuple[bool, ...]  #: per leaf of the device model, whether it varies by member


def _carry0(y0: np.ndarray) -> dict[str, jax.Array]:
    """The per-run state carried between chunks: engine state, each foot's previous normal force
    (N) and penetration (m), contact flag (−1 before the first step). Committed to the default
    device, as the chunk's output carry is: an uncommitted first carry compiles the chunk twice."""
    n = len(y0)
    carry = {"y": y0, "pf": np.zeros((n, 2)), "pd": np.zeros((n, 2)),
             "on": np.full((n, 2), -1, np.int32)}
    return jax.device_put(carry, jax.devices()[0])


@functools.lru_cache(maxsize=8)
def chunk_fn(key: ChunkKey):
    """The jitted ``chunk(varied, terms, dt, stop, carry, n0, m, targets) -> (carry, out)`` of
    ``key``: steps n0 … n0+m−1 (m ≤ CHUNK) of every run that are before its ``stop`` (N,),
    ``targets`` (N, CHUNK, 4) the slide positions at the end of each step; per run the device
    model's ``key.batched`` leaves ``varied`` (each (N, ...); the other leaves are the model of
    ``key.setup``, constants of the compiled function as in the per-run step), law ``terms``
    (N, 7) and engine step ``dt`` (N,) s. A scan over the sample windows the chunk may touch (window w holds
    steps (n0 // every + w)·every …, those outside the chunk masked), each a scan over its
    ``every`` steps. ``out`` per run and window: the sample (its first step's state and force,
    when that step is in the chunk), the force extremes over its steps in the chunk, and per
    step and foot a contact-event candidate (time s, +1/−1, whether the force crossed)."""
    setup, every = key.setup, key.every
    model, _ = compiled(setup)
    step = make_model_step(model, setup.mode == "native", False)
    shared = setup.mode == "shared"
    nq, adr = model.mj.nq, jnp.asarray(model.qadr)
    s0 = setup.spec.foot_offset
    thr = CONTACT_THRESHOLD_BW * setup.spec.body_weight
    leaves, treedef = jax.tree_util.tree_flatten(model.mx)

    def one_run(varied, terms, dt, stop, c, n0, m, targets):
        it = iter(varied)
        mx = jax.tree_util.tree_unflatten(
            treedef, [next(it) if b else leaf for leaf, b in zip(leaves, key.batched, strict=True)])
        nx, nz = terms[5], terms[6]
        t_off = 0.0 if shared else 0.5 * dt

        def engine_step(c, n):
            active = (n >= n0) & (n < n0 + m) & (n < stop)
            y = c["y"]
            q, qd = y[adr], y[nq + adr]
            target = targets[jnp.clip(n - n0, 0, CHUNK - 1)]
            u = jnp.zeros(10).at[:4].set(target)
            if shared:
                pos, vel = feet(q, qd, s0)
                f, fn, pen = shared_law(terms, pos, vel)
                u = u.at[4:8].set(f.reshape(4))
            y1, out = step(mx, y, u)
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

    return jax.jit(jax.vmap(one_run, in_axes=(0, 0, 0, 0, 0, None, None, 0)))


def _windows(every: int) -> int:
    """Sample windows a chunk of at most CHUNK steps can touch."""
    return CHUNK // every + 2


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
    scenario: Scenario, contact: str, duration: float, initials: list[Start],
    record_dt: float = RECORD_DT,
) -> list[Recording]:
    """``[run("mjx", scenario, contact, duration=duration, initial=i) for i in initials]`` as
    one batched rollout (see the module docstring); falls stop a run as in the driver."""
    n = len(initials)
    return run_batch_scenarios([scenario] * n, contact, [duration] * n, list(initials), record_dt)


def run_batch_scenarios(
    scenarios: list[Scenario], contact: str, durations: list[float],
    initials: list[Start | None] | None = None, record_dt: float = RECORD_DT,
    stop_on_fall: bool = True,
) -> list[Recording]:
    """``[run("mjx", s, contact, duration=d, stop_on_fall=stop_on_fall, initial=i,
    record_dt=record_dt) for s, d, i in zip(scenarios, durations, initials)]`` as one batched
    rollout (``initials`` None: each scenario's own start). Raises
    :class:`~bipedbench.core.errors.Unsupported` for members that cannot share one rollout
    (:mod:`bipedbench_mjx.members`)."""
    wall0 = time.perf_counter()
    n_runs = len(scenarios)
    mem = members(scenarios, contact, durations, initials or [None] * n_runs, record_dt)
    out, events, end, why = _rollout(mem, scenarios, stop_on_fall)
    wall = (time.perf_counter() - wall0) / max(1, n_runs)
    return [_recording(scenarios[i], contact, mem.setups[i], mem.every, int(mem.n_steps[i]), out,
                       events[i], i, int(end[i]), why[i], wall, mem.settings[i])
            for i in range(n_runs)]


def _targets(mem: Members, n0: int) -> np.ndarray:
    """(N, CHUNK, 4) m, each member's slide targets at the end of steps n0 … n0+CHUNK−1 (one
    evaluation per distinct program and engine step)."""
    done: dict[tuple[int, float], np.ndarray] = {}
    rows = []
    for prog, setup in zip(mem.programs, mem.setups, strict=True):
        key = (id(prog), setup.dt)
        if key not in done:
            done[key] = prog.arrays((np.arange(n0, n0 + CHUNK) + 1) * setup.dt)[0]
        rows.append(done[key])
    return np.stack(rows)


def _rollout(mem: Members, scenarios: list[Scenario], stop_on_fall: bool):
    """The chunk loop: (samples by name (N, n, ...), events per run, samples kept per run,
    fall reason per run)."""
    n_runs, every, n_steps, per = len(scenarios), mem.every, mem.n_steps, mem.per
    nq, adr = mem.model.mj.nq, mem.model.qadr
    n_rec = -(-n_steps // every)
    shape = (n_runs, int(n_rec.max()))
    out = {k: np.full(shape + s, np.nan) for k, s in
           (("q", (NQ,)), ("qd", (NQ,)), ("jf", (4,)), ("n_max", (2,)), ("n_min", (2,)),
            ("z_max", (2,)), ("z_min", (2,)))}
    out["grf"] = np.zeros(shape + (4,))
    events: list[list[tuple[float, int, float, int]]] = [[] for _ in range(n_runs)]
    end = n_rec.copy()  # samples kept per run (the driver's n_done)
    why: list[str | None] = [None] * n_runs
    fn = chunk_fn(ChunkKey(model_key(mem.setups[0]), every, mem.batched))
    fixed = (mem.varied, jnp.asarray(mem.terms), jnp.asarray(mem.dts), jnp.asarray(n_steps))
    shared = mem.setups[0].mode == "shared"
    carry = _carry0(mem.y0)
    n0 = 0
    while (live := np.flatnonzero(np.equal(why, None) & (n0 < n_steps))).size:
        due = [i for i in live if n0 % per[i] == 0 and hasattr(mem.programs[i], "at_section")]
        if due:
            y = np.asarray(carry["y"])
            for i in due:
                mem.programs[i].at_section(n0 // per[i], y[i, adr], y[i, nq + adr])
        n1 = min(n0 + CHUNK, int(min((n0 // per[i] + 1) * per[i] for i in live)),
                 int(n_steps[live].max()))
        carry, b = fn(*fixed, carry, n0, n1 - n0, jnp.asarray(_targets(mem, n0)))
        first_new = _store(out, events, jax.tree_util.tree_map(np.asarray, b), n0, n1, every,
                           shared)
        for i in live:
            fell = _fall(out["q"][i], first_new, min((n1 - 1) // every + 1, int(n_rec[i])),
                         scenarios[i].ground, stop_on_fall)
            if fell is not None:
                end[i], why[i] = fell
        n0 = n1
    return out, events, end, why


def _store(out: dict[str, np.ndarray], events: list[list[tuple]], b: dict[str, np.ndarray],
           n0: int, n1: int, every: int, shared: bool) -> int:
    """Put the chunk of steps n0 … n1−1 (its outputs ``b``) into ``out`` and ``events``;
    returns the first sample it began."""
    w0, w1 = n0 // every, (n1 - 1) // every + 1
    span, k = slice(w0, w1), w1 - w0
    first_new = w0 if n0 % every == 0 else w0 + 1  # a window begun in the last chunk
    new = slice(first_new - w0, k)
    for name in ("q", "qd", "jf"):
        out[name][:, first_new:w1] = b[name][:, new]
    if shared:
        out["grf"][:, first_new:w1] = b["grf"][:, new]
    else:
        out["grf"][:, span] += b["grf"][:, :k]
    for name, op in (("n_max", np.fmax), ("n_min", np.fmin), ("z_max", np.fmax),
                     ("z_min", np.fmin)):
        out[name][:, span] = op(out[name][:, span], b[name][:, :k])
    for i, w, j, foot in zip(*np.nonzero(b["event"][..., 2]), strict=True):
        tc, sign, _ = b["event"][i, w, j, foot]
        events[i].append((tc, foot, sign, (w0 + w) * every + j))
    return first_new


def _fall(q: np.ndarray, r0: int, r1: int, ground: Ground,
          stop_on_fall: bool) -> tuple[int, str] | None:
    """(samples kept, reason) of the first of samples r0 … r1−1 of one run's states ``q`` at
    which the driver stops it (a fall when ``stop_on_fall``, else only a divergence), or None."""
    bad = _fallen(q[r0:r1], ground) if stop_on_fall else ~np.all(np.isfinite(q[r0:r1]), axis=1)
    for r in r0 + np.flatnonzero(bad):
        reason = fall_reason(q[r], ground)
        if reason is not None and (stop_on_fall or reason.startswith("diverged")):
            return int(r) + 1, reason
    return None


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


__all__ = ["CHUNK", "run_batch", "run_batch_scenarios"]
