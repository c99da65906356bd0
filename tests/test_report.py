"""The HTML report: verdicts, deltas and the paper table; self-contained, faithful to
results.parquet, safe, and alive (and readable) in a browser."""

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bipedbench.reports.html import format_delta, metric_tables, paper_rows, render, verdicts
from bipedbench.reports.paper import claims
from bipedbench.reports.tolerances import PAPER, SUMMARY_METRICS, VS_REFERENCE
from bipedbench.studies.validation.compass_report import compass_report_section

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
REF = {"step_period_s": 1.07, "step_length_m": 0.52, "speed_mps": 0.486, "theta_td_rad": 0.28,
       "duty_factor": 0.565, "double_support_fraction": 0.13, "grf_impact_bw": 5.0,
       "grf_loading_bw": 1.4, "grf_valley_bw": 0.6, "grf_pushoff_bw": 1.1, "bounces_per_step": 0.0,
       "work_positive_j": 3.2, "cost_of_transport": 0.08, "rtf": 40.0}


def trial(engine: str, contact: str = "shared", status: str = "walking", steady: int = 9,
          **metrics: float | None) -> dict:
    """A result row as compare writes it, with the reference's metrics unless overridden."""
    fell = status == "fell"
    row = {"engine": engine, "scenario": "level", "contact": contact, "status": status,
           "reason": "hip below 0.6 m" if fell else None, "steps_total": steady + 3,
           "steps_steady": steady, "steps_transient": 2, "steps_fall": 1 if fell else 0,
           "steps_before_fall": steady + 3 if fell else None, "fall_time_s": 7.5 if fell else None,
           "gait_source": "tuned", "control": "open loop", "slope": 0.0, "dt": 1e-4,
           "metrics_null_reason": None}
    for m in SUMMARY_METRICS:
        row[m.name] = metrics.get(m.name, REF[m.name])
        row[f"{m.name}_spread"] = 1e-4
    if steady == 0:
        row.update({m.name: None for m in SUMMARY_METRICS if m.name != "rtf"},
                   metrics_null_reason="no steady step: fell after 2 transient steps")
    return row


def hand_rows() -> list[dict]:
    """One scenario, both contact modes: agreement, a disagreement, a fall, a crash, a skip."""
    return [
        trial("reference"),
        trial("mujoco", step_period_s=1.07 * 1.0001),
        trial("dart", step_period_s=1.07 * 1.004, theta_td_rad=0.2825),
        trial("pymunk", status="fell", steady=0),
        trial("mujoco", "native", grf_impact_bw=7.5),
        {**trial("drake", "native", status="failed", steady=0), "reason": "RuntimeError: <b>boom</b>",
         "metrics_null_reason": None},
        {"engine": "ghost", "scenario": None, "contact": None, "status": "unavailable",
         "reason": "not installed"},
    ]


def hand_payload(steps: int = 200) -> dict:
    """A plot payload like :func:`bipedbench.reports.payload.plot_payload`'s."""
    pct = np.linspace(0, 100, 101)
    curve = (1.2 * np.sin(np.pi * pct / 100) ** 0.5).round(4).tolist()
    t = (np.arange(steps) * 0.02).round(4).tolist()
    z = [0.95] * steps
    stick = {"t": t, "hip": [[0.01 * i for i in range(steps)], z],
             "feet": [[[0.0] * steps, [0.0] * steps]] * 2, "ends": [[[0.0] * steps, [0.0] * steps]] * 2,
             "contact": [[1] * steps, [0] * steps]}
    series = {"t": t, "x": stick["hip"][0], "z": z, "phi0": z, "phi1": z, "len0": z, "len1": z}
    grf = {"pct": pct.round(2).tolist(), "z": {"mean": curve, "std": [0.05] * 101, "stances": 8},
           "x": {"mean": curve, "std": [], "stances": 8}}
    return {"grf": grf, "series": series, "stick": stick}


def by_group(items: list[dict], contact: str) -> dict:
    return next(v for v in items if v["contact"] == contact)


def test_verdict_counts_agreement_and_names_what_differs():
    shared, native = by_group(verdicts(hand_rows()), "shared"), by_group(verdicts(hand_rows()), "native")
    n = len(VS_REFERENCE)
    assert (shared["agree"], shared["engines"], shared["metrics"], shared["state"]) == (1, 3, n, "differ")
    text = shared["text"]
    assert text.startswith(f"level · shared: 1 of 3 engines agree with the reference on all {n} metrics")
    assert (f"dart agrees on {n - 2} of {n}, differs on step period (+0.4 %), "
            "θ at touchdown (+0.0025 rad)") in text
    assert "pymunk (fell): no steady step: fell after 2 transient steps" in text
    assert text.endswith("(steady steps: reference 9, mujoco 9, dart 9, pymunk 0).")
    assert native["agree"] == 0 and "GRF impact peak (+50 %)" in native["text"]
    assert "drake (failed): RuntimeError: <b>boom</b>" in native["text"]
    only_falls = verdicts([trial("reference"), trial("pymunk", status="fell", steady=0)])[0]
    assert only_falls["state"] == "incomplete" and "0 of 1 engine agrees" in only_falls["text"]


