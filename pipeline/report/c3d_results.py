"""``results.c3d``: the input C3D with the trial's results added as model outputs (METHODS §19,
DESIGN §4).

The input file is copied through ezc3d: its points, analogs, plates, events and every other
parameter are kept (a float file's samples exactly; an integer file comes back as floats, within
its POINT:SCALE). A TRC input is made into a C3D: its markers in the TRC's units and its forces as
``*GroundReactionForce`` points. To that go:

- **Model outputs with Plug-in Gait's labels and units** (Vicon's Plug-in Gait Reference Guide,
  the outputs stored in the shared PiG files): ``LHipAngles`` … in degrees, ``LHipMoment`` … in
  N·mm/kg (hip and knee extensor +, ankle plantarflexor + in X, as Vicon stores them),
  ``LHipPower`` … in W/kg with the total power in Z (the component where Plug-in Gait keeps it):
  every component from the 3-D model where it (its kinetics, for moments and powers) ran, else
  the planar model's sagittal angle and moment in X and its power in Z,
  ``LGroundReactionForce`` in N/kg in the file's
  own laboratory frame (the frame of Vicon's stored ones; force of the ground on the foot).
  Each label is listed in ``POINT:ANGLES``, ``MOMENTS``, ``POWERS`` or ``FORCES``, with the unit
  strings Vicon writes in ``POINT:ANGLE_UNITS`` etc. ("deg", "Nmm", "W", "N": they do not say
  "per kg") where the input has none.
- **The joint centres and the head top** (``LHJC`` … ``HeadTop``, POINT:UNITS, lab frame) and the
  **GRF estimated from kinematics** (``LEstimatedGRF``, N/kg, lab frame).

Which column goes where is the table :data:`RESULT_POINTS` (one :class:`Component` a row): the
3-D model's rows (:data:`THREE_D_POINTS`, from ``kinematics_3d.csv`` and ``dynamics_3d.csv``)
before the planar model's (:data:`PLANAR_POINTS`), so that a label is written from the 3-D model
when it ran and from the planar model otherwise (:func:`source_table`). A component no row
fills is NaN (never 0); a point's residual is 0 where any of its components has a value and −1
where none has (a residual belongs to the whole point, METHODS §19).

A label already in the input (Vicon's own ``RKneeAngles``) is kept as it is and ours is written
as ``<label>_gait`` (``_gait2`` … should that exist too). Every label written here is listed in
``GAIT_PIPELINE:POINTS``, so that reading the file back (:mod:`pipeline.io.c3d`) does not take
them for markers. The events the pipeline chose (plate or kinematic events: those read from the
file are there already) are appended to ``EVENT`` as ``Foot Strike`` / ``Foot Off`` with context
``Right`` / ``Left`` and their source in ``DESCRIPTIONS``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..io.c3d import parse_c3d, unit_to_metres
from ..io.trc import read_trc
from ..model.results import StageResults
from ..model.trial import Trial

#: Appended to one of our labels that the input already has.
SUFFIX = "_gait"
#: The group listing every label this module wrote (read back, they are not markers).
OWN_GROUP = "GAIT_PIPELINE"
#: Point kinds: the POINT parameter listing them, its unit parameter, Vicon's unit string.
KINDS = {
    "angle": ("ANGLES", "ANGLE_UNITS", "deg"),
    "moment": ("MOMENTS", "MOMENT_UNITS", "Nmm"),
    "power": ("POWERS", "POWER_UNITS", "W"),
    "force": ("FORCES", "FORCE_UNITS", "N"),
    "position": (None, None, None),
}
#: Vicon's POINT:TYPE_GROUPS: each listing parameter with the stem of its unit parameter.
TYPE_GROUPS = ("ANGLES", "ANGLE", "POWERS", "POWER", "FORCES", "FORCE", "MOMENTS", "MOMENT")
EVENT_LABELS = {"foot_strike": ("Foot Strike", 1), "foot_off": ("Foot Off", 2)}  # icon as Vicon
CONTEXTS = {"r": "Right", "l": "Left"}
MAX_ENTRIES = 255  # of one C3D parameter's list (its dimension is one byte)


@dataclass(frozen=True)
class Component:
    """One component of one output point: C3D ``label``'s ``axis`` (0, 1, 2 = X, Y, Z) is
    ``sign`` × column ``column`` of the CSV table ``table``, converted to Vicon's unit of the
    ``kind`` (:func:`unit_factor`).

    ``frame`` ``"sagittal"``: the point's three rows are the sagittal x, y, z of a vector, which
    is rotated into the laboratory frame; a lab component that needs a sagittal component no row
    gives is NaN. ``"point"``: the value is the C3D component as it is.
    """

    label: str
    kind: str
    axis: int
    table: str
    column: str
    sign: float = 1.0
    frame: str = "point"


def _sides() -> Iterable[tuple[str, str]]:
    return (("l", "L"), ("r", "R"))


#: The planar model's outputs (DESIGN §3-4) as Plug-in Gait points; signs measured against
#: Vicon's stored outputs on PiG FlatFoot-Full (tests/test_results_c3d.py).
PLANAR_POINTS: tuple[Component, ...] = (
    *(
        Component(f"{S}{joint}Angles", "angle", 0, "kinematics.csv", f"{s}_{column}")
        for s, S in _sides()
        for joint, column in (
            ("Hip", "hip_flexion_deg"),
            ("Knee", "knee_flexion_deg"),
            ("Ankle", "ankle_dorsiflexion_deg"),
        )
    ),
    *(
        Component(f"{S}PelvisAngles", "angle", 0, "kinematics.csv", "pelvis_tilt_deg")
        for _, S in _sides()
    ),
    *(
        Component(
            f"{S}{joint.title()}Moment", "moment", 0, "dynamics.csv", f"{s}_{joint}_moment_Nm"
        )
        for s, S in _sides()
        for joint in ("hip", "knee", "ankle")
    ),
    *(
        Component(f"{S}{joint.title()}Power", "power", 2, "dynamics.csv", f"{s}_{joint}_power_W")
        for s, S in _sides()
        for joint in ("hip", "knee", "ankle")
    ),
    *(
        Component(
            f"{S}GroundReactionForce", "force", k, "grf.csv", f"{s}_grf_{a}_N", frame="sagittal"
        )
        for s, S in _sides()
        for k, a in enumerate("xyz")
    ),
    *(
        Component(f"{S}EstimatedGRF", "force", k, "grf.csv", f"{s}_grf_est_{a}_N", frame="sagittal")
        for s, S in _sides()
        for k, a in enumerate("xy")
    ),
    *(
        Component(f"{S}{J}JC", "position", k, "joint_centres.csv", f"{s}_{j}jc_{a}_m")
        for s, S in _sides()
        for j, J in (("h", "H"), ("k", "K"), ("a", "A"))
        for k, a in enumerate("xyz")
    ),
    *(
        Component("HeadTop", "position", k, "joint_centres.csv", f"head_top_{a}_m")
        for k, a in enumerate("xyz")
    ),
)

#: The 3-D model's outputs (DESIGN §7: Plug-in Gait's components and signs, so every sign is +),
#: from ``kinematics_3d.csv`` and ``dynamics_3d.csv``; a trial without them skips these rows.
THREE_D_POINTS: tuple[Component, ...] = (
    *(
        Component(
            f"{S}{joint.title()}Angles",
            "angle",
            k,
            "kinematics_3d.csv",
            f"{s}_{joint}_angle_{a}_deg",
        )
        for s, S in _sides()
        for joint in ("pelvis", "hip", "knee", "ankle")
        for k, a in enumerate("xyz")
    ),
    *(
        Component(
            f"{S}FootProgressAngles", "angle", 2, "kinematics_3d.csv", f"{s}_foot_progression_deg"
        )
        for s, S in _sides()
    ),
    *(
        Component(
            f"{S}{joint.title()}Moment",
            "moment",
            k,
            "dynamics_3d.csv",
            f"{s}_{joint}_moment_{a}_Nm",
        )
        for s, S in _sides()
        for joint in ("hip", "knee", "ankle")
        for k, a in enumerate("xyz")
    ),
    *(
        Component(
            f"{S}{joint.title()}Power", "power", 2, "dynamics_3d.csv", f"{s}_{joint}_power_3d_W"
        )
        for s, S in _sides()
        for joint in ("hip", "knee", "ankle")
    ),
)
#: Every point of results.c3d: the 3-D model's rows first, so that they win where they exist.
RESULT_POINTS = (*THREE_D_POINTS, *PLANAR_POINTS)


class C3DNotWritten(Exception):
    """The trial gets no results.c3d; the message says why, in the user's terms."""


