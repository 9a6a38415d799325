"""The signals stage of one trial (DESIGN §1): the cutoff decided once, and every derivative the
later stages read.

Between the planar kinematics and the dynamics. :func:`trial_signals` filters and differentiates
the sagittal landmarks and segment angles (:func:`sagittal_motion`, by
:func:`pipeline.stages.signals.differentiate` with the ``[signals]`` section: a configured cutoff or
Winter's residual analysis, METHODS §4.4), and q at the landmarks' cutoff, so that the dynamics
(joint loads and the rigid-link check) and ``kinematics.csv`` share one decision. A trial whose
dynamics cannot run (a static trial, no body mass, a segment without kinematics) has no landmark
motion to decide from: its q is differentiated at its own cutoff, and the stage's record says so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import SignalsSettings
from ..errors import TrialError
from ..model.trial import SEGMENTS, SIDES, Trial
from . import signals
from .cycles import gait_cycles
from .newton_euler import LANDMARKS, SagittalMotion, continuous_q, segment_angles
from .planar import PELVIS_ANGLES

if TYPE_CHECKING:
    from .planar import Kinematics

#: The dynamics' sagittal points (:data:`~pipeline.stages.newton_euler.LANDMARKS` and the heels) by
#: the names the planar kinematics give them.
KINEMATICS_POINTS = {"head_top": "head_top"} | {
    f"{side}_{ours}": f"{side}_{theirs}"
    for side in SIDES
    for ours, theirs in (
        ("hip", "hjc"),
        ("knee", "kjc"),
        ("ankle", "ajc"),
        ("toe", "toe"),
        ("heel", "heel"),
    )
}


#: How a note names each point and segment, in the user's terms (the residual analysis's
#: remarks reach the report and summary.json).
PART_WORDS = {
    "head_top": "head top",
    "hip": "hip centre",
    "knee": "knee centre",
    "ankle": "ankle centre",
    "toe": "toe",
    "heel": "heel",
    "hat": "trunk (HAT)",
    "thigh": "thigh",
    "shank": "shank",
    "foot": "foot",
}
SIDE_WORDS = {"r": "right", "l": "left"}


def signal_name(name: str) -> str:
    """A point or segment in words: ``"r_knee"`` → "right knee centre", ``"hat"`` → "trunk
    (HAT)"."""
    side, _, part = name.partition("_")
    if side in SIDE_WORDS and part in PART_WORDS:
        return f"{SIDE_WORDS[side]} {PART_WORDS[part]}"
    return PART_WORDS.get(name, name.replace("_", " "))


def point_signal_names(names: list[str]) -> list[str]:
    """The columns of sagittal points stacked (x, y) per point, by name: "right knee centre,
    forward", "right knee centre, vertical"."""
    return [f"{signal_name(n)}, {axis}" for n in names for axis in ("forward", "vertical")]


#: q's columns (:data:`~pipeline.model.trial.Q_NAMES`) in words.
Q_SIGNAL_NAMES = (
    "head top, forward",
    "head top, vertical",
    *(f"{signal_name(segment)} segment angle" for segment in SEGMENTS),
)
#: :data:`~pipeline.stages.planar.PELVIS_ANGLES` in words.
PELVIS_SIGNAL_NAMES = (
    "pelvic tilt",
    *(f"{SIDE_WORDS[side]} hip flexion (thigh against the pelvis)" for side in SIDES),
)


def sagittal_points(kinematics: Kinematics) -> dict[str, np.ndarray]:
    """The (T, 2) sagittal trajectories of :data:`KINEMATICS_POINTS`, by the dynamics' names."""
    return {ours: kinematics.points[theirs] for ours, theirs in KINEMATICS_POINTS.items()}


