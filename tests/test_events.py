"""Gait events: the C3D EVENT group, force-plate thresholds, Zeni et al. (2008), source choice.

References: the events Vicon Nexus (and Qualisys, Motion Analysis) stored in the shared C3D
files and the counts in their PROVENANCE tables; analytic force and marker signals whose
events are known in closed form.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.config import Settings, load_config, load_settings
from pipeline.errors import ConfigError, TrialError
from pipeline.io.c3d import C3DFile, read_c3d
from pipeline.model.trial import FootLoad, ForcePlate, GaitEvent, LabAxes
from pipeline.stages.events import (
    FOOT_OFF,
    FOOT_STRIKE,
    SAME_EVENT_S,
    alternating,
    choose_events,
    contact_events,
    file_events,
    loaded_intervals,
    plate_events,
    stance_flags,
    zeni_events,
)
from pipeline.stages.forceplates import PlateContact

EVENTS_CONFIG = load_settings().events
PIG_WALKS = ("PiG_Motion-FlatFoot-Full", "PiG_Motion-FlatFoot-Hole", "PiG_Motion3_FF")


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _synthetic_c3d(event_group: dict | None, rate: float = 100.0, first: int = 0, n: int = 200):
    """A C3DFile with no points of interest, only an EVENT group and a frame clock."""
    parameters = {} if event_group is None else {"EVENT": event_group}
    return C3DFile(
        path=Path("synthetic.c3d"),
        point_rate_hz=rate,
        first_frame=first,
        labels=[],
        points=np.zeros((n, 0, 3)),
        point_units="mm",
        analog_rate_hz=0.0,
        analog_labels=[],
        analogs=np.zeros((0, 0)),
        analog_units=[],
        parameters=parameters,
    )


def _markers_m(c3d: C3DFile) -> dict[str, np.ndarray]:
    """Points by their label, in metres (the PiG files use the canonical labels)."""
    return {label: c3d.points[:, i] * c3d.point_scale_m for i, label in enumerate(c3d.labels)}


def _pelvis_axes(
    markers: dict[str, np.ndarray],
    vertical: tuple[float, float, float] = (0.0, 0.0, 1.0),  # Z up in these Vicon files
    asis: tuple[str, str] = ("LASI", "RASI"),
    back: tuple[str, ...] = ("LPSI", "RPSI"),
) -> LabAxes:
    """Forward = horizontal mean of (mid-ASIS − mid-PSIS or sacrum)."""
    vertical = np.asarray(vertical, dtype=float)
    front = np.mean([markers[name] for name in asis], axis=0)
    rear = np.mean([markers[name] for name in back], axis=0)
    direction = np.nanmean(front - rear, axis=0)
    direction -= (direction @ vertical) * vertical
    return LabAxes(vertical=vertical, forward=direction / np.linalg.norm(direction))


def _match(reference: list[GaitEvent], detected: list[GaitEvent], max_s: float = 0.25):
    """Signed errors (s) from each reference event to the nearest detected one of the same side
    and kind (within ``max_s``), and the reference events left unmatched."""
    errors, unmatched = [], []
    for ref in reference:
        same = [d.time_s - ref.time_s for d in detected if (d.side, d.kind) == (ref.side, ref.kind)]
        nearest = min(same, key=abs, default=None)
        if nearest is None or abs(nearest) > max_s:
            unmatched.append(ref)
        else:
            errors.append(nearest)
    return np.array(errors), unmatched


def _raw_event_times(c3d: C3DFile) -> np.ndarray:
    """EVENT:TIMES seconds + 60·minutes, read straight from the parameter (test's own parse)."""
    raw = np.asarray(c3d.parameters["EVENT"]["TIMES"], dtype=float)
    pairs = raw.reshape(-1, 2) if raw.ndim == 1 else raw.T
    return pairs[:, 0] * 60 + pairs[:, 1]


# ---------------------------------------------------------------------------------------------
# 1. Events written in the file
# ---------------------------------------------------------------------------------------------

#: File → (EVENT:USED from the PROVENANCE tables, ezc3d's TIMES ndim there).
CORPUS_EVENTS = {
    ("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"): (12, 1),
    ("btkdata", "PiG", "PiG_Motion-FlatFoot-Hole.c3d"): (10, 2),
    ("btkdata", "PiG", "PiG_Motion3_FF.c3d"): (12, 2),
    ("btkdata", "others", "parameterOverflow.c3d"): (6, 2),
    ("c3d_org_samples", "sample_00", "MotionAnalysisCorporation_Walk1.c3d"): (8, 2),
    ("c3d_org_samples", "sample_03", "gait-pig.c3d"): (9, 2),
    ("c3d_org_samples", "sample_09", "PlugInC3D.c3d"): (8, 2),
    ("c3d_org_samples", "sample_09", "VER4C3D.c3d"): (8, 2),
    ("ezc3d_testfiles", "Qualisys.c3d"): (7, 2),
    ("btkdata", "PiG", "PiG_Calibration-FlatFoot-Full.c3d"): (0, 2),
    ("c3d_org_samples", "sample_25", "analogfpscale04.c3d"): (0, 2),
}

_VICON_WORDS = {"Foot Strike": FOOT_STRIKE, "Foot Off": FOOT_OFF, "Left": "l", "Right": "r"}
_CODES = {"LHS": ("l", FOOT_STRIKE), "RHS": ("r", FOOT_STRIKE), "LTO": ("l", FOOT_OFF),
          "RTO": ("r", FOOT_OFF)}  # fmt: skip


def _naive_counts(c3d: C3DFile) -> Counter:
    """(side, kind) counts by a literal reading of the three conventions in the corpus."""
    group = c3d.parameters["EVENT"]
    labels = list(np.atleast_1d(group.get("LABELS", [])))
    contexts = list(np.atleast_1d(group.get("CONTEXTS", [""] * len(labels))))
    counts: Counter = Counter()
    for label, context in zip(labels, contexts, strict=True):
        if label in _CODES:  # Qualisys: code in the label, no contexts
            counts[_CODES[label]] += 1
        elif context in _CODES:  # Motion Analysis: empty label, code in the context
            counts[_CODES[context]] += 1
        else:  # Vicon: event name in the label, side in the context
            counts[(_VICON_WORDS[context], _VICON_WORDS[label])] += 1
    return counts


@pytest.mark.parametrize("parts", list(CORPUS_EVENTS), ids=lambda p: p[-1])
def test_file_events_of_the_corpus(parts):
    """Every event of every shared C3D with an EVENT group is read, on the frame clock."""
    c3d = read_c3d(shared_path(*parts))
    used, times_ndim = CORPUS_EVENTS[parts]
    events, warns = file_events(c3d)
    assert warns == []
    assert len(events) == used
    if used == 0:
        return
    assert np.ndim(c3d.parameters["EVENT"]["TIMES"]) == times_ndim  # the flat-TIMES quirk
    assert Counter((e.side, e.kind) for e in events) == _naive_counts(c3d)
    assert sorted(e.time_s for e in events) == pytest.approx(sorted(_raw_event_times(c3d)))
    assert all(e.source == "file" for e in events)
    # every event falls on a recorded frame (Vicon: frame f at (f − 1) / rate)
    frames = np.array([e.time_s for e in events]) * c3d.point_rate_hz - c3d.first_frame
    assert frames.min() >= -0.5 and frames.max() <= c3d.points.shape[0] - 0.5


def test_every_shared_c3d_with_events_is_covered():
    """No shared C3D with events escapes the table above, and none gives an event warning."""
    root = shared_path()
    with_events = set()
    for path in sorted(root.rglob("*.c3d")):
        try:
            c3d = read_c3d(path)
        except TrialError:  # Eb015si.c3d: SGI byte order, refused by ezc3d
            continue
        used = np.asarray(c3d.parameters.get("EVENT", {}).get("USED", [0])).ravel()
        if used.size and used[0] > 0:
            with_events.add(path.relative_to(root).parts)
            assert file_events(c3d)[1] == [], path.name
    assert with_events == {parts for parts, (used, _) in CORPUS_EVENTS.items() if used}


def test_flat_times_of_flatfoot_full_give_the_vicon_sequence():
    """PiG_Motion-FlatFoot-Full: TIMES comes back flat [min, sec, min, sec, …]; the gait
    sequence must still alternate R strike, L strike, R off, … as in walking."""
    events, _ = file_events(read_c3d(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")))
    sequence = [(e.side, e.kind) for e in events]
    r_fs, l_fs, r_fo, l_fo = (
        ("r", FOOT_STRIKE),
        ("l", FOOT_STRIKE),
        ("r", FOOT_OFF),
        ("l", FOOT_OFF),
    )
    assert sequence[:6] == [r_fs, l_fs, r_fo, r_fs, l_fo, l_fs]
    assert events[0].time_s == pytest.approx(1.53, abs=1e-6)
    assert events[-1].time_s == pytest.approx(4.59, abs=1e-6)


def test_file_events_conventions_and_warnings():
    """Synthetic EVENT groups: spellings, a General event, a time outside the trial, conflicts."""
    group = {
        "USED": np.array([7]),
        "LABELS": ["Foot Strike", "Event", "", "Left Foot Off", "R Foot Off", "LHS", "Foot Off"],
        "CONTEXTS": ["Right", "General", "LHS", "General", "", "Right", "Left"],
        # flat interleaved minutes, seconds; the last at 1 min 30 s, outside the 2 s trial
        "TIMES": np.array([0, 0.5, 0, 0.6, 0, 0.7, 0, 0.8, 0, 0.9, 0, 1.0, 1, 30.0]),
    }
    events, warns = file_events(_synthetic_c3d(group))
    assert [(e.time_s, e.side, e.kind) for e in events] == [
        (0.5, "r", FOOT_STRIKE),
        (0.7, "l", FOOT_STRIKE),
        (0.8, "l", FOOT_OFF),
        (0.9, "r", FOOT_OFF),
    ]
    assert len(warns) == 3
    assert "'Event'" in warns[0] and "General" in warns[0]  # kept in the warnings
    assert "'LHS'" in warns[1] and "'Right'" in warns[1]  # side conflict
    assert "90.000 s" in warns[2] and "outside" in warns[2]


def test_file_events_without_group_or_with_broken_times():
    assert file_events(_synthetic_c3d(None)) == ([], [])
    broken = {"USED": [3], "LABELS": ["LHS"] * 3, "TIMES": np.zeros((2, 1))}
    events, warns = file_events(_synthetic_c3d(broken))
    assert events == [] and len(warns) == 1 and "TIMES" in warns[0]


# ---------------------------------------------------------------------------------------------
# 2. Force-plate events
# ---------------------------------------------------------------------------------------------

RATE = 1000.0


def _half_sine(t: np.ndarray, start: float, duration: float, peak: float) -> np.ndarray:
    inside = (t >= start) & (t <= start + duration)
    return np.where(inside, peak * np.sin(np.pi * (t - start) / duration), 0.0)


def _crossings(start: float, duration: float, peak: float, level: float) -> tuple[float, float]:
    """Analytic times where a half sine rises above and falls below ``level``."""
    offset = duration * np.arcsin(level / peak) / np.pi
    return start + offset, start + duration - offset


def test_loaded_intervals_on_analytic_contacts():
    """Half-sine stances: strike/off within one sample of the analytic 20 N crossings; a 40 ms
    tap is ignored; a bounce 3 ms after the foot off is not a new contact; record edges."""
    t = np.arange(0, 3.0, 1 / RATE)
    fz = (
        _half_sine(t, -0.3, 0.5, 700.0)  # already loaded at the start
        + _half_sine(t, 0.6, 0.6, 650.0)
        + _half_sine(t, 1.5, 0.04, 300.0)  # a tap, shorter than min_contact_s
        + _half_sine(t, 2.2, 0.9, 800.0)  # still loaded at the end
    )
    on, off = _crossings(0.6, 0.6, 650.0, 20.0)
    bounce = (t > off + 0.003) & (t < off + 0.006)
    fz[bounce] = 25.0
    found = loaded_intervals(fz, RATE, EVENTS_CONFIG)
    assert len(found) == 3
    assert found[0][0] is None and abs(t[found[0][1]] - _crossings(-0.3, 0.5, 700, 20)[1]) <= 1e-3
    assert abs(t[found[1][0]] - on) <= 1 / RATE and abs(t[found[1][1]] - off) <= 1 / RATE
    assert abs(t[found[2][0]] - _crossings(2.2, 0.9, 800, 20)[0]) <= 1 / RATE
    assert found[2][1] is None


def test_loaded_intervals_flicker_at_impact():
    """Force crossing 20 N several times within a few ms at impact (as on plate 2 of
    PiG_Motion-FlatFoot-Hole) is one contact from the first crossing, not a dropped tap."""
    t = np.arange(0, 1.5, 1 / RATE)
    fz = _half_sine(t, 0.4, 0.7, 600.0)
    fz[(t >= 0.4) & (t < 0.41)] = np.tile([25.0, 10.0, 25.0, 12.0, 16.0], 2)
    found = loaded_intervals(fz, RATE, EVENTS_CONFIG)
    assert len(found) == 1
    assert t[found[0][0]] == pytest.approx(0.4)
    assert t[found[0][1]] == pytest.approx(_crossings(0.4, 0.7, 600.0, 20.0)[1], abs=1 / RATE)


def test_loaded_intervals_hysteresis_and_gaps():
    """A dip to the 15–20 N band mid-stance ends the contact (first sample below 20 N) but
    does not re-arm a strike; 30 ms unloaded (< min_unloaded_s) is not enough either; NaN
    samples inside a contact leave its foot off unknown."""
    t = np.arange(0, 2.0, 1 / RATE)
    fz = np.zeros_like(t)
    fz[(t >= 0.2) & (t < 0.5)] = 400.0
    fz[(t >= 0.5) & (t < 0.52)] = 17.0  # band: below threshold, above threshold − hysteresis
    fz[(t >= 0.52) & (t < 0.7)] = 400.0
    fz[(t >= 0.73) & (t < 0.9)] = 400.0  # after 30 ms unloaded only
    fz[(t >= 1.2) & (t < 1.6)] = 400.0
    fz[(t >= 1.4) & (t < 1.45)] = np.nan
    found = loaded_intervals(fz, RATE, EVENTS_CONFIG)
    assert [(t[a] if a is not None else None, t[b] if b is not None else None) for a, b in found] \
        == [(pytest.approx(0.2), pytest.approx(0.5)), (pytest.approx(1.2), None)]  # fmt: skip


def _read_pig_with_contacts(stem: str):
    from pipeline.stages import forceplates

    c3d = read_c3d(shared_path("btkdata", "PiG", f"{stem}.c3d"))
    markers = _markers_m(c3d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plates, _ = forceplates.plates_from_c3d(c3d, load_settings().forceplates)
        found = forceplates.contacts(
            plates,
            markers,
            c3d.time_s,
            np.array([0.0, 0.0, 1.0]),
            load_settings().forceplates,
            {"r": ["RHEE", "RTOE", "RANK"], "l": ["LHEE", "LTOE", "LANK"]},
        )
    return c3d, plates, found


@pytest.mark.parametrize(
    ("stem", "tolerance_frames", "n_assigned"),
    [
        ("PiG_Motion-FlatFoot-Full", 2.0, 4),
        # Vicon put the right foot off 2.5 frames before the 20 N crossing (its force is
        # still 85 N at 9.02 s): the file event is not a plate threshold there.
        ("PiG_Motion3_FF", 3.0, 6),
    ],
)
def test_plate_events_agree_with_vicon_events(stem, tolerance_frames, n_assigned):
    """Every plate contact assigned to a foot (valid or not, to test the timing on all of
    them), then the valid ones only as the pipeline uses them, against the file's events."""
    c3d, plates, found = _read_pig_with_contacts(stem)
    reference, _ = file_events(c3d)
    assigned = [dataclasses.replace(c, valid=True) for c in found if c.side is not None]
    detected = plate_events(assigned, plates, EVENTS_CONFIG, c3d.time_s)
    assert len(detected) == n_assigned
    errors, unmatched = _match(detected, reference)  # each plate event to its file event
    assert unmatched == []
    assert np.max(np.abs(errors)) * c3d.point_rate_hz <= tolerance_frames

    used = plate_events(found, plates, EVENTS_CONFIG, c3d.time_s)
    assert 0 < len(used) <= len(detected)
    assert set(used) <= set(detected)


def test_plate_events_on_flatfoot_hole_and_a_heel_landing_off_the_plate():
    """PiG_Motion-FlatFoot-Hole: plate 2 (lab x 0–0.5 m) is loaded from 2.801 s, 8 frames after
    the file's right foot strike (2.72 s), because the right heel landed 0.19 m beyond the plate
    edge and only the forefoot is on the plate. The other three plate events agree within 2
    frames, and the contact is not valid for the plate module, so the pipeline's plate events
    leave that strike out."""
    c3d, plates, found = _read_pig_with_contacts("PiG_Motion-FlatFoot-Hole")
    reference, _ = file_events(c3d)
    on_plate_1 = [dataclasses.replace(c, side="r", valid=True) for c in found if c.plate == 1]
    on_plate_0 = [dataclasses.replace(c, valid=True) for c in found if c.plate == 0]
    detected = plate_events(on_plate_0 + on_plate_1, plates, EVENTS_CONFIG, c3d.time_s)
    errors, unmatched = _match(detected, reference)
    frames = errors * c3d.point_rate_hz
    late_strike = [e for e in detected if (e.side, e.kind) == ("r", FOOT_STRIKE)]
    assert len(detected) == 4 and unmatched == [] and len(late_strike) == 1
    assert late_strike[0].time_s == pytest.approx(2.801, abs=1e-3)
    assert np.sort(np.abs(frames))[:3].max() <= 2.0 and np.abs(frames).max() > 5.0
    strike_frame = round((2.72 - c3d.time_s[0]) * c3d.point_rate_hz)
    heel_x = _markers_m(c3d)["RHEE"][strike_frame, 0]
    assert heel_x > plates[1].corners_m[:, 0].max() + 0.1
    used = plate_events(found, plates, EVENTS_CONFIG, c3d.time_s)
    assert all(e.time_s != late_strike[0].time_s for e in used)


@pytest.mark.parametrize(
    ("parts", "tolerance_frames"),
    [
        (("c3d_org_samples", "sample_00", "MotionAnalysisCorporation_Walk1.c3d"), 2.0),
        (("c3d_org_samples", "sample_09", "PlugInC3D.c3d"), 2.0),
        # Qualisys' own foot offs come up to 23 ms (4.6 frames at 200 Hz) after the 20 N
        # crossing: they are not plate thresholds; the strikes agree within 2 frames.
        (("ezc3d_testfiles", "Qualisys.c3d"), 5.0),
    ],
    ids=lambda p: p[-1] if isinstance(p, tuple) else str(p),
)
def test_plate_events_other_vendors(parts, tolerance_frames):
    """Through the whole chain (marker set, plates, contacts): every valid contact's events
    match the file's events of the same foot."""
    from pipeline.model import markersets
    from pipeline.stages import forceplates

    c3d = read_c3d(shared_path(*parts))
    labels, _ = markersets.clean_labels(c3d.labels)
    points = c3d.points * c3d.point_scale_m
    kept, _ = markersets.resolve_duplicates(labels, points)
    labels = [labels[i] for i in kept]
    markerset = markersets.detect_markerset(labels, "auto")
    markers, _ = markersets.canonical_markers(labels, points[:, kept], markerset)
    config = load_settings().forceplates
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plates, _ = forceplates.plates_from_c3d(c3d, config)
        vertical = np.array([0.0, 0.0, 1.0])
        feet = {side: list(names) for side, names in markerset.foot_markers.items()}
        found = forceplates.contacts(plates, markers, c3d.time_s, vertical, config, feet)
    detected = plate_events(found, plates, EVENTS_CONFIG, c3d.time_s, vertical)
    errors, unmatched = _match(detected, file_events(c3d)[0])
    assert len(detected) == 4 and unmatched == []
    assert np.max(np.abs(errors)) * c3d.point_rate_hz <= tolerance_frames


def test_plate_events_match_vicon_at_analog_precision_on_gait_pig():
    """gait-pig.c3d: Vicon wrote its events at analog precision (800 Hz, e.g. 1.03625 s) from
    the plates; ours fall within one analog sample — the plate clock t0 + i / rate is right."""
    from pipeline.stages import forceplates

    c3d = read_c3d(shared_path("c3d_org_samples", "sample_03", "gait-pig.c3d"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plates, _ = forceplates.plates_from_c3d(c3d, load_settings().forceplates)
    reference, _ = file_events(c3d)
    detected = []
    for plate in plates:
        fz = plate.force_N[:, 2]
        t = c3d.time_s[0] + np.arange(fz.size) / plate.rate_hz
        for on, off in loaded_intervals(fz, plate.rate_hz, EVENTS_CONFIG):
            # the side from the file event at the strike (this test is about timing)
            side = min(reference, key=lambda e: abs(e.time_s - t[on])).side
            detected += [GaitEvent(t[on], side, FOOT_STRIKE, "plate")]
            detected += [GaitEvent(t[off], side, FOOT_OFF, "plate")]
    errors, unmatched = _match(detected, reference)
    assert len(detected) == 4 and unmatched == []
    assert np.max(np.abs(errors)) <= 1.0 / c3d.analog_rate_hz + 1e-6


def test_plate_events_edges_validity_and_fallback():
    """A contact loaded from the first sample gives only its foot off; invalid contacts and
    contacts without a side give nothing; without frame times the contact times are used."""
    t = np.arange(0, 2.0, 1 / RATE)
    fz = _half_sine(t, -0.2, 0.6, 600.0) + _half_sine(t, 1.0, 0.6, 600.0)
    force = np.column_stack([np.zeros_like(fz), np.zeros_like(fz), fz])
    plate = ForcePlate(0, 2, np.zeros((4, 3)), RATE, force, force * np.nan, force * 0)
    frames = 0.5 + np.arange(0, 200) / 100.0  # the trial clock starts at 0.5 s
    contacts = [
        PlateContact(0, "l", 0.5, 0.5 + _crossings(-0.2, 0.6, 600, 20)[1], True),
        PlateContact(0, "r", 1.5, 2.1, True),
        PlateContact(0, "r", 1.5, 2.1, False, "both feet on the plate"),
        PlateContact(0, None, 1.5, 2.1, False, "no foot on the plate"),
    ]
    events = plate_events(contacts, [plate], EVENTS_CONFIG, frames)
    assert [(e.side, e.kind) for e in events] == [("l", FOOT_OFF), ("r", FOOT_STRIKE),
                                                  ("r", FOOT_OFF)]  # fmt: skip
    expected = 0.5 + np.array([_crossings(-0.2, 0.6, 600, 20)[1], *_crossings(1.0, 0.6, 600, 20)])
    assert [e.time_s for e in events] == pytest.approx(expected, abs=1.5 / RATE)
    fallback = plate_events(contacts[1:2], [plate], EVENTS_CONFIG)
    assert [e.time_s for e in fallback] == [1.5, 2.1]


def test_contact_events_from_foot_loads_y_up():
    """Per-foot loads at the point rate with Y up (OpenSim), NaN in swing as FootLoad has."""
    t = np.arange(0, 2.0, 1 / 100.0)
    fz = _half_sine(t, 0.3, 0.7, 700.0)
    force = np.column_stack([0.1 * fz, fz, np.zeros_like(fz)])
    force[fz < 20.0] = np.nan
    load = FootLoad(force, force * 0, force * 0, np.isfinite(force[:, 1]), "mot")
    events = contact_events({"r": load}, t, EVENTS_CONFIG)
    assert contact_events({"r": load}, t, EVENTS_CONFIG, np.array([0.0, 1.0, 0.0])) == events
    assert contact_events({"r": load}, t, EVENTS_CONFIG, np.array([0.0, 0.0, 1.0])) == []
    on, off = _crossings(0.3, 0.7, 700.0, 20.0)
    assert [(e.side, e.kind) for e in events] == [("r", FOOT_STRIKE), ("r", FOOT_OFF)]
    assert events[0].time_s == pytest.approx(on, abs=0.01)
    assert events[1].time_s == pytest.approx(off, abs=0.01)


# ---------------------------------------------------------------------------------------------
# 3. Zeni et al. (2008)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("stem", PIG_WALKS)
def test_zeni_events_against_vicon_events(stem):
    """Mean |error| ≤ 2 frames, max ≤ 5 frames; the only file events not found lie within
    0.1 s of the record's ends, where an extremum cannot be confirmed; events found that the
    file does not list lie one stride (±15 %) beyond the file's events of that foot."""
    c3d = read_c3d(shared_path("btkdata", "PiG", f"{stem}.c3d"))
    markers = _markers_m(c3d)
    reference, _ = file_events(c3d)
    detected = zeni_events(markers, c3d.time_s, _pelvis_axes(markers), None, EVENTS_CONFIG)
    errors, unmatched = _match(reference, detected)
    frames = np.abs(errors) * c3d.point_rate_hz
    assert len(errors) >= len(reference) - 2
    assert frames.mean() <= 2.0 and frames.max() <= 5.0
    for event in unmatched:
        assert min(event.time_s - c3d.time_s[0], c3d.time_s[-1] - event.time_s) <= 0.1
    _, extra = _match(detected, reference)
    for event in extra:
        same = sorted(e.time_s for e in reference if (e.side, e.kind) == (event.side, event.kind))
        stride = np.median(np.diff(same))
        gap = min(abs(event.time_s - same[0]), abs(event.time_s - same[-1]))
        assert abs(gap - stride) <= 0.15 * stride


def test_zeni_on_the_opensim_treadmill_trial_against_its_force_record():
    """subject01_walk1 (treadmill, 60 Hz, Y up; the pelvis does not travel): Zeni's events
    against the 20 N crossings of the per-foot vertical GRF of the .mot (600 Hz): within 2
    frames; only an event in the last 0.1 s of the record (not confirmable) is missed."""
    from pipeline.io.mot import read_mot
    from pipeline.io.trc import read_trc

    trc = read_trc(shared_path("opensim_gait2354", "subject01_walk1.trc"))
    grf, _ = read_mot(shared_path("opensim_gait2354", "subject01_walk1_grf.mot"))
    markers = {label: trc.points[:, i] * trc.point_scale_m for i, label in enumerate(trc.labels)}
    axes = _pelvis_axes(markers, (0.0, 1.0, 0.0), ("L.ASIS", "R.ASIS"), ("V.Sacral",))
    feet = {"r": ("R.Heel", "R.Toe.Tip"), "l": ("L.Heel", "L.Toe.Tip")}
    detected = zeni_events(markers, trc.time_s, axes, feet, pelvis=(("V.Sacral",),))

    t = grf["time"].to_numpy()
    rate = 1.0 / np.median(np.diff(t))
    reference = []
    for side, column in (("r", "ground_force_vy"), ("l", "1_ground_force_vy")):
        for on, off in loaded_intervals(grf[column].to_numpy(), rate, EVENTS_CONFIG):
            reference += [GaitEvent(float(t[i]), side, kind, "mot") for i, kind in
                          ((on, FOOT_STRIKE), (off, FOOT_OFF)) if i is not None]  # fmt: skip
    assert len(reference) >= 7
    errors, unmatched = _match(reference, detected)
    assert all(min(e.time_s, trc.time_s[-1] - e.time_s) <= 0.1 for e in unmatched)
    assert len(errors) >= len(reference) - 1
    assert np.max(np.abs(errors)) * trc.rate_hz <= 2.0


@pytest.mark.parametrize("stem", ["PiG_Calibration-FlatFoot-Full", "PiG_Calibration3_FF"])
def test_zeni_finds_nothing_in_static_trials(stem):
    """Standing still: the feet sway by millimetres about the pelvis, no step is taken."""
    c3d = read_c3d(shared_path("btkdata", "PiG", f"{stem}.c3d"))
    markers = _markers_m(c3d)
    assert zeni_events(markers, c3d.time_s, _pelvis_axes(markers)) == []


def test_zeni_unrefined_strikes_come_early():
    """Zeni's heel maximum, before the landing refinement, precedes the file's strikes (the
    heel slows to the pelvis speed before it lands): every strike early or within a frame,
    on average by more than 2 frames — the reason for the refinement."""
    strike_errors = []
    for stem in PIG_WALKS:
        c3d = read_c3d(shared_path("btkdata", "PiG", f"{stem}.c3d"))
        markers = _markers_m(c3d)
        config = dataclasses.replace(EVENTS_CONFIG, zeni_refine_strike=False)
        detected = zeni_events(markers, c3d.time_s, _pelvis_axes(markers), None, config)
        reference = [e for e in file_events(c3d)[0] if e.kind == FOOT_STRIKE]
        errors, _ = _match(reference, detected)
        strike_errors += list(errors * c3d.point_rate_hz)
    assert max(strike_errors) <= 1.0 and np.mean(strike_errors) < -2.0


def test_zeni_needs_the_walking_direction():
    """PiG_Motion3_FF walks along +Y: with lab +X as 'forward' the method finds garbage."""
    c3d = read_c3d(shared_path("btkdata", "PiG", "PiG_Motion3_FF.c3d"))
    markers = _markers_m(c3d)
    reference, _ = file_events(c3d)
    wrong = LabAxes(vertical=np.array([0.0, 0.0, 1.0]), forward=np.array([1.0, 0.0, 0.0]))
    errors, unmatched = _match(reference, zeni_events(markers, c3d.time_s, wrong))
    assert len(unmatched) > 2 or np.mean(np.abs(errors)) * c3d.point_rate_hz > 2.0


def _treadmill(rate: float = 120.0, duration: float = 4.0, period: float = 1.1):
    """Treadmill walking along lab −X with Y up: pelvis fixed; heel and toe swing as sines.

    Heel x (forward) = 0.3 sin(2π t / P): maxima at P/4 + kP. Toe forward = 0.25 sin(2π (t − 0.35
    P) / P) + 0.1: minima at 0.35 P + 3P/4 + kP. Heel height has a dip (its landing) 0.04 s after
    each maximum.
    """
    t = np.arange(0, duration, 1 / rate)
    forward, up = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    heel_x = 0.3 * np.sin(2 * np.pi * t / period)
    toe_x = 0.25 * np.sin(2 * np.pi * (t - 0.35 * period) / period) + 0.1
    phase = (t - period / 4 - 0.04) % period
    phase = np.minimum(phase, period - phase)
    heel_h = 0.03 + 0.5 * phase**2  # a parabola with its minimum at the landing
    pelvis = np.tile([0.2, 1.0, 0.1], (t.size, 1))
    markers = {
        "SACR": pelvis,
        "RHEE": pelvis + np.outer(heel_x, forward) + np.outer(heel_h - 1.0, up),
        "RTOE": pelvis + np.outer(toe_x, forward) + np.outer(0.02 - 1.0, up),
    }
    axes = LabAxes(vertical=up, forward=forward)
    strikes = period / 4 + period * np.arange(4)
    offs = 1.1 * period + period * np.arange(3)  # the minimum at 0.1 P is cut by the start
    return t, markers, axes, strikes[strikes < duration], offs[offs < duration]


def test_zeni_on_analytic_treadmill_walk():
    """Extrema at their analytic times (one sample); the landing refinement moves strikes 40 ms."""
    t, markers, axes, strikes, offs = _treadmill()
    config = dataclasses.replace(EVENTS_CONFIG, zeni_refine_strike=False, zeni_lowpass_hz=0)
    events = zeni_events(markers, t, axes, None, config)
    found_strikes = [e.time_s for e in events if e.kind == FOOT_STRIKE]
    found_offs = [e.time_s for e in events if e.kind == FOOT_OFF]
    assert all(e.side == "r" and e.source == "zeni" for e in events)  # no left-foot markers
    assert found_strikes == pytest.approx(strikes, abs=1 / 120)
    assert found_offs == pytest.approx(offs, abs=1 / 120)
    refined = zeni_events(
        markers, t, axes, None, dataclasses.replace(config, zeni_refine_strike=True)
    )
    refined_strikes = [e.time_s for e in refined if e.kind == FOOT_STRIKE]
    assert refined_strikes == pytest.approx(strikes + 0.04, abs=1 / 120)


def test_zeni_ignores_extrema_cut_by_edges_and_gaps():
    """An extremum inside a marker gap, or a record starting at an extremum, gives no event."""
    t, markers, axes, strikes, _ = _treadmill()
    markers = {name: xyz.copy() for name, xyz in markers.items()}
    around = (t > strikes[1] - 0.05) & (t < strikes[1] + 0.05)
    markers["RHEE"][around] = np.nan
    start = int(np.argmin(np.abs(t - strikes[0])))
    clipped = {name: xyz[start:] for name, xyz in markers.items()}
    config = dataclasses.replace(EVENTS_CONFIG, zeni_refine_strike=False)
    found = [e.time_s for e in zeni_events(clipped, t[start:], axes, None, config)
             if e.kind == FOOT_STRIKE]  # fmt: skip
    assert found == pytest.approx(strikes[2:], abs=1 / 120)


def test_zeni_pelvis_fallback_to_psis_midpoint_and_no_pelvis():
    t, markers, axes, strikes, _ = _treadmill()
    sacrum = markers.pop("SACR")
    side = np.array([0.0, 0.0, 0.05])
    psis = {"LPSI": sacrum + side, "RPSI": sacrum - side}
    config = dataclasses.replace(EVENTS_CONFIG, zeni_refine_strike=False)
    found = zeni_events({**markers, **psis}, t, axes, None, config)
    assert [e.time_s for e in found if e.kind == FOOT_STRIKE] == pytest.approx(strikes, abs=1 / 120)
    assert zeni_events(markers, t, axes, None, config) == []


# ---------------------------------------------------------------------------------------------
# 4. Choosing between sources
# ---------------------------------------------------------------------------------------------


def _ev(t: float, side: str, kind: str, source: str) -> GaitEvent:
    return GaitEvent(t, side, kind, source)


def test_choose_events_order_and_fill():
    plate = [_ev(2.551, "r", FOOT_STRIKE, "plate"), _ev(3.145, "r", FOOT_OFF, "plate")]
    file = [
        _ev(1.53, "r", FOOT_STRIKE, "file"),
        _ev(2.54, "r", FOOT_STRIKE, "file"),
        _ev(3.14, "r", FOOT_OFF, "file"),
        _ev(2.02, "l", FOOT_STRIKE, "file"),
    ]
    zeni = [_ev(3.57, "r", FOOT_STRIKE, "zeni"), _ev(2.03, "l", FOOT_STRIKE, "zeni"),
            _ev(2.65, "l", FOOT_OFF, "zeni")]  # fmt: skip
    by_source = {"plate": plate, "file": file, "zeni": zeni}
    chosen = choose_events(by_source, ["plate", "file", "zeni"])
    assert chosen == sorted(
        [plate[0], plate[1], file[0], file[3], zeni[0], zeni[2]],
        key=lambda e: (e.time_s, e.side, e.kind),
    )
    primary_only = choose_events(by_source, ["plate", "file", "zeni"], fill=False)
    assert set(primary_only) == {*plate, file[3]}  # right from the plates, left from the file
    assert set(choose_events(by_source, ["zeni"])) == set(zeni)
    assert choose_events(by_source, []) == []
    with pytest.raises(ConfigError, match="forceplate"):
        choose_events(by_source, ["forceplate", "file"])


_events = st.lists(
    st.builds(
        _ev,
        st.floats(0, 10, allow_nan=False),
        st.sampled_from(["r", "l"]),
        st.sampled_from([FOOT_STRIKE, FOOT_OFF]),
        st.just("x"),
    ),
    max_size=8,
)


@settings(max_examples=200, deadline=None)
@given(plate=_events, file=_events, zeni=_events)
def test_choose_events_never_drops_a_file_event_silently(plate, file, zeni):
    """Each file event is used, or a higher-ranked event of its side and kind is within
    SAME_EVENT_S of it (the same event, timed by the better source)."""
    by_source = {
        "plate": [dataclasses.replace(e, source="plate") for e in plate],
        "file": [dataclasses.replace(e, source="file") for e in file],
        "zeni": [dataclasses.replace(e, source="zeni") for e in zeni],
    }
    chosen = choose_events(by_source, ["plate", "file", "zeni"])
    for event in by_source["file"]:
        assert event in chosen or any(
            (c.side, c.kind, c.source) == (event.side, event.kind, "plate")
            and abs(c.time_s - event.time_s) < SAME_EVENT_S
            for c in chosen
        )
    assert all(e in chosen for e in by_source["plate"])


# ---------------------------------------------------------------------------------------------
# The sequence of the events used (METHODS §16)
# ---------------------------------------------------------------------------------------------


def test_a_double_foot_off_is_dropped_and_listed():
    """Analytic sequence: right strikes at 0.0, 1.0, 2.0 s, foot offs at 0.6 and 1.6 s, and an
    injected foot off at 0.3 s (a tap's) from the top-ranked source: the one at 60 % of its
    cycle is kept, the injected one dropped with its reason; the left side, alternating,
    is untouched."""
    right = [_ev(0.0, "r", FOOT_STRIKE, "file"), _ev(0.3, "r", FOOT_OFF, "plate"),
             _ev(0.6, "r", FOOT_OFF, "file"), _ev(1.0, "r", FOOT_STRIKE, "file"),
             _ev(1.6, "r", FOOT_OFF, "file"), _ev(2.0, "r", FOOT_STRIKE, "file")]  # fmt: skip
    left = [_ev(0.5, "l", FOOT_STRIKE, "file"), _ev(1.1, "l", FOOT_OFF, "file")]
    kept, dropped = alternating(right + left, ["plate", "file", "zeni"])
    assert [(e, why.split(":")[0]) for e, why in dropped] == [
        (right[1], "right foot off at 0.300 s (plate) dropped")
    ]
    assert "second right foot off" in dropped[0][1] and "kept 0.600 s" in dropped[0][1]
    assert kept == sorted([e for e in right if e is not right[1]] + left, key=lambda e: e.time_s)
    for side in "rl":
        kinds = [e.kind for e in kept if e.side == side]
        assert all(a != b for a, b in itertools.pairwise(kinds))


def test_at_the_record_edge_the_ranked_source_wins():
    """Two strikes before the first foot off (no foot off before them to time against): the
    strike of the source ranked first is kept."""
    events = [_ev(0.10, "l", FOOT_STRIKE, "zeni"), _ev(0.40, "l", FOOT_STRIKE, "file"),
              _ev(1.00, "l", FOOT_OFF, "file")]  # fmt: skip
    kept, dropped = alternating(events, ["plate", "file", "zeni"])
    assert kept == events[1:] and [e for e, _ in dropped] == [events[0]]


@settings(max_examples=200, deadline=None)
@given(events=_events)
def test_events_used_always_alternate(events):
    """Whatever the input, each side's kept events alternate, and every event is either kept
    or dropped with a reason."""
    kept, dropped = alternating(events, ["x"])
    for side in "rl":
        kinds = [e.kind for e in kept if e.side == side]
        assert all(a != b for a, b in itertools.pairwise(kinds))
    assert sorted(map(id, kept + [e for e, _ in dropped])) == sorted(map(id, events))


def test_stance_outside_its_normal_share_is_flagged_not_dropped():
    """A cycle of 1 s with its foot off at 0.85 s (85 %, toe walking or crouch) is flagged;
    one at 0.62 s is not."""
    events = [_ev(0.0, "r", FOOT_STRIKE, "file"), _ev(0.85, "r", FOOT_OFF, "file"),
              _ev(1.0, "r", FOOT_STRIKE, "file"), _ev(1.62, "r", FOOT_OFF, "file"),
              _ev(2.0, "r", FOOT_STRIKE, "file")]  # fmt: skip
    (note,) = stance_flags(events)
    assert "right cycle 0.000-1.000 s" in note and "85 %" in note and "flagged" in note
    assert alternating(events, ["file"])[1] == []


def test_an_injected_file_foot_off_is_dropped_in_ingestion(monkeypatch):
    """Vicon reference (PiG_Motion-FlatFoot-Full's events): a right Foot Off added at 2.80 s,
    mid-stance between the strike at 2.54 s and the foot off at 3.14 s, is dropped from the
    events used and listed in the quality log; the lab's own events stay."""
    from pipeline.stages import ingest

    path = shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")
    original = read_c3d(path)
    group = dict(original.parameters["EVENT"])
    group["USED"] = np.array([13])
    group["LABELS"] = [*group["LABELS"], "Foot Off"]
    group["CONTEXTS"] = [*group["CONTEXTS"], "Right"]
    group["TIMES"] = np.concatenate([np.asarray(group["TIMES"]), [0.0, 2.80]])
    injected = dataclasses.replace(original, parameters={**original.parameters, "EVENT": group})
    monkeypatch.setattr(ingest, "read_c3d", lambda p: injected)
    trial = ingest.load_trial(path, Settings.from_config(load_config()), path.parent)
    assert any(e.source == "file" and abs(e.time_s - 2.80) < 1e-6 for e in trial.events)
    assert not any(abs(e.time_s - 2.80) < 1e-6 for e in trial.events_used)
    (entry,) = trial.quality.of_kind("event_sequence")
    assert (entry["side"], entry["event"], entry["source"]) == ("r", FOOT_OFF, "file")
    assert entry["time_s"] == pytest.approx(2.80)
    for side in "rl":
        kinds = [e.kind for e in trial.events_used if e.side == side]
        assert all(a != b for a, b in itertools.pairwise(kinds))


def test_one_contact_rule_for_events_and_plate_stretches():
    """Convention (issue 19 item 3): the events' hysteresis contacts and the plates' COP
    stretches are the one function :func:`pipeline.model.contacts.loaded_stretches`."""
    from pipeline.model import contacts
    from pipeline.stages import events, forceplates

    assert events.loaded_stretches is contacts.loaded_stretches
    assert forceplates.loaded_stretches is contacts.loaded_stretches


def test_without_hysteresis_the_contacts_are_the_runs_above_the_threshold():
    """Analytic: a force record built from known runs above 20 N (a 3-sample blip inside, a
    run cut by each edge, one of exactly the minimum length) gives those runs of at least the
    minimum length, the cut ones whatever their length, with None for the cut ends."""
    from pipeline.model.contacts import loaded_stretches

    rate = 1000.0
    fz = np.zeros(400)
    for a, b in ((0, 5), (50, 53), (100, 120), (200, 300), (390, 400)):
        fz[a:b] = 100.0
    found = loaded_stretches(fz, rate, threshold_N=20.0, min_contact_s=0.02)
    assert found == [(None, 5), (100, 120), (200, 300), (390, None)]


@pytest.mark.parametrize(
    "mask, runs",
    [
        ([], []),
        ([0], []),
        ([1], [(0, 0)]),
        ([1, 1, 1], [(0, 2)]),
        ([0, 1, 1, 0, 1], [(1, 2), (4, 4)]),
        ([1, 0, 0, 1, 1, 0], [(0, 0), (3, 4)]),
    ],
)
def test_true_runs_of_hand_made_masks(mask, runs):
    """Analytic: the runs of True of a hand-written mask, first and last index inclusive, a
    run touching either end closed there."""
    from pipeline.model.contacts import true_runs

    assert true_runs(np.array(mask, dtype=bool)) == runs


def test_frames_between_is_the_mask_of_the_times():
    """Analytic: on increasing frame times, the slice of :func:`frames_between` selects exactly
    the frames the comparisons ``start ≤ t ≤ stop`` (``t < stop``) select, bounds on a frame,
    between frames, outside the record and reversed; :func:`first_between` is the first time
    strictly inside."""
    from pipeline.model.contacts import first_between, frames_between

    t = np.arange(50) / 10.0
    for start, stop in [(1.0, 2.0), (1.05, 2.05), (-np.inf, 0.3), (4.5, np.inf), (3.0, 1.0)]:
        for before_stop in (False, True):
            mask = (t >= start) & ((t < stop) if before_stop else (t <= stop))
            index = np.arange(t.size)[frames_between(t, start, stop, before_stop=before_stop)]
            assert np.array_equal(index, np.flatnonzero(mask))
    times = [0.5, 1.0, 1.5]
    assert first_between(times, 0.5, 1.5) == 1.0
    assert first_between(times, 1.0, 1.5) is None
    assert first_between(times, -1.0, 0.5) is None
    assert first_between(times, 1.5, 9.0) is None
