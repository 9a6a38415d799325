"""Head-referenced planar kinematics of the 7-segment model (model contract, METHODS §8.2).

Sagittal frame: x forward along the walking direction, y up, z = x × y to the subject's right;
angles counter-clockwise seen from +z. The generalized coordinates are

    q = [x_head, y_head, θ_HAT, θ_thigh R, θ_shank R, θ_foot R, θ_thigh L, θ_shank L, θ_foot L]

with (x_head, y_head) the top of the head and each θ the angle from +x to the segment's
proximal → distal vector (HAT: hips → head top; foot: heel → toe). In the rigid-link model both
hips project to one point P = H − L_HAT·u(θ_HAT), u(θ) = (cos θ, sin θ).

Two ways to get q (config ``[planar] method``):

* ``"joint_centres"`` — directly from the joint centres, frame by frame, as Plug-in Gait
  (CGM1) computes its angles (the links then change length a little from frame to frame: that
  variation is reported as a rigid-body check);
* ``"rigid_chain"`` (pipeline/configs/default.toml) — a least-squares fit of q to all segment points
  at once with the link lengths fixed (the global optimisation of Lu & O'Connor 1999, here in
  the plane), which keeps the links rigid as the equations of motion assume and averages marker
  noise over the points (tests/test_dynamics.py measures its effect on the hip moment of a walk
  with 1 mm marker noise); marker residuals are reported per
  segment.
  A point that rests on gap-filled marker samples (``JointCentres.interpolated``) has no weight
  on those frames: the chain bridges the gap from the segments that are measured (a model-based
  fill), instead of following a spline through noisy samples. Across such frames the fit is
  kept on its branch continuous in time (:func:`continuous_branch`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import PlanarSettings
from ..errors import TrialError
from ..model.centres import MISSING, Calibration, JointCentres
from ..model.geometry import wrap_angle as wrap
from ..model.trial import SEGMENTS, SIDES, GaitEvent, LabAxes
from .joints import pelvis_frame

#: Links of the chain from the head: each segment's parent (HAT is the root).
PARENT = {"r_thigh": "hat", "r_shank": "r_thigh", "r_foot": "r_shank"} | {
    "l_thigh": "hat",
    "l_shank": "l_thigh",
    "l_foot": "l_shank",
}

#: Points (lab → sagittal) that track each segment in the rigid-chain fit. The legs are tracked
#: by their joint centres (which carry the wand, cluster and static-calibration information) and
#: the foot by its heel and toe points, so that its angle stays the heel → toe direction; the
#: HAT by the head top, the mid-hip and the pelvis and C7 markers present. ``{s}``: side letter.
SEGMENT_POINTS = {
    "hat": ("head_top", "mid_hip", "LASI", "RASI", "LPSI", "RPSI", "SACR", "C7"),
    "thigh": ("{s}_hjc", "{s}_kjc"),
    "shank": ("{s}_kjc", "{s}_ajc"),
    "foot": ("{s}_ajc", "{s}_heel", "{s}_toe"),
}


def u(theta: np.ndarray) -> np.ndarray:
    """Unit vector(s) (cos θ, sin θ), shape (..., 2)."""
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def to_sagittal(p_lab: np.ndarray, axes: LabAxes) -> np.ndarray:
    """(x, y) sagittal coordinates of lab points (T, 3) (the lateral coordinate is dropped)."""
    return axes.to_sagittal(p_lab)[..., :2]


def segment_angle(proximal: np.ndarray, distal: np.ndarray) -> np.ndarray:
    """Angle from +x to the proximal → distal vector, (T, 2) points, radians in (−π, π]."""
    v = distal - proximal
    return np.arctan2(v[..., 1], v[..., 0])


#: The clinical sagittal angle of each joint, as :func:`clinical_angles` names it per side
#: (the hip's: against the pelvis, :func:`pelvis_angles`).
ANGLE_NAMES = {"hip": "hip_flexion", "knee": "knee_flexion", "ankle": "ankle_dorsiflexion"}

#: The model's own hip angle, the thigh against the HAT (DESIGN §3), per side.
HAT_HIP = "hip_flexion_hat"

#: The angles :func:`pelvis_angles` takes from the pelvis markers and the joint centres.
PELVIS_ANGLES = ("pelvis_tilt", *(f"{side}_{ANGLE_NAMES['hip']}" for side in SIDES))

#: The angles of one side in ``kinematics.csv`` order (DESIGN §4), after ``pelvis_tilt``.
SIDE_ANGLES = (ANGLE_NAMES["hip"], HAT_HIP, ANGLE_NAMES["knee"], ANGLE_NAMES["ankle"])


def clinical_angles(q: np.ndarray) -> dict[str, np.ndarray]:
    """Hip flexion relative to the HAT, knee flexion and ankle dorsiflexion, rad (METHODS §8.2).

    knee = θ_thigh − θ_shank; hip = θ_thigh − θ_HAT + π; ankle = θ_foot − θ_shank − π/2;
    all wrapped to (−π, π]. Keys: ``r_hip_flexion_hat``, ``r_knee_flexion`` …
    ``l_ankle_dorsiflexion``.
    """
    out: dict[str, np.ndarray] = {}
    for k, side in enumerate(SIDES):
        thigh, shank, foot = q[:, 3 + 3 * k], q[:, 4 + 3 * k], q[:, 5 + 3 * k]
        out[f"{side}_{HAT_HIP}"] = wrap(thigh - q[:, 2] + np.pi)
        out[f"{side}_knee_flexion"] = wrap(thigh - shank)
        out[f"{side}_ankle_dorsiflexion"] = wrap(foot - shank - np.pi / 2.0)
    return out


def pelvis_angles(
    centres: JointCentres, axes: LabAxes, markers: Mapping[str, np.ndarray] | None
) -> tuple[dict[str, np.ndarray], str]:
    """Pelvic tilt and the pelvis-relative hip flexion as Plug-in Gait defines them, rad
    (METHODS §8.2).

    The pelvis frame is CGM's (METHODS §1.1, :func:`pipeline.stages.joints.pelvis_frame`: origin
    mid-ASIS, y toward LASI, z = (origin − SACR or mid-PSIS) × y, x = y × z). Plug-in Gait's
    angles are Cardan angles in the order flexion (about the proximal lateral axis), adduction,
    rotation (Davis et al. 1991; Kadaba et al. 1990). For R = R_y(α)·R_x(β)·R_z(γ) the first angle
    depends on the distal z axis alone, α = atan2(z·x_p, z·z_p), so

    * hip flexion = atan2(−d·x, d·z), d the thigh's long axis KJC → HJC from the joint centres
      (not the fitted q), x and z the pelvis axes: the thigh in the pelvis's sagittal plane,
      flexion +;
    * pelvic tilt = atan2(z·f, z·v), z the pelvis's z axis, f and v the walking direction and the
      vertical of ``axes``: the pelvis in the progression frame, anterior tilt +.

    Keys :data:`PELVIS_ANGLES`. Without the pelvis markers the
    angles are NaN and the second value says why (empty otherwise).
    """
    nan = np.full(centres.time_s.shape, np.nan)
    try:
        pelvis = pelvis_frame(markers or {})
    except TrialError as err:
        return dict.fromkeys(PELVIS_ANGLES, nan), f"no pelvis-relative hip flexion ({err.cause})"
    x, z = pelvis.axes[..., 0], pelvis.axes[..., 2]
    sag_z = axes.to_sagittal(z)
    out = {"pelvis_tilt": np.arctan2(sag_z[:, 0], sag_z[:, 1])}
    for side in SIDES:
        thigh = centres.point(f"{side}_hjc") - centres.point(f"{side}_kjc")
        flexion = np.arctan2(-np.einsum("ti,ti->t", thigh, x), np.einsum("ti,ti->t", thigh, z))
        out[f"{side}_{ANGLE_NAMES['hip']}"] = flexion
    return out, ""


@dataclass
class Kinematics:
    """Planar kinematics of one trial (sagittal frame; m and rad inside).

    ``points`` holds the sagittal (T, 2) position of every model point: ``head_top``, ``hip``
    (the mid-hip P) and per side ``hjc`` (where the thigh starts: the side's own HJC with
    ``joint_centres``, P in the rigid chain), ``kjc``, ``ajc``, ``heel``, ``toe``.
    ``measured_hjc`` keeps each side's measured HJC for the reference-point analysis.
    ``angles_rad`` has the clinical angles (keys without unit, e.g. ``r_knee_flexion``);
    :meth:`columns` writes them in degrees with DESIGN §4 names.
    ``segment_lengths_m`` are the 3-D joint-centre distances per frame (HAT: mid-HJC → head
    top; foot: AJC → toe point) and ``length_rms_m`` their RMS variation about the mean.
    ``foot_geometry[side]`` = (h_x, h_y, t_x) of the heel and toe points in the foot frame
    (origin AJC, e1 along heel → toe; t_y = h_y). ``link_lengths_m`` are the sagittal link
    lengths of the model (fixed in the rigid-chain fit; trial means otherwise). ``dropped``
    names the segments left without an angle (a foot without its toe marker) and why; their
    angle, the ankle angle and their points are NaN.
    """

    time_s: np.ndarray
    q: np.ndarray  # (T, 9)
    points: dict[str, np.ndarray]
    angles_rad: dict[str, np.ndarray]
    segment_lengths_m: dict[str, np.ndarray]
    length_rms_m: dict[str, float]
    link_lengths_m: dict[str, float]
    foot_geometry: dict[str, tuple[float, float, float]]
    method: str
    measured_hjc: dict[str, np.ndarray] = field(default_factory=dict)
    residuals_mm: dict[str, float] = field(default_factory=dict)
    quality: list[str] = field(default_factory=list)
    dropped: dict[str, str] = field(default_factory=dict)  # segment → why it has no angle

    def columns(self) -> dict[str, np.ndarray]:
        """The position part of ``kinematics.csv`` (DESIGN §4): q and the clinical angles."""
        out = {"time_s": self.time_s, "head_x_m": self.q[:, 0], "head_y_m": self.q[:, 1]}
        out["hat_angle_deg"] = np.degrees(self.q[:, 2])
        for k, side in enumerate(SIDES):
            for j, seg in enumerate(("thigh", "shank", "foot")):
                out[f"{side}_{seg}_angle_deg"] = np.degrees(self.q[:, 3 + 3 * k + j])
        out["pelvis_tilt_deg"] = np.degrees(self.angles_rad["pelvis_tilt"])
        for side in SIDES:
            for name in SIDE_ANGLES:
                out[f"{side}_{name}_deg"] = np.degrees(self.angles_rad[f"{side}_{name}"])
        return out


# ---------------------------------------------------------------------------------------------
# q directly from the joint centres


def _lab_points(centres: JointCentres) -> dict[str, np.ndarray]:
    """The lab-frame points of the model: joint centres, mid-hip, head top, heel and toe."""
    pts = {"head_top": centres.head_top, "mid_hip": (centres.r_hjc + centres.l_hjc) / 2.0}
    for side in SIDES:
        for joint in ("hjc", "kjc", "ajc"):
            pts[f"{side}_{joint}"] = centres.point(f"{side}_{joint}")
        pts[f"{side}_heel"] = centres.heel[side]
        pts[f"{side}_toe"] = centres.toe[side]
    return pts


def q_from_points(sag: Mapping[str, np.ndarray]) -> np.ndarray:
    """q (T, 9) from sagittal points: head top, mid-hip, and per side HJC, KJC, AJC, heel, toe.

    The thigh angle is taken from the side's own HJC to its KJC (the anatomical thigh); the HAT
    from the hips' mid-point to the head top.
    """
    cols = [sag["head_top"][:, 0], sag["head_top"][:, 1]]
    cols.append(segment_angle(sag["mid_hip"], sag["head_top"]))
    for side in SIDES:
        cols.append(segment_angle(sag[f"{side}_hjc"], sag[f"{side}_kjc"]))
        cols.append(segment_angle(sag[f"{side}_kjc"], sag[f"{side}_ajc"]))
        cols.append(segment_angle(sag[f"{side}_heel"], sag[f"{side}_toe"]))
    return np.stack(cols, axis=1)


def _rotate(v: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate 2-vectors v (..., 2) by θ (...) counter-clockwise."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def foot_geometry(ajc: np.ndarray, heel: np.ndarray, toe: np.ndarray) -> tuple[float, float, float]:
    """(h_x, h_y, t_x): mean heel and toe coordinates in the foot frame (origin AJC, e1 heel →
    toe), from sagittal (T, 2) points; t_y = h_y by construction."""
    theta = segment_angle(heel, toe)
    h = np.nanmean(_rotate(heel - ajc, -theta), axis=0)
    t = np.nanmean(_rotate(toe - ajc, -theta), axis=0)
    return float(h[0]), float((h[1] + t[1]) / 2.0), float(t[0])


def _lengths(lab: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """3-D segment lengths per frame (m)."""

    def dist(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(lab[b] - lab[a], axis=-1)

    out = {"hat": dist("mid_hip", "head_top")}
    for side in SIDES:
        out[f"{side}_thigh"] = dist(f"{side}_hjc", f"{side}_kjc")
        out[f"{side}_shank"] = dist(f"{side}_kjc", f"{side}_ajc")
        out[f"{side}_foot"] = dist(f"{side}_ajc", f"{side}_toe")
    return out


def _rms_about_mean(x: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((x - np.nanmean(x)) ** 2)))


def _sagittal_links(sag: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Mean sagittal link lengths of the model: HAT (P → head top), thigh (P → KJC), shank."""

    def mean_dist(a: str, b: str) -> float:
        distance = np.linalg.norm(sag[b] - sag[a], axis=-1)
        return float(np.nanmean(distance)) if np.isfinite(distance).any() else np.nan

    out = {"hat": mean_dist("mid_hip", "head_top")}
    for side in SIDES:
        out[f"{side}_thigh"] = mean_dist("mid_hip", f"{side}_kjc")
        out[f"{side}_shank"] = mean_dist(f"{side}_kjc", f"{side}_ajc")
    return out


