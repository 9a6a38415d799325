"""The gait variable score and the gait profile score (Baker et al. 2009; METHODS §18).

Baker R, McGinley JL, Schwartz MH, Beynon S, Rozumalski A, Graham HK, Tirosh O (2009) The gait
profile score and movement analysis profile. Gait Posture 30:265–269:

- the **gait variable score** of one kinematic variable is the RMS difference between the
  subject's mean curve and the reference mean over the gait cycle, at 51 points (0–100 % in 2 %
  steps): GVS = √(Σₜ (x̄ₜ − x̄ᵣₑ𝒻,ₜ)² / 51);
- the **gait profile score** of a side is the RMS of its GVSs: GPS = √(Σᵢ GVSᵢ² / N);
- the **overall** GPS is the RMS over the GVSs of both sides with the pelvis counted once (its
  variables are the same segment's on both sides): 15 variables of the nine-variable score.
  Counting the pelvis once, each pelvic variable enters with the mean of its two sides' squared
  GVSs, so that neither side's cycles are preferred.

The scores are general over a list of :class:`GaitVariable` (a variable of ``cycles.csv`` and
its curve in the reference set): :data:`SAGITTAL` is what the planar model gives (pelvic tilt,
pelvis-relative hip flexion, knee flexion, ankle dorsiflexion; a *sagittal* GPS, not comparable
with the nine-variable score), :data:`NINE_VARIABLES` the score of Baker et al. over the 3-D
model's Plug-in Gait angles (``cycles_3d.csv``). The minimal clinically important difference of
the GPS is 1.6° (Baker R, McGinley JL, Schwartz M, Thomason P, Rodda J, Graham HK (2012) The
minimal clinically important difference for the Gait Profile Score. Gait Posture 35:612–615).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

#: The gait cycle at which the scores are taken: 0–100 % in 2 % steps (Baker et al. 2009).
GPS_PERCENT = np.arange(0.0, 101.0, 2.0)
#: Minimal clinically important difference of the GPS, degrees (Baker et al. 2012).
GPS_MCID_DEG = 1.6


@dataclass(frozen=True)
class GaitVariable:
    """One kinematic variable of the score: its name in the cycle tables (no side prefix), its
    curve in the reference set (``quantity``, ``reference``: the normative file's names), and
    whether it is a pelvic angle (counted once in the overall score)."""

    variable: str
    quantity: str
    reference: str
    pelvis: bool = False


#: The planar model's sagittal score (METHODS §18): Schwartz 2008 names.
SAGITTAL: tuple[GaitVariable, ...] = (
    GaitVariable("pelvis_tilt_deg", "Joint Rotations", "Pelvic Ant/Posterior Tilt", pelvis=True),
    GaitVariable("hip_flexion_deg", "Joint Rotations", "Hip Flex/Extension"),
    GaitVariable("knee_flexion_deg", "Joint Rotations", "Knee Flex/Extension"),
    GaitVariable("ankle_dorsiflexion_deg", "Joint Rotations", "Ankle Dorsi/Plantarflexion"),
)

#: Baker et al. (2009)'s nine variables, as the 3-D model names them in ``cycles_3d.csv``
#: (Plug-in Gait components and signs): Schwartz 2008 names.
NINE_VARIABLES: tuple[GaitVariable, ...] = (
    GaitVariable("pelvis_angle_x_deg", "Joint Rotations", "Pelvic Ant/Posterior Tilt", True),
    GaitVariable("pelvis_angle_y_deg", "Joint Rotations", "Pelvic Up/Down Obliquity", True),
    GaitVariable("pelvis_angle_z_deg", "Joint Rotations", "Pelvic Int/External Rotation", True),
    GaitVariable("hip_angle_x_deg", "Joint Rotations", "Hip Flex/Extension"),
    GaitVariable("hip_angle_y_deg", "Joint Rotations", "Hip Ad/Abduction"),
    GaitVariable("hip_angle_z_deg", "Joint Rotations", "Hip Int/External Rotation"),
    GaitVariable("knee_angle_x_deg", "Joint Rotations", "Knee Flex/Extension"),
    GaitVariable("ankle_angle_x_deg", "Joint Rotations", "Ankle Dorsi/Plantarflexion"),
    GaitVariable("foot_progression_deg", "Joint Rotations", "Foot Int/External Progression"),
)


def at_score_points(percent: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """A curve over the gait cycle (``percent`` 0–100) at :data:`GPS_PERCENT` (linear
    interpolation; the 101-point cycles and the 51-point references both contain the points)."""
    return np.interp(GPS_PERCENT, np.asarray(percent, float), np.asarray(curve, float))


def gait_variable_score(mean: np.ndarray, reference: np.ndarray) -> float:
    """GVS (Baker et al. 2009): RMS of the subject's mean curve minus the reference mean, both
    at the 51 points of :data:`GPS_PERCENT` (degrees)."""
    mean, reference = np.asarray(mean, float), np.asarray(reference, float)
    if mean.shape != GPS_PERCENT.shape or reference.shape != GPS_PERCENT.shape:
        raise ValueError(f"a gait variable score takes {GPS_PERCENT.size} points per curve")
    return float(np.sqrt(np.mean((mean - reference) ** 2)))


def gait_profile_score(scores: Sequence[float], weights: Sequence[float] | None = None) -> float:
    """GPS (Baker et al. 2009): RMS of gait variable scores, √(Σ wᵢ GVSᵢ² / Σ wᵢ) (all weights
    1 for a side's score)."""
    gvs = np.asarray(scores, float)
    w = np.ones_like(gvs) if weights is None else np.asarray(weights, float)
    return float(np.sqrt(np.sum(w * gvs**2) / np.sum(w)))


@dataclass(frozen=True)
class GaitProfile:
    """The scores of one subject's session: ``gvs[side][variable]`` and ``gps`` per side and
    ``"overall"`` (degrees), over ``variables``; ``missing[side]`` lists the variables the
    subject's cycles lack (a side's GPS needs every variable; without both sides there is no
    overall score)."""

    name: str
    variables: tuple[str, ...]
    gvs: dict[str, dict[str, float]]
    gps: dict[str, float]
    missing: dict[str, list[str]]


def gait_profile(
    name: str,
    variables: Sequence[GaitVariable],
    means: Mapping[str, Mapping[str, np.ndarray]],
    references: Mapping[str, np.ndarray],
) -> GaitProfile:
    """The GVSs and GPSs of ``means[side][variable]`` (each at :data:`GPS_PERCENT`) against
    ``references[variable]`` (at the same points). A side gets a GPS only when it has every
    variable; the overall score needs both sides' (pelvis once, see the module docstring)."""
    gvs: dict[str, dict[str, float]] = {}
    missing: dict[str, list[str]] = {}
    for side, curves in means.items():
        gvs[side] = {
            v.variable: gait_variable_score(curves[v.variable], references[v.variable])
            for v in variables
            if v.variable in curves and np.all(np.isfinite(curves[v.variable]))
        }
        missing[side] = [v.variable for v in variables if v.variable not in gvs[side]]
    gps = {
        side: gait_profile_score(list(s.values())) for side, s in gvs.items() if not missing[side]
    }
    if len(gps) == 2:
        pelvis = [v.variable for v in variables if v.pelvis]
        scores, weights = [], []
        for side_scores in gvs.values():
            for variable, score in side_scores.items():
                scores.append(score)
                weights.append(0.5 if variable in pelvis else 1.0)
        gps["overall"] = gait_profile_score(scores, weights)
    return GaitProfile(name, tuple(v.variable for v in variables), gvs, gps, missing)
