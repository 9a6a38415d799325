"""3-D inverse dynamics of the Plug-in Gait lower body (METHODS §17; DESIGN §7).

Each leg is a chain of three rigid segments, foot, tibia and femur, whose anatomical frames
(:class:`~pipeline.model.segments.SegmentFrame`, Plug-in Gait's axes: x anterior, y to the left,
z proximal; the foot's z runs from the toe back to the ankle) come from the 3-D model's
kinematics, and whose joint centres are the planar model's (:class:`JointCentres`). From the
ground up (Winter 2009, ch. 5, in three dimensions; METHODS §8.1) every segment obeys

    F_p = m (a_c − g) − F_d
    M_p = I α + ω × (I ω) − M_d − (r_d − r_c) × F_d − (r_p − r_c) × F_p

with F_d, M_d the load on the segment at its distal point r_d (for the foot: the measured GRF
at the COP with the free moment; higher up, minus the load found on the segment below) and
F_p, M_p the load the proximal segment applies at the joint r_p: the net joint force and the
internal net joint moment acting on the distal segment. I = R I_seg Rᵀ is the inertia about
the COM in the laboratory frame and ω, α the segment's angular velocity and acceleration,
from the frames' rotation matrices R: ω = vee(Ṙ Rᵀ), α = vee(R̈ Rᵀ + Ṙ Ṙᵀ) (the skew-symmetric
parts, since low-passed matrices are only nearly orthogonal).

The loads are reported as Plug-in Gait stores them (Vicon's FAQ "How does Polygon display
Plug-in Gait lower body force and moments?"; verified component by component on Vicon's
outputs, tests/test_newton_euler_3d.py): in the frame of the joint's **distal** segment; the
moment's X about the flexion axis with hip extensor, knee extensor and ankle plantarflexor +,
Y abductor + (hip, knee) and evertor + (ankle), Z external rotator +, the left side mirrored
so that both sides share these signs; the force's components along the distal segment's x, y,
z, the ankle's x and z negated, not mirrored. Joint power is M_p · (ω_distal − ω_proximal),
+ when generated (the total that Plug-in Gait stores in the Z of ``*Power``); the hip's
proximal segment is the pelvis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import TrialError
from ..model.centres import JointCentres
from ..model.contacts import trial_contacts
from ..model.geometry import rows_dot
from ..model.inertia_3d import SegmentInertia3D, plug_in_gait_segments
from ..model.segments import SegmentFrame
from ..model.trial import SIDES, FootLoad, Trial
from . import signals

#: Joints of a leg from the ground up, each with its distal and proximal segment.
JOINTS_3D = (("ankle", "foot", "tibia"), ("knee", "tibia", "femur"), ("hip", "femur", "pelvis"))

#: Each leg segment's proximal joint and distal point, between which its COM lies.
SEGMENT_ENDS_3D = {"foot": ("ankle", "toe"), "tibia": ("knee", "ankle"), "femur": ("hip", "knee")}

#: Plug-in Gait's moment components (X, Y, Z) for the right side: the axis of the distal
#: segment's frame (0 x, 1 y, 2 z) and its sign. The left side negates Y and Z (mirror).
PIG_MOMENT_AXES = {
    "hip": ((1, 1.0), (0, -1.0), (2, -1.0)),
    "knee": ((1, -1.0), (0, -1.0), (2, -1.0)),
    "ankle": ((1, 1.0), (2, 1.0), (0, -1.0)),
}
#: Plug-in Gait's signs of the joint force along the distal segment's x, y, z (both sides).
PIG_FORCE_SIGNS = {"hip": (1.0, 1.0, 1.0), "knee": (1.0, 1.0, 1.0), "ankle": (-1.0, 1.0, -1.0)}


@dataclass
class Kinetics3D:
    """Joint loads of both legs from :func:`newton_euler_3d` (SI units, NaN where unknown).

    ``moment_Nm[f"{side}_{joint}"]`` (T, 3) and ``force_N`` (T, 3) are Plug-in Gait's X, Y, Z
    components (module docstring); ``power_W`` (T,) the total joint power. ``moment_lab_Nm`` and
    ``force_lab_N`` hold the same internal moment and force on the distal segment as laboratory
    vectors (for drawing them at the joint).
    """

    time_s: np.ndarray
    moment_Nm: dict[str, np.ndarray]
    force_N: dict[str, np.ndarray]
    power_W: dict[str, np.ndarray]
    moment_lab_Nm: dict[str, np.ndarray]
    force_lab_N: dict[str, np.ndarray]
    body_mass_kg: float
    cutoff_hz: float

    def columns(self) -> dict[str, np.ndarray]:
        """``dynamics_3d.csv`` (DESIGN §4): ``time_s``, the moments ``r_hip_moment_x_Nm`` …,
        the powers ``r_hip_power_3d_W`` …, the joint forces ``r_hip_force_3d_x_N`` …"""
        columns = {"time_s": self.time_s}
        keys = [f"{side}_{joint}" for side in SIDES for joint in ("hip", "knee", "ankle")]
        for key in keys:
            for k, axis in enumerate("xyz"):
                columns[f"{key}_moment_{axis}_Nm"] = self.moment_Nm[key][:, k]
        for key in keys:
            columns[f"{key}_power_3d_W"] = self.power_W[key]
        for key in keys:
            for k, axis in enumerate("xyz"):
                columns[f"{key}_force_3d_{axis}_N"] = self.force_N[key][:, k]
        return columns


def _vee(matrix: np.ndarray) -> np.ndarray:
    """The vector (T, 3) of the skew-symmetric part of (T, 3, 3) matrices."""
    return 0.5 * np.stack(
        [
            matrix[:, 2, 1] - matrix[:, 1, 2],
            matrix[:, 0, 2] - matrix[:, 2, 0],
            matrix[:, 1, 0] - matrix[:, 0, 1],
        ],
        axis=1,
    )


def angular_motion(
    frame: SegmentFrame, rate_hz: float, cutoff_hz: float, order: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity (rad/s) and acceleration (rad/s²) of a segment, (T, 3) lab vectors.

    The nine elements of R (columns the segment's axes) are low-passed and differentiated
    (:func:`pipeline.stages.signals.butterworth`, METHODS §4.2); then Ṙ Rᵀ = [ω]× and
    R̈ Rᵀ + Ṙ Ṙᵀ = [α]×, the skew-symmetric part of each kept.
    """
    n = len(frame.axes)
    smooth = signals.butterworth(frame.axes.reshape(n, 9), rate_hz, cutoff_hz, order)
    rot, rot_d, rot_dd = (a.reshape(n, 3, 3) for a in (smooth.x, smooth.dx, smooth.ddx))
    transposed = np.swapaxes(rot, 1, 2)
    omega = _vee(rot_d @ transposed)
    alpha = _vee(rot_dd @ transposed + rot_d @ np.swapaxes(rot_d, 1, 2))
    return omega, alpha


