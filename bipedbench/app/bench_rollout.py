"""MuJoCo's batched C-level path (``mujoco.rollout``) against the adapter's Python step loop,
native contact, on the level scenario: :func:`mujoco_rollout_bench`.

Times are wall seconds, rates engine steps per wall second; the variant model's deviations from
the adapter are in m / rad (hip coordinates and leg angles) and m (slides).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np

from bipedbench.app.bench_harness import DEFAULT_REPS, DEFAULT_STEPS, problem, time_bare
from bipedbench.core.state import Q_NAMES
from bipedbench.scenarios.gait import initial_state
from bipedbench.scenarios.scenario import load_scenario


def _rollout_model_xml(xml: str) -> str:
    """The native MJCF with each slide's equality target driven by a control.

    ``mujoco.rollout`` takes per-step *controls* (``mjSTATE_CTRL``, ``MOCAP_POS``, applied
    forces, ``EQ_ACTIVE``), not model parameters: the adapter's slide targets live in
    ``model.eq_data`` and cannot change inside a rollout. The variant adds, per slide, a
    massive driver body on a world slide ``drv_<slide>`` (no collision, no gravity effect on
    the walker), a ``position`` actuator on it (ctrl = target) and turns the slide's equality
    into the coupling ``slide = drv_<slide>``. The walker's equality row and the contact rows
    are unchanged; the driver lands on its control to within ~m_drv/(kp·h²) of the step's
    change, so the slide does too, and the servo gain enters the integrator's metric only on
    the driver's own DOF (its body is a child of the world, so the walker's rows and the foot's
    ``invweight0`` do not see it).
    """
    import re

    from bipedbench.export.mjcf import SLIDES

    drivers = []
    acts = []
    for i, joint in enumerate(SLIDES):
        drivers.append(
            f'    <body name="drv_{joint}" pos="{3.0 + i} 5 0">'
            f'<joint name="drv_{joint}" type="slide" axis="1 0 0"/>'
            f'<inertial pos="0 0 0" mass="{DRIVER_MASS!r}" diaginertia="1 1 1"/></body>'
        )
        acts.append(f'    <position name="act_{joint}" joint="drv_{joint}" kp="{DRIVER_KP!r}" '
                    f'kv="0" ctrllimited="false"/>')
    xml = xml.replace("  </worldbody>", "\n".join(drivers) + "\n  </worldbody>", 1)
    for joint in SLIDES:
        xml, n = re.subn(rf'(<joint name="eq_{joint}" joint1="{joint}")',
                         rf'\1 joint2="drv_{joint}"', xml)
        assert n == 1, joint
    xml = xml.replace('polycoef="0 0 0 0 0"', 'polycoef="0 1 0 0 0"')
    return xml.replace("  <sensor>", "  <actuator>\n" + "\n".join(acts) + "\n  </actuator>\n"
                       "  <sensor>", 1)


DRIVER_MASS = 1.0e3  #: kg, each rollout driver body (separate from the walker)
DRIVER_KP = 1.0e14  #: N/m, its position servo (kp·h²/m = 1e3 at h = 1e-4: lands on ctrl)


def mujoco_rollout_bench(steps: int = DEFAULT_STEPS, batch: int = 16, reps: int = DEFAULT_REPS,
                         threads: int | None = None) -> dict[str, Any]:
    """MuJoCo native contact: the Python step loop vs ``mujoco.rollout`` on a driver variant.

    Measures, side by side: the adapter's ``bare_loop`` (equality targets set from Python,
    one ``mj_step`` per call), the same loop on the rollout variant (ctrl set from Python),
    one ``rollout`` of that variant (the whole open-loop program in C), and a batch of
    ``batch`` rollouts (different ``gait.v0``) on ``threads`` threads. Also reports how far
    the variant's trajectory is from the adapter's (it is a different model: see
    :func:`_rollout_model_xml`).

    What it showed (README, Performance): the variant follows the adapter to ~1e-7 over a 2 s
    walk, but one rollout is only ~1.1x faster than a Python ``mj_step`` loop on the same
    variant, and slower than the adapter's own bare loop: in native mode the Python cost of a
    step (setting four targets) is ~1 µs of ~6, less than what the variant's four extra DOFs
    and actuators add to ``mj_step``. Its batch on several threads scales with the cores,
    which the worker processes of ``compare``/sweeps already give. The simpler variant,
    ``position`` actuators straight on the slides (no equalities), is not the same physics:
    the servo's implicit gain enters the discrete integrator's metric and with it the native
    contact's regulariser (2.4 cm of hip deviation after 2 s at kp = 1e9, slides 2.3e-5 m off).
    """
    import mujoco
    from mujoco import rollout

    from bipedbench.export.mjcf import SLIDES

    p = problem("mujoco", "native")
    adapter = p.cls(p.setup)
    xml = _rollout_model_xml(adapter.xml)
    adapter.close()
    dt = p.setup.dt
    targets_pos, targets_vel = p.program.arrays((np.arange(steps) + 1) * dt)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)

    def qposadr(name: str) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])

    walker_qadr = np.array([qposadr(n) for n in Q_NAMES])  # the MJCF joints are named so
    drv_qadr = np.array([qposadr(f"drv_{n}") for n in SLIDES])
    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "foot0")
    spec_dim = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def initial(q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        data.qpos[walker_qadr] = q0
        data.qvel[walker_qadr] = qd0
        data.qpos[drv_qadr] = q0[4:]
        data.qvel[drv_qadr] = qd0[4:]
        state = np.empty(mujoco.mj_stateSize(model, spec_dim))
        mujoco.mj_getState(model, data, state, spec_dim)
        return state

    ctrl = np.ascontiguousarray(targets_pos)  # actuator order = SLIDES = state order
    state0 = initial(p.q0, p.qd0)

    def python_variant() -> float:
        mujoco.mj_setState(model, data, state0, spec_dim)
        c = data.ctrl
        t0 = time.perf_counter()
        for n in range(steps):
            c[:] = ctrl[n]
            mujoco.mj_step(model, data)
        return time.perf_counter() - t0

    nthread = threads or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else (os.cpu_count() or 1))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    v0s = np.linspace(0.4, 0.6, batch)
    scen = load_scenario("level")
    init_batch = []
    for v0 in v0s:
        g = scen.with_overrides({"gait.v0": float(v0)})
        init_batch.append(initial(*initial_state(g.body, g.gait, g.ground, g.contact)))
    init_batch = np.array(init_batch)

    def one_rollout() -> tuple[float, np.ndarray]:
        t0 = time.perf_counter()
        state, _ = rollout.rollout(model, datas[0], state0[None], ctrl[None])
        return time.perf_counter() - t0, state

    def batch_rollout() -> float:
        t0 = time.perf_counter()
        rollout.rollout(model, datas, init_batch, ctrl[None])
        return time.perf_counter() - t0

    best = {"bare": math.inf, "python_variant": math.inf, "rollout": math.inf,
            "rollout_batch": math.inf}
    state = None
    for _ in range(max(1, reps)):
        best["bare"] = min(best["bare"], time_bare(p, steps)[0])
        best["python_variant"] = min(best["python_variant"], python_variant())
        wall, state = one_rollout()
        best["rollout"] = min(best["rollout"], wall)
        best["rollout_batch"] = min(best["rollout_batch"], batch_rollout())
    # the variant's trajectory against the adapter's (bare loop, same targets)
    ref = p.cls(p.setup)
    ref.set_state(p.q0, p.qd0)
    check_every = max(1, steps // 200)
    dev_q = 0.0
    dev_slide = 0.0
    nq_off = 1  # the FULLPHYSICS state starts with time
    for n in range(steps):
        ref._target[:] = targets_pos[n]
        mujoco.mj_step(ref.model, ref.data)
        if (n + 1) % check_every == 0 or n == steps - 1:
            q_ref = ref.get_state()[0]
            q_var = state[0, n, nq_off:nq_off + model.nq][walker_qadr]
            dev_q = max(dev_q, float(np.max(np.abs(q_var[:4] - q_ref[:4]))))
            dev_slide = max(dev_slide, float(np.max(np.abs(q_var[4:] - targets_pos[n]))))
    ref.close()
    return {
        "engine": "mujoco", "contact": "native", "steps": steps, "batch": batch,
        "threads": nthread,
        "bare_steps_per_s": steps / best["bare"],
        "python_variant_steps_per_s": steps / best["python_variant"],
        "rollout_steps_per_s": steps / best["rollout"],
        "rollout_batch_steps_per_s": batch * steps / best["rollout_batch"],
        "rollout_gain": best["bare"] / best["rollout"],
        "rollout_batch_gain": best["bare"] * batch / best["rollout_batch"],
        "variant_max_dev_hip_angles": dev_q,
        "variant_max_slide_error_m": dev_slide,
        "variant_foot_invweight0": float(model.body_invweight0[foot, 0]),
    }
