"""OpenSim exports: round trip through our readers, against OpenSim's own example files, and
loaded by OpenSim itself when the ``opensim`` package is importable.

OpenSim's example trial ``subject01_walk1`` is already in OpenSim's frame (Y up, X forward), so
its export must give back the original marker coordinates and, up to our GRF low-pass, the
original ``subject01_walk1_grf.mot``.

The results in OpenSim's terms (``kinematics.mot``, ``inverse_dynamics.sto``) are checked against
the sign conventions OpenSim documents (``knee_angle`` negative in flexion; hip flexor, knee
extensor, ankle dorsiflexor moments +), loaded by OpenSim as ``TimeSeriesTable``s, and compared
with OpenSim's own inverse dynamics of the OpenSim trial, run in the test from the exported loads.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import opensim_inverse_dynamics, reference_module, shared_path
from test_report_rerun import SIM_WALK, stage_cache, trial_results  # noqa: F401

from pipeline.io.mot import read_mot
from pipeline.io.trc import read_trc
from pipeline.report.opensim import CENTRE_NAMES, write_opensim


@pytest.fixture(scope="module")
def sim(stage_cache):  # noqa: F811
    return trial_results(SIM_WALK, stage_cache)


@pytest.fixture(scope="module")
def sim_export(sim, tmp_path_factory):
    folder = tmp_path_factory.mktemp("osim") / "opensim"
    written = ["markers.trc", "grf.mot", "external_loads.xml", "kinematics.mot"]
    assert write_opensim(folder, sim) == [*written, "inverse_dynamics.sto"]
    return folder


@pytest.fixture(scope="module")
def osim_walk(stage_cache):  # noqa: F811
    return trial_results(shared_path("opensim_gait2354", "subject01_walk1.trc"), stage_cache)


OPENSIM_MASS_KG = 72.6  # PROVENANCE.md of opensim_gait2354: the subject's mass in OpenSim's model


@pytest.fixture(scope="module")
def osim_walk_kinetics(tmp_path_factory):
    """The OpenSim trial with its mass (so that it has dynamics), written with the csv and
    opensim outputs."""
    import pipeline

    trial = pipeline.process(
        shared_path("opensim_gait2354", "subject01_walk1.trc"),
        subject={"mass_kg": OPENSIM_MASS_KG},
    )
    return trial.write(tmp_path_factory.mktemp("osim_id"), outputs="csv,opensim")


@pytest.fixture(scope="module")
def osim_export(osim_walk, tmp_path_factory):
    folder = tmp_path_factory.mktemp("osim_walk") / "opensim"
    write_opensim(folder, osim_walk)
    return folder


def test_markers_round_trip_in_opensim_frame(sim, sim_export):
    trc = read_trc(sim_export / "markers.trc")
    assert trc.units == "mm"
    np.testing.assert_allclose(trc.time_s, sim.trial.time_s, atol=1e-9)
    rotation = sim.trial.axes.rotation
    for name, xyz in sim.trial.markers.items():
        expected = xyz @ rotation.T
        got = trc.points[:, trc.labels.index(name)] * trc.point_scale_m
        np.testing.assert_allclose(got, expected, atol=1e-8, equal_nan=True)
    for name in CENTRE_NAMES:
        got = trc.points[:, trc.labels.index(name)] * trc.point_scale_m
        np.testing.assert_allclose(got, sim.centres.point(name) @ rotation.T, atol=1e-8)


def test_opensim_frame_is_y_up_x_forward(sim, sim_export):
    # the simulated lab is Z up, walking +X: OpenSim (X, Y, Z) = lab (X, Z, −Y)
    trc = read_trc(sim_export / "markers.trc")
    lab = sim.trial.markers["RASI"]
    got = trc.points[:, trc.labels.index("RASI")] / 1e3
    np.testing.assert_allclose(got, np.column_stack([lab[:, 0], lab[:, 2], -lab[:, 1]]), atol=1e-8)
    grf, _ = read_mot(sim_export / "grf.mot")
    assert grf["ground_force_vy"].max() > 600  # vertical is Y
    assert (
        grf["ground_force_pz"][grf["ground_force_vy"] > 100].mean()
        > grf["1_ground_force_pz"][grf["1_ground_force_vy"] > 100].mean()
    )  # the right foot is on the +Z side


def test_grf_round_trip_and_swing_values(sim, sim_export):
    grf, header = read_mot(sim_export / "grf.mot")
    assert header["in_degrees"] is False
    assert not grf.isna().any().any()  # OpenSim needs numbers everywhere
    np.testing.assert_allclose(grf["time"], sim.trial.time_s, atol=1e-9)
    rotation = sim.trial.axes.rotation
    for side, prefix in (("r", ""), ("l", "1_")):
        load = sim.trial.feet[side]
        force = grf[[f"{prefix}ground_force_v{a}" for a in "xyz"]].to_numpy()
        cop = grf[[f"{prefix}ground_force_p{a}" for a in "xyz"]].to_numpy()
        torque = grf[[f"{prefix}ground_torque_{a}" for a in "xyz"]].to_numpy()
        stance = load.contact & np.all(np.isfinite(load.force_N), axis=1)
        np.testing.assert_allclose(force[stance], load.force_N[stance] @ rotation.T, rtol=1e-8)
        np.testing.assert_allclose(cop[stance], load.cop_m[stance] @ rotation.T, atol=1e-9)
        free = np.nan_to_num(load.free_moment_Nm[stance]) @ rotation.T
        np.testing.assert_allclose(torque[stance], free, atol=1e-8)
        assert np.all(force[~stance] == 0) and np.all(torque[~stance] == 0)
        assert np.all(np.isin(cop[~stance], cop[stance]))  # held at a contact COP


def test_hold_nearest_fills_each_column_from_its_last_value():
    """Swing-phase COP for OpenSim: each column's NaN take its previous value, leading NaN the
    first value, and a column without any value becomes zeros."""
    from pipeline.report.opensim import hold_nearest

    nan = np.nan
    values = np.array([[nan, 1.0, nan], [2.0, nan, nan], [nan, nan, nan], [3.0, 4.0, nan]])
    expected = np.array([[2.0, 1.0, 0.0], [2.0, 1.0, 0.0], [2.0, 1.0, 0.0], [3.0, 4.0, 0.0]])
    np.testing.assert_array_equal(hold_nearest(values), expected)


def test_external_loads_name_the_feet_and_the_columns(sim_export):
    root = ET.parse(sim_export / "external_loads.xml").getroot()
    loads = root.find("ExternalLoads")
    assert loads.find("datafile").text == "grf.mot"
    columns = set(read_mot(sim_export / "grf.mot")[0].columns)
    bodies = {}
    for force in loads.find("objects").findall("ExternalForce"):
        bodies[force.get("name")] = force.find("applied_to_body").text
        assert force.find("force_expressed_in_body").text == "ground"
        for tag, ends in (("force_identifier", "xyz"), ("point_identifier", "xyz")):
            prefix = force.find(tag).text
            assert {prefix + a for a in ends} <= columns
        torque = force.find("torque_identifier").text
        assert {torque + a for a in "xyz"} <= columns
    assert bodies == {"right": "calcn_r", "left": "calcn_l"}


def test_opensim_example_trial_gives_back_its_own_files(osim_walk, osim_export):
    original = read_trc(shared_path("opensim_gait2354", "subject01_walk1.trc"))
    export = read_trc(osim_export / "markers.trc")
    np.testing.assert_allclose(export.time_s, original.time_s, atol=1e-9)
    for label in ("R.ASIS", "L.Heel", "R.Toe.Tip", "V.Sacral"):
        got = export.points[:, export.labels.index(label)]
        want = original.points[:, original.labels.index(label)]
        np.testing.assert_allclose(got, want, atol=1e-3)  # mm; no rotation in this lab
    ref, _ = read_mot(shared_path("opensim_gait2354", "subject01_walk1_grf.mot"))
    ours, _ = read_mot(osim_export / "grf.mot")
    ref = ref.iloc[::10].reset_index(drop=True)  # 600 Hz plates, 60 Hz markers; times rounded
    np.testing.assert_allclose(ref["time"], ours["time"], atol=1e-4)
    for prefix in ("", "1_"):
        stance = ours[f"{prefix}ground_force_vy"].to_numpy() > 50
        for axis in "xyz":
            col = f"{prefix}ground_force_v{axis}"
            err = np.abs(ours[col].to_numpy() - ref[col].to_numpy())[stance]
            assert err.max() < 0.01 * 800  # within 1 % of body weight (our 30 Hz low-pass)
            col = f"{prefix}ground_force_p{axis}"
            err = np.abs(ours[col].to_numpy() - ref[col].to_numpy())[stance]
            assert err.max() < 0.002  # m


def test_opensim_loads_the_exports(osim_export):
    osim = reference_module("opensim")
    model = osim.Model(str(shared_path("opensim_gait2354", "subject01_simbody.osim")))
    markers = osim.MarkerData(str(osim_export / "markers.trc"))
    assert markers.getNumFrames() == 151
    loads = osim.ExternalLoads(str(osim_export / "external_loads.xml"), True)
    model.addModelComponent(loads)
    model.initSystem()
    left = loads.get("left")
    assert left.get_applied_to_body() == "calcn_l"
    force = left.getForceAtTime(0.6)
    ref, _ = read_mot(shared_path("opensim_gait2354", "subject01_walk1_grf.mot"))
    row = ref.iloc[(ref["time"] - 0.6).abs().argmin()]
    assert force.get(1) == pytest.approx(row["1_ground_force_vy"], abs=8.0)


def test_results_carry_opensim_names_and_signs(sim, sim_export):
    """Analytic (the sign conventions): kinematics.mot has gait10dof18musc's coordinates in
    degrees, knee_angle = −knee flexion, hip flexion and dorsiflexion as they are, pelvis_tilt
    = −(anterior tilt); inverse_dynamics.sto has hip_flexion_r_moment = −(hip extensor moment),
    knee extensor + on both sides, ankle_angle_r_moment = −(plantarflexor moment)."""
    import pandas as pd

    kin, header = read_mot(sim_export / "kinematics.mot")
    assert header["in_degrees"] is True
    assert list(kin.columns) == [
        "time",
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
        "hip_flexion_r",
        "knee_angle_r",
        "ankle_angle_r",
        "hip_flexion_l",
        "knee_angle_l",
        "ankle_angle_l",
        "lumbar_extension",
    ]
    ours = pd.DataFrame(sim.kinematics.columns())
    np.testing.assert_allclose(kin["time"], sim.trial.time_s, atol=1e-9)
    for side in ("r", "l"):
        np.testing.assert_allclose(
            kin[f"knee_angle_{side}"], -ours[f"{side}_knee_flexion_deg"], atol=1e-6
        )
        np.testing.assert_allclose(
            kin[f"hip_flexion_{side}"], ours[f"{side}_hip_flexion_deg"], atol=1e-6
        )
        np.testing.assert_allclose(
            kin[f"ankle_angle_{side}"], ours[f"{side}_ankle_dorsiflexion_deg"], atol=1e-6
        )
    np.testing.assert_allclose(kin["pelvis_tilt"], -ours["pelvis_tilt_deg"], atol=1e-6)
    hips = (sim.centres.point("r_hjc") + sim.centres.point("l_hjc")) / 2
    np.testing.assert_allclose(kin["pelvis_tx"], hips[:, 0], atol=1e-9)  # lab +X is the walk
    np.testing.assert_allclose(kin["pelvis_ty"], hips[:, 2], atol=1e-9)  # lab +Z is up
    moments, header = read_mot(sim_export / "inverse_dynamics.sto")
    assert header["in_degrees"] is False
    dyn = pd.DataFrame(sim.dynamics.dynamics.columns())
    for side in ("r", "l"):
        np.testing.assert_allclose(
            moments[f"hip_flexion_{side}_moment"], -dyn[f"{side}_hip_moment_Nm"], atol=1e-6
        )
        np.testing.assert_allclose(
            moments[f"knee_angle_{side}_moment"], dyn[f"{side}_knee_moment_Nm"], atol=1e-6
        )
        np.testing.assert_allclose(
            moments[f"ankle_angle_{side}_moment"], -dyn[f"{side}_ankle_moment_Nm"], atol=1e-6
        )


def test_opensim_reads_the_results_as_time_series_tables(sim, sim_export):
    """Reference: OpenSim's own reader (``TimeSeriesTable``) takes both files, with the
    columns and values written."""
    osim = reference_module("opensim")
    kin = osim.TimeSeriesTable(str(sim_export / "kinematics.mot"))
    assert kin.getNumRows() == sim.trial.n_frames
    assert "knee_angle_r" in list(kin.getColumnLabels())
    assert kin.getTableMetaDataAsString("inDegrees") == "yes"
    knee = np.array(kin.getDependentColumn("knee_angle_r").to_numpy())
    np.testing.assert_allclose(knee, -sim.kinematics.columns()["r_knee_flexion_deg"], atol=1e-6)
    moments = osim.TimeSeriesTable(str(sim_export / "inverse_dynamics.sto"))
    hip = np.array(moments.getDependentColumn("hip_flexion_r_moment").to_numpy())
    ours = -sim.dynamics.dynamics.columns()["r_hip_moment_Nm"]
    np.testing.assert_allclose(hip, ours, atol=1e-6, equal_nan=True)


def test_hip_moment_follows_opensim_inverse_dynamics(osim_walk_kinetics, tmp_path):
    """Reference: OpenSim 4.6's InverseDynamicsTool on the scaled gait10dof18musc model, with
    the trial's OpenSim IK (``subject01_walk1_ik_gait10dof18musc.mot``, shared data) and our
    exported ``external_loads.xml`` (so both use the same loads), muscles excluded and the
    coordinates low-passed at 6 Hz as in OpenSim's example setup. The issue's target: our
    hip_flexion_r_moment against OpenSim's has r ≥ 0.9 (the knee and ankle are held too)."""
    theirs = opensim_inverse_dynamics(
        shared_path("opensim_gait2354", "gait10dof18musc_subject01.osim"),
        shared_path("opensim_gait2354", "subject01_walk1_ik_gait10dof18musc.mot"),
        osim_walk_kinetics / "opensim" / "external_loads.xml",
        (0.0, 2.5),
        tmp_path,
        6.0,
    )
    ours, _ = read_mot(osim_walk_kinetics / "opensim" / "inverse_dynamics.sto")
    for column in ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"):
        mine = ours[column].to_numpy()
        reference = np.interp(ours["time"], theirs["time"], theirs[column])
        valid = np.isfinite(mine)
        assert valid.mean() > 0.9
        assert np.corrcoef(mine[valid], reference[valid])[0, 1] >= 0.9, column