def _ground_load(
    foot: FootLoad | None, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GRF, COP and free moment with a zero load where there is none, and the loaded mask."""
    if foot is None:
        return np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=bool)
    loaded = np.isfinite(foot.force_N).all(axis=1) & np.isfinite(foot.cop_m).all(axis=1)
    force, cop, free = (
        np.where(loaded[:, None], np.nan_to_num(a), 0.0)
        for a in (foot.force_N, foot.cop_m, foot.free_moment_Nm)
    )
    return force, cop, free, loaded


def _pig_components(side: str, joint: str, moment_local: np.ndarray) -> np.ndarray:
    mirror = 1.0 if side == "r" else -1.0
    return np.column_stack(
        [
            sign * (mirror if k else 1.0) * moment_local[:, axis]
            for k, (axis, sign) in enumerate(PIG_MOMENT_AXES[joint])
        ]
    )


def proximal_load_3d(
    mass_kg: float,
    inertia_kg_m2: np.ndarray,
    com_m: np.ndarray,
    com_acceleration_m_s2: np.ndarray,
    omega_rad_s: np.ndarray,
    alpha_rad_s2: np.ndarray,
    proximal_m: np.ndarray,
    distal_m: np.ndarray,
    distal_force_N: np.ndarray,
    distal_moment_Nm: np.ndarray,
    gravity_m_s2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Newton–Euler for one rigid segment in 3-D, distal → proximal (module docstring; the
    planar form is METHODS §8.1): from the load the distal neighbour (or the ground) applies at
    ``distal_m``, the force and moment that act on the segment at ``proximal_m``. All (T, 3)
    lab vectors but ``inertia_kg_m2`` (T, 3, 3) about the COM and ``gravity_m_s2`` (3,)."""
    force = mass_kg * (com_acceleration_m_s2 - gravity_m_s2) - distal_force_N
    moment = (
        np.einsum("tij,tj->ti", inertia_kg_m2, alpha_rad_s2)
        + np.cross(omega_rad_s, np.einsum("tij,tj->ti", inertia_kg_m2, omega_rad_s))
        - distal_moment_Nm
        - np.cross(distal_m - com_m, distal_force_N)
        - np.cross(proximal_m - com_m, force)
    )
    return force, moment


def newton_euler_3d(
    frames: Mapping[str, SegmentFrame],
    centres: JointCentres,
    feet: Mapping[str, FootLoad],
    body_mass_kg: float,
    vertical: np.ndarray,
    rate_hz: float,
    cutoff_hz: float,
    *,
    order: int = 2,
    gravity_m_s2: float = 9.80665,
    segments: Mapping[str, SegmentInertia3D] | None = None,
    contact: Mapping[str, np.ndarray] | None = None,
) -> Kinetics3D:
    """Joint forces, moments and powers of both legs by 3-D Newton–Euler (module docstring).

    ``frames`` maps ``r_foot``, ``r_tibia``, ``r_femur`` (and ``l_``) to their segment frames,
    and ``pelvis`` for the hip power (NaN without it). ``centres`` gives the hip, knee and ankle
    centres and the toe point (the foot's COM lies on ankle → toe). ``feet`` maps a side to its
    measured load (lab frame; NaN outside the contacts the plate stage accepted: the planar
    dynamics' loads, :mod:`pipeline.stages.forceplates`); a side without one carries none.
    ``body_mass_kg`` scales ``segments`` (default :func:`plug_in_gait_segments`), each with its
    trial median length. ``vertical`` is the lab's unit up vector, gravity −``gravity_m_s2``
    along it. Joint centres and rotations are low-passed at ``cutoff_hz`` (zero-lag Butterworth
    of ``order``, −3 dB at the cutoff) before differentiating, at the point rate ``rate_hz``.
    ``contact`` (per side, (T,) bool; :func:`pipeline.model.contacts.trial_contacts`), when
    given, marks the frames a foot is on the ground: where it is but has no measured load, that
    leg's loads cannot be known and are NaN, as in the planar dynamics.
    """
    segments = plug_in_gait_segments() if segments is None else segments
    gravity = -gravity_m_s2 * np.asarray(vertical, dtype=float)
    n = len(centres.time_s)
    moment, force, power, moment_lab, force_lab = {}, {}, {}, {}, {}
    pelvis = frames.get("pelvis")
    pelvis_omega = None if pelvis is None else angular_motion(pelvis, rate_hz, cutoff_hz, order)[0]
    for side in SIDES:
        points = {
            "hip": getattr(centres, f"{side}_hjc"),
            "knee": getattr(centres, f"{side}_kjc"),
            "ankle": getattr(centres, f"{side}_ajc"),
            "toe": centres.toe[side],
        }
        names = list(points)
        smooth = signals.butterworth(
            np.concatenate([points[k] for k in names], axis=1), rate_hz, cutoff_hz, order
        )
        position = {k: smooth.x[:, 3 * i : 3 * i + 3] for i, k in enumerate(names)}
        acceleration = {k: smooth.ddx[:, 3 * i : 3 * i + 3] for i, k in enumerate(names)}
        motion = {
            seg: angular_motion(frames[f"{side}_{seg}"], rate_hz, cutoff_hz, order)
            for seg in SEGMENT_ENDS_3D
        }
        dist_force, at, dist_moment, loaded = _ground_load(feet.get(side), n)
        unmeasured = np.zeros(n, dtype=bool) if contact is None else contact[side] & ~loaded
        for joint, seg, proximal in JOINTS_3D:
            prox, dist = SEGMENT_ENDS_3D[seg]
            lengths = np.linalg.norm(points[dist] - points[prox], axis=1)
            params = segments[seg]
            c = params.com_fraction
            axes = frames[f"{side}_{seg}"].axes
            principal = params.inertia_kg_m2(body_mass_kg, float(np.nanmedian(lengths)))
            f_p, m_p = proximal_load_3d(
                params.mass_fraction * body_mass_kg,
                (axes * principal[None, None, :]) @ np.swapaxes(axes, 1, 2),  # R I Rᵀ
                position[prox] + c * (position[dist] - position[prox]),
                acceleration[prox] + c * (acceleration[dist] - acceleration[prox]),
                *motion[seg],
                position[prox],
                at,
                dist_force,
                dist_moment,
                gravity,
            )
            f_p[unmeasured], m_p[unmeasured] = np.nan, np.nan
            key = f"{side}_{joint}"
            moment_lab[key], force_lab[key] = m_p, f_p
            moment[key] = _pig_components(side, joint, np.einsum("tji,tj->ti", axes, m_p))
            force[key] = np.einsum("tji,tj->ti", axes, f_p) * np.asarray(PIG_FORCE_SIGNS[joint])
            proximal_omega = pelvis_omega if proximal == "pelvis" else motion[proximal][0]
            power[key] = (
                np.full(n, np.nan)
                if proximal_omega is None
                else rows_dot(m_p, motion[seg][0] - proximal_omega)
            )
            # action–reaction: the segment above takes minus this load at this joint
            dist_force, dist_moment, at = -f_p, -m_p, position[prox]
    return Kinetics3D(
        time_s=np.asarray(centres.time_s, dtype=float),
        moment_Nm=moment,
        force_N=force,
        power_W=power,
        moment_lab_Nm=moment_lab,
        force_lab_N=force_lab,
        body_mass_kg=float(body_mass_kg),
        cutoff_hz=float(cutoff_hz),
    )


def kinetics_3d_missing(trial: Trial, frames: Mapping[str, SegmentFrame]) -> str:
    """Why the 3-D kinetics of this trial cannot run, in the user's terms; empty when they
    can: a body mass, measured ground reactions and every leg segment's frame are needed."""
    if trial.subject.get("mass_kg") is None:
        return "no body mass: give mass_kg (subject.toml, .vsk or the C3D PROCESSING Bodymass)"
    if not trial.feet:
        return "no force-plate contact: the 3-D kinetics need measured ground reactions"
    lost = [
        f"{side}_{seg}"
        for side in SIDES
        for seg in ("foot", "tibia", "femur")
        if f"{side}_{seg}" not in frames
    ]
    if lost:
        return f"no segment frame for {', '.join(name.replace('_', ' ') for name in lost)}"
    return ""


def trial_kinetics_3d(
    trial: Trial,
    centres: JointCentres,
    frames: Mapping[str, SegmentFrame],
    cutoff_hz: float,
    *,
    order: int = 2,
    gravity_m_s2: float = 9.80665,
) -> Kinetics3D:
    """The 3-D kinetics of one trial: :func:`newton_euler_3d` with the trial's body mass,
    plate loads per foot, contacts (events, else plates), vertical and point rate.

    ``cutoff_hz`` and ``order`` are the low-pass of the segment kinematics (the signals
    stage's). Raises :class:`TrialError` with the reason of :func:`kinetics_3d_missing`.
    """
    missing = kinetics_3d_missing(trial, frames)
    if missing:
        raise TrialError(trial.files[0].name if trial.files else trial.trial_id, missing)
    return newton_euler_3d(
        frames,
        centres,
        trial.feet,
        float(trial.subject["mass_kg"].value),
        trial.axes.vertical,
        trial.point_rate_hz,
        cutoff_hz,
        order=order,
        gravity_m_s2=gravity_m_s2,
        contact=trial_contacts(trial),
    )
