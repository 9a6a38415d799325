"""The HTML report and OUT/index.html (issue 7, item 2).

Static checks read the HTML with the standard library's parser; the browser checks open the pages
in headless Chromium through the DevTools protocol over a pipe (``--remote-debugging-pipe``, no
port, no extra package): console messages, exceptions and failed loads are collected, and the
page's own DOM says whether every plot decoded and how the hostile label shows. Without
``/usr/bin/chromium`` the browser tests skip, except in CI (``CI=true``), where ``.ci/run``
installs it and they fail instead.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from conftest import REPO

from pipeline.batch.batch import run_batch
from pipeline.batch.sessions import discover
from pipeline.config import load_config
from pipeline.io.c3d import read_c3d
from pipeline.io.trc import write_trc

CHROMIUM = Path("/usr/bin/chromium")
HOSTILE = "<script>alert(1)</script>"
HOSTILE_SESSION = "lab<img src=x onerror=alert(2)>"
PLOTS = {"timeline", "cycles", "cycles_3d", "grf", "residual", "muscles"}
PLOTS_WITHOUT_PLATES = {"timeline", "cycles", "cycles_3d", "grf"}  # GRF from kinematics


class _Elements(HTMLParser):
    """Every start tag with its attributes."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def elements(html: str) -> list[tuple[str, dict[str, str | None]]]:
    parser = _Elements()
    parser.feed(html)
    return parser.tags


@pytest.fixture(scope="module")
def batch_out(tmp_path_factory) -> Path:
    """A batch of the simulated session and a TRC trial whose extra marker is labelled
    ``<script>alert(1)</script>``, in a session folder whose name holds an ``<img>`` tag."""
    root = tmp_path_factory.mktemp("in")
    hostile = root / HOSTILE_SESSION
    hostile.mkdir()
    c3d = read_c3d(REPO / "sample_data" / "sim_normal" / "walk.c3d")
    labels = list(c3d.labels)
    points = c3d.points * c3d.point_scale_m
    extra = points[:, labels.index("C7")] + [0.0, 0.0, 0.05]
    write_trc(
        hostile / "walk.trc",
        [*labels, HOSTILE],
        np.concatenate([points, extra[:, None]], 1),
        c3d.point_rate_hz,
    )
    (hostile / "broken&<b>.c3d").write_bytes(b"not a C3D file" * 40)  # fails: a row, no link
    (hostile / "subject.toml").write_text(
        "mass_kg = 75.0\nheight_m = 1.78\nasis_distance_mm = 249.2\nmarker_diameter_mm = 14.0\n"
        "leg_length_mm = { left = 976.0, right = 976.0 }\n"
        "knee_width_mm = { left = 103.2, right = 103.2 }\n"
        "ankle_width_mm = { left = 71.2, right = 71.2 }\n"
    )  # the simulated subject (sample_data/sim_normal/walk_truth.json)
    out = tmp_path_factory.mktemp("out")
    jobs = discover([REPO / "sample_data" / "sim_normal", hostile])
    results = run_batch(jobs, out, load_config(), 1, ["csv", "html"], use_cache=False)
    failed = [Path(r.path).name for r in results if r.status == "failed"]
    assert failed == ["broken&<b>.c3d"], [r.cause for r in results]
    return out


def sim_report(batch_out: Path) -> Path:
    return batch_out / "sim_normal" / "walk" / "report.html"


def hostile_report(batch_out: Path) -> Path:
    return batch_out / HOSTILE_SESSION / "walk" / "report.html"


def test_report_is_self_contained(batch_out):
    """No external file or network reference: every src is a data URI, links stay in the page."""
    for path, expected in (
        (sim_report(batch_out), PLOTS),
        (hostile_report(batch_out), PLOTS_WITHOUT_PLATES),
    ):
        tags = elements(path.read_text(encoding="utf-8"))
        assert not [t for t, a in tags if t in ("script", "link", "iframe", "object")]
        sources = [a["src"] for t, a in tags if "src" in a]
        assert sources and all(s.startswith("data:image/svg+xml;base64,") for s in sources)
        assert all((a.get("href") or "#").startswith("#") for t, a in tags if t == "a")
        plots = {a.get("data-plot") for t, a in tags if t == "img"}
        assert plots == expected, path


