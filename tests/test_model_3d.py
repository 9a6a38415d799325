"""The 3-D lower-body model with Plug-in Gait's definitions (issue 22; METHODS §17, DESIGN §7):
segment frames, static foot offsets and joint angles against Vicon's own outputs stored in the
btkdata/PiG files (bones ``PELO/PELA/PELL/PELP``…, ``*Angles``), analytic cases, and the stage's
degradation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import calibration_of, joints_settings, shared_path
from test_joints import pig_trial, vicon_points

from pipeline.errors import TrialError
from pipeline.io.mot import read_mot
from pipeline.model.segments import SEGMENTS_3D, SegmentFrame
from pipeline.model.trial import Trial
from pipeline.stages import joints
from pipeline.stages.angles_3d import cardan_yxz, clinical_angles, foot_progress_angles
from pipeline.stages.foot_offsets import static_foot_offsets
from pipeline.stages.model_3d import Model3D, model_3d
from pipeline.stages.segments_3d import rotate_about

#: Each PiG file with its static (None: the session has none of the same subject) and the marker
#: diameter the files do not store (data README: 16 mm for the FlatFoot trials, else 14 mm).
#: All were processed with Plug-in Gait's "foot flat" option (their names say so; their statics'
#: FootProgressAngles x is −90° at every frame).
PIG = {
    "PiG_Motion-FlatFoot-Full.c3d": ("PiG_Calibration-FlatFoot-Full.c3d", 0.016),
    "PiG_Motion-FlatFoot-Hole.c3d": (None, 0.016),
    "PiG_Motion3_FF.c3d": ("PiG_Calibration3_FF.c3d", 0.014),
    "PiG_Calibration-FlatFoot-Full.c3d": ("PiG_Calibration-FlatFoot-Full.c3d", 0.016),
    "PiG_Calibration3_FF.c3d": ("PiG_Calibration3_FF.c3d", 0.014),
}
STATICS = [n for n in PIG if "Calibration" in n]
#: Vicon's bone outputs of each segment: origin, then points on its anterior (x), left (y) and
#: proximal (z) axes.
BONES = {
    "pelvis": "PEL",
    "r_femur": "RFE",
    "l_femur": "LFE",
    "r_tibia": "RTI",
    "l_tibia": "LTI",
    "r_foot": "RFO",
    "l_foot": "LFO",
}
CONFIG = {
    "joints": {"hjc": "davis", "davis_angles": "pig", "foot_flat": True},
    "planar": {"method": "joint_centres"},
}
ANGLE_TARGET_DEG = 0.5  # issue 22: each component within 0.5° RMS of Vicon's


def pig_model(name: str) -> tuple[Trial, Model3D, dict[str, np.ndarray]]:
    """A btkdata/PiG file through ingestion, its static calibration, joint centres and the 3-D
    model, with Vicon's stored outputs."""
    static_name, diameter = PIG[name]
    static = None if static_name is None else shared_path("btkdata", "PiG", static_name)
    return vicon_model(shared_path("btkdata", "PiG", name), static, diameter, foot_flat=True)


def vicon_model(
    path: Path, static_path: Path | None, diameter: float, foot_flat: bool
) -> tuple[Trial, Model3D, dict[str, np.ndarray]]:
    """A Vicon file through ingestion, the static calibration, joint centres and the 3-D model
    (``foot_flat``: Plug-in Gait's option as the file was processed), with Vicon's outputs."""
    config = {**CONFIG, "joints": {**CONFIG["joints"], "foot_flat": foot_flat}}
    trial = pig_trial(path, diameter)
    calibration = None
    if static_path is not None:
        calibration = calibration_of(pig_trial(static_path, diameter), config)
    centres = joints.joint_centres(trial, joints_settings(config), calibration)
    model = model_3d(trial, centres, calibration, foot_flat=foot_flat)
    return trial, model, vicon_points(path)


def vicon_frame(vicon: dict[str, np.ndarray], bone: str) -> SegmentFrame:
    """Vicon's segment frame from its bone outputs (origin and the three axis points)."""
    origin = vicon[bone + "O"]
    axes = [vicon[bone + k] - origin for k in "ALP"]
    axes = np.stack([a / np.linalg.norm(a, axis=1, keepdims=True) for a in axes], axis=-1)
    return SegmentFrame(origin=origin, axes=axes)