# ---------------------------------------------------------------------------------------------
# rigid-chain fit (Lu & O'Connor 1999, planar)


def _chain(segment: str) -> list[str]:
    """Segments from the root (HAT) down to ``segment``."""
    path = [segment]
    while path[-1] in PARENT:
        path.append(PARENT[path[-1]])
    return path[::-1]


def _track_names(segment: str) -> list[str]:
    if segment == "hat":
        return list(SEGMENT_POINTS["hat"])
    side, kind = segment.split("_")
    return [n.format(s=side, S=side.upper()) for n in SEGMENT_POINTS[kind]]


@dataclass
class ChainModel:
    """A planar rigid chain: link lengths and the points fixed in each segment.

    Every tracked point k is p_k = H + Σ_j R(θ_j) V[k, j] with H = (x_head, y_head), j over the
    seven segment angles; V holds the link vectors of the segments above the point's segment
    and the point's own coordinates in its segment's frame (origin: HAT at the head top, thigh
    at the hip P, shank at the KJC, foot at the AJC; e1 along the segment).
    """

    links_m: dict[str, float]
    names: list[tuple[str, str]]  # (segment, point name) per tracked point
    local: np.ndarray  # (K, 2) coordinates in the segment frame
    vectors: np.ndarray  # (K, 7, 2)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """Model positions (T, K, 2) of the tracked points for q (T, 9)."""
        c, s = np.cos(q[:, 2:]), np.sin(q[:, 2:])  # (T, 7)
        vx, vy = self.vectors[..., 0].T, self.vectors[..., 1].T  # (7, K)
        return np.stack([q[:, :1] + c @ vx - s @ vy, q[:, 1:2] + s @ vx + c @ vy], axis=-1)

    def normal_equations(
        self, q: np.ndarray, weight: np.ndarray, residual: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Newton normal equations JᵀWJ (T, 9, 9) and JᵀW r (T, 9) of the point fit.

        ``weight`` (T, K) is 0 or 1 per point and frame, ``residual`` (T, K, 2) model − measured.
        The column of ∂p_k/∂θ_j is u_kj = R(θ_j + π/2) V_kj, so with Δ = θ_j − θ_i

            Σ_k w_k u_ki · u_kj = cos Δ · Σ_k w_k V_ki·V_kj − sin Δ · Σ_k w_k V_ki × V_kj,

        sums over the points that depend on q only through the weights: every term is a
        product of (T, K) weights or residuals with constant (K, ·) tables of the vectors V,
        and no (T, K, 2, 9) Jacobian is formed.
        """
        t, k = weight.shape
        v = self.vectors  # (K, 7, 2)
        dot = np.einsum("kia,kja->kij", v, v).reshape(k, 49)
        cross = np.einsum("kia,kjb,ab->kij", v, v, [[0.0, 1.0], [-1.0, 0.0]]).reshape(k, 49)
        c, s = np.cos(q[:, 2:]), np.sin(q[:, 2:])  # (T, 7)
        cos_delta = c[:, :, None] * c[:, None, :] + s[:, :, None] * s[:, None, :]
        sin_delta = c[:, :, None] * s[:, None, :] - s[:, :, None] * c[:, None, :]
        normal = np.empty((t, 9, 9))
        normal[:, 2:, 2:] = cos_delta * (weight @ dot).reshape(t, 7, 7) - sin_delta * (
            weight @ cross
        ).reshape(t, 7, 7)
        # R(θ + π/2) = [[−s, −c], [c, −s]]
        summed = (weight @ v.reshape(k, 14)).reshape(t, 7, 2)  # Σ_k w_k V_kj
        normal[:, 0, 2:] = -s * summed[..., 0] - c * summed[..., 1]
        normal[:, 1, 2:] = c * summed[..., 0] - s * summed[..., 1]
        normal[:, 2:, :2] = normal[:, :2, 2:].transpose(0, 2, 1)
        normal[:, 0, 0] = normal[:, 1, 1] = weight.sum(axis=1)
        normal[:, 0, 1] = normal[:, 1, 0] = 0.0
        wr_x, wr_y = residual[..., 0] * weight, residual[..., 1] * weight  # (T, K)
        mx = (wr_x @ v.reshape(k, 14)).reshape(t, 7, 2)  # Σ_k (w r_x) V_kj
        my = (wr_y @ v.reshape(k, 14)).reshape(t, 7, 2)
        gradient = np.empty((t, 9))
        gradient[:, 0], gradient[:, 1] = wr_x.sum(axis=1), wr_y.sum(axis=1)
        gradient[:, 2:] = -s * mx[..., 0] - c * mx[..., 1] + c * my[..., 0] - s * my[..., 1]
        return normal, gradient


def build_chain(
    reference_sag: Mapping[str, np.ndarray], q_ref: np.ndarray, links_m: Mapping[str, float]
) -> ChainModel:
    """The chain model with each point's segment coordinates averaged over reference frames.

    ``reference_sag`` are sagittal points of the reference (static trial, or the trial itself)
    and ``q_ref`` their joint-centre q. Points absent from the reference are left out.
    """
    hat_origin = reference_sag["head_top"]
    origins = {"hat": hat_origin, "r_thigh": reference_sag["mid_hip"]}
    origins["l_thigh"] = reference_sag["mid_hip"]
    for side in SIDES:
        origins[f"{side}_shank"] = reference_sag[f"{side}_kjc"]
        origins[f"{side}_foot"] = reference_sag[f"{side}_ajc"]
    link_vector = {"hat": np.array([-links_m["hat"], 0.0])}
    for side in SIDES:
        link_vector[f"{side}_thigh"] = np.array([links_m[f"{side}_thigh"], 0.0])
        link_vector[f"{side}_shank"] = np.array([links_m[f"{side}_shank"], 0.0])
    names, local, vectors = [], [], []
    for j, seg in enumerate(SEGMENTS):
        theta = q_ref[:, 2 + j]
        for name in _track_names(seg):
            if name not in reference_sag or not np.isfinite(reference_sag[name]).any():
                continue
            c = np.nanmean(_rotate(reference_sag[name] - origins[seg], -theta), axis=0)
            if not np.all(np.isfinite(c)):
                continue
            v = np.zeros((7, 2))
            for parent in _chain(seg)[:-1]:
                v[SEGMENTS.index(parent)] = link_vector[parent]
            v[j] += c
            names.append((seg, name))
            local.append(c)
            vectors.append(v)
    return ChainModel(dict(links_m), names, np.array(local), np.array(vectors))


FIT_BLOCK_FRAMES = 2048  # frames fitted together by :func:`fit_chain`
MIN_CHAIN_POINTS = 6  # points a frame needs for the nine coordinates (two per point, some slack)


def fit_chain(
    chain: ChainModel,
    measured: np.ndarray,
    q0: np.ndarray,
    iterations: int = 30,
    tolerance: float = 1e-10,
) -> np.ndarray:
    """Least-squares q (T, 9) of the chain to measured sagittal points (T, K, 2).

    Levenberg–Marquardt (Gauss–Newton with a small damping), batched over the frames that have
    not converged yet. Points missing in a frame get zero weight there; frames with too few
    points come back NaN.
    """
    q = np.array(q0, dtype=float)
    valid = np.all(np.isfinite(measured), axis=-1)  # (T, K)
    target = np.where(valid[..., None], measured, 0.0)
    w = valid.astype(float)
    enough = valid.sum(axis=1) >= MIN_CHAIN_POINTS
    start = np.all(np.isfinite(q), axis=1)
    if start.any():  # frames without a joint-centre guess start from the nearest frame with one
        good = np.flatnonzero(start)
        frame = np.arange(len(q))
        after = good[np.minimum(np.searchsorted(good, frame), good.size - 1)]
        before = good[np.maximum(np.searchsorted(good, frame, side="right") - 1, 0)]
        q = q[np.where(frame - before <= after - frame, before, after)]
    damping = 1e-9 * np.eye(9)
    fit = enough & np.all(np.isfinite(q), axis=1)
    for first in range(0, len(q), FIT_BLOCK_FRAMES):  # blocks bound the temporaries' size
        active = first + np.flatnonzero(fit[first : first + FIT_BLOCK_FRAMES])
        for _ in range(iterations):
            if active.size == 0:
                break
            qa = q[active]
            normal, gradient = chain.normal_equations(
                qa, w[active], chain.positions(qa) - target[active]
            )
            step = -np.linalg.solve(normal + damping, gradient[..., None])[..., 0]
            q[active] += step
            active = active[np.abs(step).max(axis=1) >= tolerance]
    q[~enough] = np.nan
    return q


#: The fastest rotation taken as possible for a segment of the chain, rad/s. Sagittal segment
#: angular velocities in walking peak in swing, the shank and foot being the fastest, at a few
#: hundred degrees per second (Winter 2009, Appendix A; Mentiplay et al. 2018 for the joints
#: across walking speeds); 1000°/s bounds them with a margin.
MAX_SEGMENT_RATE_RAD_S = np.radians(1000.0)


def continuous_branch(
    chain: ChainModel, measured: np.ndarray, q: np.ndarray, time_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """q (T, 9) on the branch continuous in time: no segment turns faster than
    :data:`MAX_SEGMENT_RATE_RAD_S` between the frames of its angle (DESIGN §1, METHODS §8.2).

    Where points are missing the chain's least squares can have more than one minimum (a knee
    bent either way between a hip and an ankle), a weak one (a thigh seen by its hip centre
    alone) or none (a shank and foot seen by the toe alone), and a frame's fit can land far
    from its neighbours'. The best-seen frames (the most points with weight, fitted from their
    joint-centre angles) are trusted; every run of the other frames is walked from each trusted
    neighbour (:func:`_walk_branch`), and each frame keeps the walk that leaves it fewer angles
    empty (the nearer neighbour's on a tie). ``measured`` (T, K, 2) is the fit's input, as
    :func:`fit_chain` takes it. Returns q and the (T, 7) mask of the angles left NaN (order
    :data:`~pipeline.model.trial.SEGMENTS`).
    """
    q = np.array(q, dtype=float)
    lost = np.zeros((len(q), len(SEGMENTS)), dtype=bool)
    fitted = np.all(np.isfinite(q), axis=1)
    if not fitted.any():
        return q, lost
    seen = np.all(np.isfinite(measured), axis=-1).sum(axis=1)
    trusted = fitted & (seen == seen[fitted].max())
    first_trusted = int(np.flatnonzero(trusted)[0])
    watched = ~_unseen(chain, measured[[first_trusted]], q[[first_trusted]])[0]
    blind = np.zeros_like(lost)
    walked = fitted & ~trusted
    blind[walked] = _unseen(chain, measured[walked], q[walked]) & watched
    edges = np.flatnonzero(np.diff(np.r_[False, ~trusted, False].astype(int)))
    for first, end in zip(edges[::2], edges[1::2], strict=True):
        walks = []
        if first > 0:
            frames = range(first, end)
            walks.append(
                (first - 1, *_walk_branch(chain, measured, q, time_s, frames, watched, blind))
            )
        if end < len(q):
            frames = range(end - 1, first - 1, -1)
            walks.append((end, *_walk_branch(chain, measured, q, time_s, frames, watched, blind)))
        for t in range(first, end):
            _, q[t], lost[t] = min(
                ((anchor, q_w[t], lost_w[t]) for anchor, q_w, lost_w in walks),
                key=lambda walk: (walk[2].sum(), abs(t - walk[0])),
            )
    return q, lost


def _walk_branch(
    chain: ChainModel,
    measured: np.ndarray,
    q: np.ndarray,
    time_s: np.ndarray,
    frames: range,
    watched: np.ndarray,
    blind: np.ndarray,
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """One walk of :func:`continuous_branch` over ``frames``, a run of frames that are not
    trusted, from the trusted frame just before the first (forward or backward).

    Only the ``watched`` segments (those the trusted frames determine) are checked. On each
    fitted frame an angle the points do not determine (``blind`` (T, 7), :func:`_unseen`) is
    NaN. An angle that has turned from its last accepted value more than the bound allows in
    the time between (or with so much time between that the bound allows any angle: ω·Δt ≥ π)
    makes the frame fitted again from the accepted solution, the continuation of the branch. A
    knee whose centre is not seen is put on its flexed branch (:func:`_knees_to_flex`) unless
    that makes more angles jump. An angle still beyond the bound is NaN with the segments below
    it (their angles rest on it). Returns per frame its q and its (7,) mask of the angles left
    NaN.
    """
    below = [[k for k, name in enumerate(SEGMENTS) if seg in _chain(name)] for seg in SEGMENTS]
    anchor = frames.start - frames.step
    ref, ref_t = q[anchor].copy(), np.full(len(SEGMENTS), anchor)
    out_q: dict[int, np.ndarray] = {}
    out_lost: dict[int, np.ndarray] = {}

    def jumps(q_t: np.ndarray, t: int, unseen: np.ndarray) -> np.ndarray:
        reach = MAX_SEGMENT_RATE_RAD_S * np.abs(time_s[t] - time_s[ref_t])
        turned = (reach >= np.pi) | (np.abs(wrap(q_t[2:] - ref[2:])) > reach)
        return watched & ~unseen & turned

    def refit(t: int, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q_t = fit_chain(chain, measured[t : t + 1], start[None])[0]
        return q_t, watched & _unseen(chain, measured[t : t + 1], q_t[None])[0]

    for t in frames:
        q_t, gone = q[t].copy(), np.zeros(len(SEGMENTS), dtype=bool)
        if np.all(np.isfinite(q_t)):
            unseen = blind[t]
            if jumps(q_t, t, unseen).any():
                q_t, unseen = refit(t, ref)
            for k in _knees_to_flex(chain, measured[t], q_t):
                flexed, flexed_unseen = refit(t, _mirrored_knee(chain, q_t, k))
                if jumps(flexed, t, flexed_unseen).sum() <= jumps(q_t, t, unseen).sum():
                    q_t, unseen = flexed, flexed_unseen
            gone = unseen.copy()
            for j in np.flatnonzero(jumps(q_t, t, unseen)):
                gone[below[j]] = True
            q_t[2:][gone] = np.nan
            ref[:2], ref[2:][~gone], ref_t[~gone] = q_t[:2], q_t[2:][~gone], t
        out_q[t], out_lost[t] = q_t, gone
    return out_q, out_lost


def _knees_to_flex(chain: ChainModel, measured_t: np.ndarray, q_t: np.ndarray) -> list[int]:
    """Sides (0 right, 1 left) whose knee centre has no weight on this frame and whose fit has
    the knee hyperextended (points (K, 2), q (9,)).

    The chain sees the thigh by its hip and knee centres only, so with the knee centre missing
    the hip and the ankle leave two knees, mirror images about the hip–ankle line, that fit the
    points alike (the thigh's hip centre lies almost on P). The knee is a hinge that flexes one
    way (Kapandji, The Physiology of the Joints, vol. 2: a few degrees of hyperextension), and
    in walking it stays flexed but for a few degrees at heel strike and mid-stance (Winter 2009,
    Appendix A): where the data cannot tell the two apart, the flexed one is the anatomical one.
    """
    out = []
    for k, side in enumerate(SIDES):
        knee = [i for i, (_, name) in enumerate(chain.names) if name == f"{side}_kjc"]
        unseen = knee and not np.isfinite(measured_t[knee]).any()
        if unseen and wrap(q_t[3 + 3 * k] - q_t[4 + 3 * k]) < 0.0:
            out.append(k)
    return out


def _mirrored_knee(chain: ChainModel, q_t: np.ndarray, k: int) -> np.ndarray:
    """q (9,) with side k's knee reflected about the hip–ankle line: thigh and shank angles
    θ → 2φ − θ, φ the direction P → AJC (the ankle and the foot stay where they are)."""
    side = SIDES[k]
    thigh, shank = q_t[3 + 3 * k], q_t[4 + 3 * k]
    ankle = chain.links_m[f"{side}_thigh"] * u(thigh) + chain.links_m[f"{side}_shank"] * u(shank)
    phi = np.arctan2(ankle[1], ankle[0])
    out = q_t.copy()
    out[3 + 3 * k], out[4 + 3 * k] = 2.0 * phi - thigh, 2.0 * phi - shank
    return out


#: Relative eigenvalue under which a direction of the fit's normal matrix counts as unseen:
#: numerical rank, as a least-squares solver's rcond (exact null directions come out near the
#: machine precision, a point with a lever of a few millimetres some five orders higher).
UNSEEN_RCOND = 1e-9


def _unseen(chain: ChainModel, measured: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(T, 7) mask: the segment angles each frame's points do not determine (they take part in a
    null direction of the fit's normal matrix JᵀWJ), for points (T, K, 2) and q (T, 9)."""
    weight = np.all(np.isfinite(measured), axis=-1).astype(float)
    normal, _ = chain.normal_equations(q, weight, np.zeros(measured.shape))
    value, vector = np.linalg.eigh(normal)
    null = value <= UNSEEN_RCOND * value[:, -1:]  # (T, 9)
    return (vector[:, 2:, :] ** 2 * null[:, None, :]).sum(axis=2) > UNSEEN_RCOND


def _residuals_mm(chain: ChainModel, q: np.ndarray, measured: np.ndarray) -> dict[str, float]:
    """RMS distance (mm) between model and measured points, per segment over all frames."""
    dist = np.linalg.norm(chain.positions(q) - measured, axis=-1)  # (T, K)
    out = {}
    for seg in SEGMENTS:
        cols = [k for k, (s, _) in enumerate(chain.names) if s == seg]
        if cols and np.isfinite(dist[:, cols]).any():
            out[seg] = float(np.sqrt(np.nanmean(dist[:, cols] ** 2)) * 1e3)
    return out


def _model_points(chain: ChainModel, q: np.ndarray, feet: Mapping[str, tuple]) -> dict:
    """Sagittal model points (head top, hip P, KJC, AJC, heel, toe) for q from the fit."""
    links = chain.links_m
    head = q[:, :2]
    hip = head - links["hat"] * u(q[:, 2])
    pts = {"head_top": head, "hip": hip, "r_hjc": hip, "l_hjc": hip}
    for k, side in enumerate(SIDES):
        knee = hip + links[f"{side}_thigh"] * u(q[:, 3 + 3 * k])
        ankle = knee + links[f"{side}_shank"] * u(q[:, 4 + 3 * k])
        h_x, h_y, t_x = feet[side]
        e1, e2 = u(q[:, 5 + 3 * k]), u(q[:, 5 + 3 * k] + np.pi / 2.0)
        pts[f"{side}_kjc"], pts[f"{side}_ajc"] = knee, ankle
        pts[f"{side}_heel"] = ankle + h_x * e1 + h_y * e2
        pts[f"{side}_toe"] = ankle + t_x * e1 + h_y * e2
    return pts


# ---------------------------------------------------------------------------------------------
# a foot with a marker missing (graceful degradation, DESIGN §6)

#: Frames taken as foot flat when no static says where the heel is: the lowest tenth of the
#: ankle centre's heights over the trial (mid-stance, when the sole is on the floor).
FOOT_FLAT_QUANTILE = 0.10


def _present(points: np.ndarray) -> bool:
    return bool(np.isfinite(points).all(axis=-1).any())


def heel_from_toe_and_ankle(
    ajc: np.ndarray, toe: np.ndarray, geometry: tuple[float, float, float]
) -> np.ndarray:
    """Sagittal heel point (T, 2) of a foot seen by its ankle centre and toe point only.

    The foot is rigid: in the foot frame (origin AJC, e1 heel → toe) the toe is (t_x, h_y) and
    the heel (h_x, h_y), so the foot angle is the AJC → toe angle less atan2(h_y, t_x), and the
    heel follows (``geometry`` = (h_x, h_y, t_x) as :func:`foot_geometry` gives it).
    """
    h_x, h_y, t_x = geometry
    theta = segment_angle(ajc, toe) - np.arctan2(h_y, t_x)
    return ajc + _rotate(np.array([h_x, h_y]), theta)


def flat_foot_geometry(ajc: np.ndarray, toe: np.ndarray) -> tuple[float, float, float]:
    """(h_x, h_y, t_x) of a heel-less foot without a static trial: the heel → toe line taken as
    level at foot flat (Plug-in Gait places HEE at the height of TOE above the sole), i.e. the
    toe's offset from the AJC in the frames of :data:`FOOT_FLAT_QUANTILE` is (t_x, h_y); the heel
    point is put on that line below the ankle centre (h_x = 0)."""
    heights = ajc[:, 1]
    flat = heights <= np.nanquantile(heights, FOOT_FLAT_QUANTILE)
    t_x, h_y = np.nanmedian((toe - ajc)[flat & np.isfinite(toe).all(axis=1)], axis=0)
    return 0.0, float(h_y), float(t_x)


def degrade_legs(
    sag: dict[str, np.ndarray],
    sources: Mapping[str, str],
    calibration: Calibration | None,
    quality: list[str],
) -> tuple[dict[str, str], set[str]]:
    """Make each shank and foot from the points it has (``sag`` is changed in place); the hip
    never depends on them, the knee only on the ankle centre.

    * no ankle centre (``sources`` gives the reason): shank and foot dropped;
    * heel and toe: the foot as usual (heel → toe);
    * no heel: the heel from :func:`heel_from_toe_and_ankle` with the foot geometry of the static
      trial, else :func:`flat_foot_geometry` (flagged in ``quality``);
    * no toe: the foot dropped.

    A dropped segment's points are NaN and its reason goes to ``quality``. Returns the dropped
    segments with their reasons, and the names of the points made here (which the rigid chain
    must not track as if measured).
    """
    dropped: dict[str, str] = {}
    made: set[str] = set()
    for side in SIDES:
        ajc, heel, toe = (sag[f"{side}_{p}"] for p in ("ajc", "heel", "toe"))
        s = side.upper()
        if not _present(ajc):
            why = sources.get(f"{side}_ajc", "").removeprefix(MISSING) or "no ankle centre"
            dropped[f"{side}_shank"] = dropped[f"{side}_foot"] = why
            lost = "knee and ankle angles"
        elif _present(heel) and _present(toe):
            continue
        elif _present(toe):
            geometry = None if calibration is None else calibration.foot_geometry.get(side)
            if geometry is not None and np.all(np.isfinite(geometry)):
                how = f"heel → toe angle from the foot geometry of static {calibration.trial_id}"
            else:
                geometry = flat_foot_geometry(ajc, toe)
                how = (
                    "assumed: heel → toe line level at foot flat (no static), heel point on it "
                    "below the ankle; foot and ankle angles carry that assumption"
                )
            sag[f"{side}_heel"] = heel_from_toe_and_ankle(ajc, toe, geometry)
            made.add(f"{side}_heel")
            quality.append(f"{side} foot from the toe point and ankle centre (no {s}HEE): {how}")
            continue
        else:
            dropped[f"{side}_foot"] = f"no {s}TOE"
            lost = "ankle angle"
        sag[f"{side}_heel"] = np.full_like(heel, np.nan)
        sag[f"{side}_toe"] = np.full_like(toe, np.nan)
        segments = " and ".join(seg.split("_")[1] for seg in dropped if seg.startswith(side))
        quality.append(
            f"{side} {segments} dropped ({dropped[f'{side}_foot']}): {lost} and the segments' "
            "columns left empty"
        )
    return dropped, made


# ---------------------------------------------------------------------------------------------
# the stage


def sagittal_points(
    centres: JointCentres, axes: LabAxes, markers: Mapping[str, np.ndarray] | None = None
) -> dict[str, np.ndarray]:
    """Sagittal (T, 2) positions of the model points and of the tracked segment markers present."""
    lab = _lab_points(centres)
    tracked = {name for seg in SEGMENTS for name in _track_names(seg)}
    for name in tracked & set(markers or {}):
        lab.setdefault(name, markers[name])
    return {name: to_sagittal(xyz, axes) for name, xyz in lab.items()}


def planar_kinematics(
    centres: JointCentres,
    axes: LabAxes,
    settings: PlanarSettings,
    markers: Mapping[str, np.ndarray] | None = None,
    calibration: Calibration | None = None,
    trial: str = "trial",
) -> Kinematics:
    """q, clinical angles and the rigid-body checks of one trial (``settings``: ``[planar]``).

    ``markers`` (lab frame) are the segment markers used by the rigid-chain fit besides the
    joint centres; with a static ``calibration`` the fit uses its link lengths and point
    coordinates, and ``zero_ankle_at_static`` subtracts its standing ankle angle.
    """
    method = settings.method
    sag = sagittal_points(centres, axes, markers)
    lab = _lab_points(centres)
    lengths = _lengths(lab)
    quality: list[str] = []
    dropped, made = degrade_legs(sag, centres.sources, calibration, quality)
    q_jc = q_from_points(sag)
    links = _sagittal_links(sag)
    nan_foot = (np.nan, np.nan, np.nan)
    feet = {
        s: nan_foot
        if f"{s}_foot" in dropped
        else foot_geometry(sag[f"{s}_ajc"], sag[f"{s}_heel"], sag[f"{s}_toe"])
        for s in SIDES
    }
    no_angle = [2 + SEGMENTS.index(segment) for segment in dropped]
    if method == "joint_centres":
        q = q_jc
        points = {k: sag[k] for k in lab}
        points["hip"] = points.pop("mid_hip")
        residuals: dict[str, float] = {}
    elif method == "rigid_chain":
        ref_sag, ref_q = sag, q_jc.copy()
        ref_q[:, no_angle] = 0.0  # keeps a dropped segment's origin (KJC, AJC) in the chain
        static_chain = calibration is not None and all(
            np.isfinite(v).all()
            for v in (*calibration.link_lengths_m.values(), *calibration.foot_geometry.values())
        )
        if static_chain:
            ref_sag, ref_q = calibration.static_sagittal, calibration.static_q
            links, feet = calibration.link_lengths_m, calibration.foot_geometry
            quality.append(
                f"rigid chain: link lengths and point coordinates from {calibration.trial_id}"
            )
        elif calibration is not None:
            quality.append(
                f"rigid chain: static {calibration.trial_id} lacks a segment, link lengths are "
                "this trial's means"
            )
        else:
            quality.append("rigid chain: no static trial, link lengths are this trial's means")
        chain = build_chain(ref_sag, ref_q, links)
        chain = _only_present(chain, {k: v for k, v in sag.items() if k not in made})
        if len(chain.names) < MIN_CHAIN_POINTS:
            raise TrialError(
                trial,
                f"rigid chain: {len(chain.names)} segment points have a position in the "
                f"reference frames, the fit needs {MIN_CHAIN_POINTS} (joint centres missing?)",
            )
        measured = np.stack([sag[name] for _, name in chain.names], axis=1)
        bridged = _interpolated(centres, [name for _, name in chain.names])
        if bridged.any():
            quality.append(
                f"rigid chain: {int(bridged.any(axis=1).sum())} frames fitted without the "
                "points that rest on gap-filled marker samples"
            )
        start = q_jc.copy()
        start[:, no_angle] = 0.0  # a dropped segment has no point: its angle stays put
        weighted = np.where(bridged[..., None], np.nan, measured)
        q, lost = continuous_branch(
            chain, weighted, fit_chain(chain, weighted, start), centres.time_s
        )
        quality.extend(_discontinuity_notes(lost, centres.time_s))
        q[:, no_angle] = np.nan
        residuals = _residuals_mm(chain, q, measured)
        points = _model_points(chain, q, feet)
    else:
        raise TrialError(trial, f"unknown planar method {method!r} (joint_centres, rigid_chain)")
    angles = clinical_angles(q)
    pelvic, no_pelvis = pelvis_angles(centres, axes, markers)
    angles |= pelvic
    if no_pelvis:
        quality.append(no_pelvis)
    if settings.zero_ankle_at_static:
        if calibration is None:
            quality.append("zero_ankle_at_static asked but no static trial: ankle not zeroed")
        else:
            for side in SIDES:
                key = f"{side}_ankle_dorsiflexion"
                angles[key] = wrap(angles[key] - calibration.static_ankle_rad[side])
            quality.append(f"ankle angles zeroed at the standing posture of {calibration.trial_id}")
    rms = {k: _rms_about_mean(v) for k, v in lengths.items() if k not in dropped}
    for seg, value in rms.items():
        if seg != "hat" and value > 0.005:
            quality.append(f"{seg} length varies by {value * 1e3:.1f} mm RMS (more than 5 mm)")
    return Kinematics(
        time_s=centres.time_s,
        q=q,
        points=points,
        angles_rad=angles,
        segment_lengths_m=lengths,
        length_rms_m=rms,
        link_lengths_m=dict(links),
        foot_geometry=dict(feet),
        method=method,
        measured_hjc={side: sag[f"{side}_hjc"] for side in SIDES},
        residuals_mm=residuals,
        quality=quality,
        dropped=dropped,
    )


def _time_ranges(time_s: np.ndarray, frames: np.ndarray) -> str:
    """Runs of frames as times, e.g. ``3.02–3.16 s, 3.40 s``, to the frame interval's digits."""
    if frames.size == 0:
        return ""
    interval = float(np.median(np.diff(time_s))) if time_s.size > 1 else 1.0
    digits = max(2, int(np.ceil(-np.log10(interval))))
    breaks = np.flatnonzero(np.diff(frames) > 1)
    runs = zip(frames[np.r_[0, breaks + 1]], frames[np.r_[breaks, frames.size - 1]], strict=True)
    return ", ".join(
        f"{time_s[a]:.{digits}f} s"
        if a == b
        else f"{time_s[a]:.{digits}f}–{time_s[b]:.{digits}f} s"
        for a, b in runs
    )


def _discontinuity_notes(lost: np.ndarray, time_s: np.ndarray) -> list[str]:
    """Quality notes for the angles :func:`continuous_branch` left NaN, per segment."""
    notes = []
    for j, segment in enumerate(SEGMENTS):
        frames = np.flatnonzero(lost[:, j])
        if frames.size:
            side, _, name = segment.rpartition("_")
            notes.append(
                f"rigid chain: {f'{side} ' if side else ''}{name} angle left empty on "
                f"{frames.size} frames ({_time_ranges(time_s, frames)}): points missing or "
                "gap-filled there, and what is left does not determine it or no fit of it stays "
                f"within {np.degrees(MAX_SEGMENT_RATE_RAD_S):.0f}°/s of the frames around"
            )
    return notes


def _interpolated(centres: JointCentres, names: Sequence[str]) -> np.ndarray:
    """(T, K) mask: tracked point k rests on gap-filled marker samples at frame t."""
    marks = centres.interpolated
    none = np.zeros(len(centres.time_s), dtype=bool)
    columns = []
    for name in names:
        if name == "mid_hip":
            columns.append(marks.get("r_hjc", none) | marks.get("l_hjc", none))
        else:
            columns.append(marks.get(name, none))
    return np.stack(columns, axis=1)


def _only_present(chain: ChainModel, sag: Mapping[str, np.ndarray]) -> ChainModel:
    """The chain restricted to the points this trial has."""
    keep = [k for k, (_, name) in enumerate(chain.names) if name in sag]
    return ChainModel(
        chain.links_m, [chain.names[k] for k in keep], chain.local[keep], chain.vectors[keep]
    )


# ---------------------------------------------------------------------------------------------
# the seed paper's reference-point analysis (its Table 1 and Fig. 7)


def contacts_from_events(events: Sequence[GaitEvent], time_s: np.ndarray) -> dict[str, np.ndarray]:
    """Per side, a (T,) mask of foot contact: from each foot strike to the next foot off.

    Before a side's first event the foot is in contact if that event is a foot off.
    """
    out = {}
    for side in SIDES:
        own = sorted((e for e in events if e.side == side), key=lambda e: e.time_s)
        mask = np.zeros(time_s.shape, dtype=bool)
        if own:
            state = own[0].kind == "foot_off"
            start = time_s[0] - 1.0
            for event in own:
                if state:
                    mask |= (time_s >= start) & (time_s < event.time_s)
                state = event.kind == "foot_strike"
                start = event.time_s
            if state:
                mask |= time_s >= start
        out[side] = mask
    return out


def reference_point_analysis(
    kinematics: Kinematics, contact: Mapping[str, np.ndarray] | Sequence[GaitEvent]
) -> dict[str, Any]:
    """Right − left HJC difference in the sagittal plane (mm), in single and double support.

    The planar model puts both hips at one point; this measures what that costs (seed paper,
    Table 1 and Fig. 7): horizontal (x) and vertical (y) components of HJC_R − HJC_L, their
    minimum and maximum over the frames of single support (one foot in contact) and of double
    support (both). ``contact`` maps ``"r"``/``"l"`` to (T,) boolean masks, or is a list of
    gait events (see :func:`contacts_from_events`).
    """
    if not isinstance(contact, Mapping):
        contact = contacts_from_events(contact, kinematics.time_s)
    diff = (kinematics.measured_hjc["r"] - kinematics.measured_hjc["l"]) * 1e3
    n_contact = contact["r"].astype(int) + contact["l"].astype(int)
    phases = {"single_support": n_contact == 1, "double_support": n_contact == 2}
    out: dict[str, Any] = {}
    for k, component in enumerate(("horizontal_mm", "vertical_mm")):
        out[component] = {}
        for phase, mask in phases.items():
            values = diff[mask & np.isfinite(diff[:, k]), k]
            out[component][phase] = (
                {"min": float(values.min()), "max": float(values.max()), "frames": int(values.size)}
                if values.size
                else {"min": None, "max": None, "frames": 0}
            )
    return out
