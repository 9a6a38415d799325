"""Ingestion: one trial's files → a :class:`~pipeline.model.trial.Trial` (DESIGN §1, issue 2).

C3D trials: labels cleaned and mapped to canonical names through the marker-set files, points to
metres, gaps filled up to ``[ingest] max_gap_s`` (longer gaps stay NaN and are reported), lab
axes from the pelvis, force plates computed from their analog channels and assigned to the
feet, events from the file, the plates and the markers (Zeni et al. 2008), subject values with
their sources. OpenSim trials: ``.trc`` markers with the ``.mot`` ground reaction forces of the
same stem (or ``<stem>_grf.mot``), already given per foot.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..batch.sessions import is_static_name
from ..config import (
    EventsSettings,
    ForceplatesSettings,
    IngestSettings,
    Settings,
    SubjectSettings,
    load_settings,
)
from ..errors import TrialError
from ..io.c3d import C3DFile, read_c3d
from ..model import axes as lab_axes_mod
from ..model import markersets, subject
from ..model.trial import FootLoad, ForcePlate, GaitEvent, LabAxes, QualityLog, Sourced, Trial
from . import events as events_mod
from . import forceplates, gaps, subject_measure

#: The marker set of a trial whose labels match no known set: no canonical markers.
UNKNOWN_MARKERSET = markersets.MarkerSet("unknown", "no known marker set", {}, {}, {}, {})


def _markers_in_metres(
    labels: list[str], points_m: np.ndarray, markerset_name: str, quality: QualityLog, name: str
) -> tuple[dict[str, np.ndarray], dict[str, str], markersets.MarkerSet]:
    """Clean labels, resolve duplicates, map to canonical names (``markerset_name``: the
    ``[ingest] markerset``); log every choice."""
    cleaned, notes = markersets.clean_labels(labels)
    for note in notes:
        quality.add("labels", note)
    kept, notes = markersets.resolve_duplicates(cleaned, points_m)
    for note in notes:
        quality.add("duplicate_label", note)
    cleaned = [cleaned[i] for i in kept]
    points_m = points_m[:, kept]
    try:
        markerset = markersets.detect_markerset(cleaned, markerset_name, name)
    except TrialError as err:
        # Plates and events can still be read; later stages say they have no markers to use.
        quality.add("markerset_unknown", err.cause)
        return {}, {}, UNKNOWN_MARKERSET
    markers, labels_of = markersets.canonical_markers(cleaned, points_m, markerset)
    vertical, _ = lab_axes_mod.vertical_axis(markers)
    checked = markersets.anatomical_check(markers, labels_of, markerset, vertical, name)
    markers, labels_of = checked.markers, checked.labels_of
    unknown = markerset.unknown(cleaned)
    quality.add(
        "markerset",
        f"marker set {markerset.name}: {len(markers)} markers mapped, {len(unknown)} labels unused",
        unused=unknown,
        mapping={label: canonical for canonical, label in labels_of.items()},
    )
    for kind, message, details in checked.findings:
        quality.add(kind, message, **details)
    return markers, labels_of, markerset


def _fill_gaps(
    markers: dict[str, np.ndarray],
    time_s: np.ndarray,
    rate_hz: float,
    max_gap_s: float,
    quality: QualityLog,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Fill gaps up to ``max_gap_s`` (``[ingest]``, cubic spline); markers never valid are
    dropped; every gap is logged.

    Returns the trajectories and, per marker with a filled gap, the (T,) mask of its filled
    samples (``Trial.filled``)."""
    filled, found = gaps.fill_gaps(markers, rate_hz, float(max_gap_s), t0_s=float(time_s[0]))
    masks: dict[str, np.ndarray] = {}
    for gap in found:
        if gap.marker not in filled:
            quality.add(
                "marker_absent", f"marker {gap.marker} has no valid sample", marker=gap.marker
            )
            continue
        if gap.filled:
            mask = masks.setdefault(gap.marker, np.zeros(len(time_s), dtype=bool))
            mask[gap.start_frame : gap.start_frame + gap.n_frames] = True
        verb = "filled" if gap.filled else f"left empty ({gap.reason})"
        quality.add(
            "gap_filled" if gap.filled else "gap_unfilled",
            f"marker {gap.marker}: gap of {gap.duration_s:.3f} s at {gap.start_s:.3f} s {verb}",
            marker=gap.marker,
            start_s=gap.start_s,
            duration_s=gap.duration_s,
        )
    return filled, masks


