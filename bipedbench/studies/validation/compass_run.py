"""The compass gait's own fields of a recorded run (``bipedbench run --scenario compass-gait``).

Every heel strike of a steady step (:mod:`bipedbench.reports.steps`) is measured as
:class:`bipedbench.studies.validation.compass_map.EngineCompassMap` measures it on its section: the impact
ends when the landing foot's ground-normal velocity has decayed to ``IMPACT_END`` of its value
at touchdown (linear between the recording's samples), and the post-impact rates (trailing
leg, landing leg) are the effective ones: the state ``EFFECTIVE_AFTER`` s after the touchdown
carried back to it by the rigid model's swing flow. The fields are medians over the steady
steps with their interquartile range (``_spread``), like the headline metrics.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bipedbench.core.state import ANKLE0, KNEE0, PHI0, X, Z
from bipedbench.reports.metrics import analyze
from bipedbench.scenarios.recording import Recording
from bipedbench.studies.validation.compass_map import EFFECTIVE_AFTER, IMPACT_END, effective_post_rates
from bipedbench.studies.validation.rigid_compass import RigidCompass

#: field -> index in the per-impact tuple of :func:`impact_measures`
FIELDS = {"post_impact_phid_trailing_rad_s": 0, "post_impact_phid_landing_rad_s": 1,
          "impact_duration_s": 2}


def foot_normal_velocity(rec: Recording, leg: int) -> np.ndarray:
    """(n,) m/s, the foot's velocity along the ground normal (+ out of the ground) per sample."""
    q, qd = rec.q, rec.qd
    phi, phid = q[:, PHI0 + leg], qd[:, PHI0 + leg]
    s = rec.scenario.body.foot_offset + q[:, KNEE0 + leg] + q[:, ANKLE0 + leg]
    sd = qd[:, KNEE0 + leg] + qd[:, ANKLE0 + leg]
    vx = qd[:, X] + sd * np.sin(phi) + s * np.cos(phi) * phid
    vz = qd[:, Z] - sd * np.cos(phi) + s * np.sin(phi) * phid
    nx, nz = rec.scenario.ground.normal
    return vx * nx + vz * nz


def impact_measures(rec: Recording, t_td: float, leg: int, vn: np.ndarray, model: RigidCompass
                    ) -> tuple[float, float, float] | None:
    """(φ̇ trailing rad/s, φ̇ landing rad/s, impact duration s) of the heel strike of ``leg``
    touching down at ``t_td`` s; ``vn`` its :func:`foot_normal_velocity`, ``model`` the rigid
    model of the run's spec. None when the impact does not end inside the recording."""
    i0 = int(np.searchsorted(rec.t, t_td, side="right"))
    j = int(np.searchsorted(rec.t, t_td + EFFECTIVE_AFTER))
    if i0 < 1 or j >= len(rec.t):
        return None
    floor = -IMPACT_END * abs(vn[i0 - 1])
    done = np.nonzero(vn[i0:] >= floor)[0]
    if not len(done):
        return None
    i = i0 + int(done[0])
    w = (floor - vn[i - 1]) / (vn[i] - vn[i - 1]) if i > i0 and vn[i] != vn[i - 1] else 1.0
    w = min(max(w, 0.0), 1.0)
    t_end = rec.t[i - 1] + w * (rec.t[i] - rec.t[i - 1])
    trailing, landing = effective_post_rates(model, float(rec.t[j] - t_td), rec.q[j], rec.qd[j], leg)
    return trailing, landing, float(max(t_end - t_td, 0.0))


def run_fields(rec: Recording) -> dict[str, Any]:
    """The compass fields of a run: post-impact rates (rad/s) and impact duration (s), each the
    median over the steady steps with its ``_spread``; None when there is no steady step."""
    table = analyze(rec)[1]
    steady = table[table["phase"] == "steady"]
    vn = [foot_normal_velocity(rec, leg) for leg in (0, 1)]
    model = RigidCompass.from_spec(rec.scenario.body, rec.scenario.ground.slope)
    found = [impact_measures(rec, float(t), int(f), vn[int(f)], model)
             for t, f in zip(steady["t_touchdown_s"], steady["foot"], strict=True)]
    values = np.array([m for m in found if m is not None], float).reshape(-1, len(FIELDS))
    out: dict[str, Any] = {}
    for name, j in FIELDS.items():
        v = values[:, j]
        q25, q50, q75 = np.percentile(v, [25, 50, 75]) if len(v) else (math.nan,) * 3
        out[name] = float(q50) if len(v) else None
        out[f"{name}_spread"] = float(q75 - q25) if len(v) else None
    return out
