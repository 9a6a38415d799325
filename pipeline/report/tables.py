"""The CSV tables of DESIGN §4, as ordered column dictionaries, and their writer.

Values that cannot exist (a foot in swing has no COP) are NaN inside and empty in the files,
never zero. Every column name carries its unit.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..model.trial import SIDES, Trial
from ..stages.cycles import long_table
from ..stages.planar import PELVIS_ANGLES


def _cells(column: np.ndarray) -> list[str]:
    """A column's cells: floats to 9 significant digits ("%.9g"), NaN and None empty, anything
    else as ``str`` (integers, labels)."""
    values = np.asarray(column)
    if values.dtype.kind == "f":
        return ["" if math.isnan(v) else f"{v:.9g}" for v in values.tolist()]
    return ["" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in values]


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A CSV of equal-length columns; NaN is written as an empty cell (quoting as needed, rows
    ended by a newline).

    A table of floats, integers and plain labels (every table) is written a row at a time with
    one ``%``-format of its columns: the same text as :func:`_cells` gives cell by cell, in
    half the time. No float's text but NaN's contains "nan", nor does an integer's, so blanking
    it there is exact when no label holds it; a label the CSV would quote, or holding "nan", or
    a cell of another kind sends the table through the csv module cell by cell.
    """
    values = [np.asarray(column) for column in columns.values()]
    with open(path, "w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file, lineterminator="\n")
        writer.writerow(columns)
        formats = [_row_format(v) for v in values]
        if values and all(formats):
            row = ",".join(formats)  # type: ignore[arg-type]
            rows = zip(*(v.tolist() for v in values), strict=True)
            file.writelines((row % r).replace("nan", "") + "\n" for r in rows)
        else:
            writer.writerows(zip(*(_cells(v) for v in values), strict=True))


def _row_format(column: np.ndarray) -> str | None:
    """The ``%``-format of a column's cells in a row (:func:`write_csv`), None where only the
    csv module writes them as :func:`_cells` does."""
    if column.dtype.kind == "f":
        return "%.9g"
    if column.dtype.kind in "iu":
        return "%d"
    if column.dtype.kind in "OU" and all(
        isinstance(label, str) and not _QUOTED.intersection(label) and "nan" not in label
        for label in set(column.tolist())
    ):
        return "%s"
    return None


#: Characters that make the csv module quote a cell (its QUOTE_MINIMAL, this dialect).
_QUOTED = frozenset(',"\r\n')


def measured_grf_columns(trial: Trial) -> dict[str, np.ndarray]:
    """``grf.csv`` measured part: per foot, sagittal frame (x forward, y up, z lateral)."""
    columns: dict[str, np.ndarray] = {"time_s": trial.time_s}
    nan3 = np.full((trial.n_frames, 3), np.nan)
    for side in SIDES:
        load = trial.feet.get(side)
        force = trial.axes.to_sagittal(load.force_N) if load else nan3
        cop = trial.axes.to_sagittal(load.cop_m) if load else nan3
        free = load.free_moment_Nm @ trial.axes.vertical if load else nan3[:, 0]
        for k, axis in enumerate("xyz"):
            columns[f"{side}_grf_{axis}_N"] = force[:, k]
        for k, axis in enumerate("xyz"):
            columns[f"{side}_cop_{axis}_m"] = cop[:, k]
        columns[f"{side}_free_moment_Nm"] = free
    return columns


def trial_tables(results: Any, data: Any) -> dict[str, dict[str, np.ndarray]]:
    """File name → columns, for the tables the trial's stages allow.

    ``data`` is the trial's :class:`~pipeline.model.results.Analysis` (derivatives of q and
    the time-normalised cycles).
    """
    trial = results.trial
    tables: dict[str, dict[str, np.ndarray]] = {}
    if results.centres is not None:
        tables["joint_centres.csv"] = results.centres.columns()
    if results.kinematics is not None:
        tables["kinematics.csv"] = kinematics_columns(
            results.kinematics, data.derivatives, data.pelvis_derivatives
        )
    dyn = results.dynamics
    if dyn is not None and dyn.dynamics is not None:
        tables["dynamics.csv"] = dyn.dynamics.columns()
    if results.muscles is not None:
        from ..stages.muscles import muscle_columns

        tables["muscles.csv"] = muscle_columns(results.muscles)
    if trial.feet or (dyn is not None and dyn.grf_estimate is not None):
        grf = measured_grf_columns(trial)
        if dyn is not None and dyn.grf_estimate is not None:
            grf |= dyn.grf_estimate.columns()
        tables["grf.csv"] = grf
    if any(table.shape[0] for side in data.normalised.values() for table in side.values()):
        tables["cycles.csv"] = long_table(data.normalised)
    if results.model_3d is not None:
        tables["kinematics_3d.csv"] = results.model_3d.columns()
    if results.kinetics_3d is not None:
        tables["dynamics_3d.csv"] = results.kinetics_3d.columns()
    if any(table.shape[0] for side in data.normalised_3d.values() for table in side.values()):
        tables["cycles_3d.csv"] = long_table(data.normalised_3d)
    return tables


# --- kinematics.csv: positions, velocities and accelerations ---------------------------------

#: q columns of kinematics.csv (DESIGN §4) without their unit, and whether each is a length.
Q_NAMES = (
    ("head_x", True),
    ("head_y", True),
    ("hat_angle", False),
    *((f"{side}_{seg}_angle", False) for side in SIDES for seg in ("thigh", "shank", "foot")),
)

#: Clinical angles as combinations of q (METHODS §8.2): name → {q index: weight}. The constant
#: offsets (π, −π/2) vanish in the derivatives.
CLINICAL_FROM_Q = {
    f"{side}_{name}": weights
    for k, side in enumerate(SIDES)
    for name, weights in (
        ("hip_flexion_hat", {3 + 3 * k: 1.0, 2: -1.0}),
        ("knee_flexion", {3 + 3 * k: 1.0, 4 + 3 * k: -1.0}),
        ("ankle_dorsiflexion", {5 + 3 * k: 1.0, 4 + 3 * k: -1.0}),
    )
}


def kinematics_columns(
    kinematics: Any, derivatives: Any | None, pelvis: Any | None = None
) -> dict[str, np.ndarray]:
    """``kinematics.csv``: q and the clinical angles, then (with ``derivatives``, a
    :class:`~pipeline.stages.signals.Derivatives` of q) their velocities and accelerations.

    The clinical-angle derivatives from q are the same linear combinations of the q derivatives
    as the angles are of q, so they share q's filter exactly; the pelvic tilt and the
    pelvis-relative hip flexions are not functions of q: their rates are ``pelvis``'s (the
    signals stage takes them as q's), empty without it.
    """
    columns = kinematics.columns()
    if derivatives is None:
        return columns
    for order, rates in (("vel", derivatives.dx), ("acc", derivatives.ddx)):
        suffix = {"vel": ("m_s", "deg_s"), "acc": ("m_s2", "deg_s2")}[order]
        for j, (name, is_length) in enumerate(Q_NAMES):
            values = rates[:, j] if is_length else np.degrees(rates[:, j])
            columns[f"{name}_{order}_{suffix[0] if is_length else suffix[1]}"] = values
        for name, weights in CLINICAL_FROM_Q.items():
            combined = sum(w * rates[:, j] for j, w in weights.items())
            columns[f"{name}_{order}_{suffix[1]}"] = np.degrees(combined)
        own = None if pelvis is None else getattr(pelvis, {"vel": "dx", "acc": "ddx"}[order])
        for j, name in enumerate(PELVIS_ANGLES):
            empty = np.full(len(kinematics.time_s), np.nan)
            columns[f"{name}_{order}_{suffix[1]}"] = empty if own is None else np.degrees(own[:, j])
    return columns
