"""Static calibration: subject measurements and anatomical points fixed to tracking markers.

From a standing (static) trial this module measures what the motion trials need and may not be
able to see (issue 4, Build item 1):

* subject values, when not given: inter-ASIS distance (mean LASI–RASI), leg lengths (ASIS →
  knee marker → medial malleolus marker, METHODS §15), knee and ankle widths (lateral to medial
  marker, minus one marker diameter since each marker centre sits one radius off the skin),
  body mass from the plates under both feet, the standing height's head-top offset
  (:mod:`pipeline.stages.subject_measure`);
* anatomical points — knee and ankle centres, the top of the head — expressed in frames fixed to
  clusters of tracking markers. In a motion trial without the epicondyle/malleolus markers (the
  OpenSim trial has none) each point is rebuilt frame by frame by the least-squares rigid fit of
  its cluster (Söderkvist & Wedin 1993, :func:`pipeline.model.geometry.rigid_fit`): the calibrated
  anatomical systems technique (Cappozzo et al. 1995);
* virtual markers for the 3-D model: the knee and ankle markers fixed to the thigh and shank
  clusters (:data:`VIRTUAL_MARKERS`), rebuilt in motion trials that lack them;
* the standing posture's planar kinematics: link lengths and point coordinates for the
  rigid-chain fit, and the standing ankle angle (``[planar] zero_ankle_at_static``).

Which cluster carries a joint centre. A knee or ankle centre lies between two segments and could
be fixed to either one's cluster; skin markers move over the bone (soft-tissue artefact, largest
on the thigh: Leardini et al. 2005), so the two choices give different centres in motion.
``[joints] ankle_cluster`` (default ``"foot"``): the mid-malleolar point is fixed to the foot's
markers (heel, midfoot, metatarsal heads, toe: bony landmarks close to the ankle), as the foot
segment of Visual3D and the talus/calcaneus of an OpenSim model are placed by the foot markers;
on the OpenSim example trial it follows the IK model's mid-malleolar point more closely than the
shank cluster does, and the ankle angle follows OpenSim IK more closely (tests/test_planar.py;
figures in bench/figures.md). ``"shank"`` is the earlier behaviour.
``[joints] knee_cluster`` (default ``"thigh"``): the knee centre in the thigh cluster, as the
femur carries it in OpenSim's one-degree-of-freedom knee; ``"shank"`` fixes it to the shank
cluster instead, which keeps the thigh (HJC → KJC) length steadier on that trial, at the price
of an ankle angle further from IK's (the IK tibia follows the femur through the knee). Either
choice falls back to the other cluster when the preferred one has fewer than 3 markers.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..config import JointsSettings, PlanarSettings
from ..errors import ConfigError, TrialError
from ..model.centres import CalibratedPoint, Calibration
from ..model.subject import as_float, missing_value, plausible_measurements, session_subject
from ..model.trial import SIDES, Sourced, Trial
from . import joints, planar
from . import subject_measure as measure
from .foot_offsets import static_foot_offsets
from .model_3d import foot_flexion_axis_of

#: Tracking clusters per segment: canonical names (``{S}`` = R or L) of markers that move with
#: the segment: Plug-in Gait wand and joint markers, the OpenSim gait2354 three-marker clusters
#: and foot markers (``pipeline/configs/markersets/opensim_gait2354.toml``), metatarsal heads.
CLUSTERS = {
    "thigh": ("{S}THI", "{S}KNE", "{S}THU", "{S}THF", "{S}THR"),
    "shank": ("{S}TIB", "{S}ANK", "{S}SKU", "{S}SKF", "{S}SKR"),
    "foot": ("{S}HEE", "{S}TOE", "{S}MFS", "{S}MFL", "{S}TOL", "{S}TOM", "{S}MT1", "{S}MT5"),
}
#: The two segments each calibrated joint centre can be fixed to, and the config key
#: (``[joints]``) that says which is tried first; the other is the fallback when the first has
#: fewer than 3 markers. Defaults: the knee in the thigh cluster, the ankle in the foot cluster.
JOINT_CLUSTERS = {
    "kjc": ("knee_cluster", ("thigh", "shank")),
    "ajc": ("ankle_cluster", ("foot", "shank")),
}
#: The 3-D model's frame markers (pipeline.stages.segments_3d) calibrated on the static as
#: virtual markers into the cluster of the segment they define, for motion trials that have the
#: cluster but not the marker (the OpenSim trial's thigh and shank clusters).
VIRTUAL_MARKERS = {"KNE": "thigh", "ANK": "shank"}
HEAD_CLUSTER = joints.HEAD_MARKERS
TRUNK_CLUSTER = ("C7", "T10", "CLAV", "STRN", "LSHO", "RSHO", "LACR", "RACR")


def _calibrate_point(
    markers: Mapping[str, np.ndarray], names: tuple[str, ...], point: np.ndarray, source: str
) -> CalibratedPoint | None:
    """The point fixed to the cluster markers among ``names`` present (≥ 3), or None."""
    cluster = tuple(n for n in names if joints.marker_or_none(markers, n) is not None)
    if len(cluster) < 3:
        return None
    cluster_xyz = np.stack([markers[n] for n in cluster], axis=1)
    valid = np.all(np.isfinite(cluster_xyz), axis=(1, 2)) & np.all(np.isfinite(point), axis=1)
    if not valid.any():
        return None
    return CalibratedPoint(
        cluster=cluster,
        cluster_static=np.mean(cluster_xyz[valid], axis=0),
        point_static=np.mean(point[valid], axis=0),
        source=f"static-calibrated into cluster {'/'.join(cluster)} ({source})",
    )


def cluster_order(joint: str, settings: JointsSettings) -> tuple[str, str]:
    """The segments whose clusters may carry ``joint`` (``"kjc"`` or ``"ajc"``), the one the
    ``[joints]`` section asks for first (:data:`JOINT_CLUSTERS`)."""
    key, (default, other) = JOINT_CLUSTERS[joint]
    first = getattr(settings, key)
    if first not in (default, other):
        raise ConfigError(f"[joints] {key} must be {default!r} or {other!r}, not {first!r}")
    return (default, other) if first == default else (other, default)


def measured_subject(
    static: Trial, marker_diameter_m: float, floor_m: float = 0.0, gravity_m_s2: float = 9.80665
) -> tuple[dict[str, Sourced], list[str]]:
    """Subject values measured on the static trial (DESIGN §2 "a measurement on the static"),
    each with its ``static:…`` source, and notes (why the plates gave no body mass)."""
    m = static.markers
    out: dict[str, Sourced] = {}
    notes: list[str] = []
    lasi, rasi = joints.marker_or_none(m, "LASI"), joints.marker_or_none(m, "RASI")
    if lasi is not None and rasi is not None:
        out["asis_distance_m"] = Sourced(joints.asis_distance(m), "static:LASI–RASI distance")
    out |= measure.standing_leg_lengths(static)
    out |= measure.joint_widths(m, marker_diameter_m, "static")
    if static.plates and as_float(static.subject, "mass_kg") is None:
        mass, how = measure.mass_on_plates(static, gravity_m_s2)
        if mass is not None:
            out["mass_kg"] = mass
        else:
            notes.append(f"no body mass from the plates of {static.trial_id}: {how}")
    top = joints.marker_or_none(m, "HEADTOP")
    if top is not None:
        height = float(np.nanmean(top @ static.axes.vertical)) - floor_m
        out["height_m"] = Sourced(height, "static:HEADTOP height above the floor")
    return out, notes


def _vertex_above(origin: np.ndarray, vertical: np.ndarray, top_height_m: float) -> np.ndarray:
    """The point straight above ``origin`` (T, 3) at ``top_height_m`` along ``vertical``."""
    return origin + np.outer(top_height_m - origin @ vertical, vertical)


def calibrate(static: Trial, settings: JointsSettings, gravity_m_s2: float) -> Calibration:
    """Calibrate a session on its static trial (``settings``: the ``[joints]`` section, for the
    hip regression and the clusters of the knee and ankle; ``gravity_m_s2`` for the body mass
    from the plates).

    Given subject values win over measured ones (DESIGN §2); the measured ones fill the gaps,
    each with its ``static:…`` source.
    """
    gravity = float(gravity_m_s2)
    diameter = as_float(static.subject, "marker_diameter_m")
    if diameter is None:
        raise TrialError(static.trial_id, missing_value("marker_diameter_m", "the calibration"))
    floor, floor_how = joints.floor_height(static)
    measured, notes = measured_subject(static, diameter, floor, gravity)
    measured, dropped = plausible_measurements(measured)
    notes += dropped
    subject = session_subject(static.subject, measured)
    markers = static.markers
    name = static.trial_id
    hip = joints.hip_subject(subject, markers, name)
    hjc, hip_how = joints.hip_joint_centres(markers, hip, settings.hjc, settings.davis_angles, name)
    knees, ankles, sources = joints.knee_ankle_centres(
        markers, hjc, subject, hip.marker_radius_m, None, name
    )
    points: dict[str, CalibratedPoint] = {}
    for side in SIDES:
        for key, xyz in (("kjc", knees[side]), ("ajc", ankles[side])):
            for segment in cluster_order(key, settings):
                names = tuple(n.format(S=side.upper()) for n in CLUSTERS[segment])
                calibrated = _calibrate_point(markers, names, xyz, sources[f"{side}_{key}"])
                if calibrated is not None:
                    points[f"{side}_{key}"] = calibrated
                    break
        for suffix, segment in VIRTUAL_MARKERS.items():
            marker = joints.marker_or_none(markers, side.upper() + suffix)
            if marker is None:
                continue
            names = tuple(n.format(S=side.upper()) for n in CLUSTERS[segment])
            names = tuple(n for n in names if n != side.upper() + suffix)
            calibrated = _calibrate_point(markers, names, marker, f"{side.upper()}{suffix} marker")
            if calibrated is not None:
                points[side.upper() + suffix] = calibrated

    vertical = static.axes.vertical
    head_top = joints.marker_or_none(markers, "HEADTOP")
    height = as_float(subject, "height_m")
    head_how = "top-of-head marker"
    c7_vertex = None
    if head_top is None:
        if height is None:
            needed = missing_value("height_m", "the head top")
            raise TrialError(name, f"no top-of-head marker in the static: {needed}")
        top_height = floor + height
        at_height = f"the standing height ({height * 1e3:.0f} mm above the {floor_how})"
        head = joints.head_frame(markers)
        c7 = joints.marker_or_none(markers, "C7")
        if head is not None:
            head_top = _vertex_above(head[0], vertical, top_height)
            calibrated = _calibrate_point(
                markers, HEAD_CLUSTER, head_top, f"vertex above the head band at {at_height}"
            )
            if calibrated is None:
                raise TrialError(name, "head markers never all valid together in the static")
            points["head_top"] = calibrated
            head_how = calibrated.source
        elif c7 is not None:
            head_top = _vertex_above(c7, vertical, top_height)
            calibrated = _calibrate_point(
                markers, TRUNK_CLUSTER, head_top, f"vertex above C7 at {at_height}"
            )
            if calibrated is not None:
                points["head_top_c7"] = calibrated
                head_how = calibrated.source
            else:
                trunk = joints.trunk_frame(markers, (hjc["r"] + hjc["l"]) / 2.0)
                if trunk is None:
                    raise TrialError(name, "C7 without LASI/RASI: no trunk frame for the head top")
                c7_vertex = np.nanmean(
                    np.einsum("tji,tj->ti", trunk[1], head_top - trunk[0]), axis=0
                )
                head_how = f"C7 + offset in the trunk frame to {at_height}"
        else:
            mid_hip = (hjc["r"] + hjc["l"]) / 2.0
            head_top = joints.upright_head_top(mid_hip, height, vertical)
            head_how = "assumed: upright trunk (no head or trunk markers in the static)"
    centres = joints.JointCentres.assemble(
        static.time_s,
        markers,
        hjc,
        knees,
        ankles,
        head_top,
        {**sources, "r_hjc": hip_how, "l_hjc": hip_how, "head_top": head_how},
        name,
    )
    straight = PlanarSettings(method="joint_centres", zero_ankle_at_static=False)
    kin = planar.planar_kinematics(centres, static.axes, straight, markers)
    sag = planar.sagittal_points(centres, static.axes, markers)
    static_ankle = {s: float(np.nanmean(kin.angles_rad[f"{s}_ankle_dorsiflexion"])) for s in SIDES}
    notes.append(f"floor from the {floor_how}")
    values = static_values(markers, centres, kin, points, name)
    values["floor"] = floor_how
    try:
        torsion = {side: as_float(static.subject, f"{side}_tibial_torsion_rad") for side in SIDES}
        foot_axis = {side: foot_flexion_axis_of(torsion[side] or 0.0) for side in SIDES}
        foot_offsets = static_foot_offsets(
            markers, centres, vertical, settings.foot_flat, name, foot_axis
        )
    except TrialError as err:
        foot_offsets = {}
        notes.append(f"no static foot offsets for the 3-D model: {err.cause}")
    return Calibration(
        trial_id=name,
        subject=subject,
        points=points,
        static_centres=centres,
        static_sagittal=sag,
        static_q=kin.q,
        link_lengths_m=kin.link_lengths_m,
        foot_geometry=kin.foot_geometry,
        static_ankle_rad=static_ankle,
        c7_vertex_local_m=c7_vertex,
        notes=notes,
        measured=measured,
        values=values,
        foot_offsets_rad=foot_offsets,
    )


#: The lateral marker a knee or ankle centre is placed from (Plug-in Gait's chord, METHODS §1.3).
LATERAL_MARKERS = {"kjc": "KNE", "ajc": "ANK"}


def static_values(
    markers: Mapping[str, np.ndarray],
    centres: joints.JointCentres,
    standing: planar.Kinematics,
    points: Mapping[str, CalibratedPoint],
    trial: str,
) -> dict[str, object]:
    """What a static calibrates, in millimetres and degrees as its report shows them (means
    over the static's frames):

    * ``hip_centre_in_pelvis_mm``: each HJC in the pelvis frame (METHODS §1.1: origin mid-ASIS),
      as anterior, lateral (away from the midline) and superior offsets;
    * ``joint_centre_offset_mm``: each knee and ankle centre's distance from its lateral marker
      (the chord's width / 2 + marker radius, METHODS §1.3) and what carries it into the motion
      trials (the cluster it is fixed to);
    * ``link_lengths_mm``: the model's sagittal link lengths in the standing posture;
    * ``standing_angles_deg``: pelvic tilt and each side's hip (against the pelvis), knee and
      ankle angles, the ankle being the offset ``[planar] zero_ankle_at_static`` removes.
    """
    frame = joints.pelvis_frame(markers, trial)
    hips = {}
    for side in SIDES:
        local = np.einsum("tji,tj->ti", frame.axes, centres.point(f"{side}_hjc") - frame.origin)
        x, y, z = np.nanmean(local, axis=0)
        hips[side] = {
            "anterior": 1e3 * x,
            "lateral": 1e3 * (y if side == "l" else -y),
            "superior": 1e3 * z,
        }
    offsets: dict[str, dict[str, object]] = {}
    for side in SIDES:
        for key, suffix in LATERAL_MARKERS.items():
            name = f"{side}_{key}"
            marker = joints.marker_or_none(markers, side.upper() + suffix)
            distance = (
                None
                if marker is None
                else 1e3 * float(np.nanmean(np.linalg.norm(centres.point(name) - marker, axis=1)))
            )
            point = points.get(name)
            offsets[name] = {
                "from_marker": side.upper() + suffix,
                "distance": distance,
                "method": centres.sources.get(name, ""),
                "carried_by": None if point is None else "/".join(point.cluster),
            }
    angles = {"pelvis_tilt": float(np.degrees(np.nanmean(standing.angles_rad["pelvis_tilt"])))}
    for side in SIDES:
        for joint in ("hip", "knee", "ankle"):
            angle = standing.angles_rad[f"{side}_{planar.ANGLE_NAMES[joint]}"]
            angles[f"{side}_{joint}"] = float(np.degrees(np.nanmean(angle)))
    return {
        "hip_centre_method": centres.sources.get("r_hjc", ""),
        "hip_centre_in_pelvis_mm": hips,
        "joint_centre_offset_mm": offsets,
        "head_top": centres.sources.get("head_top", ""),
        "link_lengths_mm": {k: 1e3 * v for k, v in standing.link_lengths_m.items()},
        "standing_angles_deg": angles,
    }
