"""Anatomical segment frames of the 3-D lower-body model (Plug-in Gait, CGM 1.0; METHODS §17,
DESIGN §7): the one shape in which the model's kinematics hand its segments to its kinetics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The model's segments, proximal to distal, each side's after the pelvis.
SEGMENTS_3D = ("pelvis", "r_femur", "r_tibia", "r_foot", "l_femur", "l_tibia", "l_foot")


@dataclass(frozen=True)
class SegmentFrame:
    """One segment's anatomical frame at every frame of a trial, in the laboratory frame (m).

    ``origin`` is (n, 3): the segment's origin where Plug-in Gait places it, the point of its
    ``*O`` bone output: the pelvis midway between the hip centres (``PELO``), the femur at the
    KJC (``LFEO``), the tibia at the AJC (``LTIO``); the foot at the TOE marker (Vicon's
    ``LFOO`` is not: pipeline.stages.segments_3d). ``axes`` is (n, 3, 3), ``axes[i, :, k]``
    the k-th unit axis at frame i, so that ``axes[i]`` rotates segment coordinates into the
    laboratory's, as Vicon's bone points ``*A``, ``*L``, ``*P`` (verified on the btkdata/PiG
    files): x anterior, y to the subject's left on both sides (lateral on the left segments,
    medial on the right ones), z along the segment from its distal towards its proximal joint.
    The foot follows Plug-in Gait's own naming: z from the toe back towards the ankle, x dorsal
    (≈ up), y to the left. The tibia is the knee's (Vicon's ``LTI*``: tibial torsion removed).
    Frames where a defining marker is missing are NaN.
    """

    origin: np.ndarray
    axes: np.ndarray

    def __post_init__(self) -> None:
        n = self.origin.shape[0]
        if self.origin.shape != (n, 3) or self.axes.shape != (n, 3, 3):
            raise ValueError(
                f"segment frame shapes {self.origin.shape} and {self.axes.shape}: "
                "expected (n, 3) and (n, 3, 3)"
            )
