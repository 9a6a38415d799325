"""The trial report's cycle figure and its caption (issue 20 item 4): a pelvic-tilt panel with
its corridor, and the children's-corridor caveat under the corridors (METHODS §18).

References: the shared Schwartz et al. (2008) curves (``../shared/data/normative``, read here
without the package), the simulated walk of ``sample_data/sim_normal``.
"""

from __future__ import annotations

import base64
import csv
import re

import numpy as np
import pytest
from conftest import REPO, shared_path

from pipeline.batch.run import process_trial
from pipeline.batch.sessions import discover
from pipeline.config import load_config
from pipeline.report import plots


@pytest.fixture(scope="module")
def walk_page(tmp_path_factory) -> str:
    out = tmp_path_factory.mktemp("out")
    (job,) = [j for j in discover([REPO / "sample_data" / "sim_normal"]) if j.trial_id == "walk"]
    process_trial(job, out, load_config(), ["html"], use_cache=False)
    return (out / job.session / "walk" / "report.html").read_text(encoding="utf-8")


def test_pelvic_tilt_panel_has_schwartz_corridor():
    """Independent reference: the pelvic-tilt panel (the angle row's first) is shaded with the
    shared file's free-speed 'Pelvic Ant/Posterior Tilt' mean ± 1 SD (its extent at every 2 %),
    and its clinical range takes that corridor in."""
    path = shared_path("normative", "schwartz2008_curves.csv")
    with path.open(encoding="utf-8") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if (r["variable"], r["speed"]) == ("Pelvic Ant/Posterior Tilt", "Free")
        ]
    mean = np.array([float(r["mean"]) for r in rows])
    sd = np.abs([float(r["sd"]) for r in rows])
    figure = plots._CycleFigure(("angle", "moment", "power"), "Free")
    assert figure.panels[0, 0] == "pelvis_tilt_deg"
    low, high = figure.normative[0, 0]
    assert low == pytest.approx(float(np.min(mean - sd)), abs=1e-9)
    assert high == pytest.approx(float(np.max(mean + sd)), abs=1e-9)
    scale_low, scale_high, _ = plots.CYCLE_SCALES["pelvis_tilt_deg"]
    assert scale_low <= low and high <= scale_high
    assert (1, 0) not in figure.panels and (2, 0) not in figure.panels  # no pelvis moment


def test_report_cycle_figure_shows_pelvic_tilt_with_its_explanation(walk_page):
    """The simulated walk's report draws the pelvic-tilt panel (its title in the figure's SVG)
    and says what the angle is under the figure."""
    src = re.search(r'<img src="([^"]+)" alt="joint curves over the gait cycle"', walk_page)
    svg = base64.b64decode(src.group(1).split(",", 1)[1]).decode("utf-8")
    assert ">pelvic tilt<" in svg
    assert "<code>pelvis_tilt_deg</code>" in walk_page and "anterior tilt +" in walk_page


def test_corridor_caption_says_the_norms_are_childrens(walk_page):
    """METHODS §18 and the normative PROVENANCE: Schwartz's subjects are typically developing
    children; the caption under the corridors says so, and what that means for an adult."""
    caveat = re.search(r"<p [^>]*data-corridor-caveat>(.*?)</p>", walk_page, re.S)
    assert caveat is not None
    text = caveat.group(1)
    assert "typically developing children" in text and "adult" in text
    assert walk_page.index("data-corridor=") < caveat.start()  # under the corridor's source