def axis_errors_deg(ours: SegmentFrame, theirs: SegmentFrame) -> np.ndarray:
    """Angle (deg) between each of our axes and Vicon's, (T, 3), NaN where either is missing."""
    cos = np.clip(np.einsum("tik,tik->tk", ours.axes, theirs.axes), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def vicon_angles(vicon: dict[str, np.ndarray], label: str) -> np.ndarray:
    """A stored Vicon angle output in degrees (``vicon_points`` scales every point by 1e-3);
    Motion3_FF and its static name their outputs with a ``V`` suffix."""
    key = label if label in vicon else label + "V"
    return vicon[key] * 1e3


def rms(error: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(error**2)))


# ---------------------------------------------------------------------------------------------
# analytic cases


def test_cardan_yxz_recovers_known_rotations() -> None:
    """Analytic: a frame built as R_y(a) R_x(b) R_z(c) of a random proximal frame decomposes
    back into (a, b, c), the Plug-in Gait order (flexion, ab/adduction, rotation)."""
    rng = np.random.default_rng(1)
    n = 200
    abc = rng.uniform([-2.5, -1.2, -2.5], [2.5, 1.2, 2.5], size=(n, 3))
    proximal = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    proximal[np.linalg.det(proximal) < 0, :, 0] *= -1
    distal = rotate_about(
        rotate_about(rotate_about(proximal, 1, abc[:, 0]), 0, abc[:, 1]), 2, abc[:, 2]
    )
    np.testing.assert_allclose(cardan_yxz(proximal, distal), abc, atol=1e-9)


def test_a_mirrored_trial_gives_the_left_angles_on_the_right() -> None:
    """Analytic property of the clinical signs (METHODS §17: left mirrored to share the right's
    signs): mirroring a real trial about its sagittal plane and swapping the sides' labels gives
    the original left angles as the right ones, component by component."""
    trial, model, _ = pig_model("PiG_Motion-FlatFoot-Full.c3d")
    lateral = trial.axes.lateral

    def mirror(frame: SegmentFrame) -> SegmentFrame:
        reflect = np.eye(3) - 2.0 * np.outer(lateral, lateral)
        axes = np.einsum("ij,tjk->tik", reflect, frame.axes)
        axes[..., 1] *= -1.0  # the reflected frame's y points right: turn it to the left again
        return SegmentFrame(origin=frame.origin @ reflect, axes=axes)

    swap = {
        "pelvis": "pelvis",
        **{f"{a}_{s}": f"{b}_{s}" for a, b in ("rl", "lr") for s in ("femur", "tibia", "foot")},
    }
    mirrored = {swap[name]: mirror(frame) for name, frame in model.segments.items()}
    ankles = {name: mirrored[name] for name in ("r_tibia", "l_tibia")}  # no torsion here
    angles = clinical_angles(mirrored, ankles, trial.axes)
    for column, values in model.angles_deg.items():
        if column.startswith("l_"):
            np.testing.assert_allclose(angles["r" + column[1:]], values, atol=1e-6, err_msg=column)


# ---------------------------------------------------------------------------------------------
# segment frames against Vicon's bones


