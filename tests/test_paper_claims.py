"""The report's judgement of the paper's four conclusions (bipedbench.reports.paper)."""

from bipedbench.reports.html import render
from bipedbench.reports.paper import Entry, claims, level_trials, verdict

HUMAN = {"theta_td_rad": 0.325, "double_support_fraction": 0.19, "grf_impact_bw": 1.6,
         "grf_loading_bw": 1.2, "grf_valley_bw": 0.7, "grf_pushoff_bw": 1.1, "bounces_per_step": 0.0}


def row(engine: str, scenario: str = "level", contact: str = "shared", slope: float = 0.0,
        **metrics) -> dict:
    return {"engine": engine, "scenario": scenario, "contact": contact, "slope": slope,
            "status": "walking", "metrics_null_reason": None, **HUMAN, **metrics}


def by_claim(rows, sweeps=None, family=None) -> dict:
    return {c["claim"].split(" (")[0]: c for c in claims(rows, sweeps, family)}


def test_a_human_like_trial_reproduces_the_first_three_claims():
    got = by_claim([row("reference"), row("mujoco")])
    for name in ("step length of the most stable walk", "double support", "floor reaction force"):
        assert got[name]["verdict"] == "reproduced", got[name]
        assert [e.who for e in got[name]["entries"]] == ["reference · level · shared",
                                                         "mujoco · level · shared"]


def test_each_miss_is_named_with_its_number():
    got = by_claim([row("reference", theta_td_rad=0.284, double_support_fraction=0.13,
                        grf_impact_bw=4.98, bounces_per_step=2.0, grf_valley_bw=0.55)])
    theta = got["step length of the most stable walk"]["entries"][0]
    assert (theta.ours, theta.verdict, theta.why) == ("0.284 rad", "not reproduced",
                                                      "outside 0.29–0.35 rad")
    assert got["double support"]["entries"][0].why == "outside 15–25 %"
    grf = got["floor reaction force"]["entries"][0]
    assert "2 bounces per step" in grf.why and "impact 4.98 BW (human ≤ 2)" in grf.why
    assert "valley 0.55 BW (human 0.6–0.9)" in grf.why and "loading" not in grf.why


def test_only_level_trials_count_and_a_fall_is_not_measured():
    rows = [row("reference"), row("mujoco", "slope", slope=0.2, theta_td_rad=0.1),
            {**row("dart"), "status": "fell", "theta_td_rad": None,
             "metrics_null_reason": "no steady step: fell after 2 transient steps"},
            {"engine": "ghost", "scenario": None, "contact": None, "status": "unavailable"}]
    assert [r["engine"] for r in level_trials(rows)] == ["reference", "dart"]
    entries = by_claim(rows)["step length of the most stable walk"]["entries"]
    assert entries[1] == Entry("dart · level · shared", "–", "not measured",
                               "no steady step: fell after 2 transient steps")
    assert by_claim(rows)["step length of the most stable walk"]["verdict"] == "reproduced"


def test_claim_verdicts_aggregate_the_trials():
    yes, no, na = (Entry("a", "1", "reproduced"), Entry("b", "2", "not reproduced"),
                   Entry("c", "–", "not measured"))
    assert [verdict(e) for e in ([yes, na], [no, na], [yes, no], [na], [])] == [
        "reproduced", "not reproduced", "partly", "not measured", "not measured"]


def sweep(series: str, points: list[tuple[float, float | None, float | None]]) -> dict:
    return {"slope": {"rows": [{"engine": series, "slope": a, "A": amp, "T_step": t,
                                "label": "" if amp is not None else "no symmetric landing"}
                               for a, amp, t in points]}}


def test_fig7_is_judged_on_the_spread_and_the_range_covered():
    flat = sweep("basic motion", [(a / 10, 0.036, 1.0) for a in range(-2, 3)])
    got = by_claim([], flat)["kick parameters against slope"]
    assert got["verdict"] == "reproduced" and got["entries"][0].who == "basic motion"
    steep = sweep("basic motion", [(-0.2, 0.02, 1.0), (0.0, 0.03, 1.0), (0.2, 0.04, 1.0)])
    assert "A spreads 67 % of its median" in by_claim([], steep)["kick parameters against slope"][
        "entries"][0].why
    part = sweep("basic motion", [(-0.2, None, None), (0.1, 0.036, 1.0), (0.2, 0.036, 1.0)])
    why = by_claim([], part)["kick parameters against slope"]["entries"][0].why
    assert why == "covers +0.100…+0.200 of -0.20…+0.20 rad"
    none = sweep("basic motion", [(0.0, None, None)])
    entry = by_claim([], none)["kick parameters against slope"]["entries"][0]
    assert entry.verdict == "not measured" and "no symmetric landing" in entry.why


def test_fig7_without_a_sweep_uses_the_stored_family():
    family = {"rows": [{"slope": 0.1, "A": 0.03, "T_step": 0.7, "converged": True},
                       {"slope": 0.2, "A": 0.013, "T_step": 0.7, "converged": True},
                       {"slope": 0.09, "A": 0.031, "T_step": 0.7, "converged": False}]}
    entries = by_claim([], None, family)["kick parameters against slope"]["entries"]
    assert [e.who for e in entries] == ["basic motion", "tuned family (reference)"]
    assert entries[0].verdict == "not measured" and "bipedbench sweep slope" in entries[0].why
    assert "2 points" in entries[1].ours and entries[1].verdict == "not reproduced"


def test_the_report_shows_every_entry_once():
    rows = [row("reference"), row("mujoco", grf_impact_bw=3.0)]
    html = render(rows, {}, {"engines": []})
    table = html[html.index('id="paper-claims-table"'):]
    table = table[:table.index("</table>")]
    assert table.count("<tr data-claim") == 2 * 3 + 1  # three trial claims; Fig. 7: no sweep, no family
    assert "impact 3.00 BW (human ≤ 2)" in table and 'class="paper-verdict partly"' in table
