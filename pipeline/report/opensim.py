"""OpenSim exports of one trial: ``opensim/markers.trc``, ``grf.mot`` and ``external_loads.xml``.

Frame. OpenSim's models stand in a Y-up ground frame with X forward and Z to the subject's right
(gait2354, gait10dof18musc). Both files are written in that frame: the trial's sagittal axes
(:attr:`LabAxes.rotation`, x along the walking direction, y up, z = x × y), origin kept at the
lab origin, so ``p_opensim = R p_lab``. Markers and loads share the rotation, so they stay
together; a lab that is already Y-up with X along the walk gets its own coordinates back.

``markers.trc`` (mm): every marker under its canonical name and, when the file named it
otherwise, also under its label as written in the file (a model's marker set may use either;
OpenSim ignores the markers its model does not have), then the joint centres and head top as
virtual markers (``r_hjc`` … ``head_top``) when they were computed.

``grf.mot`` has per foot, as in OpenSim's own example ``subject01_walk1_grf.mot``, the force
``ground_force_vx|vy|vz`` (N), the point of application ``ground_force_px|py|pz`` (m) and the
free torque ``ground_torque_x|y|z`` (N·m, about the COP), right foot unprefixed and left foot with
the ``1_`` prefix. OpenSim cannot read empty values, so in swing the force and torque are 0 (the
foot carries no load) and the point holds the nearest COP of a contact (the arrows then do not
jump to the origin in the GUI). ``external_loads.xml`` applies the first set to ``calcn_r`` and
the second to ``calcn_l``, both expressed in ground (OpenSim 4 ``ExternalLoads``).

The results in OpenSim's terms (METHODS §19), for overlaying on OpenSim's own IK and ID:
``kinematics.mot`` has the coordinates of the planar gait10dof18musc model that the planar
model determines, with OpenSim's names and signs (every rotation counter-clockwise about
ground's +Z seen from the right, :data:`COORDINATES`), degrees (``inDegrees=yes``) and metres;
``inverse_dynamics.sto`` the joint moments as ``<coordinate>_moment`` in N·m with OpenSim's
signs (hip flexor +, knee extensor +, ankle dorsiflexor +: the generalised force along each
coordinate). The zero of each angle is the planar model's (the pelvis from its markers, the
foot heel → toe), not the scaled OpenSim model's: the offsets are measured in the README's table.
Samples the pipeline could not compute are ``nan``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..io.mot import write_mot
from ..io.trc import write_trc
from ..model.results import StageResults
from ..model.trial import Trial

#: Column prefix and OpenSim body of each foot, in the order of OpenSim's example.
FOOT_SETS = {"r": ("", "calcn_r"), "l": ("1_", "calcn_l")}
CENTRE_NAMES = ("r_hjc", "l_hjc", "r_kjc", "l_kjc", "r_ajc", "l_ajc", "head_top")
OPENSIM_DOCUMENT_VERSION = "40000"


def to_opensim(p_lab: np.ndarray, trial: Trial) -> np.ndarray:
    """Lab points or vectors (…, 3) in OpenSim's ground frame (X forward, Y up, Z right)."""
    return trial.axes.to_sagittal(p_lab)


def marker_table(results: StageResults) -> tuple[list[str], np.ndarray]:
    """TRC labels and points (T, N, 3) in metres, OpenSim frame (see the module docstring)."""
    trial: Trial = results.trial
    labels: list[str] = []
    columns: list[np.ndarray] = []
    for name, xyz in trial.markers.items():
        for label in dict.fromkeys([name, trial.marker_labels.get(name, name)]):
            labels.append(label)
            columns.append(xyz)
    if results.centres is not None:
        for name in CENTRE_NAMES:
            labels.append(name)
            columns.append(results.centres.point(name))
    if not columns:
        return labels, np.zeros((trial.n_frames, 0, 3))
    return labels, to_opensim(np.stack(columns, axis=1), trial)