@pytest.mark.parametrize("name", list(PIG))
def test_segment_frames_match_vicon_bones(name: str) -> None:
    """Vicon reference (the file's bone outputs): every segment's axes within 0.5° of Vicon's at
    every frame (the angle target: an axis off by more moves an angle by as much), and the
    origins of the pelvis (mid-HJC), femur (KJC) and tibia (AJC) within 1 mm."""
    _, model, vicon = pig_model(name)
    assert set(model.segments) == set(SEGMENTS_3D)
    for segment, bone in BONES.items():
        ours, theirs = model.segments[segment], vicon_frame(vicon, bone)
        errors = axis_errors_deg(ours, theirs)
        assert np.isfinite(errors).sum() > 0.5 * errors.size, (segment, "too few frames")
        assert np.nanmax(errors) <= ANGLE_TARGET_DEG, (segment, np.nanmax(errors, axis=0))
        if segment.endswith("foot"):
            continue  # Vicon's foot origin: test_foot_origin_is_vicons
        distance = np.linalg.norm(ours.origin - theirs.origin, axis=1) * 1e3
        assert np.nanmax(distance) <= 1.0, (segment, np.nanmax(distance))


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="measured 12-25 mm from RFOO/LFOO on PiG_Motion-FlatFoot-Full (up to 45 mm on the other "
    "btkdata files): our origin is the TOE marker (pyCGM, the Reference Guide). Nexus's foot bone "
    "has AJC - FOO along (0.0917, ±0.0917, 1) in its foot frame in every file, of length "
    "0.90-1.02 × |AJC - TOE| (not a constant fraction: a construction not found); Workstation's "
    "(sample 09) is the TOE marker moved 12.5 mm (its marker radius) along its bone's -x",
)
def test_foot_origin_is_vicons() -> None:
    """Vicon reference (LFOO/RFOO): the foot's origin within 1 mm."""
    _, model, vicon = pig_model("PiG_Motion-FlatFoot-Full.c3d")
    for segment in ("r_foot", "l_foot"):
        theirs = vicon_frame(vicon, BONES[segment])
        distance = np.linalg.norm(model.segments[segment].origin - theirs.origin, axis=1) * 1e3
        assert np.nanmax(distance) <= 1.0, (segment, np.nanmax(distance))


# ---------------------------------------------------------------------------------------------
# static foot offsets


@pytest.mark.parametrize(
    ("static", "motion"),
    [
        ("PiG_Calibration-FlatFoot-Full.c3d", "PiG_Motion-FlatFoot-Full.c3d"),
        ("PiG_Calibration3_FF.c3d", "PiG_Calibration3_FF.c3d"),
    ],
)
def test_static_foot_offsets_match_the_values_vicon_used(static: str, motion: str) -> None:
    """Vicon reference (PROCESSING): the offsets computed on the static (foot flat) within 0.5°
    of the ones Vicon stored after calibrating on it. The FlatFoot static stores 0 (not yet
    calibrated when it was saved): its motion trial holds the values its outputs use."""
    _, diameter = PIG[static]
    trial = pig_trial(shared_path("btkdata", "PiG", static), diameter)
    centres = joints.joint_centres(trial, joints_settings(CONFIG))
    computed = static_foot_offsets(trial.markers, centres, trial.axes.vertical, True)
    stored = pig_trial(shared_path("btkdata", "PiG", motion), diameter).subject
    for side in "rl":
        expected = [
            stored[f"{side}_static_{k}_rad"].value for k in ("plantar_flexion", "rotation_offset")
        ]
        np.testing.assert_allclose(computed[side], expected, atol=np.radians(ANGLE_TARGET_DEG))


def test_a_one_frame_static_gives_the_offsets() -> None:
    """Vicon reference (PROCESSING of PiG_Calibration3_FF): the static calibration of one
    frame of the static gives its offsets within 0.5°."""
    trial = pig_trial(shared_path("btkdata", "PiG", "PiG_Calibration3_FF.c3d"), 0.014)
    one = {name: xyz[40:41] for name, xyz in trial.markers.items()}
    static = Trial(
        **{**trial.__dict__, "markers": one, "time_s": trial.time_s[40:41], "filled": {}}
    )
    computed = calibration_of(static, CONFIG).foot_offsets_rad
    for side in "rl":
        expected = [
            trial.subject[f"{side}_static_{k}_rad"].value
            for k in ("plantar_flexion", "rotation_offset")
        ]
        np.testing.assert_allclose(computed[side], expected, atol=np.radians(ANGLE_TARGET_DEG))


def test_the_static_offsets_win_over_the_motion_files_copy() -> None:
    """Vicon reference: PiG_Motion3_FF's PROCESSING stores other offsets (R 0.135 rad) than its
    static (0.186 rad); Vicon's outputs of the motion trial use the static's (the ankle angles
    below), so the model takes them and reports both."""
    _, model, _ = pig_model("PiG_Motion3_FF.c3d")
    right = model.foot_offsets["r"]
    assert right["source"].startswith("static PiG_Calibration3_FF")
    assert right["used"][0] == pytest.approx(0.18600498, abs=1e-6)
    assert any(k.startswith("this trial") for k in right["found"])
    assert any(k.startswith("computed on static") for k in right["found"])


