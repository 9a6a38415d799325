"""Gait cycles and time normalisation to percent of the cycle.

A gait cycle (stride) runs from one initial contact (foot strike) of a foot to the next initial
contact of the same foot (METHODS §8.3). Curves are compared across cycles and against normative
data after resampling each cycle onto 0, 1, …, 100 % of its duration: 101 points, both contacts
included, as in the normative files of METHODS §12.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..model.contacts import first_between
from ..model.trial import SIDES, GaitEvent

#: Sample points of a normalised cycle, % of the cycle.
PERCENT = np.linspace(0.0, 100.0, 101)


@dataclass(frozen=True)
class Cycle:
    """One gait cycle of one foot: from ``start_s`` (foot strike) to ``end_s`` (the next one)."""

    side: str
    index: int  # 0-based, per side, in time order
    start_s: float
    end_s: float
    foot_off_s: float | None  # the foot off of this foot inside the cycle, if any

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def stance_percent(self) -> float | None:
        if self.foot_off_s is None:
            return None
        return 100.0 * (self.foot_off_s - self.start_s) / self.duration_s


def gait_cycles(
    events: Sequence[GaitEvent], time_s: np.ndarray | None = None
) -> dict[str, list[Cycle]]:
    """Per side, every full cycle the events give (foot strike → next ipsilateral foot strike).

    With ``time_s``, cycles that do not lie inside the recorded time are left out.
    """
    t_first = -np.inf if time_s is None else float(time_s[0])
    t_last = np.inf if time_s is None else float(time_s[-1])
    out: dict[str, list[Cycle]] = {}
    for side in SIDES:
        own = [e for e in events if e.side == side]
        strikes = sorted(e.time_s for e in own if e.kind == "foot_strike")
        offs = sorted(e.time_s for e in own if e.kind == "foot_off")
        cycles = []
        for start, end in itertools.pairwise(strikes):
            if start < t_first or end > t_last:
                continue
            off = first_between(offs, start, end)
            cycles.append(Cycle(side, len(cycles), start, end, off))
        out[side] = cycles
    return out


def time_normalise(time_s: np.ndarray, values: np.ndarray, cycle: Cycle) -> np.ndarray:
    """``values`` (T,) linearly interpolated at 0…100 % of ``cycle`` (101 points).

    A point whose neighbouring samples include a NaN is NaN: a gap is never bridged.
    """
    return _interpolated(np.asarray(values, dtype=float), *_cycle_samples(time_s, [cycle]))[0]


def _cycle_samples(time_s: np.ndarray, cycles: Sequence[Cycle]) -> tuple[np.ndarray, np.ndarray]:
    """For the 0…100 % points of each cycle (n_cycles, 101): the sample before each point and
    its weight towards the next sample (linear interpolation)."""
    start = np.array([c.start_s for c in cycles], dtype=float)[:, None]
    duration = np.array([c.duration_s for c in cycles], dtype=float)[:, None]
    t = start + PERCENT / 100.0 * duration
    time_s = np.asarray(time_s, dtype=float)
    k = np.clip(np.searchsorted(time_s, t, side="right") - 1, 0, len(time_s) - 2)
    weight = (t - time_s[k]) / (time_s[k + 1] - time_s[k])
    return k, weight


def _interpolated(values: np.ndarray, k: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``values`` between samples ``k`` and ``k + 1`` at ``weight``; a point exactly on a
    finite sample keeps it, whatever its neighbour holds."""
    below, above = values[k], values[k + 1]
    out = below + weight * (above - below)
    return np.where(weight == 0.0, below, out)


def normalised_cycles(
    time_s: np.ndarray,
    curves: Mapping[str, Mapping[str, np.ndarray]],
    cycles: Mapping[str, Sequence[Cycle]],
) -> dict[str, dict[str, np.ndarray]]:
    """Per side and variable, an (n_cycles, 101) array of the time-normalised curves
    (:func:`time_normalise` of every cycle, the sample positions found once per side).

    ``curves[side][variable]`` is a (T,) signal on ``time_s``; sides without cycles give
    (0, 101) arrays.
    """
    out: dict[str, dict[str, np.ndarray]] = {}
    for side in curves:
        found = list(cycles.get(side, ()))
        if not found:
            out[side] = {name: np.zeros((0, PERCENT.size)) for name in curves[side]}
            continue
        k, weight = _cycle_samples(time_s, found)
        out[side] = {
            name: _interpolated(np.asarray(x, dtype=float), k, weight)
            for name, x in curves[side].items()
        }
    return out


def long_table(normalised: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """``cycles.csv`` columns (DESIGN §4): ``side, cycle, percent, variable, value``, one row per
    normalised sample, ordered by side, variable, cycle and percent.

    Each (side, variable) block's labels are one index into the block's label pair, the label
    columns taken from it in one pass (a 10-min walk has millions of rows)."""
    blocks = [(s, name, table) for s, by in normalised.items() for name, table in by.items()]
    if not blocks:
        empty = np.array([], dtype=object)
        return {"side": empty, "cycle": empty, "percent": empty, "variable": empty, "value": empty}
    n_cycles = np.array([table.shape[0] for _, _, table in blocks])
    block = np.repeat(np.arange(len(blocks)), n_cycles * PERCENT.size)
    sides = np.array([s for s, _, _ in blocks], dtype=object)
    names = np.array([name for _, name, _ in blocks], dtype=object)
    return {
        "side": sides[block],
        "cycle": np.concatenate([np.repeat(np.arange(n), PERCENT.size) for n in n_cycles]),
        "percent": np.tile(PERCENT, int(n_cycles.sum())),
        "variable": names[block],
        "value": np.concatenate([table.ravel() for _, _, table in blocks]),
    }
