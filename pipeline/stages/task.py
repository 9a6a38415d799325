"""The task a trial shows: level walking, stairs, ramp, running, turning, or unknown (METHODS §16).

Level-walking norms and the double-support model of the GRF estimate hold for level walking only
(DESIGN §6), so the task is decided from the trial itself, with the evidence written beside it:

* **pelvis rise**: the pelvis centre's height at the end of the trial minus at its start (the
  mean over the first and last tenth of the frames it is seen in), and its height range within
  each stride (foot strike to the next of that foot). Level walking rises by nothing and moves
  the pelvis by about 5 cm within a stride; stairs and ramps rise or fall by more than
  :data:`TRIAL_RISE_M` over the trial;
* **contact heights**: the height of each foot at mid-stance (the middle third of each stance,
  foot strike to foot off; the mean of the foot's heel, toe and ankle markers), and the rise
  from one contact to the next. On stairs the feet stand on discrete levels a riser apart
  (building codes allow risers of 102-178 mm, IBC 2018 §1011.5.2: a rise of at least
  :data:`STAIR_RISER_M` between contacts on different levels); on a ramp the contact heights
  change by the slope times the step, which the steepest ramp allowed, 1:12 (ADA 2010 §405.2),
  keeps below 7 cm for a step of 0.8 m;
* **flight**: running has phases with neither foot in stance (from the events used);
* **direction change**: the range (5th to 95th percentile) of the pelvis heading (ASIS midpoint
  from the PSIS midpoint or sacrum, projected on the floor) over the trial; turning changes it
  by more than :data:`TURN_DEG`;
* **speed**: the pelvis's net horizontal travel over the trial's duration. A treadmill walk does
  not travel and is level walking.

The order of the rules: a rise over the trial makes stairs or a ramp whatever else holds; a
pelvis moving more within a stride than any gait does makes ``unknown``; then a flight phase
makes running, a heading change turning; feet that stay within :data:`STILL_FOOT_M` are
standing (``unknown``); level walking needs the stride range within :data:`STRIDE_RANGE_M` and
no rise. Anything else is ``unknown``, as is a static trial or one
without pelvis markers.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..model.contacts import frames_between
from ..model.markersets import load_markerset
from ..model.trial import SIDES, GaitEvent, Trial
from .events import FOOT_OFF, FOOT_STRIKE

LEVEL_WALKING = "level walking"
TASKS = (LEVEL_WALKING, "stairs", "ramp", "running", "turning", "unknown")

TRIAL_RISE_M = 0.15  # METHODS §16: stairs and ramps rise or fall by more over the trial
STRIDE_RANGE_M = 0.1  # METHODS §16: the pelvis height range within a stride of level walking
STAIR_RISER_M = 0.10  # IBC 2018 §1011.5.2: risers of 4-7 in (102-178 mm)
SAME_LEVEL_M = 0.03  # contacts closer in height than this stand on one level
TURN_DEG = 30.0  # METHODS §16: turning changes the progression direction by more
MIN_FLIGHT_S = 0.02  # a flight shorter than this (two frames at 100 Hz) is event timing noise
#: A walking foot moves a step length forth and back in every stride (≳ 0.5 m even at the
#: slowest walking speeds, Perry & Burnfield 2010): feet whose floor positions stay within this
#: over the trial are standing, not walking (on the ground or on a treadmill).
STILL_FOOT_M = 0.1
_END_FRACTION = 0.1  # the trial's start and end heights: means over this part of the frames
#: A pelvis moving more than this many times :data:`STRIDE_RANGE_M` within a stride, without
#: rising over the trial, follows none of the gaits above (running's vertical excursion is of
#: the order of walking's): the markers are suspect and the task is unknown.
_BOUNCE_LIMIT = 2.0

#: Pelvis centre candidates, first complete one wins (canonical Plug-in Gait names).
_PELVIS_POINTS = (
    ("RASI", "LASI", "RPSI", "LPSI"),
    ("RASI", "LASI", "SACR"),
    ("RASI", "LASI"),
    ("RPSI", "LPSI"),
)
_PIG_FEET = {"r": ("RHEE", "RTOE", "RANK"), "l": ("LHEE", "LTOE", "LANK")}


@dataclass(frozen=True)
class Task:
    """The task of one trial and the evidence it was decided on (``summary.json`` ``task``)."""

    task: str
    evidence: dict[str, Any] = field(default_factory=dict)

    @property
    def level_walking(self) -> bool:
        return self.task == LEVEL_WALKING

    @property
    def not_level_walking(self) -> str:
        """The reason a level-walking method is skipped, in the user's terms ("" when not)."""
        return "" if self.level_walking else f"not level walking ({self.task})"

    def summary(self) -> dict[str, Any]:
        return {"task": self.task, "evidence": dict(self.evidence)}


