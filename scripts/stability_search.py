"""Search for a stable periodic orbit of the level gait (beyond the paper).

Continues the tuned level orbit of the reference (bipedbench/scenarios/data/gaits/
level-reference-shared.toml) in the shared law's damping c, re-solving the orbit by
Levenberg–Marquardt shooting with T_step free at each value and printing its Floquet
multipliers; then walks 120 s from the last orbit in mujoco and the reference. Measured here:

    c = 1.0e4  residual 1.3e-11  max|λ| 6.64  (the shipped gait)
    c = 1.3e4  residual 4.5e-12  max|λ| 3.73
    c = 1.5e4  residual 2.9e-11  max|λ| 0.68  (stable)
    c = 1.7e4  residual 3.6e-13  max|λ| 0.64  (stable): the reference walks 116 steps in 120 s

Run: python scripts/stability_search.py  (about 10 minutes on 2 cores); writes stable.json.
"""
import json
import time
from dataclasses import asdict, replace

import numpy as np

from bipedbench.analysis.orbit import solve_orbit
from bipedbench.analysis.stepmap import StepMap
from bipedbench.reports.metrics import compute_metrics
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait_file import gait_path, load_gait

scen, orbit0 = load_gait(gait_path("level", "reference", "shared"))
s = np.array(orbit0["section"])
for c in (1.3e4, 1.5e4, 1.7e4):
    scen = replace(scen, contact=replace(scen.contact, c=c))
    mp = StepMap("reference", scen, "shared")
    o = solve_orbit(mp, s, free=("T_step",), tol=1e-10, max_iter=30)
    print(json.dumps({"c": c, "residual": o.residual, "converged": o.converged,
                      "mult": [abs(m) for m in o.multipliers][:3], "T": o.gait.T_step}), flush=True)
    s, scen = o.s, replace(scen, gait=o.gait)
q0, qd0 = mp.state(s)
json.dump({"c": c, "gait": asdict(scen.gait), "q0": q0.tolist(), "qd0": qd0.tolist(),
           "section": s.tolist(), "residual": o.residual,
           "multipliers": [[m.real, m.imag] for m in o.multipliers]}, open("stable.json", "w"))
for eng in ("mujoco", "reference"):
    t0 = time.time()
    rec = run(eng, replace(scen, duration=120.0), "shared", initial=(q0, qd0))
    m = compute_metrics(rec)
    print(json.dumps({"engine": eng, "status": m["status"], "steps": m["steps_total"], "sim_s": rec.sim_s,
                      "wall": time.time() - t0, "reason": m["reason"]}), flush=True)