def _subject_layers(
    path: Path, session_dir: Path, c3d: C3DFile | None, quality: QualityLog
) -> list[tuple[str, dict[str, Any]]]:
    """Subject values from every given source, in DESIGN §2 precedence (the measurements on the
    static and the motion trial come later, ranked below them: :func:`subject.session_subject`)."""
    from ..io import vsk

    layers: list[tuple[str, dict[str, Any]]] = []
    if c3d is not None:
        names = [n for n in c3d.param("SUBJECTS", "NAMES", []) or [] if str(n).strip()]
        if names:
            layers.append(("c3d:SUBJECTS", {"name": str(names[0]).strip()}))
    toml = session_dir / "subject.toml"
    if toml.exists():
        layers.append(("subject.toml", subject.read_subject_toml(toml, path.name)))
    for vsk_path in sorted(path.parent.glob("*.vsk")):
        layers.append(
            (f"vsk:{vsk_path.name}", vsk.subject_values_from_vicon(vsk.read_vsk(vsk_path), True))
        )
    if c3d is not None and c3d.parameters.get("PROCESSING"):
        software = " ".join(map(str, c3d.param("MANUFACTURER", "SOFTWARE", []) or []))
        values = vsk.subject_values_from_vicon(c3d.parameters["PROCESSING"], "Nexus" in software)
        if values:
            layers.append(("c3d:PROCESSING", values))
    for mp_path in sorted(path.parent.glob("*.mp")):
        layers.append((f"mp:{mp_path.name}", vsk.subject_values_from_vicon(vsk.read_mp(mp_path))))
    return layers


def _given_subject(
    path: Path,
    session_dir: Path,
    c3d: C3DFile | None,
    defaults: SubjectSettings,
    quality: QualityLog,
) -> dict[str, Sourced]:
    """The subject values of every given source, resolved (:func:`subject.resolve_subject`,
    ``defaults`` the ``[subject]`` section)."""
    layers = _subject_layers(path, session_dir, c3d, quality)
    return subject.resolve_subject(layers, defaults, path.name)


def _plate_note_kind(note: str) -> str:
    """The quality-log kind of a force plate's note: ``plate_rejected`` only for a plate left
    out, ``plate_sign`` for the sign rule's, ``plate_note`` for a note on a plate in use."""
    if forceplates.PLATE_SKIPPED in note:
        return "plate_rejected"
    return "plate_sign" if forceplates.SIGN_RULE in note else "plate_note"


def _body_weight_N(given: dict[str, Sourced], gravity_m_s2: float) -> float | None:
    """Body weight from a given body mass, for the plates' stance rule (METHODS §16: a stance
    peaks at ≥ 50 % of body weight); None without a mass (the rule is then relative)."""
    mass = subject.as_float(given, "mass_kg")
    return None if mass is None else mass * float(gravity_m_s2)