def test_verdict_without_a_reference_value_says_so():
    (v,) = verdicts([trial("reference", steady=0), trial("mujoco")])
    assert v["state"] == "none" and "no verdict: the reference has no steady step" in v["text"]


def test_delta_is_percent_for_rel_and_unit_for_abs():
    assert format_delta(0.004, "rel", "s") == "+0.4 %"
    assert format_delta(-0.0021, "abs", "rad") == "-0.0021 rad"
    assert format_delta(0.003, "abs", "–") == "+0.003"
    assert format_delta(None, "rel", "s") is None
    table = by_group(metric_tables(hand_rows()), "shared")
    period = next(line for line in table["lines"] if line["metric"].name == "step_period_s")
    assert period["tolerance"] == "± 0.1 %"
    assert [c["status"] for c in period["cells"]] == ["ref", "pass", "fail", "null"]


def test_paper_table_judges_the_reference():
    rows = {p["metric"]: p for p in paper_rows(hand_rows())}
    assert set(rows) == set(PAPER)
    period = rows["step_period_s"]
    assert (period["ours"], period["delta"], period["verdict"]) == (1.07, "+3.4 %", "reproduced")
    assert period["range"] == "1.07 – 1.074" and period["within"] == "3 of 3"
    theta = rows["theta_td_rad"]
    assert (theta["verdict"], theta["delta"]) == ("not reproduced", "-0.04 rad")
    assert rows["steps_total"]["verdict"] == "reproduced" and rows["steps_total"]["tolerance"] == "≥ 11 steps"
    short = {p["metric"]: p for p in paper_rows([trial("reference", steady=5)])}["steps_total"]
    assert (short["ours"], short["verdict"]) == (8, "not measured") and "still walking" in short["reason"]


def test_nulls_are_grey_and_falls_are_shown_once():
    html = render(hand_rows(), {}, {"engines": []})
    pymunk = re.findall(r'<td class="(c-[a-z/]+)" data-key="pymunk/level/shared"[^>]*title="([^"]*)"', html)
    assert len(pymunk) == len(SUMMARY_METRICS)
    assert {c for c, _ in pymunk} == {"c-null"} | ({"c-na"} if "rtf" not in VS_REFERENCE else set())
    assert "no steady step: fell after 2 transient steps" in pymunk[0][1]
    assert re.search(r'class="c-fail" data-key="dart/level/shared" data-metric="step_period_s"', html)
    assert len(re.findall(r'class="l status-fell"', html)) == 1  # the trials table, nowhere else
    assert "RuntimeError: &lt;b&gt;boom&lt;/b&gt;" in html and "<b>boom</b>" not in html


def test_compass_rows_appear_once_with_a_result_column():
    row = {"engine": "mujoco", "k": 1e6, "kind": "cycle", "period": 0.74, "theta": 0.27,
           "period_rel": 0.004, "theta_rel": -0.003, "post_rates": (-0.4, -1.0), "impact_duration": 0.004,
           "multipliers": [(0.1, 0.2)], "max_multiplier": 0.22, "residual": 1e-4, "converged": True,
           "pass": True, "status": "ok"}
    sweep = {**row, "kind": "sweep", "k": 1e5, "residual": 0.1, "converged": False, "pass": False}
    sec = compass_report_section([row, sweep, dict(row)])
    engines = [r[0] for r in sec["rows"][2:]]
    assert engines == ["mujoco", "mujoco (sweep)"]
    assert "converged" not in sec["header"] and sec["header"][-2:] == ["orbit residual", "result"]
    assert [r[-1] for r in sec["rows"][2:]] == ["within the tolerances",
                                               "no periodic gait (residual > 1e-08)"]


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    from bipedbench.app.compare import compare

    out = tmp_path_factory.mktemp("report")
    xss = out / "xss.toml"
    xss.write_text('name = "<script>alert(1)</script>"\nduration = 0.4\n')
    assert compare(engines="reference,mujoco", scenarios=f"level,{xss}", contacts="shared", out=out,
                   duration=6.0, workers=2) == 0
    return out


