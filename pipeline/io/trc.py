"""OpenSim / Motion Analysis ``.trc`` marker files (track row column), read and written.

Layout of the text format, tab-separated (OpenSim User's Guide, "Marker (.trc) files"):

1. ``PathFileType  4  (X/Y/Z)  <file name>``
2. header keys: ``DataRate CameraRate NumFrames NumMarkers Units OrigDataRate
   OrigDataStartFrame OrigNumFrames``
3. their values
4. ``Frame#  Time  <label 1>  ""  ""  <label 2> …`` (one label per X/Y/Z triple)
5. ``""  ""  X1 Y1 Z1  X2 Y2 Z2 …``
6. data rows: frame number, time, then three coordinates per marker; a missing marker is
   written as empty fields.

The Time column is often rounded (OpenSim's example trial has 0.017 for frame 2 at 60 Hz), so
:attr:`TRCFile.time_s` is computed from the frame numbers, ``(frame − 1) / rate``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import TrialError
from .text import text_lines

_TRC_UNITS_TO_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}

_HEADER_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)


@dataclass
class TRCFile:
    """The content of one TRC file, coordinates in file units (see :attr:`point_scale_m`)."""

    path: Path
    rate_hz: float
    units: str
    labels: list[str]
    points: np.ndarray  # (T, N, 3) in ``units``; NaN where a marker is missing
    frames: np.ndarray  # (T,) frame numbers as written (1-based in OpenSim files)
    time_column_s: np.ndarray  # (T,) the Time column as written (may be rounded)
    header: dict[str, str] = field(default_factory=dict)

    @property
    def point_scale_m(self) -> float:
        """Factor from the file's length unit to metres."""
        return _TRC_UNITS_TO_M[self.units.strip().lower()]

    @property
    def time_s(self) -> np.ndarray:
        """Exact frame times ``(frame − 1) / rate`` (not the rounded Time column)."""
        return (self.frames - 1) / self.rate_hz


def _fields(line: str) -> list[str]:
    """Tab-separated fields of one line; lines without tabs are split on white space."""
    line = line.rstrip("\r\n")
    return list(map(str.strip, line.split("\t"))) if "\t" in line else line.split()


