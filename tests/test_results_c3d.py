"""``results.c3d`` (issue 21, METHODS §19): read back with ezc3d, the reader the lab's tools
share, never with our own writer's code.

References: the simulated sample walk (our tables are its truth for what was written); Vicon's
own Plug-in Gait outputs stored in PiG FlatFoot-Full (labels, units, frames and signs); the
input files themselves (every original sample unchanged); OpenSim's ``subject01_walk1_grf.mot``
for a TRC input's forces; the pipeline run twice (the round trip gives identical CSVs).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path
from test_report_rerun import SIM_WALK, stage_cache, trial_results  # noqa: F401

from pipeline.cli import main
from pipeline.io.c3d import read_c3d
from pipeline.io.mot import read_mot
from pipeline.report import c3d_results
from pipeline.report.c3d_results import SUFFIX, point_values, write_results_c3d
from pipeline.report.write import TrialOutputs

FLATFOOT = ("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")
OPENSIM_MASS_KG = 72.6  # PROVENANCE.md of opensim_gait2354: the subject's mass in OpenSim's model


def _ezc3d(path: Path):
    import ezc3d

    return ezc3d.c3d(str(path))


def _written(results, folder: Path):
    """(results.c3d as ezc3d reads it, the trial's CSV tables)."""
    tables = TrialOutputs(results).tables()
    path = folder / "results.c3d"
    assert write_results_c3d(path, results, tables) is None
    return _ezc3d(path), tables


def _labels(document) -> list[str]:
    return list(document["parameters"]["POINT"]["LABELS"]["value"])


def _event_pairs(value) -> np.ndarray:
    """EVENT:TIMES as (N, 2) (minutes, seconds): ezc3d gives 2 × N, or a flat interleaved
    vector for some files."""
    times = np.asarray(value, dtype=float)
    return times.T if times.ndim == 2 else times.reshape(-1, 2)


def _point(document, label: str) -> np.ndarray:
    """(3, T) of one point, NaN where ezc3d marks it invalid (residual < 0)."""
    return document["data"]["points"][:3, _labels(document).index(label)]


@pytest.fixture(scope="module")
def sim(stage_cache):  # noqa: F811
    return trial_results(SIM_WALK, stage_cache)


@pytest.fixture(scope="module")
def sim_c3d(sim, tmp_path_factory):
    return _written(sim, tmp_path_factory.mktemp("sim_c3d"))


@pytest.fixture(scope="module")
def flatfoot(stage_cache):  # noqa: F811
    return trial_results(shared_path(*FLATFOOT), stage_cache)


@pytest.fixture(scope="module")
def flatfoot_c3d(flatfoot, tmp_path_factory):
    return _written(flatfoot, tmp_path_factory.mktemp("pig_c3d"))


def _check_written_model(document, tables, knee, hip, power) -> None:
    """RKneeAngles X is ``knee`` of the model's table (≤ 0.01°), RHipMoment X ``hip`` / mass in
    N·mm/kg (the mass the file's PROCESSING gives), LKneePower Z ``power`` / mass in W/kg, each
    (table, column); the point still valid (residual 0) where it has a value."""
    mass = float(document["parameters"]["PROCESSING"]["Bodymass"]["value"][0])
    np.testing.assert_allclose(
        _point(document, "RKneeAngles")[0], tables[knee[0]][knee[1]], atol=0.01
    )
    moment = tables[hip[0]][hip[1]]
    np.testing.assert_allclose(
        _point(document, "RHipMoment")[0], moment * 1000 / mass, atol=1e-3, equal_nan=True
    )
    np.testing.assert_allclose(
        _point(document, "LKneePower")[2],
        tables[power[0]][power[1]] / mass,
        atol=1e-5,
        equal_nan=True,
    )
    assert np.isnan(_point(document, "LKneePower")[:2]).all()
    residuals = document["data"]["meta_points"]["residuals"][
        0, _labels(document).index("RHipMoment")
    ]
    np.testing.assert_array_equal(residuals >= 0, np.isfinite(moment))


def test_sim_walk_holds_plug_in_gait_points_of_the_3d_model(sim_c3d):
    """Simulated walk, where the 3-D model and its kinetics ran (issue 21 must-show, the model
    that wrote it): RKneeAngles X is ``r_knee_angle_x_deg`` of kinematics_3d.csv and Y, Z its
    other components (≤ 0.01°), RHipMoment X the 3-D hip moment / mass in N·mm/kg, LKneePower Z
    the 3-D power in W/kg, its X and Y NaN (never 0)."""
    document, tables = sim_c3d
    assert "kinematics_3d.csv" in tables and "dynamics_3d.csv" in tables
    _check_written_model(
        document,
        tables,
        ("kinematics_3d.csv", "r_knee_angle_x_deg"),
        ("dynamics_3d.csv", "r_hip_moment_x_Nm"),
        ("dynamics_3d.csv", "l_knee_power_3d_W"),
    )
    knee = _point(document, "RKneeAngles")
    for k, axis in enumerate("yz", start=1):
        np.testing.assert_allclose(
            knee[k], tables["kinematics_3d.csv"][f"r_knee_angle_{axis}_deg"], atol=0.01
        )
    hip = _point(document, "RHipMoment")
    np.testing.assert_allclose(
        hip[1],
        tables["dynamics_3d.csv"]["r_hip_moment_y_Nm"]
        * 1000
        / float(document["parameters"]["PROCESSING"]["Bodymass"]["value"][0]),
        atol=1e-3,
        equal_nan=True,
    )


def test_sim_walk_without_the_3d_tables_holds_the_planar_model(sim, tmp_path):
    """Simulated walk written without the 3-D model's tables (as a trial where it did not
    run): RKneeAngles X is ``r_knee_flexion_deg`` (≤ 0.01°) with Y, Z NaN, RHipMoment X the
    planar hip moment / mass in N·mm/kg with Y, Z NaN, LKneePower Z the planar power in W/kg."""
    tables = {
        name: columns
        for name, columns in TrialOutputs(sim).tables().items()
        if not name.endswith("_3d.csv")
    }
    path = tmp_path / "results.c3d"
    assert write_results_c3d(path, sim, tables) is None
    document = _ezc3d(path)
    _check_written_model(
        document,
        tables,
        ("kinematics.csv", "r_knee_flexion_deg"),
        ("dynamics.csv", "r_hip_moment_Nm"),
        ("dynamics.csv", "l_knee_power_W"),
    )
    assert np.isnan(_point(document, "RKneeAngles")[1:]).all()
    assert np.isnan(_point(document, "RHipMoment")[1:]).all()


def test_sim_walk_keeps_the_input_and_its_clock(sim, sim_c3d):
    """Input file: every original point, residual and analog sample equal, the frame count,
    first frame and point and analog rates those of the input."""
    document, _ = sim_c3d
    original = _ezc3d(SIM_WALK)
    n = original["data"]["points"].shape[1]
    assert _labels(document)[:n] == _labels(original)
    np.testing.assert_array_equal(document["data"]["points"][:, :n], original["data"]["points"])
    np.testing.assert_array_equal(document["data"]["analogs"], original["data"]["analogs"])
    np.testing.assert_array_equal(
        document["data"]["meta_points"]["residuals"][:, :n],
        original["data"]["meta_points"]["residuals"],
    )
    for block in ("points", "analogs"):
        for key in ("first_frame", "last_frame", "frame_rate"):
            assert document["header"][block][key] == original["header"][block][key]
    assert document["data"]["points"].shape[2] == sim.trial.n_frames


def test_sim_walk_events_are_added_with_their_source(sim, sim_c3d):
    """The pipeline's events (plate events for this walk; those it took from the file are there
    already) follow the file's own in EVENT,
    labelled Foot Strike / Foot Off with context Right / Left and the source in DESCRIPTIONS."""
    document, _ = sim_c3d
    event = document["parameters"]["EVENT"]
    original = _ezc3d(SIM_WALK)["parameters"]["EVENT"]
    n = int(original["USED"]["value"][0])
    times = _event_pairs(event["TIMES"]["value"])[:, 1]
    ours = [
        (label, context, round(float(t), 3))
        for label, context, t, text in zip(
            event["LABELS"]["value"],
            event["CONTEXTS"]["value"],
            times,
            event["DESCRIPTIONS"]["value"],
            strict=True,
        )
        if text.startswith("gait-pipeline")
    ]
    assert list(event["LABELS"]["value"][:n]) == list(original["LABELS"]["value"])
    names = {"foot_strike": "Foot Strike", "foot_off": "Foot Off", "r": "Right", "l": "Left"}
    found = [e for e in sim.trial.events_used if e.source != "file"]  # the file's are kept
    assert {e.source for e in found} == {"plate"} and len(found) >= 4
    expected = [(names[e.kind], names[e.side], round(e.time_s, 3)) for e in found]
    assert ours == expected
    assert int(event["USED"]["value"][0]) == n + len(expected)


def test_lab_frame_of_a_sagittal_vector_has_nan_where_a_component_is_missing():
    """Analytic: walking along lab −Y with Z up, sagittal (x, y, z) = lab (−Y, Z, −X); a planar
    estimate without z gives lab Y = −x, Z = y and lab X NaN (it needs the missing z)."""
    rotation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    components = [
        c3d_results.Component("REstimatedGRF", "force", k, "grf.csv", f"c{k}", frame="sagittal")
        for k in range(2)
    ]
    tables = {"grf.csv": {"c0": np.array([1.0, 2.0]), "c1": np.array([700.0, 800.0])}}
    values = point_values(components, tables, rotation, factor=0.5)
    assert np.isnan(values[0]).all()
    np.testing.assert_allclose(values[1], [-0.5, -1.0])
    np.testing.assert_allclose(values[2], [350.0, 400.0])
    assert point_values(components, {}, rotation, 1.0) is None  # the model did not run


def test_a_label_is_written_from_the_first_model_that_ran():
    """Analytic: a label with rows from a 3-D table before the planar one takes all its
    components from the 3-D table when the trial has it, and from the planar one otherwise
    (never a mix)."""
    rows = [
        c3d_results.Component("RKneeAngles", "angle", k, "kinematics_3d.csv", f"k{k}")
        for k in range(3)
    ] + [c3d_results.Component("RKneeAngles", "angle", 0, "kinematics.csv", "flexion")]
    planar = {"kinematics.csv": {"flexion": np.array([10.0])}}
    three_d = {"kinematics_3d.csv": {f"k{k}": np.array([20.0 + k]) for k in range(3)}}
    np.testing.assert_array_equal(
        point_values(rows, planar | three_d, np.eye(3), 1.0), [[20.0], [21.0], [22.0]]
    )
    values = point_values(rows, planar, np.eye(3), 1.0)
    assert values[0, 0] == 10.0 and np.isnan(values[1:]).all()


def test_flatfoot_keeps_every_vicon_label_and_sample(flatfoot_c3d):
    """Vicon's PiG FlatFoot-Full (a float file): every original label, point sample, residual,
    analog sample and event unchanged (Vicon's RKneeAngles among them); ours under the
    documented suffix, listed under POINT:ANGLES …, with Vicon's unit strings kept."""
    document, _ = flatfoot_c3d
    original = _ezc3d(shared_path(*FLATFOOT))
    n = original["data"]["points"].shape[1]
    labels = _labels(document)
    assert labels[:n] == _labels(original) and "RKneeAngles" in labels[:n]
    np.testing.assert_array_equal(
        document["data"]["points"][:, :n], original["data"]["points"], strict=True
    )
    np.testing.assert_array_equal(
        document["data"]["meta_points"]["residuals"][:, :n],
        original["data"]["meta_points"]["residuals"],
    )
    np.testing.assert_array_equal(document["data"]["analogs"], original["data"]["analogs"])
    ours = labels[n:]
    assert "RKneeAngles" + SUFFIX in ours and "RHJC" in ours
    assert not set(ours) & set(labels[:n])
    point = document["parameters"]["POINT"]
    before = original["parameters"]["POINT"]
    for listing in ("ANGLES", "MOMENTS", "POWERS", "FORCES"):
        kept = list(before[listing]["value"])
        assert list(point[listing]["value"])[: len(kept)] == kept
    assert "RKneeAngles" + SUFFIX in point["ANGLES"]["value"]
    assert "RHipMoment" + SUFFIX in point["MOMENTS"]["value"]
    for unit in ("ANGLE_UNITS", "MOMENT_UNITS", "POWER_UNITS", "FORCE_UNITS"):
        assert list(point[unit]["value"]) == list(before[unit]["value"])
    event, before = document["parameters"]["EVENT"], original["parameters"]["EVENT"]
    m = int(before["USED"]["value"][0])
    for name in ("LABELS", "CONTEXTS", "DESCRIPTIONS"):
        assert list(event[name]["value"][:m]) == list(before[name]["value"])
    np.testing.assert_array_equal(
        _event_pairs(event["TIMES"]["value"])[:m], _event_pairs(before["TIMES"]["value"])
    )


def _agree(vicon: np.ndarray, ours: np.ndarray) -> np.ndarray:
    """Frames where both Vicon's output (0 or NaN where it has none) and ours have a value."""
    return np.isfinite(vicon) & (vicon != 0) & np.isfinite(ours)


def test_flatfoot_signs_and_frames_match_vicons_outputs(flatfoot_c3d):
    """Vicon's Plug-in Gait outputs: our sagittal angles, moments and powers correlate
    positively with Vicon's component for component (the signs and the axis chosen), the knee
    within a few degrees (≤ 3° RMS: the model that wrote it, here the 3-D one, without the
    file's foot-flat option), and our
    GroundReactionForce is Vicon's, in N/kg in the lab frame, within 0.1 N/kg (1 % of body
    weight) per component."""
    document, _ = flatfoot_c3d
    for side in "LR":
        vicon, ours = (
            _point(document, f"{side}KneeAngles"),
            _point(document, f"{side}KneeAngles_gait"),
        )
        ok = _agree(vicon[0], ours[0])
        assert np.corrcoef(vicon[0, ok], ours[0, ok])[0, 1] > 0.9
        assert np.sqrt(np.mean((vicon[0, ok] - ours[0, ok]) ** 2)) <= 3.0
        for label in ("HipAngles", "AnkleAngles", "PelvisAngles"):
            vicon, ours = _point(document, side + label), _point(document, side + label + SUFFIX)
            ok = _agree(vicon[0], ours[0])
            assert np.corrcoef(vicon[0, ok], ours[0, ok])[0, 1] > 0.9, side + label
        vicon = _point(document, f"{side}GroundReactionForce")
        ours = _point(document, f"{side}GroundReactionForce{SUFFIX}")
        ok = _agree(vicon[2], ours[2])
        assert ok.sum() > 40
        assert np.abs(vicon[:, ok] - ours[:, ok]).mean(axis=1).max() <= 0.1
    for joint in ("Hip", "Knee", "Ankle"):  # Vicon has left-side kinetics in this file
        for quantity, axis in (("Moment", 0), ("Power", 2)):
            vicon = _point(document, f"L{joint}{quantity}")[axis]
            ours = _point(document, f"L{joint}{quantity}{SUFFIX}")[axis]
            ok = _agree(vicon, ours)
            assert ok.sum() > 100
            assert np.corrcoef(vicon[ok], ours[ok])[0, 1] > 0.9, joint + quantity


def test_ground_reaction_force_is_in_vicons_lab_frame_whatever_the_walking_direction(
    stage_cache,  # noqa: F811
    tmp_path,
):
    """Vicon's outputs in PiG Motion3_FF, whose subject walks along lab +Y (FlatFoot-Full walks
    along +X): our GroundReactionForce components are Vicon's lab X, Y, Z within 0.1 N/kg, so
    the frame is the laboratory's, not the walking direction's."""
    path = shared_path("btkdata", "PiG", "PiG_Motion3_FF.c3d")
    results = trial_results(path, stage_cache)
    assert abs(results.trial.axes.forward[1]) > 0.99
    document, _ = _written(results, tmp_path)
    for side in "LR":
        vicon = _point(document, f"{side}GroundReactionForce")
        ours = _point(document, f"{side}GroundReactionForce{SUFFIX}")
        ok = _agree(vicon[2], ours[2])
        assert ok.sum() > 40
        assert np.abs(vicon[:, ok] - ours[:, ok]).mean(axis=1).max() <= 0.1


def test_integer_file_comes_back_within_its_scale(stage_cache, tmp_path):  # noqa: F811
    """Input file ``others/Gait.c3d`` (integer samples, POINT:SCALE > 0): ezc3d writes floats,
    and every original sample is within one scale step of the stored one."""
    path = shared_path("btkdata", "others", "Gait.c3d")
    document, _ = _written(trial_results(path, stage_cache), tmp_path)
    original = _ezc3d(path)
    n = original["data"]["points"].shape[1]
    scale = abs(float(original["parameters"]["POINT"]["SCALE"]["value"][0]))
    ours, theirs = document["data"]["points"][:3, :n], original["data"]["points"][:3]
    assert np.array_equal(np.isnan(ours), np.isnan(theirs))
    assert np.nanmax(np.abs(ours - theirs)) <= scale
    np.testing.assert_allclose(document["data"]["analogs"], original["data"]["analogs"], atol=1e-6)


def test_a_file_ezc3d_cannot_copy_gets_no_results_c3d_and_a_reason(sim, tmp_path, monkeypatch):
    """A file ezc3d cannot copy: no results.c3d, the reason in summary.json, the other
    outputs written (the trial does not fail)."""

    def refuse(path):
        raise RuntimeError("parameter section damaged")

    monkeypatch.setattr(c3d_results, "parse_c3d", refuse)
    TrialOutputs(sim).write(tmp_path, ["csv", "c3d"])
    assert not (tmp_path / "results.c3d").exists()
    assert (tmp_path / "kinematics.csv").exists()
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    reason = summary["outputs_not_written"]["results.c3d"]
    assert "walk.c3d" in reason and "parameter section damaged" in reason


def test_trc_input_becomes_a_c3d_with_its_forces_as_points(tmp_path):
    """OpenSim's TRC and GRF files: the C3D holds the TRC's markers under their labels (mm, as
    in the file, float32), 151 frames at 60 Hz, and RGroundReactionForce is the right foot's
    force of ``subject01_walk1_grf.mot`` (lab = OpenSim frame here) divided by the mass,
    within our 30 Hz low-pass (1 % of body weight)."""
    import pipeline

    trial = pipeline.process(
        shared_path("opensim_gait2354", "subject01_walk1.trc"), subject={"mass_kg": OPENSIM_MASS_KG}
    )
    folder = trial.write(tmp_path, outputs="c3d")
    document = _ezc3d(folder / "results.c3d")
    assert document["header"]["points"]["frame_rate"] == 60.0
    assert document["data"]["points"].shape[2] == 151
    assert list(document["parameters"]["POINT"]["UNITS"]["value"]) == ["mm"]
    from pipeline.io.trc import read_trc

    trc = read_trc(shared_path("opensim_gait2354", "subject01_walk1.trc"))
    assert _labels(document)[: len(trc.labels)] == trc.labels
    for k, label in enumerate(trc.labels):
        np.testing.assert_allclose(_point(document, label).T, trc.points[:, k], atol=1e-3)
    grf, _ = read_mot(shared_path("opensim_gait2354", "subject01_walk1_grf.mot"))
    grf = grf.iloc[::10].reset_index(drop=True)  # 600 Hz plates, 60 Hz markers
    ours = _point(document, "RGroundReactionForce")
    reference = grf[[f"ground_force_v{a}" for a in "xyz"]].to_numpy().T / OPENSIM_MASS_KG
    loaded = np.isfinite(ours[1]) & (reference[1] > 50 / OPENSIM_MASS_KG)
    assert loaded.sum() > 50
    assert np.abs(ours[:, loaded] - reference[:, loaded]).max() <= 0.098  # 1 % of 9.81 N/kg


def test_reader_does_not_take_model_outputs_for_markers(flatfoot_c3d, tmp_path):
    """Vicon's outputs (listed under POINT:ANGLES …) and ours (GAIT_PIPELINE:POINTS, with the
    joint centres) are model outputs; the markers are the rest, Vicon's LFEP etc. among them."""
    c3d = read_c3d(shared_path(*FLATFOOT))
    labels, points = c3d.marker_columns()
    assert "RKneeAngles" in c3d.model_outputs and "RKneeAngles" not in labels
    assert {"LASI", "RTOE", "LFEP"} <= set(labels)
    assert points.shape[1] == len(labels)
    document, _ = flatfoot_c3d
    document.write(str(tmp_path / "back.c3d"))
    back = read_c3d(tmp_path / "back.c3d")
    assert back.marker_columns()[0] == labels
    assert {"RHJC", "HeadTop", "RKneeAngles_gait", "REstimatedGRF"} <= back.model_outputs


def test_more_than_255_points_split_their_lists_and_read_back(sim, tmp_path):
    """C3D parameters hold at most 255 entries (one-byte dimensions): with 21 markers and 300
    points of ours, the file ezc3d writes reads back with every label, the ANGLES listing split
    over ANGLES, ANGLES2 and our reader taking none of ours for a marker."""
    tables = TrialOutputs(sim).tables()
    extra = tuple(
        c3d_results.Component(f"Extra{i}Angles", "angle", 0, "kinematics.csv", "r_knee_flexion_deg")
        for i in range(300)
    )
    document = c3d_results.results_document(sim, tables, extra)
    document.write(str(tmp_path / "many.c3d"))
    back = _ezc3d(tmp_path / "many.c3d")
    point = back["parameters"]["POINT"]
    labels = list(point["LABELS"]["value"]) + list(point["LABELS2"]["value"])
    assert labels == _labels(_ezc3d(SIM_WALK)) + [f"Extra{i}Angles" for i in range(300)]
    assert len(point["ANGLES"]["value"]) == 255 and len(point["ANGLES2"]["value"]) == 45
    c3d = read_c3d(tmp_path / "many.c3d")
    assert c3d.marker_columns()[0] == _labels(_ezc3d(SIM_WALK))
    np.testing.assert_allclose(
        c3d.points[:, c3d.labels.index("Extra299Angles"), 0],
        tables["kinematics.csv"]["r_knee_flexion_deg"],
        atol=1e-4,
    )


def _run(session: Path, out: Path) -> Path:
    assert (
        main(
            [
                "run",
                str(session),
                "--out",
                str(out),
                "--outputs",
                "csv",
                "--no-cache",
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    return out / session.name / "walk"


def test_round_trip_through_results_c3d_gives_identical_csvs(tmp_path):
    """The pipeline itself, twice: ``gait run`` on the sample session, then on a session of its
    static and the walk's results.c3d renamed walk.c3d: every CSV byte for byte the same."""
    first = tmp_path / "first" / "sim_normal"
    first.mkdir(parents=True)
    for name in ("walk.c3d", "walk_static.c3d"):
        shutil.copy(SIM_WALK.parent / name, first / name)
    out = tmp_path / "out1"
    assert main(["run", str(first), "--out", str(out), "--outputs", "csv,c3d", "--no-cache"]) == 0
    walk = out / "sim_normal" / "walk"
    second = tmp_path / "second" / "sim_normal"
    second.mkdir(parents=True)
    shutil.copy(SIM_WALK.parent / "walk_static.c3d", second / "walk_static.c3d")
    shutil.copy(walk / "results.c3d", second / "walk.c3d")
    again = _run(second, tmp_path / "out2")
    tables = sorted(p.name for p in walk.glob("*.csv"))
    assert "dynamics.csv" in tables and "cycles.csv" in tables
    assert sorted(p.name for p in again.glob("*.csv")) == tables
    for name in tables:
        assert (again / name).read_bytes() == (walk / name).read_bytes(), name


def test_every_3d_row_names_a_column_of_the_3d_tables(flatfoot):
    """Convention (DESIGN §4): each of the 3-D rows of results.c3d reads a column that the real
    kinematics_3d.csv / dynamics_3d.csv of PiG FlatFoot-Full have, so that no 3-D point is
    silently left to the planar model; the foot progression goes to Z, the component Vicon's
    FootProgressAngles holds it in (tests/test_model_3d.py compares it there within 0.5°)."""
    tables = TrialOutputs(flatfoot).tables()
    lost = [
        f"{c.label}[{c.axis}] ← {c.table}:{c.column}"
        for c in c3d_results.THREE_D_POINTS
        if c.column not in tables.get(c.table, {})
    ]
    assert not lost, lost
    progression = [c for c in c3d_results.THREE_D_POINTS if "FootProgress" in c.label]
    assert {c.axis for c in progression} == {2}
