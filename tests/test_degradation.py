"""Graceful degradation (issue 17 item 3): a missing marker costs only what needs it.

Two kinds of test: analytic cases of the heel-less foot (a rigid foot turned through known
angles, where the heel must come back exactly), and a real walk (btkdata PiG
``PiG_Motion-FlatFoot-Full.c3d``) with a foot marker taken away, compared with the same walk
whole: the issue's target is that the hip and knee angles change by at most 0.5° RMS.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_path

from pipeline.batch.cache import StageCache
from pipeline.batch.run import run_stages
from pipeline.batch.sessions import TrialJob
from pipeline.config import Settings, load_config
from pipeline.stages.planar import flat_foot_geometry, foot_geometry, heel_from_toe_and_ankle

#: The issue's bound on what losing a foot marker may do to the hip and knee angles.
HIP_KNEE_RMS_DEG = 0.5


def _rotate(v, theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)


def test_heel_from_toe_and_ankle_is_exact_on_a_rigid_foot():
    """Analytic: a rigid foot (heel (-0.05, -0.06), toe (0.15, -0.06) from the AJC) moved and
    turned through ±40°: the heel rebuilt from AJC and toe is the true heel to rounding."""
    theta = np.linspace(-0.7, 0.7, 50)
    ajc = np.stack([np.linspace(0.0, 1.2, 50), 0.08 + 0.02 * np.sin(theta)], axis=1)
    heel = ajc + _rotate(np.array([-0.05, -0.06]), theta)
    toe = ajc + _rotate(np.array([0.15, -0.06]), theta)
    geometry = foot_geometry(ajc, heel, toe)
    np.testing.assert_allclose(geometry, (-0.05, -0.06, 0.15), atol=1e-12)
    np.testing.assert_allclose(heel_from_toe_and_ankle(ajc, toe, geometry), heel, atol=1e-12)


def test_flat_foot_geometry_finds_the_level_sole():
    """Analytic: a foot level (heel and toe at one height) in its lowest ankle frames and tilted
    elsewhere: the toe's offset in the flat frames is (t_x, h_y); the heel goes below the AJC."""
    theta = np.concatenate([np.zeros(20), np.linspace(0.1, 0.6, 80)])
    ajc = np.stack([np.zeros(100), 0.08 + 0.1 * (theta > 0)], axis=1)
    toe = ajc + _rotate(np.array([0.14, -0.05]), theta)
    assert flat_foot_geometry(ajc, toe) == pytest.approx((0.0, -0.05, 0.14), abs=1e-12)


