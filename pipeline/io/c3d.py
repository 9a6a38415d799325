"""C3D reading through ezc3d, into plain arrays and a flat parameter dictionary.

The C3D format (Motion Lab Systems, c3d.org "The C3D File Format User Guide") stores 3-D points
in POINT:UNITS with a residual per sample (negative = invalid), analog channels at an integer
multiple of the point rate, and parameter groups (POINT, ANALOG, FORCE_PLATFORM, EVENT,
SUBJECTS, PROCESSING, TRIAL). ezc3d applies the analog scaling
``(stored − |OFFSET|) · SCALE · GEN_SCALE`` on read; nothing else is interpreted here.
Before ezc3d sees a file, :mod:`.c3d_check` checks its header and parameter section (fields
that would make ezc3d crash or hang are refused in one line) and which counts fit the data.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TrialError
from .c3d_check import (
    MAX_ANALOG_RATE_HZ,
    MAX_POINT_RATE_HZ,
    MIN_POINT_RATE_HZ,
    C3DRefused,
    check_c3d,
)

#: POINT parameters that list the labels of one point type (C3D User Guide, "POINT:TYPE_GROUPS").
POINT_TYPE_LISTINGS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
_UNIT_TO_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "dm": 0.1, "in": 0.0254, "inch": 0.0254}


@dataclass
class C3DFile:
    """The content of one C3D file, units as stored (see :attr:`point_scale_m`)."""

    path: Path
    point_rate_hz: float
    first_frame: int  # 0-based index of the first stored frame (C3D header frame − 1)
    labels: list[str]  # POINT:LABELS as written, trimmed
    points: np.ndarray  # (T, N, 3) in POINT:UNITS; NaN where the residual is negative
    point_units: str
    analog_rate_hz: float
    analog_labels: list[str]
    analogs: np.ndarray  # (Ta, C), scaled to the units of ANALOG:UNITS
    analog_units: list[str]
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()  # header counts the parameters override, and which was used

    @property
    def point_scale_m(self) -> float:
        """Factor from POINT:UNITS to metres."""
        return unit_to_metres(self.point_units, self.path.name)

    @property
    def time_s(self) -> np.ndarray:
        """Frame times: (first frame + k) / rate, as Vicon and the EVENT group count them."""
        return (self.first_frame + np.arange(self.points.shape[0])) / self.point_rate_hz

    def param(self, group: str, name: str, default: Any = None) -> Any:
        """A parameter's value, or ``default`` when the group or parameter is absent."""
        return self.parameters.get(group, {}).get(name, default)

    @property
    def model_outputs(self) -> set[str]:
        """Labels of points that are a model's outputs, not markers: those listed under the
        point types of POINT:TYPE_GROUPS (Vicon: ANGLES, FORCES, MOMENTS, POWERS; the C3D
        guide adds SCALARS, REACTIONS) and those a results.c3d of ours added
        (``GAIT_PIPELINE:POINTS``, :mod:`pipeline.report.c3d_results`)."""
        listings = set(_text_list(self.param("POINT", "TYPE_GROUPS"))) | set(POINT_TYPE_LISTINGS)
        outputs = {label for name in listings for label in _listed(self.parameters, "POINT", name)}
        return outputs | set(_listed(self.parameters, "GAIT_PIPELINE", "POINTS"))

    def marker_columns(self) -> tuple[list[str], np.ndarray]:
        """The labels and points (T, N, 3) of the markers: every point but :attr:`model_outputs`."""
        outputs = self.model_outputs
        kept = [i for i, label in enumerate(self.labels) if label not in outputs]
        if len(kept) == len(self.labels):  # markers only: the points as read, not a copy
            return list(self.labels), self.points
        return [self.labels[i] for i in kept], self.points[:, kept]


def unit_to_metres(unit: str, trial: str) -> float:
    """Metres per unit of a length unit written in a file ("mm", "m", …)."""
    key = unit.strip().lower()
    if key not in _UNIT_TO_M:
        raise TrialError(trial, f"unknown length unit {unit!r} in POINT:UNITS")
    return _UNIT_TO_M[key]


def _clean_text(text: str) -> str:
    """Text as valid Unicode: bytes that do not decode (ezc3d keeps them as lone surrogates,
    which no UTF-8 writer accepts) become "?"."""
    return text.encode("utf-8", "replace").decode("utf-8")


def _clean_value(value: Any) -> Any:
    """A parameter value with every string in it made valid Unicode."""
    if isinstance(value, str):
        return _clean_text(value)
    if isinstance(value, list):
        return [_clean_value(v) for v in value]
    return value


def _text_list(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value.strip()]
    return [str(v).strip() for v in value]


def _listed(params: dict[str, dict[str, Any]], group: str, name: str) -> list[str]:
    """NAME, then NAME2, NAME3, … (a list longer than a parameter holds, 255 entries, is split
    over several parameters: LABELS, LABELS2 …)."""
    values: list[str] = []
    for suffix in ["", *[str(i) for i in range(2, 100)]]:
        key = name + suffix
        if key not in params.get(group, {}):
            if suffix:
                break
            continue
        values += _text_list(params[group][key])
    return values