def hold_nearest(values: np.ndarray) -> np.ndarray:
    """Fill the NaN of each column of (T, K) with its nearest earlier value (the first one for
    leading NaN); a column without any value becomes zeros."""
    finite = np.isfinite(values)
    rows = np.where(finite, np.arange(len(values))[:, None], -1)
    np.maximum.accumulate(rows, axis=0, out=rows)  # the last valid row at or before each
    rows = np.where(rows < 0, np.argmax(finite, axis=0), rows)
    return np.nan_to_num(np.take_along_axis(values, rows, axis=0), nan=0.0)


def grf_table(trial: Trial) -> dict[str, np.ndarray]:
    """The ``grf.mot`` columns: time, forces, points, then torques, right then left foot."""
    nan3 = np.full((trial.n_frames, 3), np.nan)
    forces, points, torques = {}, {}, {}
    for side, (prefix, _) in FOOT_SETS.items():
        load = trial.feet.get(side)
        force = to_opensim(load.force_N, trial) if load else nan3
        cop = to_opensim(load.cop_m, trial) if load else nan3
        torque = to_opensim(load.free_moment_Nm, trial) if load else nan3
        loaded = np.all(np.isfinite(force), axis=1)
        if load is not None:
            loaded &= load.contact
        force = np.where(loaded[:, None], force, 0.0)
        torque = np.where(loaded[:, None] & np.isfinite(torque), torque, 0.0)
        cop = hold_nearest(np.where(loaded[:, None], cop, np.nan))
        for k, axis in enumerate("xyz"):
            forces[f"{prefix}ground_force_v{axis}"] = force[:, k]
            points[f"{prefix}ground_force_p{axis}"] = cop[:, k]
            torques[f"{prefix}ground_torque_{axis}"] = torque[:, k]
    return {"time": trial.time_s} | forces | points | torques