def sagittal_motion(
    time_s: np.ndarray,
    points: dict[str, np.ndarray],
    rate_hz: float,
    settings: SignalsSettings,
    per_signal: bool = False,
    cutoff_hz: float | None = None,
) -> tuple[SagittalMotion, signals.Derivatives]:
    """Filtered landmark positions, their accelerations and the segments' angular rates.

    ``points`` maps every name of :data:`LANDMARKS` (and optionally ``r_heel``, ``l_heel``) to
    a (T, 2) sagittal trajectory. The positions are differentiated as one group by
    :func:`pipeline.stages.signals.differentiate` with the ``[signals]`` section (at ``cutoff_hz``
    when given: a cutoff decided before, else the section's); the segment angles
    are then differentiated with the same method and the same cutoff, so that linear and
    angular accelerations carry the same bandwidth. Returns the motion and the positions'
    :class:`~pipeline.stages.signals.Derivatives` (for its method and the group's cutoff).

    ``per_signal``: when the group's cutoff came from residual analysis (the data have a
    white-noise floor), each landmark is filtered at its own crossing (the mean of its x and y
    crossings) and each segment angle at the crossing of its own analysis, as Winter (2009,
    §3.4.4) applies the analysis signal by signal, rather than every signal at the group's
    median. The slow hips, which carry the pelvis markers' noise through Davis's regression,
    then keep less noise, and the fast distal points (knee, ankle and toe in terminal swing)
    less bias. The cutoffs used are in ``SagittalMotion.cutoffs_hz``.
    """
    names, segments = [*LANDMARKS], [*SEGMENTS]
    stacked = np.column_stack([points[name] for name in names])
    position = signals.differentiate(
        stacked, rate_hz, settings, cutoff_hz=cutoff_hz, names=point_signal_names(names)
    )
    angles = segment_angles(points)
    angle_stack = np.column_stack([angles[s] for s in segments])
    group = position.cutoff_hz
    cutoffs = dict.fromkeys([*names, *segments], group)
    if per_signal and position.cutoff_source == "residual":
        order = int(settings.order)
        own = position.residual_analysis.column_cutoffs_hz.reshape(len(names), 2).mean(axis=1)
        found = dict(zip(names, own, strict=True))
        of_angles = signals.residual_analysis(
            angle_stack,
            rate_hz,
            order=order,
            fallback_hz=group,
            names=[f"{signal_name(s)} angle" for s in segments],
        )
        if of_angles.source == "residual":  # else the angles keep the group's cutoff
            found |= dict(zip(segments, of_angles.column_cutoffs_hz, strict=True))
        cutoffs |= {name: float(c) for name, c in found.items() if np.isfinite(c)}
    if all(cutoffs[n] == group for n in names):
        pos, acc = position.x, position.ddx
    else:
        pos, _, acc = _at_cutoffs(stacked, names, cutoffs, rate_hz, settings)
    _, omega, alpha = _at_cutoffs(angle_stack, segments, cutoffs, rate_hz, settings)
    motion = SagittalMotion(
        time_s=np.asarray(time_s, dtype=float),
        position_m={n: pos[:, 2 * k : 2 * k + 2] for k, n in enumerate(names)},
        acceleration_m_s2={n: acc[:, 2 * k : 2 * k + 2] for k, n in enumerate(names)},
        angular_velocity_rad_s={s: omega[:, k] for k, s in enumerate(segments)},
        angular_acceleration_rad_s2={s: alpha[:, k] for k, s in enumerate(segments)},
        cutoffs_hz=cutoffs,
    )
    return motion, position


def _at_cutoffs(
    x: np.ndarray,
    keys: list[str],
    cutoffs: dict[str, float],
    rate_hz: float,
    settings: SignalsSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x (T, W·K) of K signals of W columns each, every signal smoothed and differentiated at
    its own cutoff (one pass per distinct cutoff); returns x, ẋ, ẍ of the same shape."""
    width = x.shape[1] // len(keys)
    out = [np.empty_like(x) for _ in range(3)]
    for cutoff in sorted(set(cutoffs[k] for k in keys)):
        cols = [
            k * width + j
            for k, key in enumerate(keys)
            if cutoffs[key] == cutoff
            for j in range(width)
        ]
        d = signals.differentiate(x[:, cols], rate_hz, settings, cutoff_hz=cutoff)
        for array, part in zip(out, (d.x, d.dx, d.ddx), strict=True):
            array[:, cols] = part
    return out[0], out[1], out[2]


@dataclass
class TrialSignals:
    """The signals stage's result for one trial.

    ``settings``: the ``[signals]`` section it ran with (the dynamics filter the GRF estimate's
    COM with the same method). ``motion`` and ``position``: the landmarks' and segment angles'
    motion and the landmarks' group :class:`~pipeline.stages.signals.Derivatives` (method, cutoff,
    residual analysis); None when the dynamics cannot run, with ``no_motion`` saying why.
    ``q_dynamics``: q (angles unwrapped) at the landmarks' cutoff, for the rigid-link check.
    ``q``: q with q̇ and q̈ for ``kinematics.csv`` (on the basis route fitted over the gait
    cycles); None with ``no_q`` saying why. ``pelvis``: the angles of
    :data:`~pipeline.stages.planar.PELVIS_ANGLES` (pelvic tilt, pelvis-relative hip flexions)
    with their rates, taken as q's (:func:`pelvis_rates`); None without q or without them.
    """

    settings: SignalsSettings
    motion: SagittalMotion | None
    position: signals.Derivatives | None
    q_dynamics: signals.Derivatives | None
    q: signals.Derivatives | None
    no_motion: str = ""
    no_q: str = ""
    pelvis: signals.Derivatives | None = None

    @property
    def filter(self) -> dict[str, object]:
        """The landmarks' filter choice (method, cutoff and its source, and the per-signal
        cutoffs where they differ from the group's); empty without landmark motion."""
        if self.position is None or self.motion is None:
            return {}
        record: dict[str, object] = {
            "method": self.position.method,
            "cutoff_hz": self.position.cutoff_hz,
            "cutoff_source": self.position.cutoff_source,
        }
        if set(self.motion.cutoffs_hz.values()) != {self.position.cutoff_hz}:
            record["signal_cutoffs_hz"] = dict(self.motion.cutoffs_hz)
        return record

    def summary(self) -> dict[str, Any]:
        """The filter choice as the stage's entry in ``summary.json`` records it, once, and from
        what q's derivatives were taken; empty when q has none (``no_q`` says why)."""
        if self.q is None:
            return {}
        if self.position is not None:
            return {**self.filter, "q": "at the joint-centre points' cutoff"}
        return {
            "method": self.q.method,
            "cutoff_hz": self.q.cutoff_hz,
            "cutoff_source": self.q.cutoff_source,
            "q": f"at its own cutoff ({self.no_motion})",
        }


