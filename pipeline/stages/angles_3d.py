"""Joint angles of the 3-D lower-body model with Plug-in Gait's sequence and signs (Kadaba et al.
1990; Davis et al. 1991; Vicon's Plug-in Gait Reference Guide; METHODS §17).

Each angle is a Cardan decomposition of the distal segment's frame in the proximal one,
``R = R_y(a) · R_x(b) · R_z(c)`` in Plug-in Gait's axis naming (x anterior, y left, z proximal,
:mod:`pipeline.stages.segments_3d`): flexion about the proximal y, then ab/adduction about the
floating x, then rotation about the distal z. The pelvis is taken relative to the progression
frame (x the walking direction, z up, y = z × x), the foot progression angle is the foot's
rotation in that frame. Left-side angles are mirrored, so that both sides share the clinical signs
of Plug-in Gait's outputs: flexion, adduction and internal rotation positive (hip, knee),
dorsiflexion, inversion and internal rotation positive (ankle), anterior tilt, up obliquity and
internal (forward) rotation of the side positive (pelvis), internal foot progression positive.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..model.segments import SegmentFrame
from ..model.trial import SIDES, LabAxes

#: The angle columns of kinematics_3d.csv per side (DESIGN §4), their components x, y, z.
JOINTS_3D = ("pelvis", "hip", "knee", "ankle")


def cardan_yxz(proximal: np.ndarray, distal: np.ndarray) -> np.ndarray:
    """(a, b, c) in radians, (T, 3), of ``R = P^T D = R_y(a) R_x(b) R_z(c)``.

    ``proximal`` and ``distal`` are (T, 3, 3) frames with the axes as columns.
    """
    r = np.einsum("tji,tjk->tik", proximal, distal)
    a = np.arctan2(r[:, 0, 2], r[:, 2, 2])
    b = np.arctan2(-r[:, 1, 2], np.hypot(r[:, 1, 0], r[:, 1, 1]))
    c = np.arctan2(r[:, 1, 0], r[:, 1, 1])
    return np.stack([a, b, c], axis=-1)


def progression_frame(axes: LabAxes, n_frames: int) -> np.ndarray:
    """The progression frame (T, 3, 3): x the walking direction, z up, y = z × x (left)."""
    x, z = axes.forward, axes.vertical
    frame = np.stack([x, np.cross(z, x), z], axis=-1)
    return np.broadcast_to(frame, (n_frames, 3, 3)).copy()


def _wrap_deg(angle: np.ndarray) -> np.ndarray:
    return (angle + 180.0) % 360.0 - 180.0


def clinical_angles(
    frames: Mapping[str, SegmentFrame],
    ankle_tibiae: Mapping[str, SegmentFrame],
    axes: LabAxes,
) -> dict[str, np.ndarray]:
    """``kinematics_3d.csv`` angle columns in degrees: ``{side}_{joint}_angle_{x,y,z}_deg`` for
    the pelvis, hip, knee and ankle, and ``{side}_foot_progression_deg``.

    The knee's distal frame is the knee's tibia, the ankle's proximal one the ankle's
    (``ankle_tibiae``, :func:`pipeline.stages.segments_3d.segment_frames`). The ankle's distal
    frame is the foot's, whose z runs toe → ankle: its Cardan ``a`` is
    −90° − dorsiflexion, and its ``c`` (about the foot's long axis) is the inversion, its ``b``
    (about the floating axis, near vertical) the rotation, as Plug-in Gait orders its outputs.
    """
    n = frames["pelvis"].axes.shape[0]
    progression = progression_frame(axes, n)
    out: dict[str, np.ndarray] = {}
    for side in SIDES:
        mirror = 1.0 if side == "r" else -1.0  # left: ab/adduction and rotations mirrored
        femur, tibia, foot = (frames[f"{side}_{s}"] for s in ("femur", "tibia", "foot"))
        ankle_tibia = ankle_tibiae[f"{side}_tibia"]
        pelvis = np.degrees(cardan_yxz(progression, frames["pelvis"].axes))
        hip = np.degrees(cardan_yxz(frames["pelvis"].axes, femur.axes))
        knee = np.degrees(cardan_yxz(femur.axes, tibia.axes))
        ankle = np.degrees(cardan_yxz(ankle_tibia.axes, foot.axes))
        components = {
            "pelvis": (pelvis[:, 0], -mirror * pelvis[:, 1], mirror * pelvis[:, 2]),
            "hip": (-hip[:, 0], mirror * hip[:, 1], mirror * hip[:, 2]),
            "knee": (knee[:, 0], mirror * knee[:, 1], mirror * knee[:, 2]),
            "ankle": (
                -90.0 - ankle[:, 0],
                mirror * ankle[:, 2],
                mirror * ankle[:, 1],
            ),
        }
        for joint, xyz in components.items():
            for axis, values in zip("xyz", xyz, strict=True):
                out[f"{side}_{joint}_angle_{axis}_deg"] = values
        out[f"{side}_foot_progression_deg"] = foot_progress_angles(progression, foot.axes, side)[
            :, 2
        ]
    return out


def foot_progress_angles(progression: np.ndarray, foot: np.ndarray, side: str) -> np.ndarray:
    """Plug-in Gait's ``FootProgressAngles`` (T, 3) in degrees: the foot frame's Cardan angles in
    the progression frame, x its ``a`` (−90° for a level foot), y its rotation about the foot's
    long axis, z its rotation about the floating (near vertical) axis: the foot progression
    angle, internal positive; y and z mirrored on the left."""
    mirror = 1.0 if side == "r" else -1.0
    a, b, c = np.degrees(cardan_yxz(progression, foot)).T
    return np.stack([a, -mirror * c, mirror * b], axis=-1)
