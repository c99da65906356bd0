"""Diagnostics of the stored orbits: why a walk leaves its orbit, noise floors, stable-orbit searches.

    python scripts/orbit_diagnostics.py walk ENGINE CONTACT [SCENARIO]
        the continuous walk from a stored orbit against the orbit, step by step (how the
        slide-lag start error of 3e-7 at step 2 was found; PyBullet native still shows 2e-5)
    python scripts/orbit_diagnostics.py noise ENGINE [SCENARIO]
        spread of the next step's stance rate over 8 random starts at 1e-9, 1e-7, 1e-5 m/s
        around the stored native orbit (DART ~3e-4 rad/s, pymunk ~1.5e-3 whatever the size:
        a noise floor; MuJoCo scales with the perturbation)
    python scripts/orbit_diagnostics.py veps V [ENGINE ...]
        the stable reference orbit (c = 1.7e4) re-solved at v_eps = V with T_step free, then
        in each ENGINE (shared contact, T_step free); largest |λ| of each
    python scripts/orbit_diagnostics.py native-path ENGINE N C1 T1
        ENGINE's native level orbit continued in N steps along (c, T_step) from the stored one
        to (C1, T1), e.g. ``mujoco 10 17000 1.0356``
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from bipedbench.analysis.orbit import solve_orbit
from bipedbench.analysis.stepmap import NS, StepMap, swap
from bipedbench.core.state import KNEE0
from bipedbench.scenarios.driver import run
from bipedbench.scenarios.gait_file import gait_path, gaits_dir, load_gait
from bipedbench.scenarios.scenario import load_scenario
from bipedbench.studies.tuning.tune import tune
from bipedbench.studies.tuning.tuned_gait import stored_orbit


def _stored(scenario: str, engine: str, contact: str):
    scen, info = load_gait(gait_path(scenario, engine, contact))
    return scen, info, StepMap(engine, scen, contact, dt=info.get("dt"))


def walk(engine: str, contact: str, scenario: str = "level", steps: int = 14) -> None:
    scen, info, mp = _stored(scenario, engine, contact)
    s_star = np.array(info["section"])
    rec = run(engine, scen, contact, dt=mp.dt, duration=steps * mp.T + mp.dt,
              initial=(np.array(info["q0"]), np.array(info["qd0"])), stop_on_fall=False,
              record_dt=mp.T)
    for k in range(1, len(rec.t)):
        s = mp.section(rec.q[k], rec.qd[k])
        s = swap(s) if k % 2 else s
        jp, jv, _ = mp.program(rec.t[k])
        print(f"step {k:2d}: max|s - s*| {np.abs(s - s_star).max():.2e}   slide lag "
              f"{np.abs(rec.qd[k, KNEE0:] - jv).max():.2e} m/s")


def noise(engine: str, scenario: str = "level") -> None:
    _, info, mp = _stored(scenario, engine, "native")
    s = np.array(info["section"])
    rng = np.random.default_rng(0)
    for scale in (1e-9, 1e-7, 1e-5):
        nxt = [mp.step(s + rng.standard_normal(NS) * scale).s_next[5] for _ in range(8)]
        print(f"{engine} {scenario}: starts ±{scale:g} -> next stance rate spread "
              f"{np.ptp(nxt):.2e} rad/s (gain {np.ptp(nxt) / scale:.3g})")


def veps(v_eps: float, engines: list[str]) -> None:
    scen, info = load_gait(gaits_dir() / "stable-level-reference-shared.toml", load_scenario("level"))
    scen = replace(scen, contact=replace(scen.contact, v_eps=v_eps))
    o = solve_orbit(StepMap("reference", scen, "shared"), np.array(info["section"]),
                    free=("T_step",), tol=1e-10, max_iter=30)
    print(f"reference, v_eps {v_eps}: residual {o.residual:.1e}, max|λ| {o.max_multiplier:.3g}, "
          f"T_step {o.gait.T_step:.5f} s", flush=True)
    for eng in engines:
        r = tune(eng, replace(scen, gait=o.gait), "shared", seed=o, verbose=False,
                 engine_free=("T_step",))
        print(f"{eng}: residual {r.orbit.residual:.1e}, max|λ| {r.orbit.max_multiplier:.3g}, "
              f"{r.steps_walked} steps", flush=True)


def native_path(engine: str, n: int, c1: float, t1: float) -> None:
    scen, info = load_gait(gait_path("level", engine, "native"))
    prev = stored_orbit(scen, info)
    c0, t0 = scen.contact.c, scen.gait.T_step
    for i in range(1, n + 1):
        c, t = c0 + i / n * (c1 - c0), t0 + i / n * (t1 - t0)
        r = tune(engine, load_scenario("level"), "native",
                 seed=replace(prev, gait=replace(prev.gait, T_step=t)),
                 contact_overrides={"c": c}, verbose=False)
        print(f"c {c:.0f} N s/m, T_step {t:.5f} s: residual {r.orbit.residual:.1e}, max|λ| "
              f"{r.orbit.max_multiplier:.3g}, {r.steps_walked} steps", flush=True)
        if r.orbit.residual > 1e-8:
            break
        prev = r.orbit


def main(argv: list[str]) -> None:
    cmd, args = argv[0], argv[1:]
    if cmd == "walk":
        walk(*args[:3])
    elif cmd == "noise":
        noise(*args[:2])
    elif cmd == "veps":
        veps(float(args[0]), args[1:])
    elif cmd == "native-path":
        native_path(args[0], int(args[1]), float(args[2]), float(args[3]))
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:] or ["help"])