def test_joint_angles_follow_opensim_inverse_kinematics(osim_walk_kinetics):
    """Reference: OpenSim 4.6's IK of the same trial on the scaled gait10dof18musc model
    (``subject01_walk1_ik_gait10dof18musc.mot``, shared data). With OpenSim's names and signs,
    each sagittal joint angle correlates with OpenSim's at r ≥ 0.9 (the issue's agreement
    criterion for the moments; the zeros differ by the offsets the README lists). The pelvic
    tilt is left out: it varies by about 1° SD here, and the planar model's pelvis takes up
    the list and rotation that the 3-D markers show."""
    ours, _ = read_mot(osim_walk_kinetics / "opensim" / "kinematics.mot")
    theirs, _ = read_mot(shared_path("opensim_gait2354", "subject01_walk1_ik_gait10dof18musc.mot"))
    np.testing.assert_allclose(ours["time"], theirs["time"], atol=1e-6)
    for side in ("r", "l"):
        for joint in ("hip_flexion", "knee_angle", "ankle_angle"):
            column = f"{joint}_{side}"
            mine, reference = ours[column].to_numpy(), theirs[column].to_numpy()
            valid = np.isfinite(mine)
            assert valid.mean() > 0.9
            assert np.corrcoef(mine[valid], reference[valid])[0, 1] >= 0.9, column