def load_trial(
    path: str | Path,
    settings: Settings | None = None,
    session_dir: Path | None = None,
    is_static: bool | None = None,
) -> Trial:
    """Read one trial (``.c3d``, or ``.trc`` with its ``.mot``) into a :class:`Trial`.

    ``settings`` (default: the default configuration's) gives the sections ingestion reads:
    ``[ingest]``, ``[forceplates]``, ``[events]``, ``[subject]`` and the ``[dynamics]`` gravity
    (a given mass's weight, for the plates' stance rule); each helper takes its own section.
    ``is_static`` defaults to the naming rule of DESIGN §2 (``static``, ``calib``, ``cal``).
    """
    path = Path(path)
    settings = settings or load_settings()
    session_dir = session_dir or path.parent
    if is_static is None:
        is_static = is_static_name(path.name)
    if not path.exists():
        raise TrialError(path.name, "file not found")
    if path.suffix.lower() == ".c3d":
        return _load_c3d(path, settings, session_dir, is_static)
    if path.suffix.lower() == ".trc":
        return _load_trc(path, settings, session_dir, is_static)
    raise TrialError(path.name, f"unsupported file type {path.suffix!r} (expected .c3d or .trc)")


@dataclass
class _Markers:
    """The marker part of a trial, common to every file format."""

    time_s: np.ndarray
    rate_hz: float
    markers: dict[str, np.ndarray]
    labels_of: dict[str, str]
    markerset: markersets.MarkerSet
    axes: LabAxes
    filled: dict[str, np.ndarray]  # marker → (T,) True on gap-filled samples


def _marker_stage(
    labels: list[str],
    points_m: np.ndarray,
    time_s: np.ndarray,
    rate_hz: float,
    settings: IngestSettings,
    quality: QualityLog,
    name: str,
) -> _Markers:
    """Labels → canonical markers, gaps filled, lab axes found; everything logged. One frame
    is a trial (a one-frame static is normal practice, DESIGN §2)."""
    if points_m.shape[0] < 1 or points_m.shape[1] == 0:
        raise TrialError(
            name, f"no marker data ({points_m.shape[1]} points, {points_m.shape[0]} frames)"
        )
    markers, labels_of, markerset = _markers_in_metres(
        labels, points_m, settings.markerset, quality, name
    )
    markers, filled = _fill_gaps(markers, time_s, rate_hz, settings.max_gap_s, quality)
    axes, notes = lab_axes_mod.lab_axes(markers)
    for note in notes:
        quality.add("axes", note)
    return _Markers(time_s, rate_hz, markers, labels_of, markerset, axes, filled)


def _assemble(
    path: Path,
    files: list[Path],
    session_dir: Path,
    events: EventsSettings,
    min_stance_s: float,
    is_static: bool,
    m: _Markers,
    quality: QualityLog,
    by_source: dict[str, list[GaitEvent]],
    given: dict[str, Sourced],
    plates: list | None = None,
    feet: dict[str, FootLoad] | None = None,
) -> Trial:
    """The Trial: Zeni events added (walking trials), the events chosen, the subject's
    ``given`` values (:func:`_given_subject`) joined by those measured on the walk."""
    if not is_static:  # standing still: no strides to find
        by_source["zeni"] = events_mod.zeni_events(
            m.markers, m.time_s, m.axes, m.markerset.foot_markers, events
        )
    order = events.order
    used, dropped = events_mod.alternating(events_mod.choose_events(by_source, order), order)
    for event, why in dropped:
        details = {"time_s": event.time_s, "side": event.side, "event": event.kind}
        quality.add("event_sequence", why, **details, source=event.source)
    for note in events_mod.stance_flags(used):
        quality.add("stance_percent", note)
    trial = Trial(
        trial_id=path.stem,
        session=session_dir.name,
        files=files,
        point_rate_hz=m.rate_hz,
        time_s=m.time_s,
        markers=m.markers,
        marker_labels=m.labels_of,
        markerset=m.markerset.name,
        axes=m.axes,
        plates=plates or [],
        feet=feet or {},
        events=[e for source in by_source.values() for e in source],
        events_used=used,
        subject=given,
        quality=quality,
        is_static=is_static,
        filled=m.filled,
    )
    if not is_static:  # values no source gives, measured on the walk itself (METHODS §15)
        measured, notes = subject.plausible_measurements(
            subject_measure.motion_subject(trial, float(min_stance_s))
        )
        for note in notes:
            quality.add("subject", note)
        trial.subject = subject.session_subject(trial.subject, measured)
    return trial


