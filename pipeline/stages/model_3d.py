"""The ``model_3d`` stage: the 3-D lower-body model with Plug-in Gait's definitions beside the
planar one (DESIGN §1, §7; METHODS §17), from the same joint centres.

It builds the segment frames (:mod:`pipeline.stages.segments_3d`) with the foot's static offsets
and the tibial torsion as subject values, and the joint angles (:mod:`pipeline.stages.angles_3d`).
A trial with clusters instead of Plug-in Gait's knee and ankle markers gets them as virtual
markers calibrated into the clusters on the static (:func:`frame_markers`; the calibrated
anatomical systems technique, Cappozzo et al. 1995).

Which foot offsets (``StaticPlantFlex``, ``StaticRotOff``). They are a calibration: Plug-in Gait
computes them on the static and Vicon's outputs of the motion trials use that static's values.
So the session's static gives them, its stored value (``PROCESSING`` or ``.vsk`` of the static;
0 is Vicon's "not computed yet") else the value computed on it
(:mod:`pipeline.stages.foot_offsets`); the motion file's own stored value counts only when the
session has no usable static (a motion file's copy can come from another calibration of the
subject). Every value found is reported with its source, the one used first.

Which foot. The uncorrected foot's flexion axis is the tibia's where the side has no tibial
torsion, the normal of the knee–ankle–toe plane where it has one
(:data:`pipeline.stages.segments_3d.FOOT_FLEXION_AXES`, :func:`foot_flexion_axis_of`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import TrialError
from ..model.centres import Calibration, JointCentres, marker_or_none
from ..model.segments import SegmentFrame
from ..model.trial import SIDES, Trial
from .angles_3d import clinical_angles
from .segments_3d import (
    FRAME_MARKERS,
    foot_flexion_axis,
    heel_line,
    segment_frames,
    static_foot,
)

#: The foot offsets as subject keys (``{side}_`` prefixed), in the order of a (plantarflexion,
#: rotation) pair.
FOOT_OFFSET_KEYS = ("static_plantar_flexion_rad", "static_rotation_offset_rad")

#: Leg markers of the Plug-in Gait set; a trial with none of them is not a Plug-in Gait trial
#: and the model does not apply to it (its skip does not make the trial partial).
PIG_LEG_MARKERS = ("THI", "KNE", "TIB", "ANK")


@dataclass
class Model3D:
    """The 3-D model of one trial: segment frames (lab, m), angles (deg, DESIGN §4 names) and
    the subject values it used, each with its source."""

    time_s: np.ndarray
    segments: dict[str, SegmentFrame]
    angles_deg: dict[str, np.ndarray]
    foot_offsets: dict[str, dict[str, Any]] = field(default_factory=dict)
    tibial_torsion: dict[str, dict[str, Any]] = field(default_factory=dict)
    foot_flexion_axis: dict[str, str] = field(default_factory=dict)  # side → FOOT_FLEXION_AXES
    virtual_markers: dict[str, str] = field(default_factory=dict)  # name → source
    missing_markers: dict[str, str] = field(default_factory=dict)  # name → reason (NaN segments)

    def columns(self) -> dict[str, np.ndarray]:
        """``kinematics_3d.csv`` columns (DESIGN §4)."""
        return {"time_s": self.time_s, **self.angles_deg}

    def summary(self) -> dict[str, Any]:
        """The ``summary.json`` record of the stage."""
        out = {
            "foot_offsets": self.foot_offsets,
            "tibial_torsion": self.tibial_torsion,
            "foot_flexion_axis": self.foot_flexion_axis,
        }
        if self.virtual_markers:
            out["virtual_markers"] = self.virtual_markers
        if self.missing_markers:
            out["missing_markers"] = self.missing_markers
        return out


def _stored(subject: Mapping[str, Any], key: str) -> tuple[float, str] | None:
    item = subject.get(key)
    if item is None or not getattr(item, "value", item):
        return None
    return float(getattr(item, "value", item)), getattr(item, "source", "given")


def foot_flexion_axis_of(tibial_torsion_rad: float) -> str:
    """The uncorrected foot's flexion axis of Vicon's Plug-in Gait for a side with this tibial
    torsion (:data:`pipeline.stages.segments_3d.FOOT_FLEXION_AXES`): the tibia's without
    torsion, the knee–ankle–toe plane with it (where the ankle's and the knee's tibia differ,
    Vicon's outputs use neither)."""
    return "knee_plane" if tibial_torsion_rad else "tibia"


def foot_offsets(
    side: str, motion_subject: Mapping[str, Any], calibration: Calibration | None
) -> dict[str, Any]:
    """The side's foot offsets (rad) and every value found, in the order of the module's rule:
    ``{"used": (plantarflexion, rotation), "source": …, "found": {source: (p, r)}}``."""
    found: dict[str, tuple[float, float]] = {}
    keys = [f"{side}_{key}" for key in FOOT_OFFSET_KEYS]
    if calibration is not None:
        stored = [_stored(calibration.subject, key) for key in keys]
        if all(stored):
            found[f"static {calibration.trial_id} ({stored[0][1]})"] = (
                stored[0][0],
                stored[1][0],
            )
        if side in calibration.foot_offsets_rad:
            found[f"computed on static {calibration.trial_id}"] = calibration.foot_offsets_rad[side]
    stored = [_stored(motion_subject, key) for key in keys]
    if all(stored):
        found[f"this trial ({stored[0][1]})"] = (stored[0][0], stored[1][0])
    if not found:
        return {"used": (0.0, 0.0), "source": "none found: 0 (no static, none stored)", "found": {}}
    source, used = next(iter(found.items()))
    return {"used": used, "source": source, "found": found}


def frame_markers(
    trial: Trial, calibration: Calibration | None
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The trial's markers with the static-calibrated virtual markers
    (:data:`pipeline.stages.calibration.VIRTUAL_MARKERS`) in place of the frame markers it lacks
    (a cluster marker set), and the source of each virtual one."""
    markers, sources = dict(trial.markers), {}
    points = {} if calibration is None else calibration.points
    for name in (side.upper() + m for side in SIDES for m in FRAME_MARKERS.values()):
        if marker_or_none(markers, name) is None and name in points:
            try:
                markers[name] = calibration.reconstruct(name, trial.markers)
            except TrialError:
                continue
            sources[name] = f"virtual marker: {points[name].source}"
    return markers, sources


def model_3d_applies(trial: Trial, calibration: Calibration | None = None) -> bool:
    """Whether the trial carries any Plug-in Gait leg marker, or the static calibrated virtual
    ones (else the model does not apply)."""
    markers, _ = frame_markers(trial, calibration)
    return any(
        marker_or_none(markers, side.upper() + suffix) is not None
        for side in SIDES
        for suffix in PIG_LEG_MARKERS
    )


def model_3d(
    trial: Trial,
    centres: JointCentres,
    calibration: Calibration | None,
    foot_flat: bool = False,
) -> Model3D:
    """The stage: segment frames and angles of ``trial`` from its joint centres.

    ``trial.subject`` is the trial's merged with the static's (as the joints stage had it);
    ``calibration`` the session's static calibration, for the foot offsets. A static trial's feet
    are its anatomical feet (:func:`pipeline.stages.segments_3d.static_foot`), as Vicon outputs
    them there, with ``foot_flat`` (``[joints] foot_flat``) as in its calibration. A missing frame
    marker costs only the segments it defines (NaN, listed in ``missing_markers``); raises
    TrialError (the stage is skipped with its reason) when no leg segment can be built.
    """
    offsets = {side: foot_offsets(side, trial.subject, calibration) for side in SIDES}
    torsion = {}
    for side in SIDES:
        stored = _stored(trial.subject, f"{side}_tibial_torsion_rad")
        value, source = stored if stored else (0.0, "none given: 0")
        torsion[side] = {"rad": value, "source": source}
    markers, virtual = frame_markers(trial, calibration)
    foot_axis = {side: foot_flexion_axis_of(torsion[side]["rad"]) for side in SIDES}
    frames, ankle_tibiae, missing = segment_frames(
        markers,
        centres,
        {side: offsets[side]["used"] for side in SIDES},
        {side: torsion[side]["rad"] for side in SIDES},
        trial.trial_id,
        foot_axis,
    )
    if not np.isfinite(frames["pelvis"].axes).any():
        raise TrialError(trial.trial_id, "the pelvis frame is never defined")
    if not any(np.isfinite(f.origin).any() for name, f in frames.items() if name != "pelvis"):
        why = "; ".join(missing.values()) or "no leg segment is ever defined"
        raise TrialError(trial.trial_id, f"no leg segment of the 3-D model: {why}")
    if trial.is_static:  # the standing foot is the anatomical one (its offsets' definition)
        for side in SIDES:
            line = heel_line(
                centres.point(f"{side}_toe"),
                centres.point(f"{side}_heel"),
                trial.axes.vertical,
                foot_flat,
            )
            toe = centres.point(f"{side}_toe")
            flexion = foot_flexion_axis(
                foot_axis[side],
                ankle_tibiae[f"{side}_tibia"].axes,
                toe,
                centres.point(f"{side}_ajc"),
                centres.point(f"{side}_kjc"),
            )
            frames[f"{side}_foot"] = static_foot(toe, line, flexion)
    angles = clinical_angles(frames, ankle_tibiae, trial.axes)
    return Model3D(
        centres.time_s,
        frames,
        angles,
        offsets,
        torsion,
        foot_axis,
        virtual,
        missing,
    )