def trial_signals(
    trial: Trial,
    kinematics: Kinematics,
    settings: SignalsSettings,
    *,
    per_signal: bool,
    no_dynamics: str = "",
) -> TrialSignals:
    """The signals stage of one trial (DESIGN §1; METHODS §4).

    ``settings`` is the ``[signals]`` section; ``per_signal`` whether the residual analysis
    gives each landmark its own cutoff (``[dynamics] residual_cutoffs``, see
    :func:`sagittal_motion`); ``no_dynamics`` the reason the dynamics cannot run, if any: then
    no landmark motion is filtered and q is differentiated at its own cutoff. When filtering
    the landmarks fails, that is the reason instead (the dynamics then report it). With
    ``cutoff_hz = "residual"`` the basis route fits q over the gait cycles at the landmarks'
    cutoff rather than deciding another.
    """
    rate, q = trial.point_rate_hz, continuous_q(kinematics.q)
    motion = position = q_dynamics = None
    if not no_dynamics:
        try:
            motion, position = sagittal_motion(
                trial.time_s, sagittal_points(kinematics), rate, settings, per_signal
            )
            q_dynamics = signals.differentiate(
                q, rate, settings, cutoff_hz=position.cutoff_hz, names=Q_SIGNAL_NAMES
            )
        except TrialError as err:
            no_dynamics, motion, position = err.cause, None, None
    decided = None  # the landmarks' cutoff, when the configuration leaves it to the analysis
    if settings.cutoff_hz == "residual" and position is not None:
        decided = float(position.cutoff_hz)
    own = q_dynamics
    if own is None or settings.method == "basis":
        cycles = gait_cycles(trial.events_used, kinematics.time_s)
        spans = sorted((c.start_s, c.end_s) for side in SIDES for c in cycles[side])
        try:
            own = signals.differentiate(
                q,
                rate,
                settings,
                cutoff_hz=decided,
                cycles=spans or None,
                start_time_s=float(kinematics.time_s[0]),
                trial=trial.trial_id,
                names=Q_SIGNAL_NAMES,
            )
        except TrialError as err:
            return TrialSignals(
                settings,
                motion,
                position,
                q_dynamics,
                None,
                no_dynamics,
                f"no velocities in kinematics.csv: {err.cause}",
            )
    if decided is not None:
        source = f"signals stage, joint-centre points: {position.cutoff_source}"
        own = replace(own, cutoff_source=source)
    pelvis = pelvis_rates(trial, kinematics, settings, own)
    return TrialSignals(settings, motion, position, q_dynamics, own, no_dynamics, pelvis=pelvis)


def pelvis_rates(
    trial: Trial, kinematics: Kinematics, settings: SignalsSettings, q: signals.Derivatives
) -> signals.Derivatives | None:
    """The angles of :data:`~pipeline.stages.planar.PELVIS_ANGLES` smoothed and differentiated
    as q was (the same method, at q's cutoff, over the same gait cycles on the basis route), so
    that every rate in ``kinematics.csv`` has one bandwidth; None when the trial has none of
    them (no pelvis markers) or no run is long enough."""
    x = np.column_stack([kinematics.angles_rad[name] for name in PELVIS_ANGLES])
    if not np.isfinite(x).any():
        return None
    cycles = gait_cycles(trial.events_used, kinematics.time_s)
    spans = sorted((c.start_s, c.end_s) for side in SIDES for c in cycles[side])
    try:
        return signals.differentiate(
            x,
            trial.point_rate_hz,
            settings,
            cutoff_hz=q.cutoff_hz,
            cycles=spans or None,
            start_time_s=float(kinematics.time_s[0]),
            trial=trial.trial_id,
            names=PELVIS_SIGNAL_NAMES,
        )
    except TrialError:
        return None
