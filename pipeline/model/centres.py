"""The joint-centre data model: the joints stage's result (:class:`JointCentres`) and the static
calibration's (:class:`Calibration`, anatomical points fixed to clusters of tracking markers),
which the joints and planar stages read (DESIGN §1).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import TrialError
from .geometry import rigid_fit
from .trial import SIDES, Sourced

#: Start of the source of a point that has no marker to come from (its values are NaN).
MISSING = "missing: "


def marker_or_none(markers: Mapping[str, np.ndarray], name: str) -> np.ndarray | None:
    """A marker's (T, 3) trajectory, or None when absent, never valid, or all exact zeros.

    Exact (0, 0, 0) samples are gaps in some files (data README) and become NaN here.
    """
    xyz = markers.get(name)
    if xyz is None:
        return None
    xyz = np.array(xyz, dtype=float)
    xyz[np.all(xyz == 0.0, axis=-1)] = np.nan
    return None if np.all(np.isnan(xyz)) else xyz


def foot_points(
    markers: Mapping[str, np.ndarray], side: str, n_frames: int
) -> tuple[tuple[np.ndarray, str], tuple[np.ndarray, str]]:
    """The foot's toe point and heel point (TOE and HEE markers), each with its source.

    Plug-in Gait puts TOE on the 2nd metatarsal head, the model's toe point. Marker sets with a
    toe-tip marker map it to TOE (``pipeline/configs/markersets``): the toe point is then a
    little more distal, which the foot's rigid-body check (AJC → toe length) shows when the
    toes bend.
    A missing marker costs only the foot: its point is NaN (``n_frames`` rows) with the source
    ``"missing: no RHEE marker"``, and the planar stage builds the foot from the points left
    (:func:`pipeline.stages.planar.planar_kinematics`); the hip and knee never need it.
    """
    out = []
    for suffix in ("TOE", "HEE"):
        name = f"{side.upper()}{suffix}"
        xyz = marker_or_none(markers, name)
        if xyz is None:
            out.append((np.full((n_frames, 3), np.nan), f"{MISSING}no {name} marker"))
        else:
            out.append((xyz, f"{name} marker"))
    return out[0], out[1]


#: The points of :class:`JointCentres`, by the names :meth:`JointCentres.point` takes.
POINT_NAMES = (
    *(f"{side}_{joint}" for joint in ("hjc", "kjc", "ajc") for side in SIDES),
    "head_top",
    *(f"{side}_{foot}" for side in SIDES for foot in ("heel", "toe")),
)


@dataclass
class JointCentres:
    """Joint centres of one trial in the lab frame (m); NaN where they cannot be computed.

    ``toe`` and ``heel`` are the foot's distal and posterior points per side (the TOE marker,
    i.e. the 2nd metatarsal head, and the HEE marker). ``sources`` says how each was obtained.
    """

    time_s: np.ndarray
    r_hjc: np.ndarray
    l_hjc: np.ndarray
    r_kjc: np.ndarray
    l_kjc: np.ndarray
    r_ajc: np.ndarray
    l_ajc: np.ndarray
    head_top: np.ndarray
    toe: dict[str, np.ndarray] = field(default_factory=dict)
    heel: dict[str, np.ndarray] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    interpolated: dict[str, np.ndarray] = field(default_factory=dict)  # name → (T,) bool
    stature: Sourced | None = None  # the default height_m the head top needed, if any

    @classmethod
    def assemble(
        cls,
        time_s: np.ndarray,
        markers: Mapping[str, np.ndarray],
        hjc: Mapping[str, np.ndarray],
        knees: Mapping[str, np.ndarray],
        ankles: Mapping[str, np.ndarray],
        head_top: np.ndarray,
        sources: dict[str, str],
        trial: str,
        stature: Sourced | None = None,
    ) -> JointCentres:
        """The centres from per-side dictionaries, with the foot points taken from ``markers``
        (their sources are added to ``sources``); ``stature`` as
        :func:`pipeline.stages.joints.head_top_point` gives it."""
        toe, heel = {}, {}
        for side in SIDES:
            (toe[side], sources[f"{side}_toe"]), (heel[side], sources[f"{side}_heel"]) = (
                foot_points(markers, side, len(time_s))
            )
        return cls(
            time_s=time_s,
            r_hjc=hjc["r"],
            l_hjc=hjc["l"],
            r_kjc=knees["r"],
            l_kjc=knees["l"],
            r_ajc=ankles["r"],
            l_ajc=ankles["l"],
            head_top=head_top,
            toe=toe,
            heel=heel,
            sources=sources,
            stature=stature,
        )

    def point(self, name: str) -> np.ndarray:
        """A named centre: ``"r_hjc"``, ``"l_ajc"``, ``"head_top"``, ``"r_toe"``, ``"l_heel"``."""
        if name.endswith(("_toe", "_heel")):
            side, what = name.split("_")
            return getattr(self, what)[side]
        return getattr(self, name)

    def columns(self) -> dict[str, np.ndarray]:
        """``joint_centres.csv`` columns of DESIGN §4 (lab frame, m)."""
        out = {"time_s": self.time_s}
        for name in ("r_hjc", "l_hjc", "r_kjc", "l_kjc", "r_ajc", "l_ajc", "head_top"):
            xyz = getattr(self, name)
            for k, axis in enumerate("xyz"):
                out[f"{name}_{axis}_m"] = xyz[:, k]
        return out


@dataclass
class CalibratedPoint:
    """An anatomical point fixed to a marker cluster, both as seen in the static trial (lab)."""

    cluster: tuple[str, ...]
    cluster_static: np.ndarray  # (N, 3) mean static positions of the cluster markers
    point_static: np.ndarray  # (3,) mean static position of the point
    source: str


@dataclass
class Calibration:
    """What a static trial gives the motion trials of the same session."""

    trial_id: str
    subject: dict[str, Sourced]
    points: dict[str, CalibratedPoint]  # "r_kjc", "head_top", …; virtual markers as "RKNE"
    static_centres: JointCentres
    static_sagittal: dict[str, np.ndarray]
    static_q: np.ndarray
    link_lengths_m: dict[str, float]
    foot_geometry: dict[str, tuple[float, float, float]]
    static_ankle_rad: dict[str, float]
    c7_vertex_local_m: np.ndarray | None = None  # head top in the trunk frame (C7-only sets)
    notes: list[str] = field(default_factory=list)
    #: every value the static measured, each with its ``static:…`` source, given or not (the
    #: session's values take the given ones first, DESIGN §2)
    measured: dict[str, Sourced] = field(default_factory=dict)
    #: what the static calibrated, as its report shows it
    #: (:func:`pipeline.stages.calibration.static_values`)
    values: dict[str, object] = field(default_factory=dict)
    #: the 3-D model's foot offsets computed on the static, side → (StaticPlantFlex,
    #: StaticRotOff) in rad (pipeline.stages.foot_offsets); empty with the reason in notes
    foot_offsets_rad: dict[str, tuple[float, float]] = field(default_factory=dict)

    def reconstruct(self, name: str, markers: Mapping[str, np.ndarray]) -> np.ndarray:
        """The calibrated point ``name`` in a trial, (T, 3) lab frame, by the cluster's rigid fit.

        Cluster markers absent from the trial are left out; fewer than 3 left is an error.
        """
        point = self.points[name]
        present = [k for k, m in enumerate(point.cluster) if m in markers]
        if len(present) < 3:
            raise TrialError(
                self.trial_id, f"{name}: fewer than 3 of {', '.join(point.cluster)} in the trial"
            )
        measured = np.stack([markers[point.cluster[k]] for k in present], axis=1)
        rotation, translation = rigid_fit(point.cluster_static[present], measured)
        return np.einsum("tij,j->ti", rotation, point.point_static) + translation
