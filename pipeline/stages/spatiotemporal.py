"""Spatiotemporal gait parameters per side from the gait events and the heel markers (METHODS §11).

For a foot (ipsilateral, "ipsi") and its gait cycle IC → next IC (IC = initial contact, FO = foot
off, contra = the other foot):

* stride time = IC_ipsi(n+1) − IC_ipsi(n); stride length = forward distance between the heel
  positions at those two contacts;
* step time = IC_ipsi(n+1) − IC_contra, the contralateral contact inside the cycle; step length =
  forward distance from the contralateral heel at IC_contra to the ipsilateral heel at
  IC_ipsi(n+1): the step that ends on this foot, between the two footprints. Both are what Vicon
  reports in the C3D ``ANALYSIS`` group (step time = stride time · (100 % − opposite foot
  contact %));
* cadence = 120 / stride time (steps per minute, two steps per stride); speed = stride length /
  stride time;
* stance = (FO_ipsi − IC_ipsi) / stride time, swing = 100 % − stance;
* initial double support = IC_ipsi → FO_contra, terminal double support = IC_contra → FO_ipsi,
  each in % of the stride; total double support = their sum; single support = the contralateral
  swing, FO_contra → IC_contra.

Forward is the sagittal x axis (walking direction, DESIGN §3), so the heel positions are the
planar model's sagittal heel points. (Any foot point can be passed: Vicon's own lengths in the
PiG sample files are reproduced to a few mm by the toe marker, not the heel.) Each parameter is
given per cycle and as mean, SD and count per side; one whose events are missing in a cycle is
None for that cycle.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..model.contacts import first_between
from ..model.trial import SIDES, GaitEvent
from .cycles import Cycle, gait_cycles

#: Parameter → unit, in the order tables show them.
PARAMETERS = {
    "stride_time": "s",
    "step_time": "s",
    "stride_length": "m",
    "step_length": "m",
    "cadence": "steps/min",
    "speed": "m/s",
    "stance": "%",
    "swing": "%",
    "initial_double_support": "%",
    "terminal_double_support": "%",
    "double_support": "%",
    "single_support": "%",
}


def _forward_at(time_s: np.ndarray, heel_x: np.ndarray, t: float | None) -> float | None:
    """Forward heel position at time ``t`` (linear interpolation); None where unknown."""
    if t is None or not (time_s[0] <= t <= time_s[-1]):
        return None
    value = float(np.interp(t, time_s, heel_x))
    return value if np.isfinite(value) else None


def _difference(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _event_times(events: Sequence[GaitEvent]) -> dict[tuple[str, str], list[float]]:
    """The sorted times of each side's foot strikes and foot offs, by (side, kind)."""
    return {
        (side, kind): sorted(e.time_s for e in events if e.side == side and e.kind == kind)
        for side in SIDES
        for kind in ("foot_strike", "foot_off")
    }


def cycle_parameters(
    cycle: Cycle,
    event_times: Mapping[tuple[str, str], list[float]],
    time_s: np.ndarray,
    heel_x: Mapping[str, np.ndarray],
) -> dict[str, float | None]:
    """The parameters of METHODS §11 for one cycle (see the module docstring);
    ``event_times`` as :func:`_event_times` gives them."""
    side = cycle.side
    contra = "l" if side == "r" else "r"
    strikes, offs = event_times[contra, "foot_strike"], event_times[contra, "foot_off"]
    stride = cycle.duration_s
    ic, fo = cycle.start_s, cycle.foot_off_s
    contra_ic = first_between(strikes, ic, cycle.end_s)
    contra_fo = first_between(offs, ic, cycle.end_s if fo is None else fo)

    def percent(start: float | None, end: float | None) -> float | None:
        span = _difference(end, start)
        return None if span is None else 100.0 * span / stride

    stride_length = _difference(
        _forward_at(time_s, heel_x[side], cycle.end_s), _forward_at(time_s, heel_x[side], ic)
    )
    step_length = _difference(
        _forward_at(time_s, heel_x[side], cycle.end_s),
        _forward_at(time_s, heel_x[contra], contra_ic),
    )
    stance = cycle.stance_percent
    initial = percent(ic, contra_fo)
    terminal = percent(contra_ic, fo)
    return {
        "stride_time": stride,
        "step_time": _difference(cycle.end_s, contra_ic),
        "stride_length": stride_length,
        "step_length": step_length,
        "cadence": 120.0 / stride,
        "speed": None if stride_length is None else stride_length / stride,
        "stance": stance,
        "swing": None if stance is None else 100.0 - stance,
        "initial_double_support": initial,
        "terminal_double_support": terminal,
        "double_support": None if initial is None or terminal is None else initial + terminal,
        "single_support": percent(contra_fo, contra_ic),
    }


def mean_sd_n(values: list[float | None]) -> dict[str, float | int | None]:
    """Mean, sample SD (None below two values) and count of the known values."""
    known = np.array([v for v in values if v is not None], dtype=float)
    if known.size == 0:
        return {"mean": None, "sd": None, "n": 0}
    sd = float(np.std(known, ddof=1)) if known.size > 1 else None
    return {"mean": float(np.mean(known)), "sd": sd, "n": int(known.size)}


def spatiotemporal(
    events: Sequence[GaitEvent], time_s: np.ndarray, heel_x: Mapping[str, np.ndarray]
) -> dict[str, Any]:
    """Per side: the parameters of every full cycle and their mean, SD and count.

    ``heel_x[side]`` is the (T,) forward (sagittal x) heel position in metres on ``time_s``.
    Returns ``{"units": …, "r": {"cycles": [...], "mean": {param: {mean, sd, n}}}, "l": …}``.
    """
    cycles = gait_cycles(events, time_s)
    # contiguous once: np.interp copies a strided column at every call
    heel_x = {side: np.ascontiguousarray(x, dtype=float) for side, x in heel_x.items()}
    event_times = _event_times(events)
    out: dict[str, Any] = {"units": dict(PARAMETERS)}
    for side in SIDES:
        rows = [cycle_parameters(c, event_times, time_s, heel_x) for c in cycles[side]]
        out[side] = {
            "cycles": [
                {"start_s": c.start_s, "end_s": c.end_s, **row}
                for c, row in zip(cycles[side], rows, strict=True)
            ],
            "mean": {p: mean_sd_n([row[p] for row in rows]) for p in PARAMETERS},
        }
    return out