# ---------------------------------------------------------------------------------------------
# angles against Vicon's


ANGLE_OUTPUTS = {"pelvis": "Pelvis", "hip": "Hip", "knee": "Knee", "ankle": "Ankle"}


def angle_errors_deg(trial: Trial, model: Model3D, vicon: dict[str, np.ndarray]) -> dict:
    """RMS difference (deg) from Vicon's output of every angle component, by Vicon's name."""
    figures = {}
    for side in "rl":
        for joint, label in ANGLE_OUTPUTS.items():
            reference = vicon_angles(vicon, f"{side.upper()}{label}Angles")
            for k, axis in enumerate("xyz"):
                ours = model.angles_deg[f"{side}_{joint}_angle_{axis}_deg"]
                figures[f"{side}{label}{axis}"] = rms(ours - reference[:, k])
        reference = vicon_angles(vicon, f"{side.upper()}FootProgressAngles")
        progression = np.broadcast_to(
            np.stack(
                [
                    trial.axes.forward,
                    np.cross(trial.axes.vertical, trial.axes.forward),
                    trial.axes.vertical,
                ],
                axis=-1,
            ),
            (trial.n_frames, 3, 3),
        )
        ours = foot_progress_angles(progression, model.segments[f"{side}_foot"].axes, side)
        np.testing.assert_array_equal(ours[:, 2], model.angles_deg[f"{side}_foot_progression_deg"])
        for k, axis in enumerate("xyz"):
            figures[f"{side}FootProgress{axis}"] = rms(ours[:, k] - reference[:, k])
    return figures


@pytest.mark.parametrize("name", list(PIG))
def test_angles_match_vicon(name: str) -> None:
    """Vicon reference (*Angles stored in the file): each component of the pelvis, hip, knee,
    ankle and foot progression angles of both sides within 0.5° RMS."""
    figures = angle_errors_deg(*pig_model(name))
    worst = {k: round(v, 3) for k, v in figures.items() if not v <= ANGLE_TARGET_DEG}
    assert not worst, worst


@pytest.mark.parametrize(
    "parts",
    [
        ("pycgm_sampledata", "Sample_2", "RoboStatic.c3d"),
        ("pycgm_sampledata", "ROM", "Sample_Static.c3d"),
    ],
)
def test_angles_and_frames_match_vicon_on_the_pycgm_statics(parts: tuple[str, ...]) -> None:
    """Vicon reference (Nexus 1.8 statics with their .vsk, processed without the foot-flat
    option): every segment's axes within 0.5° of Vicon's bones and each angle component within
    0.5° RMS."""
    path = shared_path(*parts)
    trial, model, vicon = vicon_model(path, path, 0.014, foot_flat=False)
    for segment, bone in BONES.items():
        errors = axis_errors_deg(model.segments[segment], vicon_frame(vicon, bone))
        assert np.nanmax(errors) <= ANGLE_TARGET_DEG, (segment, np.nanmax(errors, axis=0))
    figures = angle_errors_deg(trial, model, vicon)
    worst = {k: round(v, 3) for k, v in figures.items() if not v <= ANGLE_TARGET_DEG}
    assert not worst, worst


def sample09() -> tuple[Trial, Model3D, dict[str, np.ndarray]]:
    """c3d.org sample 09 (Workstation, 25 mm markers): tibial torsion, thigh and shank rotation
    offsets and the foot offsets in degrees in 42798.mp."""
    path = shared_path("c3d_org_samples", "sample_09", "PlugInC3D.c3d")
    return vicon_model(path, None, 0.025, foot_flat=False)


def test_tibial_torsion_gives_vicons_tibia_and_knee_angles_on_sample09() -> None:
    """Vicon reference (sample 09, torsion −26° / −19°): the knee's tibia frame within 0.5° of
    Vicon's RTI/LTI bones, and each knee angle component within 0.5° RMS."""
    trial, model, vicon = sample09()
    for segment in ("r_tibia", "l_tibia"):
        errors = axis_errors_deg(model.segments[segment], vicon_frame(vicon, BONES[segment]))
        assert np.nanmax(errors) <= ANGLE_TARGET_DEG, (segment, np.nanmax(errors, axis=0))
    figures = angle_errors_deg(trial, model, vicon)
    knee = {k: v for k, v in figures.items() if "Knee" in k or "Hip" in k or "Pelvis" in k}
    assert max(knee.values()) <= ANGLE_TARGET_DEG, knee


