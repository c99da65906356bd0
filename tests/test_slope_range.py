"""Fig. 7 over the whole slope range: the pseudo-arclength continuation, the stored slope
family, and the slope sweep's rule that every point has a value or a stated reason."""

import math

import numpy as np
import pytest

from bipedbench.studies.tuning.family import continue_arclength, folds


def _cubic(Z: np.ndarray) -> np.ndarray:
    """x³ − x − λ = 0: an S-shaped branch λ(x) with folds at x = ±1/√3, λ = ∓2/(3√3)."""
    return Z[:, :1] ** 3 - Z[:, :1] - Z[:, 1:2]


def test_arclength_passes_both_folds_of_an_s_curve():
    pts, why = continue_arclength(_cubic, np.array([2.0, 6.0]), np.ones(2), 0.1, 1e-4, 0.5,
                                  stop=lambda z: False, tol=1e-10, bounds=(-6.0, 6.0))
    assert why == "reached the bound -6.000"
    assert pts[-1].z[-1] == pytest.approx(-6.0) and pts[-1].z[0] == pytest.approx(-2.0)
    assert all(p.residual < 1e-10 for p in pts)
    located = folds(pts, np.ones(2))
    assert len(located) == 2
    x0, lam0 = 1 / math.sqrt(3), 2 / (3 * math.sqrt(3))
    for f, sign in zip(located, (1, -1), strict=True):
        assert f["z"][0] == pytest.approx(sign * x0, abs=0.02)
        assert f["z"][1] == pytest.approx(-sign * lam0, abs=0.005)


def test_arclength_ends_at_a_corner():
    """x = |λ|: the tangent turns by 90° at λ = 0, however small the step; the branch ends
    there instead of jumping."""
    def F(Z: np.ndarray) -> np.ndarray:
        return Z[:, :1] - np.abs(Z[:, 1:2])

    pts, why = continue_arclength(F, np.array([1.0, 1.0]), np.ones(2), 0.1, 1e-3, 0.2,
                                  stop=lambda z: False, tol=1e-10, bounds=(-1.0, 1.0))
    assert why.startswith("no step")
    assert 0.0 <= pts[-1].z[-1] < 0.01


def _family():
    from bipedbench.studies.tuning.family import stored_family

    family = stored_family()
    assert family is not None, "no stored slope family (python -m bipedbench.studies.tuning.family)"
    return family


def test_stored_family_is_one_branch_through_its_fold():
    family = _family()
    rows = family["rows"]
    assert family["method"] == "pseudo-arclength"
    assert rows[0]["slope"] == 0.2 and len(rows) >= 20
    assert all(r["residual"] < 1e-8 and r["converged"] for r in rows)
    assert all(r["T_step"] == family["T_step"] for r in rows)  # held; A and α solved for
    arc = [r["arclength"] for r in rows]
    assert arc == sorted(arc)
    # one fold, at the lowest slope of the branch: no orbit of this family below it
    (fold,) = family["folds"]
    low = min(r["slope"] for r in rows)
    assert fold["slope"] == pytest.approx(low, abs=2e-4)
    assert 0.09 < low < 0.1
    # before the fold the swing foot lands once; after it, it scuffs first
    i = min(range(len(rows)), key=lambda k: rows[k]["slope"])
    assert all(len(r["swing_contacts_s"]) == 1 for r in rows[: i - 3])
    assert all(len(r["swing_contacts_s"]) == 2 for r in rows[i + 1:])
    assert family["end"].startswith("no step")


@pytest.mark.parametrize("which", ["clean", "fold", "scuffing"])
def test_stored_family_rows_satisfy_their_residual(which):
    from bipedbench.analysis.stepmap import NS
    from bipedbench.studies.tuning.family import FREE, family_scenario, slope_residual

    family = _family()
    rows = family["rows"]
    i = min(range(len(rows)), key=lambda k: rows[k]["slope"])
    row = {"clean": rows[5], "fold": rows[i], "scuffing": rows[-1]}[which]
    scen, _ = family_scenario()
    assert FREE == ("A",) and scen.gait.T_step == family["T_step"]
    z = np.array([*row["section"], row["A"], row["slope"]])
    r = slope_residual(scen, family["step_length_m"])(z[None, :])[0]
    assert len(r) == NS + 1 and np.max(np.abs(r)) < 1e-7


