"""The members of a batched rollout: one scenario, start and duration per run, on one MJX model
structure whose numbers may differ per member.

What may differ between members: the gait (joint program, mid-stance start, and with
step-to-step feedback the engine step T_step / N of :func:`bipedbench.scenarios.control.section_dt`),
the control, the duration, the start, the push, and the straight ground's slope and the contact
parameters (shared contact: numbers of the JAX law; native contact: numbers of the model, the
slope excepted: MJX holds the floor's geometry static). The
models of all members are built, and every leaf of the device model that differs between them
(e.g. ``opt.timestep``, the slide rows' ``eq_solref``) is stacked and vmapped over; the rest is
shared. What must be equal: the body, the samples' spacing in engine steps, the contact mode
and the model's structure (array shapes and MJX's static fields); :func:`members` raises
:class:`~bipedbench.core.errors.Unsupported` naming what differs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from bipedbench.core.errors import Unsupported
from bipedbench.core.spec import Ground
from bipedbench.core.state import X
from bipedbench.engines.base import SimSetup
from bipedbench.scenarios.control import SteppedProgram, StepToStep, section_dt
from bipedbench.scenarios.gait import JointProgram, initial_state
from bipedbench.scenarios.scenario import Scenario

from bipedbench_mjx.adapter import compiled, model_key
from bipedbench_mjx.jaxsetup import jax
from bipedbench_mjx.law import law_terms
from bipedbench_mjx.model import MjxModel

Start = tuple[np.ndarray, np.ndarray]  #: (q, qd) in bipedbench.core.state order


@dataclass
class Members:
    """Everything per member the batched rollout needs, stacked along axis 0 where it varies."""

    setups: list[SimSetup]  #: each member's setup (its engine step ``dt``, s)
    programs: list[JointProgram]  #: each member's joint program (its own object when closed loop)
    settings: list[dict]  #: each member's ``Recording.settings``
    y0: np.ndarray  #: (N, 3·nq) engine start states (qpos, qvel, warm start)
    every: int  #: engine steps per recorded sample (all members)
    n_steps: np.ndarray  #: (N,) engine steps of each member
    per: np.ndarray  #: (N,) engine steps per section (feedback), ``n_steps`` when open loop
    model: MjxModel  #: the first member's model: the structure, addresses and ids
    varied: list[jax.Array]  #: the device model's leaves that differ between members, (N, ...)
    batched: tuple[bool, ...]  #: per leaf of the device model, whether it is in ``varied``
    terms: np.ndarray  #: (N, 7) :func:`bipedbench_mjx.law.law_terms` (native: only the normal)

    @property
    def dts(self) -> np.ndarray:
        """(N,) s, each member's engine step."""
        return np.array([s.dt for s in self.setups])


def _program(scen: Scenario) -> tuple[JointProgram, dict]:
    """A member's joint program and ``Recording.settings`` (as :func:`driver.run` makes them)."""
    if scen.control.closed_loop:
        prog = StepToStep(scen.gait, scen.body, scen.ground, scen.control)
        return prog, {"control": {"kind": scen.control.kind, "inputs": prog.log}}
    return JointProgram(scen.gait, scen.body, scen.ground), {}


def _start(scen: Scenario, initial: Start | None) -> Start:
    """A member's (q, qd) as :func:`driver.run` starts it: ``initial``, else the scenario's
    ``[initial]``, else the gait's mid-stance state; plus the push (m/s, along world x)."""
    if initial is None and scen.initial.q:
        initial = (np.array(scen.initial.q), np.array(scen.initial.qd))
    q0, qd0 = initial if initial is not None else initial_state(
        scen.body, scen.gait, scen.ground, scen.contact)
    qd0 = np.array(qd0, float)
    qd0[X] += scen.push
    return np.asarray(q0, float), qd0


