"""A static trial's report (issue 20 item 4) and the filter notes in a user's terms.

References: the simulated static's truth (``sample_data/sim_normal/walk_static_truth.json``: the
Davis hip offsets, the pelvis tilt and the subject values it was built from), Vicon's own outputs
stored in ``PiG_Calibration-FlatFoot-Full.c3d`` (its pelvis and hip angles, its knee and ankle
centres RFEO/RTIO), and analytic cases for the notes.
"""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, shared_path, signals_settings

from pipeline.batch.batch import run_batch
from pipeline.batch.sessions import discover
from pipeline.config import load_config
from pipeline.stages import signals
from pipeline.stages.signal_stage import PELVIS_SIGNAL_NAMES, Q_SIGNAL_NAMES

SIM = REPO / "sample_data" / "sim_normal"
FS = 100.0


class _Cells(HTMLParser):
    """The text of every element carrying one of the report's data-* attributes, by its value."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: dict[tuple[str, str], str] = {}
        self.images: dict[str, str] = {}
        self._open: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img" and attrs.get("data-plot"):
            self.images[attrs["data-plot"]] = attrs.get("src") or ""
        for key in ("data-hip", "data-offset", "data-angle", "data-link", "data-measured"):
            if attrs.get(key):
                self._open.append((key[5:], attrs[key]))
                self.cells[self._open[-1]] = ""

    def handle_data(self, data):
        for key in self._open:
            self.cells[key] += data

    def handle_endtag(self, tag):
        if tag in ("td", "span") and self._open:
            self._open.pop()


def report_cells(path: Path) -> _Cells:
    parser = _Cells()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def value(cells: _Cells, kind: str, name: str) -> float:
    return float(re.match(r"\s*(-?[\d.]+)", cells.cells[kind, name]).group(1))


@pytest.fixture(scope="module")
def static_out(tmp_path_factory) -> Path:
    """The simulated session (its static with its walk) and the PiG static given alone, in a
    session folder whose subject.toml states the 16 mm markers of the FlatFoot files (data
    README)."""
    root = tmp_path_factory.mktemp("in")
    pig = root / "PiG"
    pig.mkdir()
    source = shared_path("btkdata", "PiG", "PiG_Calibration-FlatFoot-Full.c3d")
    shutil.copy(source, pig / source.name)
    (pig / "subject.toml").write_text("marker_diameter_mm = 16.0\n")
    out = tmp_path_factory.mktemp("out")
    jobs = discover([SIM, pig])
    results = run_batch(jobs, out, load_config(), 1, ["html"], use_cache=False)
    assert all(r.status == "ok" for r in results), [r.cause for r in results]
    return out


def test_static_report_shows_the_calibration_of_the_simulated_static(static_out):
    """Simulated truth: the report's hip centres in the pelvis frame are the Davis offsets the
    static was built with, the knee and ankle centres lie half the joint width plus one marker
    radius from their lateral marker, the standing pelvic tilt is the simulated tilt, and the
    thigh and shank lengths are those of the truth's joint centres (the legs stand vertical in
    the sagittal plane). Tolerances: the report's 0.1 mm / 0.1° rounding of noise-free data."""
    truth = json.loads((SIM / "walk_static_truth.json").read_text())
    cells = report_cells(static_out / "sim_normal" / "walk_static" / "report.html")
    davis = truth["geometry"]["davis_offsets_m"]
    for side in ("r", "l"):
        assert value(cells, "hip", f"{side}_anterior") == pytest.approx(1e3 * davis["x"], abs=0.06)
        assert value(cells, "hip", f"{side}_lateral") == pytest.approx(
            -1e3 * davis["y_right"], abs=0.06
        )
        assert value(cells, "hip", f"{side}_superior") == pytest.approx(1e3 * davis["z"], abs=0.06)
    processing = truth["subject"]["processing"]
    radius = processing["MarkerDiameter"] / 2.0
    for side, s in (("r", "R"), ("l", "L")):
        knee = processing[f"{s}KneeWidth"] / 2.0 + radius
        ankle = processing[f"{s}AnkleWidth"] / 2.0 + radius
        assert value(cells, "offset", f"{side}_kjc") == pytest.approx(knee, abs=0.06)
        assert value(cells, "offset", f"{side}_ajc") == pytest.approx(ankle, abs=0.06)
    tilt = truth["geometry"]["marker_placement"]["pelvis_tilt_deg"]
    assert value(cells, "angle", "pelvis_tilt") == pytest.approx(tilt, abs=0.06)
    centres = np.genfromtxt(SIM / "walk_static_truth.csv", delimiter=",", names=True)
    for side in ("r", "l"):
        for link, (a, b) in (("thigh", ("hjc", "kjc")), ("shank", ("kjc", "ajc"))):
            p, q = (np.column_stack([centres[f"{side}_{j}_{x}_m"] for x in "xyz"]) for j in (a, b))
            length = 1e3 * float(np.mean(np.linalg.norm(p - q, axis=1)))
            assert value(cells, "link", f"{side}_{link}") == pytest.approx(length, abs=0.06)


