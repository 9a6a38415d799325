"""The foot's static offsets of Plug-in Gait (``StaticPlantFlex``, ``StaticRotOff``), computed
on the static trial (Vicon's Plug-in Gait Reference Guide; Davis et al. 1991; METHODS §17).

In the static the anatomical foot's long axis is the TOE → HEE line, horizontal when the foot is
flat on the floor (Plug-in Gait's "foot flat" option: the heel taken at the toe's height). The
offsets are the two angles that turn the uncorrected foot (TOE → AJC, with the tibia's flexion
axis; :func:`pipeline.stages.segments_3d.uncorrected_foot`) onto that axis, in the order
:func:`pipeline.stages.segments_3d.corrected_foot` applies them: plantarflexion about the foot's
y, then rotation about its new x. Each is the median over the static's frames, so a one-frame
static works.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import TrialError
from ..model.centres import JointCentres
from ..model.trial import SIDES
from .segments_3d import foot_flexion_axis, heel_line, tibia_segment, uncorrected_foot


def offsets_to_axis(foot_axes: np.ndarray, long_axis: np.ndarray, side: str) -> np.ndarray:
    """(T, 2) plantarflexion and rotation offsets (rad) that turn the uncorrected foot's z onto
    ``long_axis`` (T, 3, a heel-ward unit vector): with the axis (u, v, w) in the foot frame,
    plantarflexion = atan2(−u, w) and rotation = −asin(v), mirrored on the left."""
    u, v, w = np.einsum("tji,tj->ti", foot_axes, long_axis).T
    plantar = np.arctan2(-u, w)
    rotation = -np.arcsin(np.clip(v, -1.0, 1.0))
    return np.stack([plantar, rotation if side == "r" else -rotation], axis=-1)


def static_foot_offsets(
    markers: Mapping[str, np.ndarray],
    centres: JointCentres,
    vertical: np.ndarray,
    foot_flat: bool = False,
    trial: str = "static",
    foot_axis: Mapping[str, str] | None = None,
) -> dict[str, tuple[float, float]]:
    """Per side, (``StaticPlantFlex``, ``StaticRotOff``) in radians from a static trial.

    ``foot_flat``: the heel is taken at the toe's height along ``vertical`` (the standing foot
    is level); ``foot_axis[side]`` the uncorrected foot's flexion axis
    (:data:`pipeline.stages.segments_3d.FOOT_FLEXION_AXES`, the tibia's when not given). Raises
    TrialError naming a missing marker.
    """
    out = {}
    for side in SIDES:
        missing: dict[str, str] = {}
        tibia = tibia_segment(markers, centres, side, missing)
        if missing:
            raise TrialError(trial, f"{'; '.join(missing.values())} in the static")
        toe, heel = centres.point(f"{side}_toe"), centres.point(f"{side}_heel")
        if not (np.isfinite(toe).any() and np.isfinite(heel).any()):
            raise TrialError(trial, f"no {side.upper()}TOE and {side.upper()}HEE in the static")
        ajc, kjc = centres.point(f"{side}_ajc"), centres.point(f"{side}_kjc")
        kind = "tibia" if foot_axis is None else foot_axis[side]
        flexion = foot_flexion_axis(kind, tibia.axes, toe, ajc, kjc)
        foot = uncorrected_foot(toe, ajc, flexion)
        per_frame = offsets_to_axis(foot.axes, heel_line(toe, heel, vertical, foot_flat), side)
        plantar, rotation = np.nanmedian(per_frame, axis=0)
        out[side] = (float(plantar), float(rotation))
    return out
