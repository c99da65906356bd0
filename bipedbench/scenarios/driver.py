"""The gait driver: runs one scenario on one engine and records the trajectory.

Each step: read the feet (shared contact), evaluate the shared law, evaluate the joint
programs at the end of the step, advance the engine. Row n of a :class:`Recording` holds the
state at t_n = n·dt and the ground/joint forces acting over [t_n, t_n+dt].

A run ends early when the walker falls (hip closer than 0.6 m to the ground, a leg beyond
1.2 rad) or diverges (a non-finite state); an engine exception is status ``failed``.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from bipedbench.contact import ContactLaw
from bipedbench.engines.base import Capability, SimSetup, mode_capability
from bipedbench.engines.registry import get_engine
from bipedbench.errors import Unsupported
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import Scenario
from bipedbench.state import NQ, PHI0, PHI1, X, Z

FALL_HIP_HEIGHT = 0.6  #: m, hip distance to the ground line below which the walker fell
FALL_LEG_ANGLE = 1.2  #: rad, leg angle from vertical beyond which the walker fell
CHECK_EVERY_S = 0.01  #: s, how often the driver checks for a fall


@dataclass
class Recording:
    """A recorded run: arrays of n samples at t = n·dt, plus provenance."""

    engine: str
    engine_version: str
    scenario: Scenario
    contact: str
    dt: float
    t: np.ndarray  #: (n,) s
    q: np.ndarray  #: (n, NQ) generalized positions, see bipedbench.state
    qd: np.ndarray  #: (n, NQ) generalized velocities
    grf: np.ndarray  #: (n, 2, 2) ground force on each foot, world (x, z), N
    joint_force: np.ndarray  #: (n, 4) prescribed slide forces, N (NaN if not reported)
    status: str  #: walking, fell, diverged, failed
    reason: str | None = None
    wall_s: float = 0.0
    settings: dict = field(default_factory=dict)

    @property
    def sim_s(self) -> float:
        return float(self.t[-1] + self.dt) if len(self.t) else 0.0


def fall_reason(q: np.ndarray, scenario: Scenario) -> str | None:
    """Why the state ``q`` counts as fallen or diverged, or None."""
    if not np.all(np.isfinite(q)):
        return "diverged: non-finite state"
    nx, nz = scenario.ground.normal
    height = q[X] * nx + q[Z] * nz
    if height < FALL_HIP_HEIGHT:
        return f"fell: hip {height:.3f} m from the ground (< {FALL_HIP_HEIGHT} m)"
    for leg in (0, 1):
        if abs(q[PHI0 + leg]) > FALL_LEG_ANGLE:
            return f"fell: leg {leg} at {q[PHI0 + leg]:.3f} rad (beyond {FALL_LEG_ANGLE} rad)"
    return None


def run(
    engine: str | type,
    scenario: Scenario,
    contact: str = "shared",
    dt: float | None = None,
    duration: float | None = None,
    stop_on_fall: bool = True,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
) -> Recording:
    """Run ``scenario`` on ``engine`` (a registered name or an adapter class).

    The clock starts at t = 0 from the scenario's mid-stance initial state, or from
    ``initial`` = (q, qd) when given (e.g. a point on a periodic orbit's section).
    """
    cls = get_engine(engine) if isinstance(engine, str) else engine
    dt = scenario.dt if dt is None else dt
    duration = scenario.duration if duration is None else duration
    if mode_capability(contact) not in cls.capabilities:
        raise Unsupported(f"engine '{cls.name}' has no {contact} contact")
    n_steps = int(round(duration / dt))
    spec, ground = scenario.body, scenario.ground
    program = JointProgram(scenario.gait, spec, ground)
    q0, qd0 = initial if initial is not None else initial_state(
        spec, scenario.gait, ground, scenario.contact
    )

    t = np.arange(n_steps) * dt
    q = np.full((n_steps, NQ), np.nan)
    qd = np.full((n_steps, NQ), np.nan)
    grf = np.zeros((n_steps, 2, 2))
    jf = np.full((n_steps, 4), np.nan)
    status, reason = "walking", None
    wall0 = time.perf_counter()
    n_done = 0
    adapter = None
    try:
        adapter = cls(SimSetup(spec, ground, scenario.contact, contact, dt))  # type: ignore[arg-type]
        adapter.set_state(q0, qd0)
        if Capability.CONTINUOUS in cls.capabilities:
            n_done, reason = _run_continuous(adapter, program, scenario, t, q, qd, grf, jf,
                                             stop_on_fall)
        else:
            n_done, reason = _run_stepped(adapter, program, scenario, contact, dt, q, qd, grf,
                                          jf, stop_on_fall)
        if reason is not None:
            status = reason.partition(":")[0]
    except Exception as err:  # noqa: BLE001 - an engine fault is a result, not a crash
        status = "failed"
        reason = f"{type(err).__name__}: {err}"
        tb = traceback.extract_tb(err.__traceback__)
        if tb:
            reason += f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})"
        n_done = int(np.argmax(~np.isfinite(q[:, 0]))) if not np.all(np.isfinite(q[:, 0])) else len(t)
    finally:
        if adapter is not None:
            try:
                adapter.close()
            except Exception:  # noqa: BLE001
                pass
    wall = time.perf_counter() - wall0
    return Recording(
        engine=cls.name, engine_version=cls.engine_version(), scenario=scenario,
        contact=contact, dt=dt, t=t[:n_done], q=q[:n_done], qd=qd[:n_done],
        grf=grf[:n_done], joint_force=jf[:n_done], status=status, reason=reason, wall_s=wall,
    )


def _run_stepped(adapter, program, scenario, contact, dt, q, qd, grf, jf, stop_on_fall):
    """The per-step loop for engines advanced one dt at a time."""
    shared = contact == "shared"
    law = ContactLaw(scenario.contact, scenario.ground) if shared else None
    check_every = max(1, int(round(CHECK_EVERY_S / dt)))
    report_jf = Capability.JOINT_FORCES in adapter.capabilities
    forces = np.zeros((2, 2)) if shared else None
    n_steps = len(q)
    for n in range(n_steps):
        qn, qdn = adapter.get_state()
        q[n], qd[n] = qn, qdn
        if n % check_every == 0:
            why = fall_reason(qn, scenario)
            if why is not None and (stop_on_fall or why.startswith("diverged")):
                return n + 1, why
        if shared:
            pos, vel = adapter.foot_state()
            for i in (0, 1):
                fx, fz, _ = law.force(pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1])
                forces[i, 0], forces[i, 1] = fx, fz
            grf[n] = forces
        tp, tv, _ = program((n + 1) * dt)
        adapter.step(tp, tv, forces)
        if not shared:
            grf[n] = adapter.foot_grf()
        if report_jf:
            jf[n] = adapter.joint_forces()
    why = fall_reason(q[-1], scenario) if n_steps else None
    return n_steps, why if (why and why.startswith("diverged")) else None


def _run_continuous(adapter, program, scenario, t, q, qd, grf, jf, stop_on_fall):
    """Engines that integrate the program themselves, in chunks with fall checks."""
    chunk = max(1, int(round(0.1 / scenario.dt)))
    for start in range(0, len(t), chunk):
        sl = slice(start, min(start + chunk, len(t)))
        q[sl], qd[sl], grf[sl], jf[sl] = adapter.advance(program, t[sl])
        for n in range(sl.start, sl.stop, max(1, int(round(CHECK_EVERY_S / scenario.dt)))):
            why = fall_reason(q[n], scenario)
            if why is not None and (stop_on_fall or why.startswith("diverged")):
                return n + 1, why
        if not np.all(np.isfinite(q[sl])):
            bad = sl.start + int(np.argmax(~np.all(np.isfinite(q[sl]), axis=1)))
            return bad + 1, "diverged: non-finite state"
    return len(t), None