def test_hostile_labels_are_escaped_in_the_markup(batch_out):
    html = hostile_report(batch_out).read_text(encoding="utf-8")
    assert HOSTILE not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    index = (batch_out / "index.html").read_text(encoding="utf-8")
    assert HOSTILE_SESSION not in index and "lab&lt;img src=x onerror=alert(2)&gt;" in index
    assert not [t for t, a in elements(index) if t in ("script", "img")]


def test_index_links_every_trial_with_its_status(batch_out):
    index = (batch_out / "index.html").read_text(encoding="utf-8")
    links = [a["href"] for t, a in elements(index) if t == "a" and a["href"] != "summary.csv"]
    sessions = [h for h in links if h.endswith("/session_report.html")]
    links = [h for h in links if h not in sessions]
    assert len(sessions) == 2  # each folder has a level walk with cycles: a session report
    assert len(links) == 3  # walk, walk_static, the hostile walk; the broken file has none
    for href in links + sessions:
        assert (batch_out / unquote(href)).is_file(), href
    assert index.count(">ok<") + index.count(">partial<") == 3
    assert index.count(">failed<") == 1 and "broken&amp;&lt;b&gt;.c3d" in index
    assert not [t for t, a in elements(index) if t == "b"]


def test_report_states_the_planar_model_and_its_residuals(batch_out):
    """The quality section says how q was obtained (the rigid chain by default) with a residual
    per segment, and the trial's planar notes (where the link lengths came from)."""
    html = sim_report(batch_out).read_text(encoding="utf-8")
    section = html.split("<h3>Planar kinematics</h3>", 1)[1].split("<h3>", 1)[0]
    assert "rigid chain, Lu &amp; O'Connor 1999" in section
    for segment in ("hat", "r_thigh", "l_foot"):
        assert f"{segment} " in section
    assert "link lengths and point coordinates from walk_static" in section


def test_report_names_the_two_hip_angles_apart(batch_out):
    """Convention (DESIGN §3, issue 20 item 2): the report says its hip angle is the thigh against
    the pelvis and names the model's HAT-relative one beside it, not the other way round."""
    html = sim_report(batch_out).read_text(encoding="utf-8")
    assert "Hip: the thigh against the pelvis, as Plug-in Gait reports it" in html
    assert "<code>hip_flexion_hat_deg</code>" in html
    assert "hip angle is relative to the HAT and expected" not in html


# --- the cycle figure's two layers ----------------------------------------------------------


def _cycles(scale: float) -> dict[str, dict[str, np.ndarray]]:
    """Three gait cycles of every cycle-figure variable per side: a sine about the middle of the
    panel's clinical range, ``scale`` × a quarter of the range in amplitude (1: well inside)."""
    from pipeline.report.plots import CYCLE_SCALES

    percent = np.linspace(0.0, 100.0, 101)
    shape = np.sin(2 * np.pi * percent / 100.0)
    rng = np.random.default_rng(7)

    def cycles(low: float, high: float) -> np.ndarray:
        wave = shape + 0.05 * rng.standard_normal((3, 101))
        return 0.5 * (low + high) + scale * 0.25 * (high - low) * wave

    return {
        side: {name: cycles(low, high) for name, (low, high, _) in CYCLE_SCALES.items()}
        for side in ("r", "l")
    }


def _svg_of(uri: str) -> str:
    import base64

    return base64.b64decode(uri.split(",", 1)[1]).decode("utf-8")


