"""The HTML report: self-contained, faithful to results.parquet, safe, and alive in a browser."""

import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

from bipedbench.compare import compare

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    xss = out / "xss.toml"
    xss.write_text('name = "<script>alert(1)</script>"\nduration = 0.4\n')
    assert compare(engines="reference", scenarios=f"level,{xss}", contacts="shared", out=out,
                   duration=1.2, workers=2) == 0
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
        cells = re.findall(r'data-key="reference/level/shared".*?</tr>', html, flags=re.S)
        assert cells
        m = re.search(rf'data-metric="{metric}" data-value="([^"]*)"', cells[0])
        if m is None:
            continue
        shown = m.group(1)
        if pd.isna(value):
            assert shown in ("", "None")
        else:
            assert float(shown) == pytest.approx(value, rel=1e-12)
            checked += 1
    assert checked >= 3


def test_user_strings_are_escaped(report):
    html = (report / "index.html").read_text()
    assert "<script>alert(1)</script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here: .ci/run installs Debian's chromium")
def test_report_renders_in_headless_chromium(report):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extra")
    errors, requests = [], []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"])
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto((report / "index.html").as_uri())
        n_plots = page.evaluate("document.querySelectorAll('.plot').length")
        page.wait_for_function(f"window.bbRendered >= {n_plots}", timeout=30000)
        assert page.evaluate("document.querySelectorAll('.js-plotly-plot .main-svg').length") >= n_plots
        t0 = page.evaluate("window.bbAnimTime")
        page.click("#play")
        page.wait_for_timeout(600)
        assert page.evaluate("window.bbAnimTime") > t0
        assert page.evaluate("window.bbFramesDrawn") > 5
        assert page.evaluate("document.body.innerText").count("<script>alert(1)</script>") >= 1
        browser.close()
    assert errors == []
    assert [u for u in requests if not u.startswith("file:")] == []
