"""Fast checks of the MJX plugin (the full suite is ``bipedbench check-engine mjx``).

Compiling a jitted MJX step takes ~10 s on CPU: each compiled function is cached in module
scope by the plugin, so the tests share them.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco.mjx")

from bipedbench.app.cli import main  # noqa: E402
from bipedbench.app.conformance import check_roundtrip, stance_state  # noqa: E402
from bipedbench.core.contact import ContactLaw  # noqa: E402
from bipedbench.core.spec import BipedSpec, ContactParams, Ground  # noqa: E402
from bipedbench.core.state import foot_kinematics  # noqa: E402
from bipedbench.engines.base import SimSetup  # noqa: E402
from bipedbench.engines.registry import get_engine  # noqa: E402
from bipedbench.scenarios.driver import BatchRollout, run  # noqa: E402
from bipedbench.scenarios.scenario import resolve_scenario  # noqa: E402
from bipedbench.studies.robustness import OUTCOMES, classify, run_batch_slice  # noqa: E402

from bipedbench_mjx.adapter import MjxEngine  # noqa: E402
from bipedbench_mjx.agreement import measure  # noqa: E402
from bipedbench_mjx.law import feet, make_law  # noqa: E402

SPEC = BipedSpec()


def test_engines_json_lists_mjx_with_its_native_mapping(capsys):
    assert main(["engines", "--json"]) == 0
    info = {i["name"]: i for i in json.loads(capsys.readouterr().out)}["mjx"]
    assert info["available"], info["reason"]
    assert info["source"] == "bipedbench-mjx"
    assert info["target"] == "bipedbench_mjx.adapter:MjxEngine"
    mapping = {m["parameter"]: m["expressed"] for m in info["native_contact"]}
    assert mapping == {"k": True, "c": True, "mu": True, "v_eps": False, "restitution": True,
                       "law": False}
    assert get_engine("mjx") is MjxEngine and isinstance(MjxEngine, BatchRollout)


def test_state_roundtrip_and_feet():
    """The suite's round trip, and the feet of a double stance (foot_state_flat, the driver's
    fast path) as bipedbench.core.state computes them."""
    assert [r.status for r in check_roundtrip(MjxEngine, "shared")] == ["pass"]
    q, qd = stance_state(SPEC, ContactParams())
    qd[[0, 2, 7]] = 0.3, -0.7, 0.05
    eng = MjxEngine(SimSetup(SPEC, Ground(), ContactParams(), "shared"))
    eng.set_state(q, qd)
    pos, vel = foot_kinematics(q, qd, SPEC.foot_offset)
    np.testing.assert_array_equal(np.array(eng.foot_state()), np.array([pos, vel]))


@pytest.mark.parametrize("params", [ContactParams(), ContactParams(law="hunt-crossley")])
def test_jax_law_is_the_shared_law(params):
    """The JAX port gives ContactLaw.force's numbers on feet in and out of contact, sliding and
    lifting, on a slope."""
    ground = Ground(slope=0.1)
    law, jax_law = ContactLaw(params, ground), make_law(params, ground)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(0, [0.1, 0.005, 0.3, 0.3, 0.01, 0.01, 0.02, 0.02]) + [0, 0.95, 0, 0, 0, 0, 0, 0]
        qd = rng.normal(0, [0.5, 0.3, 1.0, 1.0, 0.05, 0.05, 0.2, 0.2])
        pos, vel = foot_kinematics(q, qd, SPEC.foot_offset)
        jpos, jvel = feet(q, qd, SPEC.foot_offset)
        np.testing.assert_allclose(np.asarray(jpos), pos, atol=1e-15)
        np.testing.assert_allclose(np.asarray(jvel), vel, atol=1e-15)
        f, fn, _ = jax_law(pos, vel)
        for i in (0, 1):
            fx, fz, n = law.force(*pos[i], *vel[i], i)
            np.testing.assert_allclose(np.asarray(f)[i], (fx, fz), rtol=1e-12, atol=1e-9)
            assert math.isclose(float(fn[i]), n, rel_tol=1e-12, abs_tol=1e-9)


def test_agreement_with_the_reference_and_mujoco():
    """The conformance bound: MJX shared vs the reference ≤ 1 mm / 1 mrad over the first second of
    the foundation gait; MJX vs MuJoCo (Euler vs MuJoCo's discrete integrator) an order closer;
    MJX vs MuJoCo's C code on the same Euler model identical to 1e-12 through the first stance
    (they part after the heel strike at 0.197 s, where rounding grows)."""
    a = measure()
    assert a.mjx_ref[0] <= 1e-3 and a.mjx_ref[1] <= 1e-3, a
    assert a.mjx_mujoco[0] <= 1e-4 and a.mjx_mujoco[1] <= 1e-4, a
    assert a.split_euler_s > 0.19, a


def test_batched_slice_is_the_per_run_path():
    """Three basin-like starts as one vmap-ed rollout give the per-run driver's recordings and
    classification (same fields and outcomes; the numbers to rounding: the batch evaluates the
    shared law in JAX, the driver in Python)."""
    scen = resolve_scenario("level", None, "mjx", "shared")
    q0, qd0 = np.array(scen.initial.q), np.array(scen.initial.qd)
    starts = []
    for dxd, dphi1d in ((0.0, 0.0), (0.02, 0.0), (0.0, 12.0)):  # the last swings over: falls
        qd = qd0.copy()
        qd[0] += dxd
        qd[3] += dphi1d
        starts.append((q0, qd))
    duration = 0.3
    rows = run_batch_slice("mjx", scen, "shared", duration, starts, 1)
    batch = MjxEngine.run_batch(scen, "shared", duration, starts)
    for rec, row, start in zip(batch, rows, starts, strict=True):
        single = run("mjx", scen, "shared", duration=duration, initial=start)
        assert rec.status == single.status and rec.reason == single.reason
        assert rec.q.shape == single.q.shape and rec.detail.events.shape == single.detail.events.shape
        if rec.status == "walking":  # a falling foot scuffs: tanh friction magnifies rounding
            np.testing.assert_allclose(rec.q, single.q, atol=1e-9)
            np.testing.assert_allclose(rec.grf, single.grf, atol=1e-6)
            np.testing.assert_allclose(rec.joint_force, single.joint_force, atol=1e-6)
            np.testing.assert_allclose(rec.detail.events, single.detail.events, atol=1e-9)
            for name in ("n_max", "n_min", "z_max", "z_min"):
                np.testing.assert_allclose(getattr(rec.detail, name), getattr(single.detail, name),
                                           atol=1e-6)
        expect = classify(single, 1)
        assert row.keys() == expect.keys() and row["outcome"] in OUTCOMES
        assert {k: v for k, v in row.items() if k != "wall_s"} == \
            {k: v for k, v in expect.items() if k != "wall_s"}
    assert [r.status for r in batch] == ["walking", "walking", "fell"]
    assert len(batch[2].t) < len(batch[0].t)


def test_check_engine_mjx_passes_every_supported_check():
    """The whole conformance suite, as a user runs it, in its own process (JAX's threads must
    not be forked by the harness's workers): ``bipedbench check-engine mjx`` (~5 min on 2 cores)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "bipedbench.app.cli", "check-engine", "mjx"],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
