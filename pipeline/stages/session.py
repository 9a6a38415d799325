"""A session across its trials (METHODS §18, DESIGN §1 "SessionAnalysis"): the mean ± SD of every
variable over all cycles of all trials, their consistency, left against right, the
spatiotemporal parameters over trials and the gait profile score.

The session takes from each trial what the trial wrote (:class:`TrialCycles`: its
``summary.json`` and its normalised cycles, ``cycles.csv`` and ``cycles_3d.csv``), so that a
session built after a batch whose cache skipped unchanged trials is the session of all of them.

- **Which trials**: level-walking motion trials with gait cycles (METHODS §16: level-walking
  norms are not applied to other tasks); every other trial is listed with why it was left out.
- **One subject**: trials of one folder are averaged only when they are of one subject
  (:func:`same_subject`): the subject names the files store agree, and every body value both
  trials measured or were given agrees within :data:`SAME_SUBJECT_TOLERANCE`. Others are
  separate subjects of the session, never averaged together.
- **Speed class**: Schwartz et al. (2008)'s class nearest the session's dimensionless speed (the
  mean speed over every cycle of the subject's trials over √(g · mean leg length)).
- **Left–right**: per variable the mean of the right-minus-left mean curves over the cycle, and
  the symmetry index of Robinson, Herzog & Nigg (1987, J Manipulative Physiol Ther 10:172–176),
  SI = 100 (X_R − X_L) / (½ (X_R + X_L)) %, of the range of motion X of each side's mean
  curve (a range is positive, where a curve's values may cross zero).
- **Consistency**: the trial furthest from the session mean is the one whose mean curves of the
  kinematic variables (degrees) differ most from the session's, RMS over the cycle, the
  variables and both sides.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model import normative
from ..model.subject import source_kind
from ..model.trial import SIDES
from .cycles import PERCENT
from .gait_profile import NINE_VARIABLES, SAGITTAL, GaitProfile, at_score_points, gait_profile
from .spatiotemporal import PARAMETERS, mean_sd_n

#: Subject value (summary.json key) → the largest difference two measurements of one person
#: take, about twice the typical error of measurement of each: body mass 2 kg (day-to-day
#: variation and scales), height 2 cm and leg length 2 cm (tape or stadiometer between
#: sessions and raters; leg length ASIS to malleolus repeats within about 1 cm).
SAME_SUBJECT_TOLERANCE: dict[str, float] = {
    "mass_kg": 2.0,
    "height_m": 0.02,
    "r_leg_length_m": 0.02,
    "l_leg_length_m": 0.02,
}
LEVEL_WALKING = "level walking"


@dataclass(frozen=True)
class TrialCycles:
    """What a session takes of one trial: its id, status and cause, ``summary.json`` (empty
    for a failed trial) and its normalised cycles ``cycles[side][variable]`` ((n, 101) arrays
    over :data:`~pipeline.stages.cycles.PERCENT`), those of the 3-D model in ``cycles_3d``."""

    trial: str
    status: str
    summary: Mapping[str, Any]
    cycles: Mapping[str, Mapping[str, np.ndarray]]
    cycles_3d: Mapping[str, Mapping[str, np.ndarray]] = field(default_factory=dict)
    cause: str = ""

    def n_cycles(self) -> int:
        """The trial's cycles, both sides."""
        return sum(_n(by_variable) for by_variable in self.cycles.values())


def _n(by_variable: Mapping[str, np.ndarray]) -> int:
    return max((a.shape[0] for a in by_variable.values()), default=0)


def left_out_reason(trial: TrialCycles) -> str | None:
    """Why a trial does not enter the session's means, or None when it does."""
    if trial.status == "failed":
        return f"failed: {trial.cause}" if trial.cause else "failed"
    if trial.summary.get("static"):
        return "static trial"
    task = (trial.summary.get("task") or {}).get("task", "unknown")
    if task != LEVEL_WALKING:
        return f"task {task}, not level walking (level-walking norms do not apply)"
    if trial.n_cycles() == 0:
        return "no gait cycles (no foot strike followed by the next one of the same foot)"
    return None