def unit_factor(kind: str, mass_kg: float | None, metres_per_unit: float) -> float:
    """Factor from the pipeline's SI value to Vicon's unit for ``kind``: degrees stay degrees,
    N·m → N·mm/kg, W → W/kg, N → N/kg, m → POINT:UNITS."""
    if kind == "angle":
        return 1.0
    if kind == "position":
        return 1.0 / metres_per_unit
    if mass_kg is None:
        raise C3DNotWritten("no body mass to express the kinetics per kilogram")
    return (1000.0 if kind == "moment" else 1.0) / mass_kg


def source_table(
    components: list[Component], tables: dict[str, dict[str, np.ndarray]]
) -> str | None:
    """The table a point is written from: the first, in row order, that the trial has a column
    of (the 3-D model's rows, put first, win over the planar ones); None when it has none."""
    return next((c.table for c in components if c.column in tables.get(c.table, {})), None)


def point_values(
    components: list[Component],
    tables: dict[str, dict[str, np.ndarray]],
    rotation: np.ndarray,
    factor: float,
) -> np.ndarray | None:
    """The (3, T) values of one point from its components, or None when none of their columns
    exists (the model that would give them did not run); all from :func:`source_table`.
    """
    table = source_table(components, tables)
    if table is None:
        return None
    found = [
        (c, tables[table][c.column])
        for c in components
        if c.table == table and c.column in tables[table]
    ]
    n = len(found[0][1])
    values = np.full((3, n), np.nan)
    for component, column in found:
        values[component.axis] = component.sign * np.asarray(column, dtype=float) * factor
    if components[0].frame == "sagittal":
        given = np.zeros(3, dtype=bool)
        given[[c.axis for c, _ in found]] = True
        # lab_i = Σ_j R[j, i] sag_j; NaN where a missing sagittal component contributes
        lab = rotation.T @ np.where(given[:, None], values, 0.0)
        needs_missing = np.abs(rotation[~given]).max(axis=0, initial=0.0) > 1e-12
        lab[needs_missing] = np.nan
        values = lab
    return values


