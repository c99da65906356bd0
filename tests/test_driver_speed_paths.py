"""The stepped driver's plain-float fast path (``FlatStep``) and the bench's breakdown of a row
above the aim (fast; no timed assertions)."""

from __future__ import annotations

import numpy as np
import pytest

from bipedbench.app.bench import why_above_aim
from bipedbench.app.bench_harness import STAGES, breakdown, problem
from bipedbench.engines.base import FlatStep
from bipedbench.engines.registry import describe, get_engine
from bipedbench.scenarios.driver import simulate
from bipedbench.scenarios.scenario import load_scenario

FLAT = [e for e in ("dart", "pymunk") if describe(e)["available"]]


def _arrays_only(cls: type) -> type:
    """An adapter class wrapping ``cls`` without its FlatStep methods: the driver takes the
    array path (``step``, ``foot_grf``) of the same engine."""

    def __init__(self, setup):
        self._inner = cls(setup)

    def __getattr__(self, name):
        if name in ("step_flat", "foot_grf_flat"):
            raise AttributeError(name)
        return getattr(self._inner, name)

    return type(f"{cls.__name__}Arrays", (), {"name": cls.name, "capabilities": cls.capabilities,
                                              "__init__": __init__, "__getattr__": __getattr__})


@pytest.mark.parametrize("overrides", [[], ["contact.touchdown='ahead'"]], ids=["law", "ahead"])
@pytest.mark.parametrize("contact", ["shared", "native"])
@pytest.mark.parametrize("engine", FLAT)
def test_flat_step_records_the_array_run(engine, contact, overrides):
    """Every recorded array, the force extremes and the contact events: bit for bit."""
    if overrides and contact != "shared":
        pytest.skip("the touchdown rule is part of the shared law")
    cls = get_engine(engine)
    assert isinstance(cls.__new__(cls), FlatStep)
    slow = _arrays_only(cls)
    p = problem(engine, contact)
    setup = p.setup
    if overrides:
        c = load_scenario("level", overrides).contact
        setup = type(setup)(setup.spec, setup.ground, c, contact, setup.dt)
    duration = 0.2537  # not a whole number of samples: a shorter last window
    a = simulate(cls, setup, p.program, p.q0, p.qd0, duration, True, p.every)
    b = simulate(slow, setup, p.program, p.q0, p.qd0, duration, True, p.every)
    probe = slow(setup)
    assert not isinstance(probe, FlatStep)
    probe.close()
    assert a.status == b.status and a.status != "failed", (a.reason, b.reason)
    for x, y in ((a.t, b.t), (a.q, b.q), (a.qd, b.qd), (a.grf, b.grf),
                 (a.joint_force, b.joint_force), (a.detail.n_max, b.detail.n_max),
                 (a.detail.n_min, b.detail.n_min), (a.detail.z_max, b.detail.z_max),
                 (a.detail.z_min, b.detail.z_min), (a.detail.events, b.detail.events)):
        assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize("contact", ["shared", "native"])
@pytest.mark.parametrize("engine", FLAT)
def test_foot_grf_flat_is_foot_grf(engine, contact):
    p = problem(engine, contact)
    adapter = p.cls(p.setup)
    try:
        adapter.set_state(p.q0, p.qd0)
        tp, tv = p.program.arrays((np.arange(300) + 1) * p.setup.dt)
        forces = np.array([[1.5, 300.0], [-2.0, 40.0]]) if contact == "shared" else None
        for n in range(300):
            adapter.step(tp[n], tv[n], forces)
            flat = adapter.foot_grf_flat()
            assert len(flat) == 4 and all(type(v) is float for v in flat)
            grf = adapter.foot_grf()
            assert grf.shape == (2, 2) and np.array(flat).tobytes() == grf.ravel().tobytes()
    finally:
        adapter.close()


def test_breakdown_adds_up_to_the_harness_beyond_bare():
    b = breakdown(problem(FLAT[0] if FLAT else "mujoco", "native"), 200, 1)
    assert set(b) == {*STAGES, "total", "bare"}
    assert b["bare"] > 0
    assert sum(b[name] for name in STAGES) == pytest.approx(b["total"])
    text = why_above_aim({"engine": "dart", "contact": "native", "breakdown_us": b})
    assert text.startswith(f"+{b['total']:.1f} µs/step") and all(name in text for name in STAGES)