def test_cycle_figure_layers_make_one_valid_svg():
    """Axes and curves are drawn as two figures and overlaid: the result is one well-formed SVG
    with unique ids, every clip path and marker reference resolving, the axes' tick labels as
    text and the 20 mean curves (10 panels: pelvic tilt and 9 joint panels, 2 sides) in the
    curves layer."""
    import re
    import xml.etree.ElementTree as ET

    from pipeline.report.plots import _CycleFigure

    svg = _svg_of(_CycleFigure(("angle", "moment", "power")).draw(_cycles(1.0), {"r": 60.0}))
    ET.fromstring(svg.encode("utf-8"))
    ids = re.findall(r' id="([^"]+)"', svg)
    assert len(ids) == len(set(ids))
    references = set(re.findall(r'(?:url\(#|href="#)([^)"]+)', svg))
    assert references and references <= set(ids)
    assert svg.count("<text") > 50  # tick labels, titles, axis labels, legend
    curves = svg[svg.index('id="curves-figure_1"') :]
    assert "<text" not in curves
    assert len(re.findall(r'<g id="curves-line2d_\d+"', curves)) >= 20


def test_cycle_figure_keeps_its_background_for_curves_in_the_same_range(monkeypatch):
    """The axes layer depends only on the axis limits, each panel's clinical range widened by
    whole ticks for curves beyond it: a second trial in the range reuses it (one figure drawn,
    the curves), a trial with 4 times the amplitude gets limits (and a background) of its own,
    and every mean curve lies inside its axis."""
    from pipeline.report import plots

    drawn = []
    svg_text = plots._svg_text
    monkeypatch.setattr(plots, "_svg_text", lambda fig: drawn.append(fig) or svg_text(fig))
    rows = ("angle", "moment", "power")
    figure = plots._CycleFigure(rows)
    first = _svg_of(figure.draw(_cycles(1.0), {}))
    assert drawn == [figure.back, figure.front]
    second = _svg_of(figure.draw(_cycles(1.02), {}))
    assert drawn[2:] == [figure.front]
    assert len(figure.backgrounds) == 1
    head = first[: first.index('id="curves-figure_1"')]
    assert second.startswith(head) and second != first
    cells = list(np.ndindex(figure.axes.shape))  # the panels and the empty cells, in order
    names = [figure.panels.get(cell) for cell in cells]
    assert names.count(None) == 2  # the pelvis has no moment or power
    clinical = [plots.CYCLE_SCALES[name][:2] if name else figure.EMPTY for name in names]
    assert next(iter(figure.backgrounds)) == tuple(clinical)
    figure.draw(_cycles(4.0), {})
    assert len(figure.backgrounds) == 2
    wide = next(reversed(figure.backgrounds))
    for (r, c), name, (low, high) in zip(cells, names, wide, strict=True):
        if name is None:
            continue
        assert figure.axes[r, c].get_ylim() == figure.back_axes[r, c].get_ylim() == (low, high)
        clinical_low, clinical_high, step = plots.CYCLE_SCALES[name]
        assert low < clinical_low and high > clinical_high
        assert ((clinical_low - low) / step) % 1 == 0 and ((high - clinical_high) / step) % 1 == 0
        for side in ("r", "l"):
            mean = figure.lines[r, c, side].get_ydata()
            assert low <= mean.min() and mean.max() <= high


def test_cycle_scales_hold_the_free_speed_corridors():
    """Each panel's clinical range takes in Schwartz 2008's free-speed corridor (mean ± 1 SD,
    METHODS §18; the shared data's values, independent of the pipeline), so that at the usual
    speed the corridor never widens the axis by itself."""
    from pipeline.model.normative import CORRIDOR_VARIABLES, corridor
    from pipeline.report.plots import CYCLE_SCALES

    for name in CORRIDOR_VARIABLES:
        low, high, _ = CYCLE_SCALES[name]
        band = corridor(name, "Free")
        assert low <= (band.mean - band.sd).min() and (band.mean + band.sd).max() <= high, name


