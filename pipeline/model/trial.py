"""The data contract between the stages (DESIGN §1).

A :class:`Trial` is what ingestion produces: marker trajectories in metres in the laboratory
frame, force-plate loads, gait events and subject parameters, each value with its source, and a
quality log. Later stages never re-read files; they take a Trial and return new objects.

Frames. *Lab frame*: the file's own axes and origin, in metres. *Sagittal frame*: x forward along
the walking direction, y up, z = x × y (to the subject's right); see :class:`LabAxes`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

SIDES = ("r", "l")
#: The generalized coordinates of the planar 7-segment model (DESIGN §1), in their order in q.
Q_NAMES = (
    "x_head",
    "y_head",
    "theta_hat",
    "theta_r_thigh",
    "theta_r_shank",
    "theta_r_foot",
    "theta_l_thigh",
    "theta_l_shank",
    "theta_l_foot",
)
LEG_SEGMENTS = ("thigh", "shank", "foot")
#: The seven segments in the order of their absolute angles q[2:].
SEGMENTS = ("hat", *(f"{side}_{seg}" for side in SIDES for seg in LEG_SEGMENTS))


@dataclass(frozen=True)
class Sourced:
    """A subject value (SI units) together with where it came from.

    ``source`` is one of ``"subject.toml"``, ``"vsk:<file>"``, ``"c3d:PROCESSING"``,
    ``"mp:<file>"``, ``"static:<what was measured>"``, ``"motion:<trial file> (…)"``,
    ``"default: <rule>"``, ``"config default"``. ``spread`` is the uncertainty of a measured
    value in its unit (SD over frames or stances), None when not measured or not known.
    """

    value: float | str
    source: str
    spread: float | None = None


@dataclass
class QualityLog:
    """What ingestion and later stages found and did: gaps, missing markers, rejected plates."""

    entries: list[dict[str, Any]] = field(default_factory=list)

    def add(self, kind: str, message: str, **details: Any) -> None:
        """Record one finding; ``message`` is a sentence a user can read."""
        self.entries.append({"kind": kind, "message": message, **details})

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.entries if e["kind"] == kind]


@dataclass(frozen=True)
class LabAxes:
    """Vertical and walking direction of a trial, as unit vectors in the lab frame.

    The sagittal frame has x = ``forward``, y = ``vertical``, z = x × y. ``forward`` is
    horizontal (orthogonal to ``vertical``).
    """

    vertical: np.ndarray
    forward: np.ndarray

    @cached_property
    def lateral(self) -> np.ndarray:
        lateral = np.cross(self.forward, self.vertical)
        lateral.flags.writeable = False
        return lateral

    @cached_property
    def rotation(self) -> np.ndarray:
        """3 × 3 matrix whose rows are the sagittal axes: ``p_sag = rotation @ p_lab``
        (computed once: the stages rotate into the sagittal frame about 80 times a trial)."""
        rotation = np.vstack([self.forward, self.vertical, self.lateral])
        rotation.flags.writeable = False
        return rotation

    def to_sagittal(self, p_lab: np.ndarray) -> np.ndarray:
        """Rotate lab-frame vectors (…, 3) into the sagittal frame (origin kept)."""
        return np.asarray(p_lab) @ self.rotation.T


@dataclass
class ForcePlate:
    """One force plate, computed from its analog channels (METHODS §6), lab frame, at
    ``rate_hz``: the analog rate as pipeline.stages.forceplates builds it, the point rate in a Trial
    (low-passed and sampled at the frame times like the feet's loads, ingestion keeps no
    analog-rate arrays).

    ``force_N`` is the reaction on the subject (vertical component positive when loaded);
    ``cop_m`` and ``free_moment_Nm`` are NaN where the vertical force is below the threshold.
    ``free_moment_Nm`` is the free-moment vector (along the plate normal) in the lab frame.
    """

    index: int  # 0-based position in FORCE_PLATFORM
    type: int
    corners_m: np.ndarray  # (4, 3) lab frame
    rate_hz: float
    force_N: np.ndarray  # (Ta, 3)
    cop_m: np.ndarray  # (Ta, 3)
    free_moment_Nm: np.ndarray  # (Ta, 3)
    channels: tuple[str, ...] = ()


@dataclass
class FootLoad:
    """Ground reaction force on one foot at the point rate, lab frame.

    NaN where the foot has no valid measured contact (never zero); ``contact`` marks the
    samples with load; ``source`` says where the load came from (``"plate 1"``, ``"mot"``).
    """

    force_N: np.ndarray  # (T, 3)
    cop_m: np.ndarray  # (T, 3)
    free_moment_Nm: np.ndarray  # (T, 3)
    contact: np.ndarray  # (T,) bool
    source: str


@dataclass(frozen=True)
class GaitEvent:
    """A foot strike or foot off; ``source`` is ``"file"``, ``"plate"`` or ``"zeni"``."""

    time_s: float
    side: str  # "r" | "l"
    kind: str  # "foot_strike" | "foot_off"
    source: str


@dataclass
class Trial:
    """One motion (or static) trial after ingestion, SI units, lab frame."""

    trial_id: str  # file stem
    session: str  # session folder name
    files: list[Path]
    point_rate_hz: float
    time_s: np.ndarray  # (T,)
    markers: dict[str, np.ndarray]  # canonical name → (T, 3) m, NaN in gaps
    marker_labels: dict[str, str]  # canonical name → label as written in the file
    markerset: str
    axes: LabAxes
    plates: list[ForcePlate] = field(default_factory=list)
    feet: dict[str, FootLoad] = field(default_factory=dict)  # "r", "l"
    events: list[GaitEvent] = field(default_factory=list)  # every event found, all sources
    events_used: list[GaitEvent] = field(default_factory=list)  # the ones chosen per config
    subject: dict[str, Sourced] = field(default_factory=dict)
    quality: QualityLog = field(default_factory=QualityLog)
    is_static: bool = False
    filled: dict[str, np.ndarray] = field(default_factory=dict)  # name → (T,) bool, gap-filled

    @property
    def n_frames(self) -> int:
        return int(self.time_s.shape[0])

    def marker(self, name: str) -> np.ndarray | None:
        """The (T, 3) trajectory of a canonical marker, or None when absent."""
        return self.markers.get(name)