def _walk_without(tmp_path, labels, with_static=False, planar_method=None):
    """Stage results of the PiG walk with ``labels`` renamed to labels no marker set knows."""
    import ezc3d

    c3d = ezc3d.c3d(str(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")))
    names = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    for label in labels:
        names[names.index(label)] = f"unused_{label}"
    c3d["parameters"]["POINT"]["LABELS"]["value"] = names
    session = tmp_path / "_".join(labels or ["whole"])
    session.mkdir()
    c3d.write(str(session / "walk.c3d"))
    static = None
    if with_static:
        static = shared_path("btkdata", "PiG", "PiG_Calibration-FlatFoot-Full.c3d")
    job = TrialJob(session / "walk.c3d", session, static, False)
    config = load_config()
    if planar_method is not None:
        config["planar"]["method"] = planar_method
    return run_stages(job, Settings.from_config(config), StageCache(None))


def _rms_deg(a, b):
    return float(np.degrees(np.sqrt(np.nanmean((a - b) ** 2))))


@pytest.fixture(scope="module")
def whole_walk(tmp_path_factory):
    return _walk_without(tmp_path_factory.mktemp("whole"), [])


def test_heel_deleted_changes_hip_and_knee_by_at_most_half_a_degree(whole_walk, tmp_path):
    """Real walk without RHEE (no static): the foot is made from toe and ankle, flagged; hip and
    knee angles within the issue's 0.5° RMS of the whole walk's; dynamics still runs."""
    results = _walk_without(tmp_path, ["RHEE"])
    planar = results.stages["planar"]
    assert planar["status"] == "ok"
    assert any(
        n.startswith("r foot from the toe point and ankle centre (no RHEE): assumed")
        for n in planar["notes"]
    )
    angles, whole = results.kinematics.angles_rad, whole_walk.kinematics.angles_rad
    for side in "rl":
        for joint in ("hip_flexion", "knee_flexion"):
            key = f"{side}_{joint}"
            assert _rms_deg(angles[key], whole[key]) <= HIP_KNEE_RMS_DEG, key
    assert np.isfinite(angles["r_ankle_dorsiflexion"]).all()
    assert results.centres.sources["r_heel"] == "missing: no RHEE marker"
    assert results.stages["dynamics"]["status"] == "ok"


def test_heel_deleted_takes_the_foot_angle_offset_from_the_static(tmp_path):
    """Real walk without RHEE, with its session's static (heel present): the heel → toe angle
    comes from the static's foot geometry, and the planar notes say so."""
    results = _walk_without(tmp_path, ["RHEE"], with_static=True)
    notes = results.stages["planar"]["notes"]
    assert (
        "r foot from the toe point and ankle centre (no RHEE): heel → toe angle from the foot "
        "geometry of static PiG_Calibration-FlatFoot-Full"
    ) in notes


def test_toe_deleted_drops_the_foot_alone(whole_walk, tmp_path):
    """Real walk without RTOE: the right foot is dropped with its reason (ankle and foot angle
    empty), hip and knee within 0.5° RMS, the left foot untouched; dynamics is skipped with the
    reason instead of failing."""
    results = _walk_without(tmp_path, ["RTOE"])
    assert results.stages["planar"]["status"] == "ok"
    assert (
        "r foot dropped (no RTOE): ankle angle and the segments' columns left empty"
        in results.stages["planar"]["notes"]
    )
    kin = results.kinematics
    assert kin.dropped == {"r_foot": "no RTOE"}
    columns = kin.columns()
    assert np.isnan(columns["r_ankle_dorsiflexion_deg"]).all()
    assert np.isnan(columns["r_foot_angle_deg"]).all()
    assert np.isfinite(columns["l_ankle_dorsiflexion_deg"]).all()
    whole = whole_walk.kinematics.angles_rad
    for side in "rl":
        for joint in ("hip_flexion", "knee_flexion"):
            key = f"{side}_{joint}"
            assert _rms_deg(kin.angles_rad[key], whole[key]) <= HIP_KNEE_RMS_DEG, key
    dynamics = results.stages["dynamics"]
    reason = "segment without kinematics (r foot: no RTOE): no joint moments"
    assert dynamics == {
        "status": "skipped",
        "reason": reason,
        "kinetics_3d": {"status": "skipped", "reason": reason},  # the 3-D foot lacks RTOE too
    }


def test_ankle_marker_deleted_drops_shank_and_foot_alone(whole_walk, tmp_path):
    """Real walk without RANK (and no medial malleolus, no static, no ankle cluster): the ankle
    centre cannot be placed, so the right shank and foot are dropped with that reason and the
    left leg keeps every angle. The hip angles: in the rigid chain the knee no longer shares
    the shank's fit, so they may move by what the chain redistributes, the thigh and shank
    length variation of the whole walk over the thigh length (radians)."""
    results = _walk_without(tmp_path, ["RANK"])
    assert results.stages["joints"]["status"] == "ok"
    assert results.centres.sources["r_ajc"].startswith(
        "missing: cannot place the right ankle centre: no RANK/RMED pair"
    )
    kin = results.kinematics
    assert set(kin.dropped) == {"r_shank", "r_foot"}
    assert any(
        n.startswith("r shank and foot dropped (cannot place the right ankle centre")
        for n in kin.quality
    )
    for name in ("r_knee_flexion", "r_ankle_dorsiflexion"):
        assert np.isnan(kin.angles_rad[name]).all(), name
    whole = whole_walk.kinematics
    for side in "rl":
        key = f"{side}_hip_flexion"
        redistributed = whole.length_rms_m[f"{side}_thigh"] + whole.length_rms_m[f"{side}_shank"]
        bound = np.degrees(redistributed / whole.link_lengths_m[f"{side}_thigh"])
        assert _rms_deg(kin.angles_rad[key], whole.angles_rad[key]) <= bound, key
    assert np.isfinite(kin.angles_rad["l_ankle_dorsiflexion"]).all()
    assert results.stages["dynamics"]["status"] == "skipped"


def test_ankle_marker_deleted_leaves_joint_centre_hip_angles_exact(tmp_path):
    """Real walk without RANK, angles straight from the joint centres (planar method
    ``joint_centres``): the hip angle is HJC → KJC against the HAT and never sees the ankle, so
    it is bit-identical to the whole walk's; the right knee and ankle angles are empty."""
    whole = _walk_without(tmp_path, [], planar_method="joint_centres").kinematics
    kin = _walk_without(tmp_path, ["RANK"], planar_method="joint_centres").kinematics
    for key in ("r_hip_flexion", "l_hip_flexion", "l_knee_flexion", "l_ankle_dorsiflexion"):
        np.testing.assert_array_equal(kin.angles_rad[key], whole.angles_rad[key], err_msg=key)
    assert np.isnan(kin.angles_rad["r_knee_flexion"]).all()