def test_report_is_self_contained(report):
    html = (report / "index.html").read_text()
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)\s*=\s*[\"']?https?:", html)
    assert html.count("Plotly=") + html.count("plotly.js") >= 1
    assert len(re.findall(r"<script>\s*/\*\*\s*\n?\s*\* plotly", html)) <= 1  # inlined once


def test_summary_numbers_equal_results_parquet(report):
    html = (report / "index.html").read_text()
    tidy = pd.read_parquet(report / "results.parquet")
    row = tidy[(tidy.engine == "reference") & (tidy.scenario == "level")]
    checked = 0
    for metric, value in zip(row.metric, row.value, strict=True):
        m = re.search(rf'data-key="reference/level/shared" data-metric="{metric}" data-value="([^"]*)"', html)
        if m is None:
            continue
        if pd.isna(value):
            assert m.group(1) == ""
        else:
            assert float(m.group(1)) == pytest.approx(value, rel=1e-12)
            checked += 1
    assert checked >= 3


def test_user_strings_are_escaped(report):
    html = (report / "index.html").read_text()
    assert "<script>alert(1)</script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html


#: a Plotly plot's axis titles, and whether they and the tick labels lie inside the plot
LABELS_INSIDE = """div => {
  const box = div.querySelector('.main-svg').getBoundingClientRect();
  const inside = r => r.width > 0 && r.left >= box.left - 1 && r.right <= box.right + 1
                      && r.top >= box.top - 1 && r.bottom <= box.bottom + 1;
  const els = [...div.querySelectorAll('.xtitle, .ytitle, .xtick text, .ytick text')];
  return {titles: [...div.querySelectorAll('.xtitle, .ytitle')].map(e => e.textContent),
          inside: els.every(e => inside(e.getBoundingClientRect()))};
}"""


def check_page(path: Path) -> str:
    """Open a report in headless Chromium, check that it renders, animates and reads; its text."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extra")
    errors, requests = [], []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(path.as_uri())
        n_plots = page.evaluate("document.querySelectorAll('.plot').length")
        page.wait_for_function(f"window.bbRendered >= {n_plots}", timeout=30000)
        assert page.evaluate("document.querySelectorAll('.js-plotly-plot .main-svg').length") >= n_plots
        for plot in [*page.query_selector_all(".grf"), page.query_selector("#rtf-plot")]:
            labels = plot.evaluate(LABELS_INSIDE)
            assert len(labels["titles"]) == 2 and all(labels["titles"]), labels
            assert labels["inside"], labels
        assert "(BW" in page.text_content(".grf .ytitle")
        assert "sim s / wall s" in page.text_content("#rtf-plot .ytitle")
        verdict_lines = page.query_selector_all("#verdicts .verdict")
        assert verdict_lines and all(" · " in v.inner_text() for v in verdict_lines)
        paper = page.query_selector_all("#paper-table tr[data-metric]")
        assert len(paper) == len(PAPER)
        assert {r.query_selector(".paper-verdict").inner_text() for r in paper} <= {
            "reproduced", "not reproduced", "not measured"}
        t0 = page.evaluate("window.bbAnimTime")
        page.click("#play")
        page.wait_for_timeout(600)
        assert page.evaluate("window.bbAnimTime") > t0
        assert page.evaluate("window.bbFramesDrawn") > 5
        t_max = float(page.inner_text("#tmax"))
        assert float(page.get_attribute("#slider", "max")) == pytest.approx(t_max, abs=0.01) and t_max > 0.1
        text = page.evaluate("document.body.innerText")
        browser.close()
    assert errors == []
    assert [u for u in requests if not u.startswith("file:")] == []
    return text


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here: .ci/run installs Debian's chromium")
def test_report_renders_in_headless_chromium(report):
    text = check_page(report / "index.html")
    assert text.count("<script>alert(1)</script>") >= 1
    assert "level · shared:" in text


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here: .ci/run installs Debian's chromium")
def test_verdicts_and_paper_table_in_headless_chromium(tmp_path):
    rows = hand_rows()
    path = tmp_path / "index.html"
    path.write_text(render(rows, {f"{r['engine']}/level/{r['contact']}": hand_payload() for r in rows},
                           {"engines": []}))
    text = check_page(path)
    shared = next(v for v in verdicts(rows) if v["contact"] == "shared")
    assert all(part in text for part in [shared["headline"], shared["steady"], *shared["findings"]])
    in_claims = sum((c["verdict"] == "not reproduced") + sum(e.verdict == "not reproduced"
                                                             for e in c["entries"])
                    for c in claims(rows))
    assert math.isclose(len(re.findall(r"\bnot reproduced\b", text)),
                        sum(p["verdict"] == "not reproduced" for p in paper_rows(rows)) + in_claims)