def test_sweep_slope_gives_every_point_a_value_or_a_reason(monkeypatch):
    """With the basic motion stubbed (no landing downhill), each of the 9 points is a row
    with A and T_step or with the reason as its label; the family follows in arclength
    order."""
    import bipedbench.studies.tuning.basic_motion as bm
    from bipedbench.studies.sweeps import run_sweep

    def fake(spec, theta, slope, contact=None):
        if slope < 0:
            raise RuntimeError("no symmetric landing: stub")
        return {"A": 0.01, "T_step": 1.0, "how": {"launch_speed_mps": 1.0,
                                                  "landing_swing_angle_rad": theta,
                                                  "landing_stance_angle_rad": -theta}}

    monkeypatch.setattr(bm, "nominal_gait", fake)
    result = run_sweep("slope", points=9, workers=1)
    basic = [r for r in result["rows"] if r["engine"] == "basic motion"]
    assert [round(r["slope"], 3) for r in basic] == [round(a, 3) for a in np.linspace(-.2, .2, 9)]
    for r in basic:
        assert (r["A"] is not None and r["T_step"] is not None) or r["label"]
    assert [r["label"] for r in basic if r["A"] is None] == ["no symmetric landing: stub"] * 4
    fam = [r for r in result["rows"] if r["engine"] == "tuned family (reference)"]
    assert [r["arclength"] for r in fam] == sorted(r["arclength"] for r in fam)
    assert "max_multiplier" in result["y"]


@pytest.mark.slow
def test_basic_motion_lands_symmetrically_over_the_whole_range():
    """The basic motion at θ = 0.27 (knees on) has a symmetric landing at −0.2, 0 and 0.2 rad
    (about 2 min)."""
    from bipedbench.core.spec import BipedSpec
    from bipedbench.studies.tuning.basic_motion import nominal_gait

    for alpha in (-0.2, 0.0, 0.2):
        n = nominal_gait(BipedSpec(), 0.27, alpha)
        assert abs(n["how"]["landing_swing_angle_rad"] - 0.27) < 1e-3
        assert 0.5 < n["T_step"] < 2.0 and 0 <= n["A"] < 0.05


def test_basic_motion_knee_program_swaps_the_leg_lengths_over_the_swing():
    """The basic motion's knee program (paper §4.1): uphill the front leg is shortest at the
    launch and longest one swing later, the rear the reverse; both feet start on the slope."""
    from bipedbench.core.spec import BipedSpec, Ground
    from bipedbench.scenarios.gait import JointProgram
    from bipedbench.studies.tuning.basic_motion import knee_gait

    spec, ground = BipedSpec(), Ground(slope=0.2)
    prog = JointProgram(knee_gait(0.27, 0.2, 0.8), spec, ground)
    x = 2 * spec.foot_offset * math.tan(0.27) * math.tan(0.2)
    k0, _, _ = prog(0.0)
    k1, _, _ = prog(0.8)
    assert k0[:2] == pytest.approx([-x / 2, x / 2]) and k1[:2] == pytest.approx([x / 2, -x / 2])
    # both feet on the ground line at legs ±θ: the rear is longer by ≈ x
    hip = np.array([-(spec.foot_offset + k0[0]) * math.sin(0.27),
                    (spec.foot_offset + k0[0]) * math.cos(0.27)])
    rear = hip + (spec.foot_offset + k0[1]) * np.array([-math.sin(0.27), -math.cos(0.27)])
    nx, nz = ground.normal
    assert abs(rear @ np.array([nx, nz])) < 0.01 * x
    assert knee_gait(0.27, 0.0, 0.8).knee is False