def test_static_report_of_a_vicon_static_agrees_with_vicon(static_out):
    """Vicon reference (PiG_Calibration-FlatFoot-Full.c3d): the standing pelvic tilt and hip
    flexion shown against Vicon's RPelvisAngles/RHipAngles X on the same frames (the issue's
    0.5° for the pelvis-relative hip, 0.1° for the tilt, which is the same definition, plus the
    report's 0.05° rounding); each knee and ankle centre's distance from its lateral marker
    against that of Vicon's own centres (RFEO, RTIO) within 0.2 mm (the file's resolution,
    tests/test_joints.py); the given subject values are the file's PROCESSING values."""
    import ezc3d

    c3d = ezc3d.c3d(str(shared_path("btkdata", "PiG", "PiG_Calibration-FlatFoot-Full.c3d")))
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
    points = c3d["data"]["points"][:3]

    def mean(label: str) -> np.ndarray:
        return points[:, labels.index(label)].T

    folder = static_out / "PiG" / "PiG_Calibration-FlatFoot-Full"
    cells = report_cells(folder / "report.html")
    vicon_tilt = float(np.mean(mean("RPelvisAngles")[:, 0]))
    assert value(cells, "angle", "pelvis_tilt") == pytest.approx(vicon_tilt, abs=0.15)
    for side, s in (("r", "R"), ("l", "L")):
        vicon_hip = float(np.mean(mean(f"{s}HipAngles")[:, 0]))
        assert value(cells, "angle", f"{side}_hip") == pytest.approx(vicon_hip, abs=0.55)
        for key, marker, centre in (("kjc", "KNE", "FEO"), ("ajc", "ANK", "TIO")):
            vicon = float(np.mean(np.linalg.norm(mean(s + centre) - mean(s + marker), axis=1)))
            assert value(cells, "offset", f"{side}_{key}") == pytest.approx(vicon, abs=0.2)
    processing = c3d["parameters"]["PROCESSING"]
    summary = json.loads((folder / "summary.json").read_text())
    knee = summary["subject"]["r_knee_width_m"]
    assert knee["value"] == pytest.approx(processing["RKneeWidth"]["value"][0] / 1e3)
    assert knee["source"] == "c3d:PROCESSING"
    # InterAsisDistance is 0 (not entered): the static measures it, the marker centres' distance
    lasi, rasi = mean("LASI"), mean("RASI")
    asis = float(np.mean(np.linalg.norm(lasi - rasi, axis=1))) / 1e3
    assert value(cells, "measured", "asis_distance_m") == pytest.approx(asis, rel=1e-3)


@pytest.mark.parametrize("trial", ["sim_normal/walk_static", "PiG/PiG_Calibration-FlatFoot-Full"])
def test_static_report_draws_the_standing_posture_in_the_side_colours(static_out, trial):
    """The standing figure is there, an SVG with both sides' colours (DESIGN §3: left red, right
    green), and the events section says why it is empty instead of showing an empty table."""
    import base64

    from pipeline.report.colours import SIDE_HEX

    path = static_out / trial / "report.html"
    images = report_cells(path).images
    assert "standing" in images
    svg = base64.b64decode(images["standing"].split(",", 1)[1]).decode()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for colour in SIDE_HEX.values():
        assert colour in svg
    html = path.read_text(encoding="utf-8")
    assert 'data-empty="events"' in html and "<th>foot strikes (s)</th>" not in html


