"""The gait driver: runs one scenario on one engine and records the trajectory.

Each step: read the feet (shared contact), evaluate the shared law, evaluate the joint
programs at the end of the step, advance the engine. Row n of a :class:`Recording` holds the
state at t_n = n·dt and the ground/joint forces acting over [t_n, t_n+dt]. Besides the samples
the driver keeps what a sample would miss: each foot's extreme ground-normal and vertical force
over the engine steps of every sample window, and the contact events (the normal force crossing
1 % BW), located within the engine step.

A run ends early when the walker falls (hip closer than 0.6 m to the ground, a leg beyond
1.2 rad) or diverges (a non-finite state); an engine exception is status ``failed``.
"""

from __future__ import annotations

import math
import time
import traceback
from typing import Protocol, runtime_checkable

import numpy as np

from bipedbench.core.contact import RECORD_DT, ContactLaw
from bipedbench.core.errors import Unsupported
from bipedbench.core.spec import Terrain
from bipedbench.core.state import NQ, PHI0, X, Z
from bipedbench.engines.base import (
    Capability,
    ContactSwitches,
    EngineAdapter,
    FlatFeet,
    FlatStep,
    SimSetup,
    mode_capability,
    terrain_unsupported,
)
from bipedbench.engines.registry import get_engine
from bipedbench.scenarios.control import SteppedProgram, StepToStep, section_dt
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.recording import GrfDetail, Recording, Simulation
from bipedbench.scenarios.scenario import Scenario

FALL_HIP_HEIGHT = 0.6  #: m, hip distance to the ground line below which the walker fell
FALL_LEG_ANGLE = 1.2  #: rad, leg angle from vertical beyond which the walker fell
CHECK_EVERY_S = 0.01  #: s, how often a continuous engine's samples are checked for a fall
CONTACT_THRESHOLD_BW = 0.01  #: a foot is in contact while its normal GRF exceeds this, in BW


@runtime_checkable
class BatchRollout(Protocol):
    """An engine adapter class that also runs many starts of one scenario as one batched
    rollout (``bipedbench stability --batch`` runs a basin slice through it).

    ``run_batch(scenario, contact, duration, initials)`` returns one :class:`Recording` per
    (q, qd) start, as :func:`run` ``(name, scenario, contact, duration=duration,
    initial=start)`` gives it (same fields, falls cut as :func:`run` cuts them).
    """

    @classmethod
    def run_batch(cls, scenario: Scenario, contact: str, duration: float,
                  initials: list[tuple[np.ndarray, np.ndarray]]) -> list[Recording]: ...


def fall_reason(q: np.ndarray, ground: Terrain) -> str | None:
    """Why the state ``q`` counts as fallen or diverged, or None (the hip's height is taken
    along the normal of the ground piece under it)."""
    if not np.all(np.isfinite(q)):
        return "diverged: non-finite state"
    p = ground.piece_at(q[X])
    height = (q[X] - p.x0) * p.nx + (q[Z] - p.z0) * p.nz
    if height < FALL_HIP_HEIGHT:
        return f"fell: hip {height:.3f} m from the ground (< {FALL_HIP_HEIGHT} m)"
    for leg in (0, 1):
        if abs(q[PHI0 + leg]) > FALL_LEG_ANGLE:
            return f"fell: leg {leg} at {q[PHI0 + leg]:.3f} rad (beyond {FALL_LEG_ANGLE} rad)"
    return None