def subject_values(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The subject name and the body values of :data:`SAME_SUBJECT_TOLERANCE` a trial used,
    those measured or given (config defaults are nobody's measurement, and are left out)."""
    subject = summary.get("subject") or {}
    values: dict[str, Any] = {}
    for key, item in subject.items():
        if not isinstance(item, Mapping) or "value" not in item:
            continue
        if key == "name" and item["value"]:
            values["name"] = str(item["value"])
        elif (
            key in SAME_SUBJECT_TOLERANCE and source_kind(str(item.get("source", ""))) != "default"
        ):
            values[key] = float(item["value"])
    return values


def same_subject(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two trials' :func:`subject_values` can be one person's: the names agree when
    both files name a subject, and each body value both have agrees within its tolerance."""
    if "name" in a and "name" in b and a["name"] != b["name"]:
        return False
    return all(
        abs(a[key] - b[key]) <= tolerance
        for key, tolerance in SAME_SUBJECT_TOLERANCE.items()
        if key in a and key in b
    )


def by_subject(trials: Sequence[TrialCycles]) -> list[list[TrialCycles]]:
    """The trials grouped by subject, in trial order: a trial joins the first group whose first
    trial is :func:`same_subject` as it."""
    groups: list[list[TrialCycles]] = []
    for trial in trials:
        values = subject_values(trial.summary)
        home = next((g for g in groups if same_subject(subject_values(g[0].summary), values)), None)
        if home is None:
            groups.append([trial])
        else:
            home.append(trial)
    return groups


@dataclass(frozen=True)
class VariableStats:
    """One variable of one side over the subject's cycles: mean and SD at each percent, the
    cycles and the trials they come from."""

    mean: np.ndarray
    sd: np.ndarray
    n_cycles: int
    n_trials: int


@dataclass
class SubjectSession:
    """One subject's trials of a session (see the module docstring)."""

    label: str
    trials: list[str]
    subject: dict[str, Any]
    cycles: dict[str, dict[str, dict[str, np.ndarray]]]  # trial → side → variable → (n, 101)
    stats: dict[str, dict[str, VariableStats]]  # side → variable
    stats_3d: dict[str, dict[str, VariableStats]]  # the 3-D model's, side → variable
    normative_source: str
    speed_class: str | None
    dimensionless_speed: float | None
    spatiotemporal: dict[str, dict[str, dict[str, Any]]]  # parameter → side → mean, sd, n
    left_right: dict[str, dict[str, float]]
    furthest_trial: dict[str, Any] | None
    profiles: list[GaitProfile]
    notes: list[str]


@dataclass
class SessionAnalysis:
    """A session folder's subjects and the trials left out of every mean (trial → reason)."""

    session: str
    subjects: list[SubjectSession]
    left_out: dict[str, str]

    @property
    def reason(self) -> str | None:
        """Why the session has no usable cycles, or None."""
        if self.subjects:
            return None
        return "no level-walking trial with gait cycles" + (
            f" ({'; '.join(f'{t}: {why}' for t, why in self.left_out.items())})"
            if self.left_out
            else ""
        )


def session_analysis(session: str, trials: Sequence[TrialCycles], source: str) -> SessionAnalysis:
    """The session of ``trials`` scored against normative ``source`` (a key of
    :data:`pipeline.model.normative.SOURCES`)."""
    left_out = {t.trial: why for t in trials if (why := left_out_reason(t)) is not None}
    used = [t for t in trials if t.trial not in left_out]
    groups = by_subject(used)
    names = [_name(group) for group in groups]
    subjects = [
        _subject_session(
            group,
            f"subject {i}" if name is None else name if names.count(name) == 1 else f"{name} ({i})",
            source,
        )
        for i, (group, name) in enumerate(zip(groups, names, strict=True), 1)
    ]
    return SessionAnalysis(session, subjects, left_out)


def _name(group: list[TrialCycles]) -> str | None:
    """The subject name the group's trials store, when they store one and the same."""
    names = {subject_values(t.summary).get("name") for t in group}
    return names.pop() if len(names) == 1 else None


def _stats(
    trials: Sequence[TrialCycles], which: str = "cycles"
) -> dict[str, dict[str, VariableStats]]:
    """Mean and SD at each percent over every cycle of ``trials`` (their ``cycles`` or
    ``cycles_3d``); a percent no cycle knows is NaN, the SD needs two cycles that know it."""
    out: dict[str, dict[str, VariableStats]] = {}
    for side in SIDES:
        tables: dict[str, list[np.ndarray]] = {}
        for t in trials:
            for variable, table in getattr(t, which).get(side, {}).items():
                if table.shape[0]:
                    tables.setdefault(variable, []).append(table)
        for variable in sorted(tables):
            table = np.vstack(tables[variable])
            known = np.isfinite(table).sum(axis=0)
            filled = np.where(np.isfinite(table), table, 0.0)
            mean = np.where(known > 0, filled.sum(axis=0) / np.maximum(known, 1), np.nan)
            squares = np.where(np.isfinite(table), (table - mean) ** 2, 0.0).sum(axis=0)
            sd = np.where(known > 1, np.sqrt(squares / np.maximum(known - 1, 1)), np.nan)
            out.setdefault(side, {})[variable] = VariableStats(
                mean, sd, table.shape[0], len(tables[variable])
            )
    return out


def _speed_class(trials: Sequence[TrialCycles]) -> tuple[float | None, str | None]:
    """The session's dimensionless speed and Schwartz 2008 class (module docstring)."""
    speeds = [
        c["speed"]
        for t in trials
        for side in SIDES
        for c in ((t.summary.get("spatiotemporal") or {}).get(side) or {}).get("cycles", [])
        if c.get("speed") is not None
    ]
    legs = [
        v[f"{side}_leg_length_m"]
        for t in trials
        if (v := _leg_values(t.summary))
        for side in SIDES
        if f"{side}_leg_length_m" in v
    ]
    if not speeds or not legs:
        return None, None
    dimensionless = normative.dimensionless_speed(float(np.mean(speeds)), float(np.mean(legs)))
    return dimensionless, normative.speed_class(dimensionless)


def _leg_values(summary: Mapping[str, Any]) -> dict[str, float]:
    subject = summary.get("subject") or {}
    return {
        k: float(subject[k]["value"])
        for k in ("r_leg_length_m", "l_leg_length_m")
        if isinstance(subject.get(k), Mapping) and subject[k].get("value")
    }


def _spatiotemporal(trials: Sequence[TrialCycles]) -> dict[str, dict[str, dict[str, Any]]]:
    """Per parameter and side: mean, SD and count over every cycle of the trials."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for parameter in PARAMETERS:
        out[parameter] = {}
        for side in SIDES:
            values = [
                c.get(parameter)
                for t in trials
                for c in ((t.summary.get("spatiotemporal") or {}).get(side) or {}).get("cycles", [])
            ]
            out[parameter][side] = mean_sd_n(values)
    return out


def symmetry_index(right: float, left: float) -> float:
    """Robinson et al. (1987): 100 (X_R − X_L) / (½ (X_R + X_L)) %, NaN when the mean is 0."""
    half_sum = 0.5 * (right + left)
    return 100.0 * (right - left) / half_sum if half_sum else math.nan


def _left_right(stats: Mapping[str, Mapping[str, VariableStats]]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    if not {"r", "l"} <= stats.keys():
        return out
    for variable in sorted(stats["r"].keys() & stats["l"].keys()):
        r, lt = stats["r"][variable].mean, stats["l"][variable].mean
        if not (np.isfinite(r).any() and np.isfinite(lt).any()):
            continue
        rom_r, rom_l = float(np.nanmax(r) - np.nanmin(r)), float(np.nanmax(lt) - np.nanmin(lt))
        out[variable] = {
            "mean_difference": float(np.nanmean(r - lt)),
            "rom_r": rom_r,
            "rom_l": rom_l,
            "symmetry_index_percent": symmetry_index(rom_r, rom_l),
        }
    return out


def _furthest(
    trials: Sequence[TrialCycles], stats: Mapping[str, Mapping[str, VariableStats]]
) -> dict[str, Any] | None:
    """The trial whose kinematic mean curves differ most (RMS, degrees) from the session's."""
    if len(trials) < 2:
        return None
    distances = {}
    for t in trials:
        squares = [
            diff[np.isfinite(diff)] ** 2
            for side, by_variable in _stats([t]).items()
            for variable, own in by_variable.items()
            if variable.endswith("_deg")
            for diff in (own.mean - stats[side][variable].mean,)
        ]
        if squares and (pooled := np.concatenate(squares)).size:
            distances[t.trial] = float(np.sqrt(np.mean(pooled)))
    if not distances:
        return None
    trial = max(distances, key=distances.__getitem__)
    return {"trial": trial, "rms_from_session_mean_deg": distances[trial], "all_deg": distances}


def _profiles(
    stats: Mapping[str, Mapping[str, VariableStats]],
    stats_3d: Mapping[str, Mapping[str, VariableStats]],
    source: str,
    speed: str | None,
) -> tuple[list[GaitProfile], list[str]]:
    """The sagittal GPS and, where the 3-D model's cycles exist, the nine-variable GPS."""
    notes: list[str] = []
    profiles = []
    for name, variables, table in (
        ("sagittal", SAGITTAL, stats),
        ("nine-variable", NINE_VARIABLES, stats_3d),
    ):
        if not table:
            continue
        if speed is None and source == "schwartz2008":
            notes.append(f"no {name} GPS: no walking speed and leg length to choose the class by")
            continue
        try:
            references = {
                v.variable: at_score_points(band.percent, band.mean)
                for v in variables
                for band in (
                    normative.reference_curve(source, v.quantity, v.reference, speed or ""),
                )
            }
        except ValueError as err:
            notes.append(f"no {name} GPS: {err}")
            continue
        means = {
            side: {
                v.variable: at_score_points(PERCENT, by_variable[v.variable].mean)
                for v in variables
                if v.variable in by_variable
            }
            for side, by_variable in table.items()
        }
        profiles.append(gait_profile(name, variables, means, references))
    return profiles, notes


def _subject_session(group: list[TrialCycles], label: str, source: str) -> SubjectSession:
    stats = _stats(group)
    stats_3d = _stats(group, "cycles_3d")
    dimensionless, speed = _speed_class(group)
    profiles, notes = _profiles(stats, stats_3d, source, speed)
    values = subject_values(group[0].summary)
    return SubjectSession(
        label=label,
        trials=[t.trial for t in group],
        subject=values,
        cycles={t.trial: {s: dict(v) for s, v in t.cycles.items()} for t in group},
        stats=stats,
        stats_3d=stats_3d,
        normative_source=source,
        speed_class=speed,
        dimensionless_speed=dimensionless,
        spatiotemporal=_spatiotemporal(group),
        left_right=_left_right(stats),
        furthest_trial=_furthest(group, stats),
        profiles=profiles,
        notes=notes,
    )