def trial_task(trial: Trial) -> Task:
    """The task of ``trial`` from its pelvis path, foot markers and events used (module doc)."""
    if trial.is_static:
        return Task("unknown", {"reason": "static trial"})
    pelvis, names = _pelvis_centre(trial.markers)
    if pelvis is None:
        return Task("unknown", {"reason": "no pelvis markers"})
    up = trial.axes.vertical
    height = pelvis @ up
    seen = np.isfinite(height)
    if seen.sum() < 2:
        return Task("unknown", {"reason": "pelvis seen in fewer than two frames"})
    time_s = trial.time_s
    end = max(1, round(_END_FRACTION * seen.sum()))
    first, last = np.flatnonzero(seen)[:end], np.flatnonzero(seen)[-end:]
    rise = float(height[last].mean() - height[first].mean())
    floor = pelvis - np.outer(height, up)
    travel = float(np.linalg.norm(floor[last].mean(axis=0) - floor[first].mean(axis=0)))
    duration = float(time_s[last].mean() - time_s[first].mean())
    events = trial.events_used
    stride_ranges = _stride_ranges(height, time_s, events)
    contacts = _contact_heights(trial, events, up)
    rises = [b["height_m"] - a["height_m"] for a, b in itertools.pairwise(contacts)]
    flights = _flights(time_s, events)
    heading = _heading_range_deg(trial.markers, up)
    evidence: dict[str, Any] = {
        "pelvis": "+".join(names),
        "pelvis_rise_m": rise,
        "pelvis_range_per_stride_m": float(np.median(stride_ranges)) if stride_ranges else None,
        "strides": len(stride_ranges),
        "speed_m_s": travel / duration if duration > 0 else None,
        "direction_change_deg": heading,
        "contact_heights_m": contacts,
        "contact_rises_m": rises,
        "flight_phases": None if flights is None else len(flights),
        "flight_s": None if flights is None else float(sum(flights)),
    }
    if abs(rise) > TRIAL_RISE_M:
        changes = [abs(r) for r in rises if abs(r) > SAME_LEVEL_M]
        if not changes:
            evidence["reason"] = "the pelvis rises but no two contact heights tell stairs or ramp"
            return Task("unknown", evidence)
        stairs = float(np.median(changes)) >= STAIR_RISER_M
        return Task("stairs" if stairs else "ramp", evidence)
    stride = evidence["pelvis_range_per_stride_m"]
    if stride is not None and stride > _BOUNCE_LIMIT * STRIDE_RANGE_M:
        evidence["reason"] = f"pelvis moves {stride:.2f} m within a stride without rising"
        return Task("unknown", evidence)
    if flights:
        return Task("running", evidence)
    if heading is not None and heading > TURN_DEG:
        return Task("turning", evidence)
    feet = _foot_excursions(trial, up)
    evidence["foot_excursion_m"] = feet
    if feet and max(feet.values()) < STILL_FOOT_M:
        evidence["reason"] = f"standing: no foot moves more than {STILL_FOOT_M:g} m"
        return Task("unknown", evidence)
    if stride is None or stride <= STRIDE_RANGE_M:
        return Task(LEVEL_WALKING, evidence)
    evidence["reason"] = f"pelvis moves {stride:.2f} m within a stride without rising"
    return Task("unknown", evidence)


def _pelvis_centre(markers: dict[str, np.ndarray]) -> tuple[np.ndarray | None, tuple[str, ...]]:
    for names in _PELVIS_POINTS:
        if all(n in markers for n in names):
            return np.mean([markers[n] for n in names], axis=0), names
    return None, ()


def _foot_names(trial: Trial) -> dict[str, tuple[str, ...]]:
    """Each side's heel, toe and ankle markers, from the trial's marker set (else Plug-in Gait)."""
    try:
        return dict(load_markerset(trial.markerset).foot_markers)
    except ConfigError:  # a set given by path or no longer installed
        return dict(_PIG_FEET)


def _foot_centres(trial: Trial) -> dict[str, np.ndarray]:
    """Per side with any foot marker, the (T, 3) mean of its heel, toe and ankle markers
    (NaN in frames where all are missing)."""
    centres = {}
    for side, names in _foot_names(trial).items():
        present = [trial.markers[n] for n in names if n in trial.markers]
        if present:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # frames with every one missing
                centres[side] = np.nanmean(np.stack(present), axis=0)
    return centres