def simulate(
    cls: type, setup: SimSetup, program, q0: np.ndarray, qd0: np.ndarray, duration: float,
    stop_on_fall: bool = True, record_every: int = 1,
) -> Simulation:
    """Advance adapter ``cls`` built from ``setup`` from (q0, qd0) under ``program``.

    ``program(t)`` gives the prescribed slides' (positions, velocities, accelerations) and
    ``program.arrays(t)`` the same for many times; a program with ``at_section(k, q, qd)``
    (step-to-step feedback) is told the state at each t = k·``program.period`` before the
    program is evaluated beyond it; that time must fall on an engine step (for a continuous
    engine, on a recorded sample). A sample is recorded every
    ``record_every`` steps. An engine exception ends the run with status ``failed``; a
    non-finite state with ``diverged``; a fall (when ``stop_on_fall``) with ``fell``.
    """
    n_steps = int(round(duration / setup.dt))
    n_rec = -(-n_steps // record_every)
    t = np.arange(n_rec) * (setup.dt * record_every)
    q = np.full((n_rec, NQ), np.nan)
    qd = np.full((n_rec, NQ), np.nan)
    grf = np.zeros((n_rec, 2, 2))
    jf = np.full((n_rec, 4), np.nan)
    detail = GrfDetail.empty(n_rec, CONTACT_THRESHOLD_BW * setup.spec.body_weight)
    events: list[tuple[float, int, int]] = []
    status, reason = "walking", None
    wall0 = time.perf_counter()
    adapter: EngineAdapter | None = None
    try:
        why = terrain_unsupported(cls, setup)
        if why is not None:
            raise Unsupported(why)
        adapter = cls(setup)
        adapter.set_state(q0, qd0)
        if Capability.CONTINUOUS in cls.capabilities:
            n_done, reason = _run_continuous(adapter, program, setup, t, q, qd, grf, jf,
                                             stop_on_fall, detail, events)
        else:
            n_done, reason = _run_stepped(adapter, program, setup, n_steps, record_every,
                                          q, qd, grf, jf, stop_on_fall, detail, events)
        if reason is not None:
            status = reason.partition(":")[0]
    except Exception as err:  # noqa: BLE001 - an engine fault is a result, not a crash
        status = "failed"
        reason = f"{type(err).__name__}: {err}"
        tb = traceback.extract_tb(err.__traceback__)
        if tb:
            reason += f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})"
        finite = np.all(np.isfinite(q), axis=1)
        n_done = int(np.argmin(finite)) if not finite.all() else n_rec
    finally:
        if adapter is not None:
            try:
                adapter.close()
            except Exception:  # noqa: BLE001 - closing a failed engine must not mask the fault
                pass
    t_end = float(t[n_done - 1] + setup.dt * record_every) if n_done else 0.0
    detail.events = np.array([e for e in sorted(events) if e[0] < t_end], float).reshape(-1, 3)
    return Simulation(t[:n_done], q[:n_done], qd[:n_done], grf[:n_done], jf[:n_done],
                      status, reason, time.perf_counter() - wall0, detail.truncated(n_done))


def run(
    engine: str | type,
    scenario: Scenario,
    contact: str = "shared",
    dt: float | None = None,
    duration: float | None = None,
    stop_on_fall: bool = True,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    record_dt: float = RECORD_DT,
    program: JointProgram | None = None,
) -> Recording:
    """Run ``scenario`` on ``engine`` (a registered name or an adapter class).

    The clock starts at t = 0 from ``initial`` = (q, qd) when given, else from the
    scenario's explicit ``[initial]`` state (e.g. a point of a tuned gait's periodic orbit),
    else from the gait's mid-stance initial condition.
    """
    cls = get_engine(engine) if isinstance(engine, str) else engine
    dt = scenario.dt if dt is None else dt
    duration = scenario.duration if duration is None else duration
    if mode_capability(contact) not in cls.capabilities:
        raise Unsupported(f"engine '{cls.name}' has no {contact} contact")
    spec, ground = scenario.body, scenario.ground
    if initial is None and scenario.initial.q:
        initial = (np.array(scenario.initial.q), np.array(scenario.initial.qd))
    q0, qd0 = initial if initial is not None else initial_state(
        spec, scenario.gait, ground, scenario.contact
    )
    if scenario.push:
        qd0 = np.array(qd0, float)
        qd0[X] += scenario.push
    every = max(1, int(round(record_dt / dt)))
    settings: dict = {}
    if program is None and scenario.control.closed_loop:
        program = StepToStep(scenario.gait, spec, ground, scenario.control)
        settings["control"] = {"kind": scenario.control.kind, "inputs": program.log}
    elif program is None:
        program = JointProgram(scenario.gait, spec, ground)
    if isinstance(program, SteppedProgram):  # its steps start on engine steps (and samples)
        dt = section_dt(program.period, dt, every, Capability.CONTINUOUS in cls.capabilities)
    setup = SimSetup(spec, ground, scenario.contact, contact, dt)  # type: ignore[arg-type]
    why = terrain_unsupported(cls, setup)
    if why is not None:
        raise Unsupported(why)
    sim = simulate(cls, setup, program, q0, qd0, duration, stop_on_fall, every)
    return Recording(
        engine=cls.name, engine_version=cls.engine_version(), scenario=scenario,
        contact=contact, dt=dt * every, engine_dt=dt, t=sim.t, q=sim.q, qd=sim.qd, grf=sim.grf,
        joint_force=sim.joint_force, status=sim.status, reason=sim.reason, wall_s=sim.wall_s,
        settings=settings, detail=sim.detail,
    )