def test_ankle_angles_match_vicon_on_sample09() -> None:
    """Vicon reference (sample 09, Workstation 4.4, tibial torsion −26° / −19°): each ankle and
    foot progression component within 0.5° RMS. The ankle's Cardan is the foot corrected by the
    static offsets in the ankle's (torsioned, malleolar) tibia; with a torsion the uncorrected
    foot takes its flexion axis from the knee–ankle–toe plane (with the tibia's, as without
    torsion, the ankle's y component was 1.73° R / 1.93° L RMS off)."""
    trial, model, vicon = sample09()
    assert model.foot_flexion_axis == {"r": "knee_plane", "l": "knee_plane"}
    figures = angle_errors_deg(trial, model, vicon)
    foot = {k: v for k, v in figures.items() if "Ankle" in k or "Foot" in k}
    assert max(foot.values()) <= ANGLE_TARGET_DEG, foot


def test_the_corrected_foot_is_vicons_toe_bone_on_sample09() -> None:
    """Vicon reference (sample 09's RTO*/LTO* bones): the foot frame, corrected by the static
    offsets of 42798.mp, within 0.5° of Vicon's ``*TO*`` bone at every frame, each axis."""
    _, model, vicon = sample09()
    for side in "rl":
        bone = vicon_frame(vicon, f"{side.upper()}TO")
        errors = axis_errors_deg(model.segments[f"{side}_foot"], bone)
        assert np.nanmax(errors) <= ANGLE_TARGET_DEG, (side, np.nanmax(errors, axis=0))


def test_without_torsion_the_foot_takes_the_tibias_flexion_axis_on_sample03() -> None:
    """Vicon reference (c3d.org sample 03, Plug-in Gait of 2000, no tibial torsion; its RTO/LTO
    bones): Vicon's corrected foot is the uncorrected foot on the tibia's flexion axis turned by
    two constant offsets: built from Vicon's own AJC (``*TIO``) and tibia bone, our foot differs
    from the bone by a rotation whose spread over the trial is within 0.5°, and on the
    knee–ankle–toe plane it is not: with sample 09 (the same Vicon C3D groups, with torsion) the
    rule follows the torsion, not the program."""
    from scipy.spatial.transform import Rotation

    from pipeline.stages.segments_3d import foot_flexion_axis, uncorrected_foot

    path = shared_path("c3d_org_samples", "sample_03", "gait-pig.c3d")
    trial = pig_trial(path, 0.025)
    vicon = {label.split(":")[-1]: xyz for label, xyz in vicon_points(path).items()}
    for side in "rl":
        s = side.upper()
        toe, ajc, kjc = trial.markers[s + "TOE"], vicon[s + "TIO"], vicon[s + "FEO"]
        tibia, bone = vicon_frame(vicon, s + "TI").axes, vicon_frame(vicon, s + "TO").axes
        spread = {}
        for kind in ("tibia", "knee_plane"):
            foot = uncorrected_foot(toe, ajc, foot_flexion_axis(kind, tibia, toe, ajc, kjc))
            relative = np.einsum("tji,tjk->tik", foot.axes, bone)
            relative = relative[np.isfinite(relative).all(axis=(1, 2))]
            spread[kind] = np.degrees(Rotation.from_matrix(relative).as_rotvec()).std(axis=0).max()
        assert spread["tibia"] <= ANGLE_TARGET_DEG < spread["knee_plane"], (side, spread)


# ---------------------------------------------------------------------------------------------
# degradation