def _without_analogs(c3d: C3DFile) -> C3DFile:
    """The file without its analog block, the largest array of a trial: past the plates only
    the points' times and the parameters (events, subject) are read."""
    return replace(c3d, analogs=np.zeros((0, c3d.analogs.shape[1])))


def _load_c3d(path: Path, settings: Settings, session_dir: Path, is_static: bool) -> Trial:
    c3d = read_c3d(path)
    quality = QualityLog()
    for note in c3d.notes:
        quality.add("c3d_header", note)
    labels, points = c3d.marker_columns()  # without model outputs (Vicon's, or ours read back)
    m = _marker_stage(
        labels,
        points * c3d.point_scale_m,
        c3d.time_s,
        c3d.point_rate_hz,
        settings.ingest,
        quality,
        path.name,
    )
    # the given subject values before the plates: a known mass makes the stance rule absolute
    given = _given_subject(path, session_dir, c3d, settings.subject, quality)
    # plate by plate: each is built at the analog rate, gives its contacts and events, and is
    # kept at the point rate only (the analog-rate loads of four plates over 10 min: 170 MB)
    rejected: list[str] = []
    plate_events: list[GaitEvent] = []

    def events_of(plate: ForcePlate, found: list[forceplates.PlateContact]) -> None:
        plate_events.extend(
            events_mod.plate_events(
                found, [plate], settings.events, time_s=m.time_s, vertical=m.axes.vertical
            )
        )

    feet, _, warnings, plates = forceplates.foot_loads(
        forceplates.iter_plates(c3d, settings.forceplates, rejected, m.axes.vertical),
        m.markers,
        m.time_s,
        m.axes.vertical,
        settings.forceplates,
        m.markerset.foot_markers,
        None if is_static else events_of,
        _body_weight_N(given, settings.dynamics.gravity_m_s2),
    )
    for w in rejected:
        quality.add(_plate_note_kind(w), w)
    for w in warnings:
        quality.add("plate_contact", w)
    c3d = _without_analogs(c3d)
    file_events, warnings = events_mod.file_events(c3d)
    for w in warnings:
        quality.add("events", w)
    by_source: dict[str, list[GaitEvent]] = {"file": file_events}
    if not is_static:
        by_source["plate"] = sorted(plate_events, key=lambda e: e.time_s)  # as plate_events sorts
    return _assemble(
        path,
        [path],
        session_dir,
        settings.events,
        settings.forceplates.min_stance_s,
        is_static,
        m,
        quality,
        by_source,
        given,
        plates,
        feet,
    )


def _grf_mot_for(trc: Path) -> Path | None:
    for candidate in (trc.with_suffix(".mot"), trc.with_name(trc.stem + "_grf.mot")):
        if candidate.exists():
            return candidate
    return None


def _load_trc(path: Path, settings: Settings, session_dir: Path, is_static: bool) -> Trial:
    from ..io import mot, trc

    data = trc.read_trc(path)
    quality = QualityLog()
    m = _marker_stage(
        data.labels,
        data.points * data.point_scale_m,
        data.time_s,
        data.rate_hz,
        settings.ingest,
        quality,
        path.name,
    )
    feet: dict[str, FootLoad] = {}
    files = [path]
    by_source: dict[str, list[GaitEvent]] = {}
    grf_path = _grf_mot_for(path)
    if not is_static and grf_path is None:
        quality.add("plates_missing", f"no ground reaction forces (.mot) beside {path.name}")
    elif not is_static:
        files.append(grf_path)
        table, _ = mot.read_mot(grf_path)
        feet = _foot_loads_from_mot(table, m, settings.forceplates, grf_path.name)
        quality.add("grf", f"ground reaction forces per foot from {grf_path.name}")
        by_source["plate"] = events_mod.contact_events(
            feet, m.time_s, settings.events, m.axes.vertical
        )
    given = _given_subject(path, session_dir, None, settings.subject, quality)
    return _assemble(
        path,
        files,
        session_dir,
        settings.events,
        settings.forceplates.min_stance_s,
        is_static,
        m,
        quality,
        by_source,
        given,
        feet=feet,
    )