def _crossing(t_prev: float, dt: float, f_prev: float, f_now: float, threshold: float,
              d_prev: float | None = None, d_now: float | None = None) -> float:
    """s, where a force sampled f_prev at t_prev and f_now at t_prev + dt crosses ``threshold``.

    Linear in the force; for a touchdown whose penetration d (m) crossed zero in the same
    interval, not before that zero crossing (a Kelvin–Voigt force jumps there).
    """
    t = t_prev + dt * (threshold - f_prev) / (f_now - f_prev)
    if d_prev is not None and d_now is not None and f_now > f_prev and d_prev <= 0.0 < d_now:
        t = max(t, t_prev - dt * d_prev / (d_now - d_prev))
    return t


def _run_stepped(adapter, program, setup: SimSetup, n_steps: int, every: int,
                 q, qd, grf, jf, stop_on_fall, detail: GrfDetail, events: list):
    """The per-step loop for engines advanced one dt at a time.

    The joint targets of all steps are evaluated up front. Recorded samples hold the state
    at the sample time; in shared mode the GRF is the law's force at that state (as the
    reference reports it), in native mode the mean of the engine's force over the
    interval up to the next sample (so impulsive rigid contacts keep their impulse). Every
    step's normal and vertical force feed the sample window's extremes and the contact
    events (``detail``, ``events``): in shared mode the force acts from the state
    ``foot_state()`` gives (the step's start, or ``foot_state_lag`` steps later), in native
    mode it is the engine's force over the step, timed at its middle.

    Written for speed (the harness is benchmarked against a bare engine loop,
    :mod:`bipedbench.app.bench`): one outer iteration per sample, methods bound once, the law
    on plain floats (``ContactLaw.force``, fed by the adapter's optional
    ``foot_state_flat()`` when it has one; ``ContactLaw.feet`` only for the stateful
    touchdown rule), the targets and foot forces handed over and read back as plain floats
    when the adapter has :class:`FlatStep`, the native GRF summed in floats, a window's force
    extremes and GRF mean gathered as floats and stored in the arrays once at the end, and
    the fall test on floats with :func:`fall_reason` called only when it may fire. The
    results are bit-identical to the straightforward loop (same operations in the same order).
    """
    shared = setup.mode == "shared"
    law = ContactLaw(setup.contact, setup.ground, setup.dt, setup.spec) if shared else None
    dt = setup.dt
    at_section = getattr(program, "at_section", None)
    per = int(round(program.period / dt)) if at_section is not None else n_steps
    next_section = base = 0  # the engine step of the next section, the first of the targets
    targets_pos = targets_vel = None
    report_jf = Capability.JOINT_FORCES in adapter.capabilities
    forces = np.zeros((2, 2)) if shared else None
    get_state, foot_state, step = adapter.get_state, adapter.foot_state, adapter.step
    foot_grf, joint_forces = adapter.foot_grf, adapter.joint_forces
    step_flat = adapter.step_flat if isinstance(adapter, FlatStep) else None
    grf_flat = adapter.foot_grf_flat if step_flat is not None else None
    plain = shared and not law.gated  # the stateless law: two force() calls on floats
    # optional adapter fast path (see bipedbench.engines.base): the feet as 8 floats
    flat = adapter.foot_state_flat if plain and isinstance(adapter, FlatFeet) else None
    force = law.force if shared else None
    feet = law.feet if shared else None
    ground = setup.ground
    nx, nz = ground.normal
    isfinite = math.isfinite
    thr = detail.threshold
    n_max, n_min, z_max, z_min = detail.n_max, detail.n_min, detail.z_max, detail.z_min
    on0 = on1 = None  # whether each foot's normal force exceeds thr (None before the first step)
    pf0 = pf1 = 0.0  # the previous step's normal forces, N
    q0x = q0z = q1x = q1z = 0.0  # the previous step's foot positions (shared), m
    # when a step's force acts, from the step's start
    t_off = getattr(adapter, "foot_state_lag", 0.0) * dt if shared else 0.5 * dt
    g00 = g01 = g10 = g11 = 0.0  # native: running sums of foot_grf() / every over a sample
    # per finished sample window: its (n_max, n_min, z_max, z_min) and native GRF mean
    extremes: list[tuple[float, ...]] = []
    means: list[tuple[float, float, float, float]] = []
    window, window_grf = extremes.append, means.append
    r = -1
    try:
        for start in range(0, n_steps, every):
            r += 1
            qn, qdn = get_state()
            if law is not None:
                law.update_state(qn)  # the implicit friction's effective masses, per sample
            q[r], qd[r] = qn, qdn
            ql = qn.tolist()
            x, z, p0, p1 = ql[X], ql[Z], ql[PHI0], ql[PHI0 + 1]
            if not isfinite(sum(ql)) or (stop_on_fall and (
                    x * nx + z * nz < FALL_HIP_HEIGHT or abs(p0) > FALL_LEG_ANGLE
                    or abs(p1) > FALL_LEG_ANGLE)):
                why = fall_reason(qn, ground)
                if why is not None and (stop_on_fall or why.startswith("diverged")):
                    return r + 1, why
            stop = min(start + every, n_steps)
            for n in range(start, stop):
                if n == next_section:
                    if at_section is not None:
                        at_section(n // per, *get_state())
                    base, next_section = n, n + per
                    targets_pos, targets_vel = program.arrays(
                        (np.arange(n, min(n + per, n_steps)) + 1) * dt)
                    if step_flat is not None:
                        targets_pos, targets_vel = targets_pos.tolist(), targets_vel.tolist()
                if shared:
                    if flat is not None:
                        p0x, p0z, p1x, p1z, v0x, v0z, v1x, v1z = flat()
                        f0x, f0z, fn0 = force(p0x, p0z, v0x, v0z, 0)
                        f1x, f1z, fn1 = force(p1x, p1z, v1x, v1z, 1)
                    else:
                        pos, vel = foot_state()
                        (p0x, p0z), (p1x, p1z) = pos.tolist()
                        if plain:
                            (v0x, v0z), (v1x, v1z) = vel.tolist()
                            f0x, f0z, fn0 = force(p0x, p0z, v0x, v0z, 0)
                            f1x, f1z, fn1 = force(p1x, p1z, v1x, v1z, 1)
                        else:
                            feet(pos, vel, forces)
                            (f0x, f0z), (f1x, f1z) = forces.tolist()
                            fn0, fn1 = f0x * nx + f0z * nz, f1x * nx + f1z * nz
                    if step_flat is not None:
                        if n == start:
                            grf[r] = ((f0x, f0z), (f1x, f1z))
                        step_flat(targets_pos[n - base], targets_vel[n - base], (f0x, f0z, f1x, f1z))
                    else:
                        forces[0, 0], forces[0, 1], forces[1, 0], forces[1, 1] = f0x, f0z, f1x, f1z
                        if n == start:
                            grf[r] = forces
                        step(targets_pos[n - base], targets_vel[n - base], forces)
                else:
                    if step_flat is not None:
                        step_flat(targets_pos[n - base], targets_vel[n - base], None)
                        f0x, f0z, f1x, f1z = grf_flat()
                    else:
                        step(targets_pos[n - base], targets_vel[n - base], None)
                        (f0x, f0z), (f1x, f1z) = foot_grf().tolist()
                    g00 += f0x / every
                    g01 += f0z / every
                    g10 += f1x / every
                    g11 += f1z / every
                    fn0, fn1 = f0x * nx + f0z * nz, f1x * nx + f1z * nz
                if n == start:
                    if report_jf:
                        jf[r] = joint_forces()
                    hi0 = lo0 = fn0
                    hi1 = lo1 = fn1
                    zh0 = zl0 = f0z
                    zh1 = zl1 = f1z
                else:
                    if fn0 > hi0:
                        hi0 = fn0
                    elif fn0 < lo0:
                        lo0 = fn0
                    if fn1 > hi1:
                        hi1 = fn1
                    elif fn1 < lo1:
                        lo1 = fn1
                    if f0z > zh0:
                        zh0 = f0z
                    elif f0z < zl0:
                        zl0 = f0z
                    if f1z > zh1:
                        zh1 = f1z
                    elif f1z < zl1:
                        zl1 = f1z
                if (fn0 > thr) is not on0:
                    if on0 is not None:
                        d = (law.penetration(q0x, q0z), law.penetration(p0x, p0z)) if shared else (None, None)
                        events.append((_crossing((n - 1) * dt + t_off, dt, pf0, fn0, thr, *d), 0,
                                       -1 if on0 else 1))
                    on0 = fn0 > thr
                if (fn1 > thr) is not on1:
                    if on1 is not None:
                        d = (law.penetration(q1x, q1z), law.penetration(p1x, p1z)) if shared else (None, None)
                        events.append((_crossing((n - 1) * dt + t_off, dt, pf1, fn1, thr, *d), 1,
                                       -1 if on1 else 1))
                    on1 = fn1 > thr
                pf0, pf1 = fn0, fn1
                if shared:
                    q0x, q0z, q1x, q1z = p0x, p0z, p1x, p1z
            window((hi0, hi1, lo0, lo1, zh0, zh1, zl0, zl1))
            if not shared:
                window_grf((g00, g01, g10, g11))
                g00 = g01 = g10 = g11 = 0.0
    except BaseException:
        if not shared and r >= 0:
            grf[r] = ((g00, g01), (g10, g11))  # what the failed sample had gathered
        raise
    finally:  # the finished windows' records, stored at once
        if extremes:
            e = np.array(extremes)
            k = len(e)
            n_max[:k], n_min[:k], z_max[:k], z_min[:k] = e[:, 0:2], e[:, 2:4], e[:, 4:6], e[:, 6:8]
        if means:
            grf[:len(means)] = np.array(means).reshape(-1, 2, 2)
    if not shared and n_steps % every:
        grf[r] *= every / (n_steps % every)  # the last interval was shorter
    return r + 1, None


def _run_continuous(adapter, program, setup: SimSetup, t, q, qd, grf, jf, stop_on_fall,
                    detail: GrfDetail, events: list):
    """Engines that integrate the program themselves, in chunks with fall checks."""
    n_done, why = _advance_continuous(adapter, program, setup, t, q, qd, grf, jf, stop_on_fall)
    switches = adapter.contact_switches() if isinstance(adapter, ContactSwitches) else []
    _sampled_detail(t[:n_done], grf[:n_done], setup.ground, switches, detail, events)
    return n_done, why


def _advance_continuous(adapter, program, setup: SimSetup, t, q, qd, grf, jf, stop_on_fall):
    sample = float(t[1] - t[0]) if len(t) > 1 else setup.dt
    check_every = max(1, int(round(CHECK_EVERY_S / sample)))
    at_section = getattr(program, "at_section", None)
    if at_section is None:
        chunk = max(1, int(round(0.1 / sample)))
        starts = list(range(0, len(t), chunk))
    else:  # chunks end at the sections (sample k·per), where the program takes its input
        per = int(round(program.period / sample))
        starts = [0, *range(per + 1, len(t), per)]
        at_section(0, *adapter.get_state())
    for j, start in enumerate(starts):
        sl = slice(start, starts[j + 1] if j + 1 < len(starts) else len(t))
        q[sl], qd[sl], grf[sl], jf[sl] = adapter.advance(program, t[sl])
        if at_section is not None and sl.stop < len(t):
            at_section(j + 1, q[sl.stop - 1], qd[sl.stop - 1])
        finite = np.all(np.isfinite(q[sl]), axis=1)
        if not finite.all():
            return sl.start + int(np.argmin(finite)) + 1, "diverged: non-finite state"
        for n in range(sl.start, sl.stop, check_every):
            why = fall_reason(q[n], setup.ground)
            if why is not None and stop_on_fall:
                return n + 1, why
    return len(t), None


def _sampled_detail(t: np.ndarray, grf: np.ndarray, ground: Terrain, switches, detail: GrfDetail,
                    events: list) -> None:
    """Force extremes and contact events of a continuous engine, from its samples and its
    contact switches ``(t s, foot, "on" | "off" | "peak", (F_x, F_z) N)``: the force just after
    a touchdown, a lift-off, the force's peak after a touchdown.

    Between these points the force is taken as linear; at a touchdown it may jump.
    """
    nx, nz = ground.normal
    thr = detail.threshold
    n = len(t)
    for foot in (0, 1):
        fz = grf[:, foot, 1]
        fn = grf[:, foot, 0] * nx + fz * nz
        pts = [(float(tt), 0, float(f), float(z)) for tt, f, z in zip(t, fn, fz, strict=True)]
        for ts, f, kind, (sx, sz) in switches:
            if f == foot:
                if kind != "peak":
                    pts.append((ts, 1, 0.0, 0.0))
                if kind != "off":
                    pts.append((ts, 2, sx * nx + sz * nz, sz))
        pts.sort()
        if n:
            window = np.clip(np.searchsorted(t, [p[0] for p in pts], side="right") - 1, 0, n - 1)
            hi = np.append(fn[1:], fn[-1])
            detail.n_max[:n, foot] = np.maximum(fn, hi)
            detail.n_min[:n, foot] = np.minimum(fn, hi)
            hz = np.append(fz[1:], fz[-1])
            detail.z_max[:n, foot] = np.maximum(fz, hz)
            detail.z_min[:n, foot] = np.minimum(fz, hz)
            for (_, kind, f, z), w in zip(pts, window, strict=True):
                if kind:
                    detail.n_max[w, foot] = max(detail.n_max[w, foot], f)
                    detail.n_min[w, foot] = min(detail.n_min[w, foot], f)
                    detail.z_max[w, foot] = max(detail.z_max[w, foot], z)
                    detail.z_min[w, foot] = min(detail.z_min[w, foot], z)
        for (ta, _, fa, _), (tb, _, fb, _) in zip(pts, pts[1:], strict=False):
            if (fa > thr) != (fb > thr):
                tc = ta if tb == ta else ta + (tb - ta) * (thr - fa) / (fb - fa)
                events.append((tc, foot, 1 if fb > thr else -1))
