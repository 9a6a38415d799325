"""Anatomical segment frames of the 3-D lower-body model with Plug-in Gait's definitions
(CGM 1.0; Kadaba et al. 1990, Davis et al. 1991, Vicon's Plug-in Gait Reference Guide;
METHODS §17, DESIGN §7).

Every frame is built from the joint centres the planar model uses (:mod:`pipeline.stages.joints`,
METHODS §1–2) and the marker that fixes the segment's plane, with Plug-in Gait's axis naming on
both sides: x anterior, y to the subject's left, z along the segment towards its proximal joint
(:class:`pipeline.model.segments.SegmentFrame`).

* **Pelvis** — origin midway between the hip centres (Vicon's ``PELO``); y RASI → LASI; x the
  sacrum → mid-ASIS direction made orthogonal to y (Gram–Schmidt); z = x × y (METHODS §1.1;
  :func:`pipeline.stages.joints.pelvis_frame`).
* **Femur** — origin KJC; z KJC → HJC; y along the knee marker's offset from the KJC (the chord
  makes it orthogonal to z, METHODS §2.1), lateral on the left and medial on the right; x = y × z.
* **Tibia** — origin AJC; z AJC → KJC; y along the ankle marker's offset from the AJC likewise;
  x = y × z. Plug-in Gait's tibial torsion turns the knee's (proximal) tibia frame from the
  ankle's about z: external torsion τ places the ankle axis τ externally of the knee's.
* **Foot** — origin at the TOE marker (Vicon's ``LFOO`` bone output is not: it keeps the AJC at
  a fixed point of the foot frame); the *uncorrected* foot has z TOE → AJC, x = f × z (≈ up),
  y = z × x, with f the foot's flexion axis (:data:`FOOT_FLEXION_AXES`): the ankle's tibia's y
  without tibial torsion, the normal of the plane of the KJC, AJC and TOE with it; Plug-in Gait
  then turns it by the static offsets, first about y by the
  plantarflexion offset (``StaticPlantFlex``), then about the new x by the rotation offset
  (``StaticRotOff``, mirrored on the right), so that the neutral standing foot has the long
  axis of the heel → toe line (:mod:`pipeline.stages.foot_offsets`). The corrected foot is
  Vicon's ``*TO*`` bone output.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..model.centres import JointCentres, marker_or_none
from ..model.geometry import unit
from ..model.segments import SegmentFrame
from ..model.trial import SIDES
from .joints import pelvis_frame

#: The marker each side's femur and tibia frame needs besides the joint centres.
FRAME_MARKERS = {"femur": "KNE", "tibia": "ANK", "foot": "TOE"}


def frame_from_yz(origin: np.ndarray, y_direction: np.ndarray, z_axis: np.ndarray) -> SegmentFrame:
    """A right-handed frame with z along ``z_axis`` and y the part of ``y_direction`` orthogonal
    to it (Gram–Schmidt), x = y × z."""
    z = unit(z_axis)
    y = unit(y_direction - np.einsum("ti,ti->t", y_direction, z)[:, None] * z)
    return SegmentFrame(origin=origin, axes=np.stack([np.cross(y, z), y, z], axis=-1))


def rotate_about(axes: np.ndarray, k: int, angle: np.ndarray | float) -> np.ndarray:
    """The frame ``axes`` (T, 3, 3) turned by ``angle`` (rad, right-handed; a scalar or one per
    frame) about its own k-th axis (0 = x, 1 = y, 2 = z): ``axes · R_k(angle)``."""
    i, j = (k + 1) % 3, (k + 2) % 3
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    out = axes.copy()
    out[..., i] = c * axes[..., i] + s * axes[..., j]
    out[..., j] = -s * axes[..., i] + c * axes[..., j]
    return out


def _marker(
    markers: Mapping[str, np.ndarray], name: str, n_frames: int, missing: dict[str, str]
) -> np.ndarray:
    """A frame marker's trajectory; NaN, with the reason in ``missing``, when it is absent (the
    segments it defines are then NaN: a missing marker costs only them, DESIGN §6)."""
    xyz = marker_or_none(markers, name)
    if xyz is None:
        missing[name] = f"no {name} marker"
        return np.full((n_frames, 3), np.nan)
    return xyz


def pelvis_segment(
    markers: Mapping[str, np.ndarray], centres: JointCentres, trial: str = "trial"
) -> SegmentFrame:
    """The pelvis frame (METHODS §1.1) with its origin midway between the hip centres."""
    frame = pelvis_frame(markers, trial)
    return SegmentFrame(origin=(centres.r_hjc + centres.l_hjc) / 2.0, axes=frame.axes)


def _left_of(side: str, marker_offset: np.ndarray) -> np.ndarray:
    """A lateral marker's offset turned to point to the subject's left (medial on the right)."""
    return marker_offset if side == "l" else -marker_offset


def femur_segment(
    markers: Mapping[str, np.ndarray],
    centres: JointCentres,
    side: str,
    missing: dict[str, str] | None = None,
) -> SegmentFrame:
    """The femur frame: origin KJC, z KJC → HJC, y along the KNE offset (to the left)."""
    kjc, hjc = centres.point(f"{side}_kjc"), centres.point(f"{side}_hjc")
    name = side.upper() + FRAME_MARKERS["femur"]
    knee = _marker(markers, name, len(kjc), {} if missing is None else missing)
    return frame_from_yz(kjc, _left_of(side, knee - kjc), hjc - kjc)


def tibia_segment(
    markers: Mapping[str, np.ndarray],
    centres: JointCentres,
    side: str,
    missing: dict[str, str] | None = None,
) -> SegmentFrame:
    """The (distal, ankle's) tibia frame: origin AJC, z AJC → KJC, y along the ANK offset."""
    ajc, kjc = centres.point(f"{side}_ajc"), centres.point(f"{side}_kjc")
    name = side.upper() + FRAME_MARKERS["tibia"]
    ankle = _marker(markers, name, len(ajc), {} if missing is None else missing)
    return frame_from_yz(ajc, _left_of(side, ankle - ajc), kjc - ajc)


def proximal_tibia(tibia: SegmentFrame, side: str, tibial_torsion_rad: float) -> SegmentFrame:
    """The knee's tibia frame: the ankle's turned back by the tibial torsion about z.

    External torsion τ (Plug-in Gait ``TibialTorsion``) puts the ankle axis τ externally of the
    knee's; external rotation is −z on the right and +z on the left (internal rotation is
    towards the subject's midline).
    """
    if tibial_torsion_rad == 0.0:
        return tibia
    back = -tibial_torsion_rad if side == "r" else tibial_torsion_rad
    return SegmentFrame(origin=tibia.origin, axes=rotate_about(tibia.axes, 2, back))


#: The uncorrected foot's flexion axis: ``"tibia"`` the ankle's tibia's y (the Reference
#: Guide's; Vicon's outputs without tibial torsion), ``"knee_plane"`` perpendicular to the plane of
#: the knee centre, ankle centre and TOE, to the left (Vicon's outputs with a tibial torsion).
FOOT_FLEXION_AXES = ("tibia", "knee_plane")


def foot_flexion_axis(
    kind: str, tibia_axes: np.ndarray, toe: np.ndarray, ajc: np.ndarray, kjc: np.ndarray
) -> np.ndarray:
    """The uncorrected foot's flexion axis (T, 3) of :data:`FOOT_FLEXION_AXES` ``kind``."""
    if kind == "knee_plane":
        return unit(np.cross(ajc - toe, kjc - ajc))
    return tibia_axes[..., 1]


def uncorrected_foot(toe: np.ndarray, ajc: np.ndarray, flexion_axis: np.ndarray) -> SegmentFrame:
    """Plug-in Gait's uncorrected foot: origin TOE, z TOE → AJC, x = f × z with f the flexion
    axis (:func:`foot_flexion_axis`), y = z × x."""
    z = unit(ajc - toe)
    x = unit(np.cross(flexion_axis, z))
    return SegmentFrame(origin=toe, axes=np.stack([x, np.cross(z, x), z], axis=-1))


def heel_line(
    toe: np.ndarray, heel: np.ndarray, vertical: np.ndarray, foot_flat: bool
) -> np.ndarray:
    """The anatomical foot's long axis in a static, TOE → HEE (unit), horizontal with
    ``foot_flat`` (Plug-in Gait's option: the heel taken at the toe's height)."""
    to_heel = heel - toe
    if foot_flat:
        to_heel = to_heel - np.outer(to_heel @ vertical, vertical)
    return unit(to_heel)


def static_foot(toe: np.ndarray, long_axis: np.ndarray, flexion_axis: np.ndarray) -> SegmentFrame:
    """The foot of a static trial as Plug-in Gait outputs it there: the uncorrected foot's
    construction, with its flexion axis, and the heel line (:func:`heel_line`) as z."""
    return uncorrected_foot(toe, toe + long_axis, flexion_axis)


def corrected_foot(
    foot: SegmentFrame, side: str, plantar_flexion_rad: float, rotation_offset_rad: float
) -> SegmentFrame:
    """The foot turned by the static offsets: about y by ``StaticPlantFlex``, then about the new
    x by ``StaticRotOff`` (its sign mirrored on the right, so that one value means the same
    anatomical offset on both sides)."""
    axes = rotate_about(foot.axes, 1, -plantar_flexion_rad)
    rotation = rotation_offset_rad if side == "r" else -rotation_offset_rad
    return SegmentFrame(origin=foot.origin, axes=rotate_about(axes, 0, rotation))


def _defined(frame: SegmentFrame) -> SegmentFrame:
    """The frame NaN (origin and axes) wherever any of its axes is undefined."""
    bad = ~np.isfinite(frame.axes).all(axis=(1, 2)) | ~np.isfinite(frame.origin).all(axis=1)
    if not bad.any():
        return frame
    origin, axes = frame.origin.copy(), frame.axes.copy()
    origin[bad], axes[bad] = np.nan, np.nan
    return SegmentFrame(origin=origin, axes=axes)


def segment_frames(
    markers: Mapping[str, np.ndarray],
    centres: JointCentres,
    foot_offsets_rad: Mapping[str, tuple[float, float]],
    tibial_torsion_rad: Mapping[str, float],
    trial: str = "trial",
    foot_axis: Mapping[str, str] | None = None,
) -> tuple[dict[str, SegmentFrame], dict[str, SegmentFrame], dict[str, str]]:
    """The model's segments (:data:`pipeline.model.segments.SEGMENTS_3D`; the tibia is the
    knee's, Vicon's ``RTI*`` bone), the ankles' tibia frames (``r_tibia``, ``l_tibia``: the
    malleoli's, torsion included) for the ankle angles and the foot, and the frame markers
    missing (name → reason; the segments they define are NaN, and the foot with its tibia).

    ``foot_offsets_rad[side]`` is (plantarflexion, rotation) offset; ``tibial_torsion_rad[side]``
    the torsion; ``foot_axis[side]`` the foot's flexion axis (:data:`FOOT_FLEXION_AXES`, the
    tibia's when not given). Raises TrialError without the pelvis markers.
    """
    missing: dict[str, str] = {}
    frames = {"pelvis": pelvis_segment(markers, centres, trial)}
    ankle_tibiae = {}
    n = len(centres.time_s)
    for side in SIDES:
        frames[f"{side}_femur"] = femur_segment(markers, centres, side, missing)
        tibia = tibia_segment(markers, centres, side, missing)
        frames[f"{side}_tibia"] = proximal_tibia(tibia, side, tibial_torsion_rad[side])
        ankle_tibiae[f"{side}_tibia"] = tibia
        toe = _marker(markers, side.upper() + FRAME_MARKERS["foot"], n, missing)
        ajc, kjc = centres.point(f"{side}_ajc"), centres.point(f"{side}_kjc")
        kind = "tibia" if foot_axis is None else foot_axis[side]
        foot = uncorrected_foot(toe, ajc, foot_flexion_axis(kind, tibia.axes, toe, ajc, kjc))
        frames[f"{side}_foot"] = corrected_foot(foot, side, *foot_offsets_rad[side])
    frames = {name: _defined(frame) for name, frame in frames.items()}
    return frames, {name: _defined(frame) for name, frame in ankle_tibiae.items()}, missing