def test_a_missing_toe_marker_costs_only_that_foot() -> None:
    """Degradation (DESIGN §6: a missing marker costs only what needs it): a PiG trial without
    RTOE has a NaN right foot, and so NaN right ankle and foot progression angles, with the
    marker named in the stage's record; every other segment and angle is unchanged."""
    trial = pig_trial(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Hole.c3d"), 0.016)
    centres = joints.joint_centres(trial, joints_settings(CONFIG))
    full = model_3d(trial, centres, None)
    del trial.markers["RTOE"]
    model = model_3d(trial, centres, None)
    assert model.summary()["missing_markers"] == {"RTOE": "no RTOE marker"}
    assert np.isnan(model.segments["r_foot"].axes).all()
    for column, values in model.angles_deg.items():
        if column.startswith(("r_ankle", "r_foot")):
            assert np.isnan(values).all(), column
        else:
            np.testing.assert_array_equal(values, full.angles_deg[column], err_msg=column)


def test_without_any_leg_marker_the_model_is_skipped_with_the_reason() -> None:
    """Degradation: with none of the frame markers (KNE, ANK, TOE) the stage raises, naming
    them (run.py lists it as skipped)."""
    trial = pig_trial(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Hole.c3d"), 0.016)
    centres = joints.joint_centres(trial, joints_settings(CONFIG))
    for name in ("RKNE", "LKNE", "RANK", "LANK", "RTOE", "LTOE"):
        del trial.markers[name]
    with pytest.raises(TrialError, match=r"no RKNE marker.*no LTOE marker"):
        model_3d(trial, centres, None)


# ---------------------------------------------------------------------------------------------
# the stage in a run: outputs and degradation


def test_kinematics_3d_and_cycles_3d_through_the_api() -> None:
    """Vicon reference and convention (DESIGN §4): ``pipeline.process`` on a PiG motion trial
    with its static gives ``kinematics_3d`` with DESIGN §4's columns, each angle within 0.5° RMS
    of Vicon's, and ``cycles_3d`` in cycles.csv's long format with the 3-D variables."""
    import pipeline

    path = shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")
    result = pipeline.process(
        path,
        static=path.with_name("PiG_Calibration-FlatFoot-Full.c3d"),
        subject={"marker_diameter_mm": 16.0},
        config={"joints": {"foot_flat": True}},
    )
    assert result.stages["model_3d"]["status"] == "ok"
    table = result.tables["kinematics_3d"]
    expected = ["time_s"]
    for side in "rl":
        for joint in ("pelvis", "hip", "knee", "ankle"):
            expected += [f"{side}_{joint}_angle_{axis}_deg" for axis in "xyz"]
        expected.append(f"{side}_foot_progression_deg")
    assert table.columns.tolist() == expected
    vicon = vicon_points(path)
    for side in "rl":
        reference = vicon_angles(vicon, f"{side.upper()}KneeAngles")
        for k, axis in enumerate("xyz"):
            error = table[f"{side}_knee_angle_{axis}_deg"].to_numpy() - reference[:, k]
            assert rms(error) <= ANGLE_TARGET_DEG, (side, axis)
    cycles = result.tables["cycles_3d"]
    assert cycles.columns.tolist() == result.tables["cycles"].columns.tolist()
    angles = {name[2:] for name in expected[1:]}
    kinetics = set(cycles["variable"]) - angles  # the 3-D kinetics' (tests/test_model_3d_kinetics)
    assert angles <= set(cycles["variable"])
    assert all("_moment_" in v or "_power_3d_" in v for v in kinetics)
    assert set(cycles["side"]) == {"r", "l"}
    assert cycles.groupby(["side", "variable", "cycle"]).size().eq(101).all()


def test_a_cluster_trial_without_static_runs_the_planar_model_only(tmp_path: Path) -> None:
    """Degradation (DESIGN §6): the OpenSim walk alone (no static: no virtual markers) has thigh
    and shank clusters and no Plug-in Gait leg marker: the 3-D model is skipped with the reason,
    as not applying (it does not make the trial partial), and the planar model runs."""
    import shutil

    import pipeline

    source = shared_path("opensim_gait2354", "subject01_walk1.trc")
    for name in ("subject01_walk1.trc", "subject01_walk1_grf.mot"):
        shutil.copy(source.with_name(name), tmp_path / name)
    result = pipeline.process(tmp_path / "subject01_walk1.trc")
    assert result.stages["calibration"]["status"] == "skipped"
    stage = result.stages["model_3d"]
    assert stage["status"] == "skipped" and stage["applies"] is False
    assert "Plug-in Gait" in stage["reason"] and "KNE" in stage["reason"]
    assert result.stages["planar"]["status"] == "ok"
    assert "kinematics" in result.tables and "kinematics_3d" not in result.tables


def test_the_opensim_trial_gets_the_3d_model_from_virtual_markers() -> None:
    """OpenSim reference (gait2354 IK of the same trial, stored in the data folder): with its
    static, the knee and ankle markers calibrated into the thigh and shank clusters give the
    3-D model; its sagittal hip, knee and ankle angles follow IK's with r ≥ 0.95 (the issue's
    figure for agreement with OpenSim) on both sides."""
    import pipeline

    path = shared_path("opensim_gait2354", "subject01_walk1.trc")
    result = pipeline.process(path, static=path.with_name("subject01_static.trc"))
    stage = result.stages["model_3d"]
    assert stage["status"] == "ok"
    assert set(stage["virtual_markers"]) == {"RKNE", "LKNE", "RANK", "LANK"}
    ik, _ = read_mot(path.with_name("subject01_walk1_ik_gait2354.mot"))
    ours = result.tables["kinematics_3d"]
    for side in "rl":
        for coordinate, column, sign in (
            (f"hip_flexion_{side}", f"{side}_hip_angle_x_deg", 1.0),
            (f"knee_angle_{side}", f"{side}_knee_angle_x_deg", -1.0),  # OpenSim: flexion −
            (f"ankle_angle_{side}", f"{side}_ankle_angle_x_deg", 1.0),
        ):
            reference = sign * np.interp(ours["time_s"], ik["time"], ik[coordinate])
            r = np.corrcoef(reference, ours[column])[0, 1]
            assert r >= 0.95, (coordinate, r)


def test_every_plug_in_gait_angle_is_read_in_the_unit_of_its_program() -> None:
    """Convention (Vicon's files): Nexus writes all of Plug-in Gait's angle parameters in
    radians, the foot offsets (which the Nexus angle tests above reproduce Vicon's outputs with)
    as the thigh and shank rotations and the tibial torsion (its .vsk gives them one
    ``QUANTITY="angle"``; the shared Nexus files store 0 for the last three, so a value is set
    here); Workstation in degrees (sample 09's .mp: torsion −26, the value that gives Vicon's
    tibia bones in the torsion test above)."""
    from pipeline.io.c3d import read_c3d
    from pipeline.io.vsk import subject_values_from_vicon

    path = shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")
    processing = dict(read_c3d(path).parameters["PROCESSING"])
    processing.update(RTibialTorsion=[0.35], LThighRotation=[-0.1], RShankRotation=[0.2])
    nexus = subject_values_from_vicon(processing, angles_in_radians=True)
    assert nexus["r_static_plantar_flexion_rad"] == pytest.approx(0.16275, abs=1e-5)
    assert nexus["r_tibial_torsion_rad"] == pytest.approx(0.35)
    assert nexus["l_thigh_rotation_rad"] == pytest.approx(-0.1)
    assert nexus["r_shank_rotation_rad"] == pytest.approx(0.2)
    workstation, _, _ = sample09()
    torsion = workstation.subject["r_tibial_torsion_rad"]
    assert torsion.source == "mp:42798.mp" and torsion.value == pytest.approx(np.radians(-26.0))


def test_foot_offsets_read_in_the_unit_each_vicon_program_writes() -> None:
    """Vicon reference (the files' own values, which the angle tests above reproduce Vicon's
    outputs with): Nexus's PROCESSING holds the offsets in radians (PiG_Motion-FlatFoot-Full:
    RStaticPlantFlex 0.16275), Workstation's .mp in degrees (sample 09: −3.75463)."""
    nexus = pig_trial(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"), 0.016)
    assert nexus.subject["r_static_plantar_flexion_rad"].value == pytest.approx(0.16275, abs=1e-5)
    workstation, _, _ = sample09()
    value = workstation.subject["r_static_plantar_flexion_rad"]
    assert value.source == "mp:42798.mp"
    assert value.value == pytest.approx(np.radians(-3.75463), abs=1e-7)