def _check_common(scenarios: list[Scenario], contact: str, every: list[int]) -> None:
    """Refuse members that cannot share one rollout (the module docstring)."""
    if contact not in ("shared", "native"):
        raise Unsupported(f"mjx batch: contact {contact!r} (shared or native)")
    if any(s.body != scenarios[0].body for s in scenarios):
        raise Unsupported("mjx batch: the members differ in the body")
    if len(set(every)) > 1:
        raise Unsupported(f"mjx batch: the members' samples span different numbers of engine "
                          f"steps ({sorted(set(every))}): their dt differ")
    for s in scenarios:
        if not isinstance(s.ground, Ground):
            raise Unsupported(f"mjx batch: a straight ground line only, not {s.ground.describe()}")


def _stack(models: list[MjxModel]) -> tuple[list[jax.Array], tuple[bool, ...]]:
    """The leaves of the members' device models that differ, stacked (N, ...), and per leaf
    whether it differs (the others are the first model's)."""
    unique = list({id(m): m for m in models}.values())
    flat = [jax.tree_util.tree_flatten(m.mx) for m in unique]
    treedef, shapes = flat[0][1], [np.shape(x) for x in flat[0][0]]
    if any(t != treedef or [np.shape(x) for x in leaves] != shapes for leaves, t in flat):
        raise Unsupported("mjx batch: the members' models differ in structure or in a field MJX "
                          "holds static (native contact: e.g. the ground's slope)")
    where = {id(m): k for k, m in enumerate(unique)}
    member = [where[id(m)] for m in models]  # each member's model, in ``unique``
    varied, batched = [], []
    for column in zip(*(f[0] for f in flat), strict=True):
        first = np.asarray(column[0])
        stack = any(not np.array_equal(first, np.asarray(x)) for x in column[1:])
        if stack:
            varied.append(jax.numpy.stack([column[k] for k in member]))
        batched.append(stack)
    return varied, tuple(batched)


def members(scenarios: list[Scenario], contact: str, durations: list[float],
            initials: list[Start | None], record_dt: float) -> Members:
    """The members of a batch: member i runs ``scenarios[i]`` for ``durations[i]`` s from
    ``initials[i]`` (None: as :func:`driver.run` starts it), sampled every ``record_dt`` s."""
    every = [max(1, int(round(record_dt / s.dt))) for s in scenarios]
    _check_common(scenarios, contact, every)
    for scen in scenarios:
        if not scen.ground.straight:
            raise Unsupported(f"mjx batch: a straight ground only, not {scen.ground.describe()} "
                              "(the JAX law and the fall test take one line)")
    progs, settings, setups = [], [], []
    open_loop: dict[int, JointProgram] = {}  # per scenario object: a program without state
    for scen in scenarios:
        if id(scen) in open_loop:
            prog, setting = open_loop[id(scen)], {}
        else:
            prog, setting = _program(scen)
            if not scen.control.closed_loop:
                open_loop[id(scen)] = prog
        dt = section_dt(prog.period, scen.dt, every[0], False) \
            if isinstance(prog, SteppedProgram) else scen.dt
        progs.append(prog)
        settings.append(setting)
        setups.append(SimSetup(scen.body, scen.ground, scen.contact, contact, dt))  # type: ignore[arg-type]
    models = [compiled(model_key(s))[0] for s in setups]
    varied, batched = _stack(models)
    nq, adr = models[0].mj.nq, models[0].qadr
    y0 = np.zeros((len(scenarios), 3 * nq))
    for i, (scen, initial) in enumerate(zip(scenarios, initials, strict=True)):
        y0[i, adr], y0[i, nq + adr] = _start(scen, initial)
    n_steps = np.array([int(round(d / s.dt)) for d, s in zip(durations, setups, strict=True)])
    per = np.array([int(round(p.period / s.dt)) if isinstance(p, SteppedProgram) else n
                    for p, s, n in zip(progs, setups, n_steps, strict=True)])
    terms = np.array([law_terms(s.contact, s.ground) if contact == "shared"
                      else np.r_[np.zeros(5), s.ground.normal] for s in setups])
    return Members(setups, progs, settings, y0, every[0], n_steps, per, models[0], varied, batched,
                   terms)


__all__ = ["Members", "Start", "members"]
