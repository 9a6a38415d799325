"""TRC / MOT / STO readers and writers, Vicon VSK and MP subject files.

References: the OpenSim example trial (opensim_gait2354/PROVENANCE.md), the pyCGM subject files
and the c3d.org ``42798.mp`` (their PROVENANCE facts), and the file text itself parsed by the
simplest possible means in the test.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from conftest import reference_module, shared_path

from pipeline.errors import TrialError
from pipeline.io.c3d import read_c3d
from pipeline.io.mot import read_mot, write_mot
from pipeline.io.trc import read_trc, write_trc
from pipeline.io.vsk import read_mp, read_vsk, subject_values_from_vicon

OPENSIM = ("opensim_gait2354",)


# --- TRC -------------------------------------------------------------------------------------


def test_walk_trc_matches_provenance_facts():
    path = shared_path(*OPENSIM, "subject01_walk1.trc")
    trc = read_trc(path)
    assert trc.points.shape == (151, 41, 3)
    assert trc.rate_hz == 60.0 and trc.units == "mm" and trc.point_scale_m == 1e-3
    assert trc.labels[:3] == ["R.ASIS", "L.ASIS", "V.Sacral"] and trc.labels[-1] == "Top.Head"
    assert np.array_equal(trc.frames, np.arange(1, 152))
    # exact frame times, not the Time column rounded to 1 ms
    assert np.array_equal(trc.time_s, np.arange(151) / 60.0)
    assert trc.time_column_s[1] == 0.017
    assert np.max(np.abs(trc.time_column_s - trc.time_s)) <= 0.0005 + 1e-12
    assert not np.isnan(trc.points).any()  # "no gaps"


def test_walk_trc_values_equal_the_file_text():
    path = shared_path(*OPENSIM, "subject01_walk1.trc")
    trc = read_trc(path)
    rows = [line.split("\t") for line in path.read_text().splitlines()[6:]]
    frame_10 = [float(v) for v in rows[9][2 : 2 + 3 * 41]]
    assert int(rows[9][0]) == 10
    np.testing.assert_array_equal(trc.points[9].ravel(), frame_10)
    top_head_last = [float(v) for v in rows[150][2 + 3 * 40 : 2 + 3 * 41]]
    np.testing.assert_array_equal(trc.points[150, 40], top_head_last)


@pytest.mark.parametrize("name", ["subject01_walk1.trc", "subject01_static.trc"])
def test_trc_every_value_is_pythons_float_of_its_cell(name, tmp_path):
    """File text (reference: Python's float of every cell, split by hand): the one-pass reader
    of plain rows gives the same double, bit for bit, for every number of the file; a copy with
    one marker blanked in frame 1 (read cell by cell) gives the same numbers and NaN there."""
    path = shared_path(*OPENSIM, name)
    lines = path.read_text().splitlines()
    rows = [line.split("\t") for line in lines[6:] if line.strip()]
    trc = read_trc(path)
    n = 2 + 3 * len(trc.labels)
    expected = np.array([[float(v) for v in row[:n]] for row in rows])
    assert trc.points.reshape(len(rows), -1).tobytes() == expected[:, 2:].tobytes()
    assert trc.time_column_s.tobytes() == expected[:, 1].tobytes()
    cells = lines[6].split("\t")
    cells[2:5] = ["", "", ""]
    (tmp_path / name).write_text("\n".join([*lines[:6], "\t".join(cells), *lines[7:]]) + "\n")
    gap = read_trc(tmp_path / name)
    expected[0, 2:5] = np.nan
    np.testing.assert_array_equal(gap.points.reshape(len(rows), -1), expected[:, 2:])


def test_static_trc_has_the_epicondyle_and_malleolus_markers():
    trc = read_trc(shared_path(*OPENSIM, "subject01_static.trc"))
    assert trc.points.shape == (300, 49, 3)
    for name in ("R.Knee.Lat", "R.Knee.Med", "L.Knee.Lat", "L.Knee.Med", "R.Ankle.Lat"):
        assert name in trc.labels
    assert trc.time_s[-1] == pytest.approx(299 / 60.0, abs=0)


def test_trc_round_trip_within_print_precision(tmp_path):
    trc = read_trc(shared_path(*OPENSIM, "subject01_walk1.trc"))
    points_m = trc.points * trc.point_scale_m
    points_m[10:14, 3] = np.nan  # a gap is written as empty fields and read back as NaN
    out = tmp_path / "markers.trc"
    write_trc(out, trc.labels, points_m, trc.rate_hz, first_frame=5)
    back = read_trc(out)
    assert back.labels == trc.labels and back.units == "mm" and back.rate_hz == 60.0
    assert np.array_equal(back.frames, np.arange(5, 156))
    np.testing.assert_allclose(back.time_column_s, (back.frames - 1) / 60.0, atol=5e-9)
    assert np.array_equal(np.isnan(back.points), np.isnan(points_m))
    np.testing.assert_allclose(back.points * 1e-3, points_m, atol=5e-10, equal_nan=True)


def test_trc_written_in_metres(tmp_path):
    points_m = np.random.default_rng(1).normal(size=(7, 2, 3))
    write_trc(tmp_path / "m.trc", ["A", "B"], points_m, 100.0, units="m")
    back = read_trc(tmp_path / "m.trc")
    assert back.point_scale_m == 1.0
    np.testing.assert_allclose(back.points, points_m, atol=5e-7)


def _broken_copy(tmp_path, keep_lines=None, edit=None):
    lines = shared_path(*OPENSIM, "subject01_walk1.trc").read_text().splitlines()
    if keep_lines is not None:
        lines = lines[:keep_lines]
    if edit is not None:
        lines = edit(lines)
    path = tmp_path / "walk.trc"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_truncated_trc_is_a_one_line_trial_error(tmp_path):
    path = _broken_copy(tmp_path, keep_lines=100)
    with pytest.raises(TrialError, match=r"walk\.trc: truncated file: header says 151 frames"):
        read_trc(path)


def test_trc_row_cut_mid_line_is_ragged(tmp_path):
    def cut(lines):
        lines[-1] = lines[-1][: len(lines[-1]) // 2]
        return lines

    with pytest.raises(TrialError, match="ragged row at line 157"):
        read_trc(_broken_copy(tmp_path, edit=cut))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda lines: ["Hello", *lines[1:]], "not a TRC file"),
        (lambda lines: [lines[0], lines[1], "\t".join(["abc"] * 8), *lines[3:]], "DataRate"),
        (
            lambda lines: [*lines[:2], lines[2].replace("\tmm\t", "\tfurlong\t"), *lines[3:]],
            "unknown length unit",
        ),
        (lambda lines: [*lines[:3], lines[3].replace("Top.Head", ""), *lines[4:]], "NumMarkers"),
    ],
)
def test_bad_trc_header(tmp_path, edit, message):
    with pytest.raises(TrialError, match=message) as err:
        read_trc(_broken_copy(tmp_path, edit=edit))
    assert "\n" not in str(err.value)


# --- MOT / STO -------------------------------------------------------------------------------


def test_grf_mot_columns_and_header():
    path = shared_path(*OPENSIM, "subject01_walk1_grf.mot")
    df, header = read_mot(path)
    assert df.shape == (1501, 19)
    assert header["version"] == "1" and header["in_degrees"] is True
    assert list(df.columns[:4]) == ["time", "ground_force_vx", "ground_force_vy", "ground_force_vz"]
    assert "1_ground_torque_z" in df.columns
    assert df["time"].iloc[0] == 0.0 and df["time"].iloc[-1] == pytest.approx(2.5)
    first_row = path.read_text().splitlines()[7].split()
    np.testing.assert_array_equal(df.iloc[0].to_numpy(), [float(v) for v in first_row])
    assert df["ground_force_py"].eq(-0.0075).all()  # COP height constant (PROVENANCE)
    vertical = df["ground_force_vy"] + df["1_ground_force_vy"]
    assert vertical.max() == pytest.approx(925, abs=1)  # peak total vertical force


def test_ik_mot_with_description_lines():
    df, header = read_mot(shared_path(*OPENSIM, "subject01_walk1_ik_gait10dof18musc.mot"))
    assert header["name"] == "Coordinates" and header["in_degrees"] is True
    assert "Units are S.I. units" in header["description"]
    assert list(df.columns) == [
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
    np.testing.assert_allclose(df["time"], np.arange(151) / 60.0, atol=1e-8)


def test_mot_round_trip(tmp_path):
    df, _ = read_mot(shared_path(*OPENSIM, "subject01_walk1_grf.mot"))
    df.loc[3, "ground_torque_x"] = np.nan
    write_mot(tmp_path / "grf.mot", df, "grf", in_degrees=False)
    back, header = read_mot(tmp_path / "grf.mot")
    assert header["name"] == "grf" and header["in_degrees"] is False
    assert header["nRows"] == "1501" and header["nColumns"] == "19"
    assert list(back.columns) == list(df.columns)
    np.testing.assert_allclose(back.to_numpy(), df.to_numpy(), rtol=1e-9, atol=0, equal_nan=True)


def test_write_mot_puts_time_first(tmp_path):
    df = pd.DataFrame({"angle": [1.0, 2.0], "time": [0.0, 0.01]})
    write_mot(tmp_path / "a.mot", df, "angles", in_degrees=True)
    back, _ = read_mot(tmp_path / "a.mot")
    assert list(back.columns) == ["time", "angle"]
    with pytest.raises(ValueError, match="time"):
        write_mot(tmp_path / "b.mot", df.drop(columns="time"), "x", in_degrees=True)


def test_version_2_sto_and_simm_headers(tmp_path):
    sto = tmp_path / "states.sto"
    sto.write_text(
        "version=2\nOpenSimVersion=4.5\nDataType=double\ninDegrees=no\nendheader\n"
        "time q1 q2\n0 0.1 0.2\n0.01 0.3 0.4\n"
    )
    df, header = read_mot(sto)
    assert header["version"] == "2" and header["in_degrees"] is False
    np.testing.assert_array_equal(df.to_numpy(), [[0, 0.1, 0.2], [0.01, 0.3, 0.4]])

    simm = tmp_path / "old.mot"
    simm.write_text("old motion\ndatacolumns 2\ndatarows 1\nrange 0 0\nendheader\ntime\tx\n0\t5\n")
    df, header = read_mot(simm)
    assert header["nColumns"] == "2" and header["range"] == "0 0" and header["in_degrees"] is None
    assert df["x"].tolist() == [5.0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("name\nversion=1\ntime\tx\n0\t1\n", "no 'endheader'"),
        ("version=1\nnRows=3\nnColumns=2\nendheader\ntime\tx\n0\t1\n0.1\t2\n", "truncated file"),
        ("version=1\nnColumns=3\nendheader\ntime\tx\n0\t1\n", "nColumns=3"),
        ("version=1\nendheader\ntime\tx\n0\t1\n0.1\n", "ragged row 2"),
        ("version=1\nendheader\ntime\tx\n0\tabc\n", "non-numeric"),
        ("version=1\nendheader\n", "no column labels"),
    ],
)
def test_bad_mot_files(tmp_path, text, message):
    path = tmp_path / "bad.mot"
    path.write_text(text)
    with pytest.raises(TrialError, match=message) as err:
        read_mot(path)
    assert str(err.value).startswith("bad.mot: ")


# --- VSK and MP ------------------------------------------------------------------------------


def _values_in_xml_text(text: str) -> dict[str, float]:
    """An independent reading of the VSK text: NAME and VALUE attributes of *Parameter tags."""
    values: dict[str, float] = {}
    for tag in re.findall(r"<(?:Static)?Parameter\s[^>]*>", text):
        name = re.search(r'\bNAME="([^"]*)"', tag)
        value = re.search(r'\bVALUE="([^"]*)"', tag)
        if name and value:
            values.setdefault(name.group(1), float(value.group(1)))
    return values


@pytest.mark.parametrize("vsk", [("ROM", "Sample_SM.vsk"), ("Sample_2", "RoboSM.vsk")])
def test_vsk_parameters_equal_the_xml_text(vsk):
    path = shared_path("pycgm_sampledata", *vsk)
    params = read_vsk(path)
    assert params == _values_in_xml_text(path.read_text())
    assert "LeftAsisTrocanterDistance" not in params  # an EXPRESSION, no VALUE
    assert params["Theta"] == pytest.approx(0.5, abs=1e-6)


def test_vsk_subject_values_match_provenance():
    rom = subject_values_from_vicon(
        read_vsk(shared_path("pycgm_sampledata", "ROM", "Sample_SM.vsk"))
    )
    assert rom["asis_distance_m"] == pytest.approx(0.215909, abs=1e-6)
    assert rom["l_leg_length_m"] == pytest.approx(0.940) and rom["r_leg_length_m"] == pytest.approx(
        0.940
    )
    assert rom["mass_kg"] == 75.0 and rom["height_m"] == pytest.approx(1.760)
    assert rom["r_knee_width_m"] == pytest.approx(0.105) and rom[
        "l_ankle_width_m"
    ] == pytest.approx(0.070)
    assert "r_asis_trochanter_m" not in rom  # left to the regression
    robo = subject_values_from_vicon(
        read_vsk(shared_path("pycgm_sampledata", "Sample_2", "RoboSM.vsk"))
    )
    assert robo["asis_distance_m"] == pytest.approx(0.281118, abs=1e-6)
    assert robo["l_leg_length_m"] == pytest.approx(1.0)


def test_mp_file_of_sample_09():
    params = read_mp(shared_path("c3d_org_samples", "sample_09", "42798.mp"))
    assert params["LLegLength"] == 1040 and params["RLegLength"] == 1040
    assert params["InterAsisDistance"] == 230
    assert params["LAsisTrocanterDistance"] == 75 and params["RAsisTrocanterDistance"] == 75
    assert len(params) == 21
    values = subject_values_from_vicon(params)
    assert values["r_leg_length_m"] == pytest.approx(1.040)
    assert values["asis_distance_m"] == pytest.approx(0.230)
    assert values["l_asis_trochanter_m"] == pytest.approx(0.075)
    assert values["l_knee_width_m"] == pytest.approx(0.097) and values[
        "r_knee_width_m"
    ] == pytest.approx(0.101)
    assert values["mass_kg"] == pytest.approx(66.2) and values["height_m"] == pytest.approx(1.890)


def test_processing_group_values():
    c3d = read_c3d(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"))
    values = subject_values_from_vicon(c3d.parameters["PROCESSING"])
    assert values["mass_kg"] == pytest.approx(47.5) and values["height_m"] == pytest.approx(1.505)
    assert values["asis_distance_m"] == pytest.approx(0.1999, abs=1e-4)
    assert values["l_leg_length_m"] == pytest.approx(0.800)
    assert values["r_asis_trochanter_m"] == pytest.approx(0.05448, abs=1e-6)
    assert "marker_diameter_m" not in values  # not stored in these files

    static = read_c3d(shared_path("btkdata", "PiG", "PiG_Calibration-FlatFoot-Full.c3d"))
    values = subject_values_from_vicon(static.parameters["PROCESSING"])
    assert "asis_distance_m" not in values and "l_asis_trochanter_m" not in values  # stored as 0

    overflow = read_c3d(shared_path("btkdata", "others", "parameterOverflow.c3d"))
    assert (
        subject_values_from_vicon(overflow.parameters["PROCESSING"])["marker_diameter_m"] == 0.014
    )


def test_vicon_name_forms():
    values = subject_values_from_vicon(
        {"LegLength": 900, "RLegLength": 0, "LeftKneeWidth": "100", "AnkleWidth": [70.0], "x": "?"}
    )
    assert values == pytest.approx(
        {
            "r_leg_length_m": 0.9,  # RLegLength 0 = not measured: the value for both legs
            "l_leg_length_m": 0.9,
            "l_knee_width_m": 0.1,
            "r_ankle_width_m": 0.07,
            "l_ankle_width_m": 0.07,
        }
    )
    assert subject_values_from_vicon({"Bodymass": 0.0, "Height": np.nan}) == {}


def test_bad_subject_files(tmp_path):
    vsk = tmp_path / "broken.vsk"
    vsk.write_text('<KinematicModel><Parameters><StaticParameter NAME="Bodymass" VALUE="7')
    with pytest.raises(TrialError, match=r"broken\.vsk: not a valid VSK"):
        read_vsk(vsk)
    vsk.write_text("<KinematicModel></KinematicModel>")
    with pytest.raises(TrialError, match="no subject parameters"):
        read_vsk(vsk)
    mp = tmp_path / "s.mp"
    mp.write_text("$Bodymass = 66.2\n$Height = tall\n")
    with pytest.raises(TrialError, match="line 2 is not"):
        read_mp(mp)


def test_opensim_reads_what_we_write(tmp_path):
    """Cross-check with OpenSim's own file adapters, where the ``opensim`` package is installed."""
    osim = reference_module("opensim")
    trc = read_trc(shared_path(*OPENSIM, "subject01_walk1.trc"))
    points_m = trc.points * trc.point_scale_m
    points_m[10:14, 3] = np.nan
    write_trc(tmp_path / "m.trc", trc.labels, points_m, trc.rate_hz)
    table = osim.TimeSeriesTableVec3(str(tmp_path / "m.trc"))
    assert list(table.getColumnLabels()) == trc.labels
    np.testing.assert_allclose(list(table.getIndependentColumn()), trc.time_s, atol=5e-9)
    read_back = np.array(
        [[list(table.getRowAtIndex(i)[j].to_numpy()) for j in range(41)] for i in range(151)]
    )
    np.testing.assert_allclose(read_back * 1e-3, points_m, atol=5e-10, equal_nan=True)

    df, _ = read_mot(shared_path(*OPENSIM, "subject01_walk1_grf.mot"))
    write_mot(tmp_path / "grf.mot", df, "grf", in_degrees=True)
    forces = osim.TimeSeriesTable(str(tmp_path / "grf.mot"))
    assert list(forces.getColumnLabels()) == list(df.columns[1:])
    np.testing.assert_allclose(forces.getMatrix().to_numpy(), df.to_numpy()[:, 1:], rtol=1e-9)