#: OpenSim ExternalLoads column prefixes of one force set: "" for ground_force_*, "1_" …
_MOT_FORCE = "ground_force_v"


def _foot_loads_from_mot(
    table: Any, m: _Markers, settings: ForceplatesSettings, name: str
) -> dict[str, FootLoad]:
    """Per-foot loads of an OpenSim GRF ``.mot`` (force, COP ``p*``, free moment ``torque``).

    Each force set (``ground_force_*``, ``1_ground_force_*``, …) is given to the foot whose
    heel and toe markers lie nearest its COP while loaded. The forces are low-passed like plate
    forces (``[forceplates] lowpass_hz``) and sampled at the marker frame times; the file's
    time column is rounded, so its samples are taken as uniform from its first time.
    """
    time_s, markers, axes = m.time_s, m.markers, m.axes
    columns = [str(c) for c in table.columns]
    prefixes = sorted({c[: -len(_MOT_FORCE) - 1] for c in columns if c.endswith(_MOT_FORCE + "x")})
    times = table[columns[0]].to_numpy(dtype=float)
    if len(times) < 2 or not prefixes:
        raise TrialError(name, "no ground_force_vx/vy/vz columns in the GRF file")
    rate = (len(times) - 1) / (times[-1] - times[0])
    mot_time = times[0] + np.arange(len(times)) / rate
    threshold = float(settings.cop_threshold_N)
    feet: dict[str, FootLoad] = {}

    def block(prefix: str, stem: str) -> np.ndarray:
        names = [f"{prefix}{stem}{axis}" for axis in "xyz"]
        if not all(n in columns for n in names):
            return np.zeros((len(times), 3))
        return table[names].to_numpy(dtype=float)

    for prefix in prefixes:
        force, cop = block(prefix, "ground_force_v"), block(prefix, "ground_force_p")
        torque = block(prefix, "ground_torque_")
        loaded = force @ axes.vertical > threshold
        side = _nearest_foot(cop[loaded], mot_time[loaded], markers, time_s, m.markerset)
        if side is None or side in feet:
            raise TrialError(
                name, f"cannot tell which foot force set {prefix or '(first)'} is under"
            )
        smooth = forceplates.lowpass_loads(np.hstack([force, cop, torque]), rate, settings)
        at_frames = np.column_stack(
            [np.interp(time_s, mot_time, smooth[:, k]) for k in range(smooth.shape[1])]
        )
        contact = at_frames[:, :3] @ axes.vertical > threshold
        f, c, t = (np.where(contact[:, None], at_frames[:, k : k + 3], np.nan) for k in (0, 3, 6))
        feet[side] = FootLoad(f, c, t, contact, f"{name} ({prefix or 'first'} force set)")
    return feet


def _nearest_foot(
    cop: np.ndarray,
    cop_time: np.ndarray,
    markers: dict[str, np.ndarray],
    time_s: np.ndarray,
    markerset: markersets.MarkerSet,
) -> str | None:
    """The side whose heel/toe markers are nearest the loaded COP samples, on average."""
    distance = {}
    for side, names in markerset.foot_markers.items():
        points = [markers[n] for n in names[:2] if n in markers]
        if not points or len(cop) == 0:
            continue
        foot = np.nanmean(np.stack(points), axis=0)
        at_cop = np.column_stack([np.interp(cop_time, time_s, foot[:, k]) for k in range(3)])
        distance[side] = float(np.nanmean(np.linalg.norm(at_cop - cop, axis=1)))
    return min(distance, key=distance.get) if distance else None
