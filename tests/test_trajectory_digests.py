"""Behaviour pinned: every engine's 2 s level-gait trajectory, bit for bit.

Each engine and contact mode runs the `level` scenario as `bipedbench run` resolves it (the
stored gait, its orbit start and feedback), 2 s; the SHA-256 of the recorded t, q, qd and GRF
arrays must equal the digest pinned in ``data/trajectory_digests.json`` for that engine
version. A restructuring of the code must leave them unchanged. A pin taken with another engine
version is a visible skip. To pin again after a deliberate change of behaviour:

    BIPEDBENCH_PIN_DIGESTS=1 pytest tests/test_trajectory_digests.py
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from bipedbench.engines.base import CONTACT_MODES, mode_capability
from bipedbench.engines.registry import describe
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.scenario import resolve_scenario

from .conftest import engine_params

PINS = Path(__file__).parent / "data" / "trajectory_digests.json"
DURATION = 2.0  #: s
PIN = os.environ.get("BIPEDBENCH_PIN_DIGESTS") == "1"


def trajectory_digest(engine: str, contact: str) -> str:
    """SHA-256 of the recorded arrays of a DURATION s `level` run (t, q, qd, grf, float64)."""
    scen = resolve_scenario("level", [], engine, contact)
    rec = run(engine, scen, contact, duration=DURATION)
    h = hashlib.sha256()
    for a in (rec.t, rec.q, rec.qd, rec.grf):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def _pins() -> dict:
    return json.loads(PINS.read_text()) if PINS.is_file() else {}


@pytest.mark.parametrize("contact", CONTACT_MODES)
@pytest.mark.parametrize("engine", engine_params())
def test_level_trajectory_is_bit_identical_to_its_pin(engine, contact):
    info = describe(engine)
    if mode_capability(contact) not in info["capabilities"]:
        pytest.skip(f"{engine} has no {contact} contact")
    key, version = f"{engine}/{contact}", info["version"]
    digest = trajectory_digest(engine, contact)
    pins = _pins()
    if PIN:
        pins[key] = {"version": version, "sha256": digest}
        PINS.parent.mkdir(exist_ok=True)
        PINS.write_text(json.dumps(dict(sorted(pins.items())), indent=1) + "\n")
        return
    pin = pins.get(key)
    if pin is None:
        pytest.skip(f"no digest pinned for {key} (BIPEDBENCH_PIN_DIGESTS=1 pins it)")
    if pin["version"] != version:
        pytest.skip(f"{key} pinned with {pin['version']}, installed {version}")
    assert digest == pin["sha256"], f"{key}: the 2 s level trajectory changed"


def test_a_rerun_gives_the_same_digest():
    """The pins mean something only if a run is deterministic: the same run twice, one process."""
    assert trajectory_digest("mujoco", "shared") == trajectory_digest("mujoco", "shared")