def _number(text: str, what: str, trial: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise TrialError(trial, f"bad TRC header: {what} is {text!r}, not a number") from None


def _plain_numbers(lines: list[str], n_columns: int, n_frames: int) -> np.ndarray | None:
    """The data rows as floats in one pass of numpy's text reader when they are plain: each
    ``n_columns`` tab-separated numbers (trailing tabs and blank lines allowed), ``n_frames`` of
    them. None otherwise (a missing marker's blank cells, another separator, a ragged row):
    :func:`_numbers_cell_by_cell` reads those and names what is wrong."""
    rows = [line.rstrip() for line in lines if line.strip()]
    if len(rows) != n_frames or not rows or any(r.count("\t") != n_columns - 1 for r in rows):
        return None
    try:
        return np.loadtxt(rows, delimiter="\t", comments=None, dtype=float, ndmin=2)
    except ValueError:
        return None


def _numbers_cell_by_cell(lines: list[str], n_columns: int, n_frames: int, name: str) -> np.ndarray:
    """The data rows as floats, a blank cell (a missing marker) NaN; a ragged, missing or
    non-numeric row is a one-line TrialError naming it."""
    rows: list[list[str]] = []
    for number, line in enumerate(lines, start=6):
        if not line.strip():
            continue
        cells = _fields(line)
        if len(cells) > n_columns and not any(cells[n_columns:]):
            cells = cells[:n_columns]  # trailing tabs
        if len(cells) != n_columns:
            raise TrialError(
                name, f"ragged row at line {number}: {len(cells)} values, expected {n_columns}"
            )
        rows.append(cells)
    if len(rows) != n_frames:
        cause = "truncated file" if len(rows) < n_frames else "extra rows"
        raise TrialError(name, f"{cause}: header says {n_frames} frames, found {len(rows)} rows")

    table = np.array(rows, dtype=object)
    table[table == ""] = "nan"
    try:
        numbers = table.astype(float) if rows else np.zeros((0, n_columns))
    except ValueError as err:
        raise TrialError(name, f"non-numeric value in the data rows ({err})") from err
    return numbers


def read_trc(path: str | Path) -> TRCFile:
    """Read a ``.trc`` file; a malformed or truncated file raises a one-line TrialError."""
    path = Path(path)
    name = path.name
    lines = text_lines(path, "TRC file")
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise TrialError(name, "not a TRC file (the first line must start with 'PathFileType')")

    keys, values = _fields(lines[1]), _fields(lines[2])
    header = dict(zip(keys, values, strict=False))
    for key in ("DataRate", "NumFrames", "NumMarkers", "Units"):
        if key not in header or not header[key]:
            raise TrialError(name, f"bad TRC header: no {key} value on line 3")
    rate = _number(header["DataRate"], "DataRate", name)
    if not rate > 0:
        raise TrialError(name, f"bad TRC header: DataRate is {rate} Hz")
    if header["Units"].strip().lower() not in _TRC_UNITS_TO_M:
        raise TrialError(name, f"bad TRC header: unknown length unit {header['Units']!r}")
    n_frames = int(_number(header["NumFrames"], "NumFrames", name))
    n_markers = int(_number(header["NumMarkers"], "NumMarkers", name))

    label_row = _fields(lines[3])
    if len(label_row) < 2 or label_row[0].lower() != "frame#":
        raise TrialError(name, "bad TRC header: line 4 must start with 'Frame#' and 'Time'")
    labels = [label for label in label_row[2:] if label]
    if len(labels) != n_markers:
        raise TrialError(
            name, f"bad TRC header: NumMarkers is {n_markers}, line 4 names {len(labels)} markers"
        )

    n_columns = 2 + 3 * n_markers
    numbers = _plain_numbers(lines[5:], n_columns, n_frames)
    if numbers is None:
        numbers = _numbers_cell_by_cell(lines[5:], n_columns, n_frames, name)
    frames = numbers[:, 0]
    if np.any(np.isnan(frames)) or np.any(frames != np.round(frames)):
        raise TrialError(name, "the Frame# column must hold whole frame numbers")
    return TRCFile(
        path=path,
        rate_hz=rate,
        units=header["Units"],
        labels=labels,
        points=numbers[:, 2:].reshape(len(numbers), n_markers, 3),
        frames=frames.astype(int),
        time_column_s=numbers[:, 1],
        header=header,
    )


def write_trc(
    path: str | Path,
    labels: Sequence[str],
    points_m: np.ndarray,
    rate_hz: float,
    first_frame: int = 1,
    units: str = "mm",
) -> None:
    """Write markers (``points_m`` (T, N, 3) in metres) as a ``.trc`` file OpenSim can read.

    Coordinates are converted to ``units``; NaN samples become empty fields (OpenSim reads them
    as missing). The Time column is ``(frame − 1) / rate`` to 1e-8 s; coordinates to 1e-6 units.
    """
    path = Path(path)
    points_m = np.asarray(points_m, dtype=float)
    n_frames, n_markers = points_m.shape[:2]
    if points_m.shape != (n_frames, len(labels), 3):
        raise ValueError(f"points_m has shape {points_m.shape}, expected (T, {len(labels)}, 3)")
    if units not in _TRC_UNITS_TO_M:
        raise ValueError(f"TRC units must be one of {sorted(_TRC_UNITS_TO_M)}, not {units!r}")
    scale = 1.0 / _TRC_UNITS_TO_M[units]
    values = {
        "DataRate": f"{rate_hz:.2f}" if float(rate_hz).is_integer() else f"{rate_hz:.10g}",
        "NumFrames": str(n_frames),
        "NumMarkers": str(n_markers),
        "Units": units,
        "OrigDataStartFrame": str(first_frame),
        "OrigNumFrames": str(n_frames),
    }
    values["CameraRate"] = values["OrigDataRate"] = values["DataRate"]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "\t".join(_HEADER_KEYS),
        "\t".join(values[k] for k in _HEADER_KEYS),
        "\t".join(["Frame#", "Time", *[f"{label}\t\t" for label in labels]]),
        "\t".join(["", "", *[f"X{i}\tY{i}\tZ{i}" for i in range(1, n_markers + 1)]]),
        "",
    ]
    coordinates = (points_m * scale).reshape(n_frames, 3 * n_markers)
    row_format = "\t".join(["%d", "%.8f", *["%.6f"] * (3 * n_markers)])
    for k in range(n_frames):
        frame = first_frame + k
        row = row_format % (frame, (frame - 1) / rate_hz, *coordinates[k])
        lines.append(row.replace("nan", ""))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