def test_a_walk_report_has_no_static_section(static_out):
    """The calibration is the static's content; a walk's report links to it by its values'
    sources only."""
    html = (static_out / "sim_normal" / "walk" / "report.html").read_text(encoding="utf-8")
    assert "data-static" not in html and 'data-plot="standing"' not in html


# ---------------------------------------------------------------------------------------------
# filter notes in a user's terms


def test_residual_analysis_notes_name_the_signal():
    """Analytic: a group whose second signal has no 1 s run without gaps (the analysis leaves it
    out) and a 5-sample island too short for the 6 Hz filter; each note names its signal as the
    caller named it, and the names change no number."""
    t = np.arange(600) / FS
    x = np.column_stack([np.sin(2 * np.pi * 1.1 * t), np.cos(2 * np.pi * 0.7 * t)])
    x[::90, 1] = np.nan  # no run of 100 samples
    names = ["right knee centre, forward", "right knee centre, vertical"]
    named = signals.residual_analysis(x, FS, names=names)
    plain = signals.residual_analysis(x, FS)
    assert named.cutoff_hz == plain.cutoff_hz
    assert any(m.startswith(names[1] + ": no stretch of 100 samples") for m in named.messages)
    assert not any("column" in m for m in named.messages)
    y = x.copy()
    y[:, 1] = np.cos(2 * np.pi * 0.7 * t)
    y[400:405, 1] = np.nan
    y[410:415, 1] = np.nan
    out = signals.differentiate(
        y, FS, signals_settings(method="butterworth", cutoff_hz=6.0), names=names
    )
    assert len(out.messages) == 1 and out.messages[0].startswith(names[1] + ", samples 405–409")


def test_static_filter_notes_are_in_a_users_terms(static_out):
    """The simulated static's q notes (its residual never falls to the noise level for some
    signals, summary.json) name each signal (head top, segment angles, pelvic tilt) rather than a
    column number."""
    summary = json.loads((static_out / "sim_normal" / "walk_static" / "summary.json").read_text())
    messages = summary["kinematics_derivatives"]["messages"]
    assert messages, "the noise-free static gives notes (residual at the ends of the range)"
    known = (*Q_SIGNAL_NAMES, *PELVIS_SIGNAL_NAMES)
    for message in messages:
        assert not re.search(r"\bcolumn \d", message), message
        assert message.startswith(known) or message.startswith("no white-noise floor"), message


def test_a_static_that_cannot_calibrate_says_why(tmp_path):
    """A static that cannot calibrate (the simulated static as a TRC without its ASIS markers
    and without the subject values its PROCESSING group gave) says so in its report, with the
    calibration's reason, instead of an empty section."""
    from pipeline.io.c3d import read_c3d
    from pipeline.io.trc import write_trc

    c3d = read_c3d(SIM / "walk_static.c3d")
    keep = [k for k, label in enumerate(c3d.labels) if label not in ("LASI", "RASI")]
    session = tmp_path / "in" / "nopelvis"
    session.mkdir(parents=True)
    write_trc(
        session / "walk_static.trc",
        [c3d.labels[k] for k in keep],
        (c3d.points * c3d.point_scale_m)[:, keep],
        c3d.point_rate_hz,
    )
    out = tmp_path / "out"
    run_batch(discover([session]), out, load_config(), 1, ["html"], use_cache=False)
    folder = out / "nopelvis" / "walk_static"
    html = (folder / "report.html").read_text(encoding="utf-8")
    reason = json.loads((folder / "summary.json").read_text())["stages"]["calibration"]["reason"]
    assert reason.startswith("static calibration failed")
    found = re.search(r'data-empty="static">([^<]*)<', html)
    assert found is not None and reason in found.group(1).replace("&#39;", "'")
    assert "data-static" not in html