def _text_list(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def _parameter(document: Any, group: str, name: str) -> Any:
    content = document["parameters"].get(group, {})
    return content[name]["value"] if name in content else None


def _joined(document: Any, group: str, name: str, remove: bool = False) -> list[str]:
    """A list parameter that long lists split over NAME, NAME2, NAME3 … (C3D parameters hold
    at most 255 entries), as one list; with ``remove`` NAME2 … are taken out of the document."""
    content = document["parameters"].get(group, {})
    values: list[str] = []
    for k, part in enumerate(("", *(str(i) for i in range(2, 100)))):
        if name + part not in content:
            if k:
                break
            continue
        values += _text_list(content[name + part]["value"])
        if remove and part:
            del content[name + part]
    return values


def _set_split(document: Any, group: str, name: str, values: list[str]) -> None:
    """Write a list parameter as NAME, NAME2 … of at most 255 entries each (the parts it had
    before are replaced)."""
    _joined(document, group, name, remove=True)
    for k in range(0, max(len(values), 1), MAX_ENTRIES):
        part = "" if k == 0 else str(k // MAX_ENTRIES + 1)
        document.add_parameter(group, name + part, values[k : k + MAX_ENTRIES])


def _point_labels(document: Any, n: int) -> list[str]:
    """POINT:LABELS, LABELS2 … as one list of the n stored points, exactly as ezc3d gives them
    (our reader trims them; a copy must not), unnamed ones named as our reader names them.
    LABELS2 … are taken out: ezc3d's writer splits the labels again itself."""
    labels = _joined(document, "POINT", "LABELS", remove=True)[:n]
    return labels + [f"point_{i + 1}" for i in range(len(labels), n)]


def own_label(label: str, taken: set[str]) -> str:
    """``label``, or ``label_gait`` (``_gait2`` …) when the file has it already."""
    candidate, k = label, 1
    while candidate.upper() in taken:
        candidate = f"{label}{SUFFIX}{k if k > 1 else ''}"
        k += 1
    taken.add(candidate.upper())
    return candidate


def _document_from_trc(trial: Trial) -> Any:
    """A new C3D holding the TRC's markers as written (units, labels, frame numbers)."""
    import ezc3d

    trc = read_trc(trial.files[0])
    document = ezc3d.c3d()
    points = np.ones((4, trc.points.shape[1], trc.points.shape[0]))
    points[:3] = np.transpose(trc.points, (2, 1, 0))
    document["parameters"]["POINT"]["RATE"]["value"] = [float(trc.rate_hz)]
    document["parameters"]["POINT"]["LABELS"]["value"] = list(trc.labels)
    document["parameters"]["POINT"]["UNITS"]["value"] = [trc.units]
    document["data"]["points"] = points
    document["header"]["points"]["first_frame"] = int(np.rint(trial.time_s[0] * trc.rate_hz))
    residuals = np.where(np.isnan(points[:3]).any(axis=0), -1.0, 0.0)[None]
    document["data"]["meta_points"] = {
        "residuals": residuals,
        "camera_masks": np.zeros((7, *residuals.shape[1:]), dtype=bool),
    }
    return document


def _events(document: Any, trial: Trial) -> None:
    """Append the pipeline's events (those not read from the file) to the EVENT group."""
    added = [e for e in trial.events_used if e.source != "file"]
    if not added:
        return
    used = _parameter(document, "EVENT", "USED")
    n = int(np.ravel(used)[0]) if used is not None and np.size(used) else 0
    times = np.zeros((2, 0))
    if n:
        raw = np.asarray(_parameter(document, "EVENT", "TIMES"), dtype=float)
        flat = raw.T.ravel() if raw.ndim == 2 else raw.ravel()  # (minutes, seconds) pairs
        times = flat[: 2 * n].reshape(n, 2).T

    def texts(name: str) -> list[str]:
        return (_text_list(_parameter(document, "EVENT", name)) + [""] * n)[:n]

    def numbers(name: str) -> list[float]:
        value = _parameter(document, "EVENT", name)
        values = [] if value is None else np.ravel(value).tolist()
        return (values + [0] * n)[:n]

    subjects = _text_list(_parameter(document, "SUBJECTS", "NAMES")) or [""]
    new_times = np.array([[0.0] * len(added), [e.time_s for e in added]])
    columns = {
        "LABELS": texts("LABELS") + [EVENT_LABELS[e.kind][0] for e in added],
        "CONTEXTS": texts("CONTEXTS") + [CONTEXTS[e.side] for e in added],
        "DESCRIPTIONS": texts("DESCRIPTIONS") + [f"gait-pipeline: {e.source} event" for e in added],
        "SUBJECTS": texts("SUBJECTS") + [subjects[0]] * len(added),
        "ICON_IDS": numbers("ICON_IDS") + [EVENT_LABELS[e.kind][1] for e in added],
        "GENERIC_FLAGS": numbers("GENERIC_FLAGS") + [0] * len(added),
    }
    document.add_parameter("EVENT", "USED", n + len(added))
    document.add_parameter("EVENT", "TIMES", np.concatenate([times, new_times], axis=1))
    for name, values in columns.items():
        document.add_parameter("EVENT", name, values)


def _list_kinds(document: Any, kinds: dict[str, list[str]]) -> None:
    """Our labels into POINT:ANGLES … and the unit strings where the input has none."""
    point = document["parameters"]["POINT"]
    listed = False
    for kind, labels in kinds.items():
        listing, unit_name, unit = KINDS[kind]
        if listing is None or not labels:
            continue
        listed = True
        _set_split(document, "POINT", listing, _joined(document, "POINT", listing) + labels)
        if unit_name not in point:
            document.add_parameter("POINT", unit_name, [unit])
    if listed and "TYPE_GROUPS" not in point:
        document.add_parameter("POINT", "TYPE_GROUPS", list(TYPE_GROUPS))


def results_document(
    results: StageResults,
    tables: dict[str, dict[str, np.ndarray]],
    points: tuple[Component, ...] = RESULT_POINTS,
) -> Any:
    """The ezc3d document of ``results.c3d``; raises :class:`C3DNotWritten` with the reason."""
    trial: Trial = results.trial
    source = trial.files[0]
    if source.suffix.lower() == ".c3d":
        try:
            document = parse_c3d(source)
        except Exception as err:  # the reader's own one-line cause
            raise C3DNotWritten(f"ezc3d cannot copy {source.name}: {err}") from err
        units = (_text_list(_parameter(document, "POINT", "UNITS")) or ["mm"])[0]
    else:
        document = _document_from_trc(trial)
        units = read_trc(source).units
    metres_per_unit = unit_to_metres(units or "mm", source.name)
    data = document["data"]
    n_points, n_frames = data["points"].shape[1:]
    if n_frames != trial.n_frames:
        raise C3DNotWritten(
            f"{source.name} stores {n_frames} frames and the trial has {trial.n_frames}"
        )
    labels = _point_labels(document, n_points)
    taken = {label.upper() for label in labels}
    mass = trial.subject.get("mass_kg")
    mass_kg = None if mass is None else float(mass.value)

    grouped: dict[str, list[Component]] = {}
    for component in points:
        grouped.setdefault(component.label, []).append(component)
    new_labels, new_values, new_texts, kinds = [], [], [], {kind: [] for kind in KINDS}
    for label, components in grouped.items():
        kind = components[0].kind
        try:
            factor = unit_factor(kind, mass_kg, metres_per_unit)
        except C3DNotWritten:
            continue  # kinetics without a body mass: the dynamics were not computed either
        values = point_values(components, tables, trial.axes.rotation, factor)
        if values is None:
            continue
        written = own_label(label, taken)
        new_labels.append(written)
        new_values.append(values)
        new_texts.append(f"gait-pipeline: {source_table(components, tables)}")
        kinds[kind].append(written)
    if not new_labels:
        raise C3DNotWritten("no results to add (no joint centres, kinematics or dynamics)")

    added = np.ones((4, len(new_labels), n_frames))
    added[:3] = np.stack(new_values, axis=1)
    residuals = np.where(np.isfinite(added[:3]).any(axis=0), 0.0, -1.0)[None]
    meta = data["meta_points"]
    masks = meta["camera_masks"]
    if masks.shape[1] != n_points:
        masks = np.zeros((7, n_points, n_frames), dtype=bool)
    document["data"]["meta_points"] = {
        "residuals": np.concatenate([meta["residuals"], residuals], axis=1),
        "camera_masks": np.concatenate(
            [masks, np.zeros((7, len(new_labels), n_frames), dtype=bool)], axis=1
        ),
    }
    document["data"]["points"] = np.concatenate([data["points"], added], axis=1)
    # beyond 255 points ezc3d's writer keeps DESCRIPTIONS2 … but writes the first 255 empty
    descriptions = _joined(document, "POINT", "DESCRIPTIONS")
    descriptions = (descriptions + [""] * n_points)[:n_points]
    document["parameters"]["POINT"]["LABELS"]["value"] = labels + new_labels
    _set_split(document, "POINT", "DESCRIPTIONS", descriptions + new_texts)
    _list_kinds(document, kinds)
    _set_split(document, OWN_GROUP, "POINTS", new_labels)
    document.add_parameter(OWN_GROUP, "SUFFIX", SUFFIX)
    _events(document, trial)
    return document


def write_results_c3d(
    path: Path, results: StageResults, tables: dict[str, dict[str, np.ndarray]]
) -> str | None:
    """Write ``path``; returns None, or the reason it was not written (for summary.json)."""
    try:
        document = results_document(results, tables)
        document.write(str(path))
    except C3DNotWritten as err:
        return str(err)
    except Exception as err:  # ezc3d's writer refuses the structure; the trial is not failed
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        path.unlink(missing_ok=True)
        return f"ezc3d cannot write this file: {text}"
    return None
