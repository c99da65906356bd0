"""The speed benchmark's plumbing and the hot paths it measures (fast; no timed assertions).

Speed targets are measured by ``bipedbench bench`` side by side in one run, not asserted
here; these tests check that the benchmark prints its fields and that the fast paths it
relies on (the adapters' ``bare_loop`` and ``foot_state_flat``) do exactly the driver's work.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bipedbench.app.bench_harness import problem
from bipedbench.app.cli import main
from bipedbench.engines.base import Capability
from bipedbench.engines.registry import describe, get_engine
from bipedbench.scenarios.driver import simulate
from tests.conftest import engine_params

ROW_KEYS = {"engine", "contact", "version", "steps", "harness_steps_per_s", "bare_steps_per_s",
            "ratio", "ratio_cpu", "status", "note"}


def _stepped(name: str) -> bool:
    info = describe(name)
    return info["available"] and Capability.CONTINUOUS not in get_engine(name).capabilities


STEPPED = [p for p in engine_params() if _stepped(p.values[0])]


@pytest.mark.slow  # two engines' harness, bare and mj_step loops, and the reference solvers (~30 s)
def test_bench_json_prints_the_fields(capsys):
    assert main(["bench", "--engines", "reference,mujoco", "--contact", "shared,native",
                 "--steps", "300", "--reps", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"machine", "steps", "reps", "ratio_aim", "engines", "wall_s"} <= set(out)
    rows = {(r["engine"], r["contact"]): r for r in out["engines"]}
    assert set(rows) == {("reference", "shared"), ("reference", "native"),
                         ("mujoco", "shared"), ("mujoco", "native")}
    for row in rows.values():
        assert ROW_KEYS <= set(row)
    ref = rows["reference", "shared"]
    assert ref["harness_steps_per_s"] > 0 and ref["bare_steps_per_s"] is None
    assert ref["ratio"] is None and "no bare loop" in ref["note"]
    assert rows["reference", "native"]["harness_steps_per_s"] is None
    for contact in ("shared", "native"):
        mj = rows["mujoco", contact]
        assert mj["harness_steps_per_s"] > 0 and mj["bare_steps_per_s"] > 0
        assert mj["ratio"] == pytest.approx(mj["bare_steps_per_s"] / mj["harness_steps_per_s"])
        assert mj["status"] == "walking"


@pytest.mark.slow  # a short bench of every engine
def test_bench_table_says_n_a(capsys):
    assert main(["bench", "--engines", "reference", "--contact", "shared", "--steps", "200",
                 "--reps", "1"]) == 0
    text = capsys.readouterr().out
    assert "n/a" in text and "ratio" in text


def test_bench_rejects_bad_steps(capsys):
    assert main(["bench", "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err


@pytest.mark.parametrize("overrides", [[], ["contact.touchdown='ahead'"]], ids=["law", "ahead"])
@pytest.mark.parametrize("contact", ["shared", "native"])
@pytest.mark.parametrize("engine", STEPPED)
def test_bare_loop_does_the_drivers_work(engine, contact, overrides):
    """bare_loop ends bit for bit where the driver's loop is at the same step."""
    cls = get_engine(engine)
    if not hasattr(cls, "bare_loop"):
        pytest.skip(f"{engine} has no bare_loop")
    if overrides and contact != "shared":
        pytest.skip("the touchdown rule is part of the shared law")
    p = problem(engine, contact)
    if overrides:
        from bipedbench.scenarios.scenario import load_scenario

        c = load_scenario("level", overrides).contact
        p.setup = type(p.setup)(p.setup.spec, p.setup.ground, c, contact, p.setup.dt)
    n = 600  # a multiple of the sampling: the driver has a sample at that step
    sim = simulate(p.cls, p.setup, p.program, p.q0, p.qd0, (n + 20) * p.setup.dt, False, p.every)
    adapter = p.cls(p.setup)
    try:
        adapter.set_state(p.q0, p.qd0)
        tp, tv = p.program.arrays((np.arange(n) + 1) * p.setup.dt)
        adapter.bare_loop(n, tp, tv)
        q, qd = adapter.get_state()
    finally:
        adapter.close()
    np.testing.assert_array_equal(q, sim.q[n // p.every])
    np.testing.assert_array_equal(qd, sim.qd[n // p.every])


@pytest.mark.parametrize("engine", STEPPED)
def test_foot_state_flat_is_foot_state(engine):
    cls = get_engine(engine)
    if not hasattr(cls, "foot_state_flat"):
        pytest.skip(f"{engine} has no foot_state_flat")
    p = problem(engine, "shared")
    adapter = p.cls(p.setup)
    try:
        adapter.set_state(p.q0, p.qd0)
        tp, tv = p.program.arrays((np.arange(50) + 1) * p.setup.dt)
        for n in range(50):
            pos, vel = adapter.foot_state()
            flat = adapter.foot_state_flat()
            assert all(type(v) is float for v in flat)
            np.testing.assert_array_equal(np.array(flat), np.concatenate([pos.ravel(), vel.ravel()]))
            adapter.step(tp[n], tv[n], np.array([[0.0, 300.0], [0.0, 0.0]]))
    finally:
        adapter.close()


@pytest.mark.parametrize("engine", STEPPED)
def test_driver_fast_path_is_bit_identical(engine):
    """The driver's foot_state_flat path and its foot_state path record the same run."""
    cls = get_engine(engine)
    if not hasattr(cls, "foot_state_flat"):
        pytest.skip(f"{engine} has no foot_state_flat")
    def foot_state(self):  # the arrays, without letting the driver see foot_state_flat
        out = np.array(cls.foot_state_flat(self)).reshape(2, 2, 2)
        return out[0], out[1]

    slow = type(f"{cls.__name__}Arrays", (cls,), {"foot_state_flat": None,
                                                   "foot_state": foot_state})
    p = problem(engine, "shared")
    a = simulate(cls, p.setup, p.program, p.q0, p.qd0, 0.2, True, p.every)
    b = simulate(slow, p.setup, p.program, p.q0, p.qd0, 0.2, True, p.every)
    assert a.status == b.status == "walking"
    for x, y in ((a.q, b.q), (a.qd, b.qd), (a.grf, b.grf), (a.joint_force, b.joint_force)):
        np.testing.assert_array_equal(x, y)
