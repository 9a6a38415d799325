"""Redraw the README's screenshots from a fresh run (``make screenshots``; issue 20 item 6).

The run is ``gait run sample_data --outputs html,rrd`` into a new folder; then, in the system's
headless Chromium driven by Playwright (../shared/BROWSER.md: the networking flags keep it off
the internet, SwiftShader gives the viewer WebGL without a GPU):

* ``docs/report.png``: the report of ``sim_normal/walk``, cut below its cycle figure;
* ``docs/viewer.png``: the Rerun web viewer on that trial's recording, served on 127.0.0.1 by
  ``gait view --web`` and drawn after its WebAssembly has started (about 20 s here);
* ``docs/session.png``: the session report of ``sim_normal``, when the run wrote one.

Usage: ``python docs/screenshots.py [--out DIR] [--docs DIR] [--viewer-wait S]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"
#: Headless Chromium without a network beyond loopback, and with software WebGL (BROWSER.md).
BROWSER_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
SESSION, TRIAL = "sim_normal", "walk"
REPORT_WIDTH = 1160  # px: the report's 1120 px column and its margins
VIEWER_SIZE = {"width": 1600, "height": 900}
SESSION_MAX_HEIGHT = 2700  # px: the top of a session report, as long as the trial report's cut
VIEW_START_S = 60.0  # gait view prints its URL within this


def fresh_run(out: Path) -> None:
    """``gait run sample_data --outputs html,rrd`` into ``out``, without the stage cache."""
    command = [sys.executable, "-m", "pipeline", "run", str(REPO / "sample_data")]
    command += ["--out", str(out), "--outputs", "html,rrd", "--no-cache"]
    subprocess.run(command, check=True, cwd=REPO)


def report_png(page, html: Path, png: Path) -> None:
    """The report from its top to just below its cycle figure."""
    page.set_viewport_size({"width": REPORT_WIDTH, "height": 900})
    page.goto(html.as_uri())
    figure = page.locator('img[data-plot="cycles"]').bounding_box()
    height = page.evaluate("document.documentElement.scrollHeight")
    bottom = height if figure is None else figure["y"] + figure["height"] + 12
    clip = {"x": 0, "y": 0, "width": REPORT_WIDTH, "height": min(bottom, height)}
    page.screenshot(path=str(png), full_page=True, clip=clip)


def session_png(page, html: Path, png: Path) -> None:
    """The top of the session report."""
    page.set_viewport_size({"width": REPORT_WIDTH, "height": 900})
    page.goto(html.as_uri())
    height = page.evaluate("document.documentElement.scrollHeight")
    clip = {"x": 0, "y": 0, "width": REPORT_WIDTH, "height": min(height, SESSION_MAX_HEIGHT)}
    page.screenshot(path=str(png), full_page=True, clip=clip)


def viewer_png(page, trial: Path, png: Path, wait_s: float) -> None:
    """The Rerun web viewer on ``trial``'s recording, ``wait_s`` after the page opened; the
    server (``gait view --web``, loopback only) is stopped by its process id afterwards."""
    command = [sys.executable, "-m", "pipeline", "view", str(trial), "--web", "--port", "0"]
    server = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        url = _served_url(server)
        page.set_viewport_size(VIEWER_SIZE)
        page.goto(url)
        page.wait_for_timeout(1000 * wait_s)
        page.screenshot(path=str(png))
    finally:
        server.terminate()
        server.wait(10)


def _served_url(server: subprocess.Popen[str]) -> str:
    """The viewer's URL from the line ``gait view --web`` prints once it answers."""
    deadline = time.monotonic() + VIEW_START_S
    while time.monotonic() < deadline:
        line = server.stdout.readline()
        if not line:
            break
        for word in line.split():
            if word.startswith("http://127.0.0.1:"):
                return word
    raise RuntimeError(f"gait view --web printed no URL (exit status {server.poll()})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="run into this folder (default: a new temp)")
    parser.add_argument("--docs", type=Path, default=REPO / "docs", help="where the PNGs go")
    parser.add_argument("--viewer-wait", type=float, default=25.0, help="seconds (WebAssembly)")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or Path(scratch) / "out"
        fresh_run(out)
        trial = out / SESSION / TRIAL
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=BROWSER_FLAGS)
            page = browser.new_page()
            report_png(page, trial / "report.html", args.docs / "report.png")
            session = out / SESSION / "session_report.html"
            if session.is_file():
                session_png(page, session, args.docs / "session.png")
            viewer_png(page, trial, args.docs / "viewer.png", args.viewer_wait)
            browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