def _labels(params: dict[str, dict[str, Any]], group: str, n: int) -> list[str]:
    """LABELS, then LABELS2, LABELS3, …, for the n stored signals, unnamed ones numbered."""
    labels = _listed(params, group, "LABELS")[:n]
    return labels + [f"{group.lower()}_{i + 1}" for i in range(len(labels), n)]


def _parse(path: Path, patches: tuple[tuple[int, bytes], ...]) -> Any:
    """ezc3d's parse of the file, or of a copy with ``patches`` (offset, bytes) applied: the
    parameter values that make the reader follow the header's counts (c3d_check)."""
    import ezc3d

    if not patches:
        return ezc3d.c3d(str(path))
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        shutil.copyfile(path, copy)
        with copy.open("r+b") as f:
            for offset, raw in patches:
                f.seek(offset)
                f.write(raw)
        return ezc3d.c3d(str(copy))


def _checked_parse(path: Path) -> tuple[Any, tuple[str, ...]]:
    """ezc3d's parse after :func:`.c3d_check.check_c3d`, and the check's notes; any failure is
    a one-line :class:`TrialError`."""
    try:
        checked = check_c3d(path)
        return _parse(path, checked.patches), checked.notes
    except C3DRefused as err:
        raise TrialError(path.name, f"cannot read C3D: {err}") from err
    except Exception as err:  # ezc3d raises RuntimeError/IOError/ValueError with terse text
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise TrialError(path.name, f"cannot read C3D: {text}") from err


def parse_c3d(path: str | Path) -> Any:
    """The ezc3d document of a file, checked and patched as :func:`read_c3d` reads it (for a
    writer that copies the file: :mod:`pipeline.report.c3d_results`)."""
    return _checked_parse(Path(path))[0]


def read_c3d(path: str | Path) -> C3DFile:
    """Read a C3D file; any reader failure becomes a one-line :class:`TrialError`.

    The file is checked first (:func:`.c3d_check.check_c3d`): a damaged header or parameter
    section is refused before ezc3d parses it, and a header whose counts fit the data where the
    parameters' do not is followed (in a patched copy), with a note in :attr:`C3DFile.notes`.
    """
    path = Path(path)
    raw, notes = _checked_parse(path)

    params = {
        _clean_text(group): {
            _clean_text(k): _clean_value(v["value"])
            for k, v in content.items()
            if k != "__METADATA__"
        }
        for group, content in raw["parameters"].items()
    }
    header = raw["header"]
    pts = np.asarray(raw["data"]["points"], dtype=float)[:3]  # (3, N, T)
    points = np.transpose(pts, (2, 1, 0)).copy()
    if points.shape[0] < 1 or points.shape[1] == 0:  # one frame: a static (DESIGN §2)
        raise TrialError(
            path.name, f"no marker data ({points.shape[1]} points, {points.shape[0]} frames)"
        )
    residuals = np.asarray(raw["data"]["meta_points"]["residuals"], dtype=float)
    if residuals.size != points.shape[0] * points.shape[1]:
        raise TrialError(path.name, "point residuals do not match the point data (corrupt file)")
    points[residuals.reshape(points.shape[1], points.shape[0]).T < 0] = np.nan
    analogs = np.asarray(raw["data"]["analogs"], dtype=float)
    # (samples, channels) as a view of ezc3d's (1, channels, samples) block: a copy would double
    # the largest array of a trial (4 plates at 1 kHz: 115 MB per 10 min)
    analogs = analogs[0].T if analogs.size else np.zeros((0, 0))

    units = _text_list(params.get("POINT", {}).get("UNITS")) or ["mm"]
    rate = float(header["points"]["frame_rate"])
    if not MIN_POINT_RATE_HZ <= rate <= MAX_POINT_RATE_HZ:
        raise TrialError(
            path.name,
            f"damaged C3D: point rate {rate:g} Hz (motion capture samples at "
            f"{MIN_POINT_RATE_HZ:g} to {MAX_POINT_RATE_HZ:g} Hz)",
        )
    n_analog = analogs.shape[1]
    analog_rate = float(header["analogs"]["frame_rate"]) if n_analog else 0.0
    if n_analog and not rate <= analog_rate <= MAX_ANALOG_RATE_HZ:
        raise TrialError(
            path.name,
            f"damaged C3D: analog rate {analog_rate:g} Hz (a multiple of the point rate "
            f"{rate:g} Hz, at most {MAX_ANALOG_RATE_HZ:g} Hz)",
        )
    analog_units = _text_list(params.get("ANALOG", {}).get("UNITS"))
    analog_units = (analog_units + [""] * n_analog)[:n_analog]
    return C3DFile(
        path=path,
        point_rate_hz=rate,
        first_frame=int(header["points"]["first_frame"]),
        labels=_labels(params, "POINT", points.shape[1]),
        points=points,
        point_units=units[0] or "mm",
        analog_rate_hz=analog_rate,
        analog_labels=_labels(params, "ANALOG", n_analog),
        analogs=analogs,
        analog_units=analog_units,
        parameters=params,
        notes=notes,
    )
