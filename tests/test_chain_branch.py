"""The rigid-chain fit on the branch continuous in time (planar ``continuous_branch``).

Where joint centres are missing the planar chain's least squares can have two minima (the knee
bent either way between the hip and the ankle) or leave an angle undetermined, and a frame's fit
can land far from its neighbours'. These tests hold the rule against simulated truth
(``sample_data/sim_normal``, written by ``pipeline.simulation`` with its exact q), on the
third-party files where issue 17 saw wrong-branch frames (real data; the physical bound a
segment's rotation cannot exceed), and on the trials that have none (nothing changes there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import calibration_of, joints_settings, planar_settings, shared_path
from test_joints import CONFIG

import pipeline
from pipeline.model.geometry import wrap_angle
from pipeline.model.trial import SEGMENTS
from pipeline.stages import joints, planar
from pipeline.stages.ingest import load_trial

SIM = Path(__file__).resolve().parent.parent / "sample_data" / "sim_normal"
RIGID = planar_settings(method="rigid_chain")
LEG_ANGLES = [f"{side}_{seg}_angle_deg" for side in "rl" for seg in ("thigh", "shank", "foot")]


@pytest.fixture(scope="module")
def simulated():
    """The noise-free simulated walk, its static's calibration and its true leg angles (rad)."""
    trial = load_trial(SIM / "walk.c3d")
    cal = calibration_of(load_trial(SIM / "walk_static.c3d", is_static=True), CONFIG)
    truth = pd.read_csv(SIM / "walk_truth.csv")
    return trial, cal, np.radians(truth[LEG_ANGLES].to_numpy())


def _without(simulated, gap: slice, names: tuple[str, ...]) -> planar.Kinematics:
    """The simulated walk's rigid-chain kinematics with joint centres / foot points removed."""
    trial, cal, _ = simulated
    centres = joints.joint_centres(trial, joints_settings(CONFIG), cal)
    for name in names:
        side, point = name.split("_")
        if point in ("heel", "toe"):
            column = getattr(centres, point)
            column[side] = column[side].copy()
            column[side][gap] = np.nan
        else:
            column = getattr(centres, name).copy()
            column[gap] = np.nan
            setattr(centres, name, column)
    return planar.planar_kinematics(centres, trial.axes, RIGID, trial.markers, cal)


@pytest.mark.parametrize("gap", [slice(20, 40), slice(60, 100), slice(160, 220), slice(200, 260)])
def test_knee_centre_gap_stays_on_the_true_branch(simulated, gap: slice) -> None:
    """Simulated truth: the right KJC removed over a gap of 0.2-0.6 s; the hip and the ankle
    leave two mirror knees there. Every leg angle of every gap frame is the true one (the
    wrong branch is off by twice the knee angle; before this rule the plain fit from the
    nearest frame was measured up to 83° off on the thigh and 106° on the shank), and none is
    left empty."""
    kin = _without(simulated, gap, ("r_kjc",))
    error = np.degrees(np.abs(wrap_angle(kin.q[gap, 3:] - simulated[2][gap])))
    assert np.isfinite(error).all()
    assert error.max() < 0.5


def test_angles_the_points_do_not_determine_are_left_empty_and_named(simulated) -> None:
    """Simulated truth: right KJC, AJC and heel removed over 0.15 s, so the right leg is seen by
    its toe alone (two coordinates for three angles: undetermined, analytically). Those three
    angles are NaN on exactly the gap frames, a quality note names each segment and the gap's
    times, and every other angle is the true one."""
    gap = slice(60, 75)
    kin = _without(simulated, gap, ("r_kjc", "r_ajc", "r_heel"))
    empty = np.isnan(kin.q[:, 3:6])
    expected = np.zeros(len(kin.q), dtype=bool)
    expected[gap] = True
    for column in empty.T:
        np.testing.assert_array_equal(column, expected)
    error = np.degrees(np.abs(wrap_angle(kin.q[:, 3:] - simulated[2])))
    assert np.nanmax(error) < 0.5
    times = f"{kin.time_s[gap.start]:.2f}–{kin.time_s[gap.stop - 1]:.2f} s"
    for segment in ("thigh", "shank", "foot"):
        notes = [n for n in kin.quality if f"r {segment} angle left empty on 15 frames" in n]
        assert len(notes) == 1 and times in notes[0], kin.quality


#: Files where issue 17 saw wrong-branch frames (|knee| or |HAT-hip| > 100°), and sample_09's
#: pair, whose left ankle read 171-175° on four frames. Measured before the rule (cells over
#: 100°, knee + HAT-hip, both sides): sample_14 22, TYPE-3 5, sample_26 59, PlugInC3D 0 (ankle 4).
WRONG_BRANCH_FILES = [
    ("c3d_org_samples", "sample_14", "sample14.c3d"),
    ("c3d_org_samples", "sample_10", "TYPE-3.c3d"),
    ("c3d_org_samples", "sample_26", "Walking_Hybrid_1_1.c3d"),
    ("c3d_org_samples", "sample_09", "PlugInC3D.c3d"),
]


@pytest.mark.parametrize("parts", WRONG_BRANCH_FILES, ids=lambda p: p[-1])
def test_third_party_files_have_no_wrong_branch_frame(parts: tuple[str, ...]) -> None:
    """Real data: no frame with |knee flexion|, |HAT-relative hip| or |ankle| over 100° (no
    human joint in walking goes there), and no segment angle that turns faster than the bound
    between two consecutive frames that have it; the planar stage still runs."""
    result = pipeline.process(shared_path(*parts))
    assert result.stages["planar"]["status"] == "ok"
    kin = result.results.kinematics
    for side in "rl":
        for name in ("knee_flexion", planar.HAT_HIP, "ankle_dorsiflexion"):
            angle = np.degrees(kin.angles_rad[f"{side}_{name}"])
            assert not (np.abs(angle) > 100.0).any(), f"{side}_{name}"
    for j, segment in enumerate(SEGMENTS):
        have = np.flatnonzero(np.isfinite(kin.q[:, 2 + j]))
        turn = np.abs(wrap_angle(np.diff(kin.q[have, 2 + j])))
        bound = planar.MAX_SEGMENT_RATE_RAD_S * np.diff(kin.time_s[have])
        assert not (turn > bound).any(), segment


PLAIN_FIT_TRIALS = [
    ("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"),
    ("btkdata", "PiG", "PiG_Motion-FlatFoot-Hole.c3d"),
    ("btkdata", "PiG", "PiG_Motion3_FF.c3d"),
    ("opensim_gait2354", "subject01_walk1.trc"),
]


@pytest.mark.parametrize("parts", PLAIN_FIT_TRIALS, ids=lambda p: p[-1])
def test_trials_without_a_wrong_branch_keep_the_plain_fit(parts, monkeypatch) -> None:
    """Real data (Vicon PiG, OpenSim's example walk), whose agreement with Vicon and OpenSim the
    planar tests hold: the rule leaves q bit for bit as the plain least squares gives it, and
    adds no note."""
    path = shared_path(*parts)
    kin = pipeline.process(path).results.kinematics
    monkeypatch.setattr(
        planar,
        "continuous_branch",
        lambda chain, measured, q, time_s: (q, np.zeros((len(q), len(SEGMENTS)), bool)),
    )
    plain = pipeline.process(path).results.kinematics
    np.testing.assert_array_equal(kin.q, plain.q)
    assert not [note for note in kin.quality if "left empty" in note]
