"""Contact of each foot with the ground, as boolean masks over the frames (DESIGN §1).

A foot is in contact from its foot strike to its next foot off (the events used, METHODS §7),
else while its plate load exceeds the threshold (:mod:`pipeline.stages.forceplates`). Used by the
dynamics (which foot carries a load, double support) and by the measurements on a walk
(mid-stance, :mod:`pipeline.stages.subject_measure`).
"""

from __future__ import annotations

import bisect

import numpy as np

from .trial import SIDES, Trial


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index, both inclusive, of every run of True in a 1-D boolean mask: the
    package's one run-finder (a run is ``mask[first : last + 1]``; plate contacts, marker gaps,
    finite stretches of a signal, double support)."""
    padded = np.zeros(len(mask) + 2, dtype=bool)  # False before and after: every run closes
    padded[1:-1] = mask
    change = np.flatnonzero(padded[1:] != padded[:-1])  # alternately a run's start and end + 1
    return list(zip(change[::2], change[1::2] - 1, strict=True))


def frames_between(
    time_s: np.ndarray, start: float, stop: float, *, before_stop: bool = False
) -> slice:
    """The frames of the increasing frame times ``time_s`` with ``start ≤ t ≤ stop`` (``t <
    stop`` with ``before_stop``), as a slice: two bisections instead of a comparison of every
    frame (a contact, a stance or a stride of a 10-min walk among its 60 000 frames)."""
    first = int(np.searchsorted(time_s, start, side="left"))
    last = int(np.searchsorted(time_s, stop, side="left" if before_stop else "right"))
    return slice(first, max(first, last))


def first_between(times: list[float], start: float, end: float) -> float | None:
    """The first of the increasing ``times`` with ``start < t < end``, or None (bisection)."""
    k = bisect.bisect_right(times, start)
    return times[k] if k < len(times) and times[k] < end else None


_UNLOADED, _BAND, _LOADED, _UNKNOWN = 0, 1, 2, -1


def loaded_stretches(
    fz_N: np.ndarray,
    rate_hz: float,
    *,
    threshold_N: float,
    hysteresis_N: float = 0.0,
    min_contact_s: float = 0.0,
    min_unloaded_s: float = 0.0,
) -> list[tuple[int | None, int | None]]:
    """Where a vertical force record loads its plate or foot: the package's one contact rule
    (gait events, METHODS §7; a plate's COP stretches, :mod:`pipeline.stages.forceplates`).

    Returns (first loaded sample, first sample after) of each contact. A contact starts at the
    first sample with ``fz > threshold_N`` after at least ``min_unloaded_s`` (one sample at
    least) of consecutive samples below ``threshold_N − hysteresis_N``, and ends at the first
    later sample not above ``threshold_N`` once it has lasted ``min_contact_s``. Unloaded
    earlier, it was a tap (dropped) if the force then stays below ``threshold_N −
    hysteresis_N`` for ``min_unloaded_s``, else the force flickering about the threshold at
    impact, and the contact goes on from its first crossing. A loaded stretch not preceded by
    such an unloaded period (a bounce of the signal just after a foot off) is not a contact.
    A contact already loaded at the first sample has start ``None``; one still loaded at the
    last sample, or interrupted by missing samples (NaN), has end ``None``; these cut contacts
    are kept whatever their length, since the part outside the record is unknown. With
    ``hysteresis_N = 0`` and no minimum unloaded time the contacts are the runs of
    ``fz > threshold_N`` (those of ``min_contact_s`` or longer, or cut), except that a sample
    exactly at the threshold, neither above nor below it, does not start the next one.
    """
    fz = np.asarray(fz_N, dtype=float)
    threshold = float(threshold_N)
    low = threshold - float(hysteresis_N)
    min_unloaded = max(1, round(float(min_unloaded_s) * rate_hz))
    min_contact = max(1, round(float(min_contact_s) * rate_hz))
    level = np.full(fz.shape, _BAND)
    with np.errstate(invalid="ignore"):
        level[fz < low] = _UNLOADED
        level[fz > threshold] = _LOADED
    level[~np.isfinite(fz)] = _UNKNOWN
    if level.size == 0:
        return []
    change = np.flatnonzero(np.diff(level)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [level.size]])

    contacts: list[tuple[int | None, int | None]] = []
    armed = False  # a long enough unloaded period has been seen since the last contact
    strike: int | None = None
    in_contact = level[0] == _LOADED  # loaded from the first sample: strike before the record
    short = False  # unloaded again before min_contact_s: a tap, or the force flickering at 20 N
    for start, stop in zip(starts, stops, strict=True):
        lv = level[start]
        if in_contact:
            if lv == _LOADED:
                continue
            in_contact, armed = False, False
            if lv == _UNKNOWN:
                contacts.append((strike, None))
            elif strike is None or start - strike >= min_contact:
                contacts.append((strike, int(start)))
            else:
                short = True
        if short and lv == _LOADED:  # loaded again before a real unloaded period: flicker
            in_contact, short = True, False
        elif lv == _UNLOADED and stop - start >= min_unloaded:
            armed, short = True, False  # a short contact followed by unloading: a tap, dropped
        elif lv == _UNKNOWN:
            armed, short = False, False
        elif lv == _LOADED and armed:
            strike, in_contact, armed = int(start), True, False
    if in_contact:
        contacts.append((strike, None))
    return contacts


def contact_from_events(time_s: np.ndarray, events: list, side: str) -> np.ndarray:
    """(T,) bool contact mask of one foot from its foot-strike and foot-off events.

    A foot is in contact from a foot strike up to the next foot off. Before the side's first
    event the state is the opposite of what that event starts (in contact before a foot off).
    """
    own = sorted((e for e in events if e.side == side), key=lambda e: e.time_s)
    contact = np.zeros(len(time_s), dtype=bool)
    if not own:
        return contact
    state = own[0].kind == "foot_off"
    start = -np.inf
    for event in own:
        if event.kind == ("foot_off" if state else "foot_strike"):
            if state:
                contact[frames_between(time_s, start, event.time_s, before_stop=True)] = True
            state, start = not state, event.time_s
    if state:
        contact[frames_between(time_s, start, np.inf)] = True
    return contact


def trial_contacts(trial: Trial) -> dict[str, np.ndarray] | None:
    """Contact masks per foot from the events used, else from the plates; None without either."""
    if trial.events_used:
        return {s: contact_from_events(trial.time_s, trial.events_used, s) for s in SIDES}
    if trial.feet:
        n = trial.n_frames
        return {
            s: trial.feet[s].contact if s in trial.feet else np.zeros(n, dtype=bool) for s in SIDES
        }
    return None