def _foot_excursions(trial: Trial, up: np.ndarray) -> dict[str, float]:
    """Per side, the largest distance (m) between the foot's floor positions over the trial
    (5th to 95th percentile of the mean of its markers along each floor axis)."""
    found = {}
    for side, foot in _foot_centres(trial).items():
        floor = foot - np.outer(foot @ up, up)
        floor = floor[np.isfinite(floor).all(axis=1)]
        if len(floor) > 1:
            low, high = np.percentile(floor, [5, 95], axis=0)
            found[side] = float(np.linalg.norm(high - low))
    return found


def _stances(events: list[GaitEvent], side: str) -> list[tuple[float, float]]:
    """(foot strike, next foot off) times of one side's complete stances."""
    ordered = sorted((e for e in events if e.side == side), key=lambda e: e.time_s)
    return [
        (a.time_s, b.time_s)
        for a, b in itertools.pairwise(ordered)
        if (a.kind, b.kind) == (FOOT_STRIKE, FOOT_OFF)
    ]


def _stride_ranges(height: np.ndarray, time_s: np.ndarray, events: list[GaitEvent]) -> list[float]:
    """The pelvis height range (m) within each stride of either side."""
    ranges = []
    for side in SIDES:
        strikes = sorted(e.time_s for e in events if e.side == side and e.kind == FOOT_STRIKE)
        for start, stop in itertools.pairwise(strikes):
            inside = height[frames_between(time_s, start, stop)]
            inside = inside[np.isfinite(inside)]
            if inside.size > 1:
                ranges.append(float(np.ptp(inside)))
    return ranges


def _contact_heights(trial: Trial, events: list[GaitEvent], up: np.ndarray) -> list[dict]:
    """Each stance's foot height at mid-stance, in time order (side, time, height in m)."""
    found = []
    for side, centre in _foot_centres(trial).items():
        foot = centre @ up
        for strike, off in _stances(events, side):
            third = (off - strike) / 3.0
            middle = foot[frames_between(trial.time_s, strike + third, off - third)]
            middle = middle[np.isfinite(middle)]
            if middle.size:
                mid = 0.5 * (strike + off)
                found.append({"side": side, "time_s": mid, "height_m": float(np.median(middle))})
    return sorted(found, key=lambda c: c["time_s"])


def _flights(time_s: np.ndarray, events: list[GaitEvent]) -> list[float] | None:
    """Durations (s) of the stretches with neither foot in stance, between the first and last
    event of both sides; None when a side has no event (nothing to tell)."""
    stance = {}
    span = [-np.inf, np.inf]
    for side in SIDES:
        ordered = sorted((e for e in events if e.side == side), key=lambda e: e.time_s)
        if not ordered:
            return None
        span = [max(span[0], ordered[0].time_s), min(span[1], ordered[-1].time_s)]
        on = np.zeros(time_s.shape, dtype=bool)
        for a, b in itertools.pairwise(ordered):
            if (a.kind, b.kind) == (FOOT_STRIKE, FOOT_OFF):
                on[frames_between(time_s, a.time_s, b.time_s)] = True
        stance[side] = on
    within = (time_s > span[0]) & (time_s < span[1])
    airborne = within & ~np.logical_or.reduce(list(stance.values()))
    edges = np.diff(np.concatenate([[0], airborne.astype(np.int8), [0]]))
    frame_s = float(np.median(np.diff(time_s))) if time_s.size > 1 else 0.0
    durations = [
        (b - a) * frame_s
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)
    ]
    return [d for d in durations if d >= MIN_FLIGHT_S]


def _heading_range_deg(markers: dict[str, np.ndarray], up: np.ndarray) -> float | None:
    """Range (deg) of the pelvis heading on the floor over the trial (None without the
    markers): the ASIS midpoint seen from the PSIS midpoint, else from the sacrum."""
    if "RASI" not in markers or "LASI" not in markers:
        return None
    front = 0.5 * (markers["RASI"] + markers["LASI"])
    if "RPSI" in markers and "LPSI" in markers:
        back = 0.5 * (markers["RPSI"] + markers["LPSI"])
    elif "SACR" in markers:
        back = markers["SACR"]
    else:
        return None
    forward = front - back
    forward -= np.outer(forward @ up, up)
    reference = np.nanmedian(forward, axis=0)
    if not np.all(np.isfinite(reference)) or np.linalg.norm(reference) == 0:
        return None
    x_axis = reference / np.linalg.norm(reference)
    y_axis = np.cross(up, x_axis)
    angle = np.arctan2(forward @ y_axis, forward @ x_axis)
    angle = angle[np.isfinite(angle)]
    if not angle.size:
        return None
    low, high = np.percentile(np.unwrap(angle), [5, 95])  # marker jitter spikes left out
    return float(np.degrees(high - low))