def _muscle_forces(peak_N: float):
    """One 1-s gait cycle per leg of every model muscle, peak force ``peak_N``."""
    from types import SimpleNamespace

    from pipeline.stages.muscles import MUSCLE_NAMES

    t = np.linspace(0.0, 1.0, 101)
    k = np.arange(len(MUSCLE_NAMES))
    force = peak_N * np.clip(np.sin(2 * np.pi * (t[:, None] + k / len(k))), 0.0, None)
    forces = SimpleNamespace(time_s=t, force_N={"r": force, "l": 0.9 * force})
    cycle = SimpleNamespace(start_s=0.0, end_s=1.0, foot_off_s=0.6)
    return forces, {"r": cycle, "l": cycle}


def test_muscle_figure_layers_share_a_background_for_legs_of_similar_strength(monkeypatch):
    """The muscle figure's force axes end at a round value above 1.3 × each leg's peak: 2000 N
    and 2100 N peaks share one background (drawn once), a 900 N leg gets another; the result
    is one valid SVG whose curves and EMG bars lie below the axes' top."""
    import xml.etree.ElementTree as ET

    from pipeline.report import plots

    drawn = []
    svg_text = plots._svg_text
    monkeypatch.setattr(plots, "_svg_text", lambda fig: drawn.append(fig) or svg_text(fig))
    figure = plots._MuscleFigure(("r", "l"))
    svg = _svg_of(figure.draw(*_muscle_forces(2000.0)))
    ET.fromstring(svg.encode("utf-8"))
    figure.draw(*_muscle_forces(2100.0))
    assert drawn == [figure.back, figure.front, figure.front]
    figure.draw(*_muscle_forces(900.0))
    assert len(figure.backgrounds) == 2
    for ax, back in zip(figure.axes, figure.back_axes, strict=True):
        low, high = ax.get_ylim()
        assert back.get_ylim() == (low, high) and high in (1200.0, 1500.0)
        assert all(line.get_ydata().max() < high for line in ax.get_lines())


def test_overlay_refuses_layers_of_different_sizes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from pipeline.report.plots import _overlay, _svg_text

    small, large = Figure(figsize=(2, 2)), Figure(figsize=(3, 2))
    for fig in (small, large):
        FigureCanvasAgg(fig)
    with pytest.raises(ValueError, match="differ in size"):
        _overlay(_svg_text(small), _svg_text(large))


# --- in a real browser ------------------------------------------------------------------------


def chromium() -> Path:
    if CHROMIUM.exists():
        return CHROMIUM
    reason = f"{CHROMIUM} not found (apt-get install chromium)"
    if os.environ.get("CI") == "true":
        pytest.fail(reason + "; .ci/run should have installed it")
    pytest.skip(reason)


class DevTools:
    """A headless Chromium driven over ``--remote-debugging-pipe`` (NUL-separated JSON)."""

    def __init__(self, browser: Path) -> None:
        self.profile = tempfile.mkdtemp(prefix="chromium-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()

        def child_fds() -> None:  # the protocol's fixed numbers: reads 3, writes 4
            read_end, write_end = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(read_end, 3)
            os.dup2(write_end, 4)

        self.process = subprocess.Popen(
            [
                str(browser),
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                "--remote-debugging-pipe",
                f"--user-data-dir={self.profile}",
                "about:blank",
            ],
            pass_fds=(3, 4),  # kept open in the child after child_fds has set them
            preexec_fn=child_fds,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            if time.monotonic() > deadline:
                raise TimeoutError("Chromium did not answer in time")
            chunk = os.read(self._from_browser, 1 << 16)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, session: str | None = None, timeout: float = 30, **params):
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def wait_for(self, method: str, timeout: float = 30) -> dict:
        for event in self.events:
            if event.get("method") == method:
                return event
        deadline = time.monotonic() + timeout
        while True:
            event = self._read_message(deadline)
            self.events.append(event)
            if event.get("method") == method:
                return event

    def open(self, url: str) -> str:
        """Load ``url`` in a new page; returns the page's session id once it has loaded."""
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Runtime", "Log", "Page"):
            self.call(f"{domain}.enable", session)
        self.events.clear()
        self.call("Page.navigate", session, url=url)
        self.wait_for("Page.loadEventFired")
        return session

    def evaluate(self, session: str, expression: str):
        result = self.call("Runtime.evaluate", session, expression=expression, returnByValue=True)
        return result["result"]["value"]

    def problems(self) -> list[str]:
        """Console errors and warnings, uncaught exceptions and failed loads seen so far."""
        out = []
        for event in self.events:
            method, params = event.get("method"), event.get("params", {})
            if method == "Runtime.consoleAPICalled" and params["type"] in ("error", "warning"):
                out.append(f"console.{params['type']}: {params['args']}")
            elif method == "Runtime.exceptionThrown":
                out.append(f"exception: {params['exceptionDetails']}")
            elif method == "Log.entryAdded" and params["entry"]["level"] in ("error", "warning"):
                out.append(f"log: {params['entry']['text']}")
        return out

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._to_browser)
        os.close(self._from_browser)
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    tools = DevTools(chromium())
    yield tools
    tools.close()


