"""Every page a run writes, opened in a real browser (issue 20 item 6).

Playwright (the dev extra) drives the system's Chromium, headless and off the network
(../shared/BROWSER.md); one browser and one run of ``sample_data`` (two sessions, each a static
and a walk) with ``--outputs html`` serve every test. Each ``*.html`` under the output folder
(trial reports, ``index.html``, each session's ``session_report.html``) must load without a
console error, a page error or a failed request, and show every image decoded (no ``<img>``
with ``naturalWidth`` 0); each trial report must carry the figures its ``summary.json`` says it
has data for, each session report its figure and scores per subject, and the index must link
the session reports before the trials. Without Playwright or ``/usr/bin/chromium`` the tests
skip, except under GAIT_REQUIRE_SHARED=1 (CI installs Chromium in ``.ci/run``), where they fail.
"""

from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
from conftest import REPO, reference_missing

from pipeline.batch.batch import run_batch
from pipeline.batch.sessions import discover
from pipeline.config import load_config

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    """One run of sample_data (both simulated sessions, static and walk) with the HTML outputs."""
    folder = tmp_path_factory.mktemp("out")
    jobs = discover([REPO / "sample_data"])
    results = run_batch(jobs, folder, load_config(), 1, ["html"], use_cache=False)
    assert all(r.status == "ok" for r in results), [(r.path, r.cause) for r in results]
    return folder


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as error:
        reference_missing(f"playwright not importable ({error}); pip install -e '.[dev]'")
    if not CHROMIUM.exists():
        reference_missing(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS)
        yield chromium
        chromium.close()


def pages(out: Path) -> list[Path]:
    return sorted(out.glob("**/*.html"))


def open_page(browser, path: Path) -> dict:
    """Load ``path`` and return its problems (console errors, page errors, failed requests), the
    images that did not decode and the ``data-plot`` of every image shown."""
    page = browser.new_page()
    problems: list[str] = []
    page.on("console", lambda m: m.type == "error" and problems.append(f"console: {m.text}"))
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url[:80]}"))
    page.goto(path.as_uri(), wait_until="load")
    images = page.evaluate(
        """() => Array.from(document.images).map(i => ({
            plot: i.dataset.plot || null, alt: i.alt, ok: i.complete && i.naturalWidth > 0}))"""
    )
    links = page.evaluate("() => Array.from(document.links).map(a => a.href)")
    subjects = page.evaluate(
        """() => Array.from(document.querySelectorAll("section[data-subject]")).map(s => ({
            figures: Array.from(s.querySelectorAll("img[data-plot]"))
                .filter(i => i.complete && i.naturalWidth > 0).map(i => i.dataset.plot),
            scores: s.querySelectorAll("table[data-score]").length}))"""
    )
    page.close()
    return {"problems": problems, "images": images, "links": links, "subjects": subjects}


def local_targets(links: list[str]) -> list[Path]:
    """The files a page's ``file:`` links point to, in the page's order."""
    return [Path(unquote(urlparse(a).path)).resolve() for a in links if a.startswith("file:")]


def expected_figures(summary: dict) -> set[str]:
    """The figures a trial report must show, from what its summary.json says the trial has:
    the standing posture for a static, the event timeline and cycle curves for a walk with
    events (the 3-D model's too when it ran), the GRF with plates, the residual with the
    dynamics, the muscles with their stage."""
    if summary["static"]:
        return {"standing"}
    stages = summary["stages"]
    figures = set()
    if summary["events_used"]:
        figures |= {"timeline", "cycles"}
        if stages.get("model_3d", {}).get("status") == "ok":
            figures.add("cycles_3d")
    if summary["force_plates"]:
        figures.add("grf")
    if stages.get("dynamics", {}).get("status") == "ok":
        figures.add("residual")
    if stages.get("muscles", {}).get("status") == "ok":
        figures.add("muscles")
    return figures


def test_a_broken_image_and_a_script_error_are_caught(browser, tmp_path):
    """The checks can fail: a page with an undecodable image and a throwing script."""
    page = tmp_path / "bad.html"
    page.write_text(
        '<!DOCTYPE html><img alt="broken" src="data:image/png;base64,AAAA">'
        "<script>throw new Error('boom')</script>",
        encoding="utf-8",
    )
    seen = open_page(browser, page)
    assert [i["alt"] for i in seen["images"] if not i["ok"]] == ["broken"]
    assert any("boom" in p for p in seen["problems"])


def test_the_run_writes_the_pages_to_check(out):
    """The run has an index, a report per trial (2 sessions × static and walk) and a session
    report per session (DESIGN §4)."""
    names = [p.relative_to(out).as_posix() for p in pages(out)]
    assert "index.html" in names
    assert len([n for n in names if n.endswith("/report.html")]) == 4
    assert {n for n in names if n.endswith("session_report.html")} == {
        "sim_noisy/session_report.html",
        "sim_normal/session_report.html",
    }


def test_every_page_loads_without_errors_and_every_image_decodes(out, browser):
    """No console error, page error or failed request on any page; every <img> decoded."""
    for path in pages(out):
        seen = open_page(browser, path)
        assert seen["problems"] == [], (path, seen["problems"])
        broken = [i["alt"] for i in seen["images"] if not i["ok"]]
        assert broken == [], (path, broken)


def test_each_trial_report_has_its_figures(out, browser):
    """Each trial report shows (decoded) the figures its summary.json has data for; the walk of
    the simulated session has all six, its static the standing posture."""
    for path in out.glob("*/*/report.html"):
        summary = json.loads((path.parent / "summary.json").read_text(encoding="utf-8"))
        shown = {i["plot"] for i in open_page(browser, path)["images"] if i["ok"]}
        assert expected_figures(summary) <= shown, (path, shown)
    walk = expected_figures(json.loads((out / "sim_normal/walk/summary.json").read_text()))
    assert walk == {"timeline", "cycles", "cycles_3d", "grf", "residual", "muscles"}


def test_each_session_report_has_its_figures(out, browser):
    """Each session report shows, per subject, its cycle figure decoded and its gait profile
    score table (a session of a simulated static and walk is one subject); its links reach the
    trials' reports."""
    for path in out.glob("*/session_report.html"):
        seen = open_page(browser, path)
        assert len(seen["subjects"]) == 1, path
        for subject in seen["subjects"]:
            assert subject["figures"] == ["session-cycles"], (path, subject)
            assert subject["scores"] >= 1, (path, subject)
        linked = set(local_targets(seen["links"]))
        assert (path.parent / "walk" / "report.html").resolve() in linked
        assert all(p.exists() for p in linked), path


def test_index_links_reach_every_report(out, browser):
    """index.html links each session report, then each trial's report (sessions first,
    DESIGN §4), and every local link it has exists."""
    local = local_targets(open_page(browser, out / "index.html")["links"])
    sessions = {p.resolve() for p in out.glob("*/session_report.html")}
    reports = {p.resolve() for p in out.glob("*/*/report.html")}
    assert sessions <= set(local) and reports <= set(local)
    assert max(local.index(p) for p in sessions) < min(local.index(p) for p in reports)
    assert all(p.exists() for p in local)