def _ordered_grf(table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Columns in the order of OpenSim's example: per foot v, p; then the torques per foot."""
    order = ["time"]
    for prefix, _ in FOOT_SETS.values():
        order += [f"{prefix}ground_force_{q}{a}" for q in "vp" for a in "xyz"]
    order += [f"{prefix}ground_torque_{a}" for prefix, _ in FOOT_SETS.values() for a in "xyz"]
    return {name: table[name] for name in order}


def external_loads_xml(datafile: str, name: str = "external_loads") -> ET.ElementTree:
    """An OpenSim 4 ``ExternalLoads`` document: one ``ExternalForce`` per foot from ``datafile``."""
    document = ET.Element("OpenSimDocument", Version=OPENSIM_DOCUMENT_VERSION)
    loads = ET.SubElement(document, "ExternalLoads", name=name)
    objects = ET.SubElement(loads, "objects")
    side_names = {"r": "right", "l": "left"}
    for side, (prefix, body) in FOOT_SETS.items():
        force = ET.SubElement(objects, "ExternalForce", name=side_names[side])
        for tag, text in (
            ("applied_to_body", body),
            ("force_expressed_in_body", "ground"),
            ("point_expressed_in_body", "ground"),
            ("force_identifier", f"{prefix}ground_force_v"),
            ("point_identifier", f"{prefix}ground_force_p"),
            ("torque_identifier", f"{prefix}ground_torque_"),
            ("data_source_name", "Unassigned"),
        ):
            ET.SubElement(force, tag).text = text
    ET.SubElement(loads, "groups")
    ET.SubElement(loads, "datafile").text = datafile
    tree = ET.ElementTree(document)
    ET.indent(tree, space="\t")
    return tree


#: gait10dof18musc coordinate → (kinematics.csv column, sign): pelvis tilt is anterior + in the
#: pipeline and counter-clockwise (posterior) + in OpenSim; the knee is negative in flexion.
COORDINATES = {
    "pelvis_tilt": ("pelvis_tilt_deg", -1.0),
    **{
        f"{joint}_{side}": (f"{side}_{column}", sign)
        for side in ("r", "l")
        for joint, column, sign in (
            ("hip_flexion", "hip_flexion_deg", 1.0),
            ("knee_angle", "knee_flexion_deg", -1.0),
            ("ankle_angle", "ankle_dorsiflexion_deg", 1.0),
        )
    },
}
#: ``inverse_dynamics.sto`` column → (dynamics.csv column, sign) (DESIGN §3: hip extensor +,
#: knee extensor +, ankle plantarflexor +; OpenSim: flexor, extensor, dorsiflexor +).
MOMENTS = {
    f"{joint}_{side}_moment": (f"{side}_{ours}_moment_Nm", sign)
    for side in ("r", "l")
    for joint, ours, sign in (
        ("hip_flexion", "hip", -1.0),
        ("knee_angle", "knee", 1.0),
        ("ankle_angle", "ankle", -1.0),
    )
}
#: gait10dof18musc's column order in its IK output.
COORDINATE_ORDER = (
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
)


def kinematics_table(
    trial: Trial, tables: dict[str, dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """The ``kinematics.mot`` columns from ``kinematics.csv`` and ``joint_centres.csv``.

    ``pelvis_tx``/``ty``: the hips' midpoint in OpenSim's frame (m). ``lumbar_extension``: the
    HAT (hips → head top) against the pelvis, counter-clockwise +: the HAT's absolute angle less
    the upright 90°, less the OpenSim pelvis tilt.
    """
    kinematics, centres = tables["kinematics.csv"], tables.get("joint_centres.csv", {})
    columns: dict[str, np.ndarray] = {"time": trial.time_s}
    for name, (column, sign) in COORDINATES.items():
        columns[name] = sign * kinematics[column]
    if "r_hjc_x_m" in centres:
        hips = np.stack(
            [(centres[f"r_hjc_{a}_m"] + centres[f"l_hjc_{a}_m"]) / 2 for a in "xyz"], axis=1
        )
        pelvis = to_opensim(hips, trial)
        columns["pelvis_tx"], columns["pelvis_ty"] = pelvis[:, 0], pelvis[:, 1]
    columns["lumbar_extension"] = kinematics["hat_angle_deg"] - 90.0 - columns["pelvis_tilt"]
    return {"time": columns["time"]} | {n: columns[n] for n in COORDINATE_ORDER if n in columns}


def moments_table(trial: Trial, dynamics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The ``inverse_dynamics.sto`` columns from ``dynamics.csv`` (N·m, OpenSim signs)."""
    return {"time": trial.time_s} | {
        name: sign * dynamics[column] for name, (column, sign) in MOMENTS.items()
    }


def write_opensim(
    folder: Path, results: StageResults, tables: dict[str, dict[str, np.ndarray]] | None = None
) -> list[str]:
    """Write ``folder/markers.trc`` and, when the trial has foot loads, ``grf.mot`` and
    ``external_loads.xml``; with its kinematics ``kinematics.mot`` and with its dynamics
    ``inverse_dynamics.sto`` (from ``tables``, the trial's CSV tables, computed when not
    given); returns the names of the files written."""
    trial: Trial = results.trial
    if tables is None:
        from .tables import trial_tables

        tables = trial_tables(results, results.analysis)
    folder.mkdir(parents=True, exist_ok=True)
    labels, points = marker_table(results)
    written = []
    if labels:
        first_frame = round(trial.time_s[0] * trial.point_rate_hz) + 1  # same times as grf.mot
        write_trc(folder / "markers.trc", labels, points, trial.point_rate_hz, first_frame)
        written.append("markers.trc")
    if trial.feet:
        table = _ordered_grf(grf_table(trial))
        write_mot(folder / "grf.mot", table, name="grf.mot", in_degrees=False)
        external_loads_xml("grf.mot").write(
            folder / "external_loads.xml", encoding="UTF-8", xml_declaration=True
        )
        written += ["grf.mot", "external_loads.xml"]
    if "kinematics.csv" in tables:
        write_mot(
            folder / "kinematics.mot",
            kinematics_table(trial, tables),
            "kinematics",
            in_degrees=True,
        )
        written.append("kinematics.mot")
    if "dynamics.csv" in tables:
        table = moments_table(trial, tables["dynamics.csv"])
        write_mot(folder / "inverse_dynamics.sto", table, "Inverse Dynamics", in_degrees=False)
        written.append("inverse_dynamics.sto")
    return written