def test_the_browser_check_sees_console_errors_and_broken_images(browser, tmp_path):
    """The checks below must be able to fail: a page with a console error, an exception and a
    missing image trips all three."""
    page = tmp_path / "bad.html"
    page.write_text(
        '<img src="missing.png" data-plot="x"><script>console.error("boom"); nope();</script>'
    )
    session = browser.open(page.as_uri())
    problems = browser.problems()
    assert any("console.error" in p for p in problems)
    assert any("exception" in p for p in problems)
    assert any("missing.png" in p or "ERR_FILE_NOT_FOUND" in p for p in problems)
    decoded = browser.evaluate(session, "[...document.images].map(i => i.naturalWidth > 0)")
    assert decoded == [False]


def test_report_renders_in_chromium(browser, batch_out, tmp_path):
    """Alone in an empty folder (so any reference to another file fails): no console message,
    every plot decoded with a real size, the hostile marker label shown as text."""
    reports = ((sim_report(batch_out), PLOTS), (hostile_report(batch_out), PLOTS_WITHOUT_PLATES))
    for source, expected in reports:
        alone = tmp_path / source.parent.parent.name.replace("<", "_").replace(">", "_")
        alone.mkdir()
        page = alone / "report.html"
        shutil.copy(source, page)
        browser.events.clear()
        session = browser.open(page.as_uri())
        images = browser.evaluate(
            session,
            "[...document.querySelectorAll('img[data-plot]')]"
            ".map(i => [i.dataset.plot, i.complete, i.naturalWidth, i.naturalHeight])",
        )
        assert {name for name, *_ in images} == expected
        assert all(done and w > 300 and h > 100 for _, done, w, h in images), images
        assert browser.evaluate(session, "document.scripts.length") == 0
        assert browser.problems() == []
        if source == hostile_report(batch_out):
            text = browser.evaluate(session, "document.body.innerText")
            assert HOSTILE in text


def test_index_renders_in_chromium(browser, batch_out):
    browser.events.clear()
    session = browser.open((batch_out / "index.html").as_uri())
    assert browser.problems() == []
    text = browser.evaluate(session, "document.body.innerText")
    assert HOSTILE_SESSION in text
    assert browser.evaluate(session, "document.images.length + document.scripts.length") == 0
    hrefs = browser.evaluate(session, "[...document.links].map(a => a.href)")
    assert len([h for h in hrefs if h.endswith("/report.html")]) == 3


def test_no_report_shows_an_empty_table(batch_out):
    """Convention (issue 20 item 4): a table without a data row is replaced by a sentence that
    says why; the simulated static's report says it has no gait events because it is a static."""
    reports = sorted(batch_out.glob("*/*/report.html"))
    assert len(reports) >= 3
    for path in reports:
        text = path.read_text(encoding="utf-8")
        for table in re.findall(r"<table>(.*?)</table>", text, flags=re.S):
            assert "<td" in table, f"{path}: empty table {table[:80]!r}"
    static = (batch_out / "sim_normal" / "walk_static" / "report.html").read_text(encoding="utf-8")
    assert 'data-empty="events"' in static and "static" in static
