"""Vicon subject measurements: ``.vsk`` (XML) and ``.mp`` (ASCII) files, and their names.

Vicon Nexus keeps a subject's anthropometric measurements (the Plug-in Gait "subject
measurements": body mass, height, leg lengths, inter-ASIS distance, knee and ankle widths, …)
in the subject's ``.vsk`` file as ``<StaticParameter NAME="…" VALUE="…"/>`` elements, in older
Workstation sessions in a ``.mp`` text file of ``$Name = value`` lines, and copies them into the
C3D ``PROCESSING`` group. Lengths are in millimetres, mass in kilograms. A parameter defined
only by an ``EXPRESSION`` (e.g. the ASIS–trochanter regression) has no measured value and is
not returned.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TrialError

_MP_LINE = re.compile(r"^\$\s*([A-Za-z_][\w ]*?)\s*=\s*(\S+)\s*$")

# Our key (SI) ← Vicon base name, whether it is given per side, metres per file unit.
_VICON_NAMES: tuple[tuple[str, str, bool, float], ...] = (
    ("mass_kg", "Bodymass", False, 1.0),
    ("height_m", "Height", False, 1e-3),
    ("leg_length_m", "LegLength", True, 1e-3),
    ("asis_distance_m", "InterAsisDistance", False, 1e-3),
    ("asis_trochanter_m", "AsisTrocanterDistance", True, 1e-3),
    ("knee_width_m", "KneeWidth", True, 1e-3),
    ("ankle_width_m", "AnkleWidth", True, 1e-3),
    ("marker_diameter_m", "MarkerDiameter", False, 1e-3),
)
#: Plug-in Gait's angle parameters (any sign; 0 = no offset) → radians: the rotation offsets of
#: the thigh and shank, the tibial torsion, and the foot's static offsets Plug-in Gait computes on
#: the static (METHODS §17). Vicon Nexus writes every one in radians (``.vsk``, where they share
#: ``QUANTITY="angle"`` with the orientations of its kinematic template, and its C3D
#: ``PROCESSING``), Workstation in degrees (``.mp``, its C3D ``PROCESSING``), as the shared files
#: show (StaticPlantFlex: Nexus ≈ 0.16, Workstation 13.6 and −0.66; TibialTorsion in sample 09's
#: .mp −26, the value that gives Vicon's tibia bones).
_VICON_ANGLES: tuple[tuple[str, str], ...] = (
    ("thigh_rotation_rad", "ThighRotation"),
    ("shank_rotation_rad", "ShankRotation"),
    ("tibial_torsion_rad", "TibialTorsion"),
    ("static_plantar_flexion_rad", "StaticPlantFlex"),
    ("static_rotation_offset_rad", "StaticRotOff"),
)
_SIDE_PREFIXES = {"r": ("R", "Right"), "l": ("L", "Left")}


def _parameters_found(path: Path, params: dict[str, float]) -> dict[str, float]:
    if not params:
        raise TrialError(path.name, "no subject parameters with a value in the file")
    return params


def read_vsk(path: str | Path) -> dict[str, float]:
    """Every named parameter with a numeric ``VALUE`` in a Vicon ``.vsk`` subject file.

    Both ``<StaticParameter>`` (subject measurements) and ``<Parameter>`` (marker offsets)
    elements are read; when a name occurs twice the first one is kept.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except OSError as err:
        raise TrialError(path.name, f"cannot read VSK file ({err.strerror})") from err
    except ET.ParseError as err:
        raise TrialError(path.name, f"not a valid VSK (XML) file: {err}") from err
    params: dict[str, float] = {}
    for element in root.iter():
        if not element.tag.endswith("Parameter"):
            continue
        name, value = element.get("NAME"), element.get("VALUE")
        if name is None or value is None or name in params:
            continue
        try:
            params[name] = float(value)
        except ValueError:
            raise TrialError(
                path.name, f"parameter {name} has a non-numeric VALUE {value!r}"
            ) from None
    return _parameters_found(path, params)


def read_mp(path: str | Path) -> dict[str, float]:
    """The ``$Name = value`` lines of a Vicon ``.mp`` subject file (other lines are ignored)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as err:
        raise TrialError(path.name, f"cannot read MP file ({err.strerror})") from err
    params: dict[str, float] = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip().startswith("$"):
            continue
        match = _MP_LINE.match(line.strip())
        value = _number(match.group(2)) if match else None
        if value is None:
            raise TrialError(path.name, f"line {number} is not '$Name = number': {line.strip()!r}")
        params[match.group(1)] = value
    return _parameters_found(path, params)


def _name_key(name: str) -> str:
    return re.sub(r"[\s_]+", "", name).lower()


def _number(value: Any) -> float | None:
    """A parameter value as a float (PROCESSING values are arrays of one number), or None."""
    try:
        array = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    return float(array[0]) if array.size and np.isfinite(array[0]) else None


def subject_values_from_vicon(
    params: Mapping[str, Any], angles_in_radians: bool = False
) -> dict[str, float]:
    """Vicon subject measurements (``.vsk``, ``.mp`` or C3D ``PROCESSING``) as SI values.

    Keys: ``mass_kg``, ``height_m``, ``r_leg_length_m``, ``l_leg_length_m``,
    ``asis_distance_m``, ``r_asis_trochanter_m``, ``l_asis_trochanter_m``, ``r_knee_width_m``,
    ``l_knee_width_m``, ``r_ankle_width_m``, ``l_ankle_width_m``, ``marker_diameter_m``.
    Names match case-insensitively and without spaces (``Marker Diameter``); a side value
    (``LLegLength`` or ``LeftLegLength``) wins over a value for both sides (``LegLength``).
    Millimetres become metres. A value of 0 (or below) means "not measured" and is left out.
    The Plug-in Gait ``ThighRotation``/``ShankRotation``/``TibialTorsion`` offsets (either
    sign) become ``{side}_thigh_rotation_rad``, ``{side}_shank_rotation_rad`` and
    ``{side}_tibial_torsion_rad``; the foot's ``StaticPlantFlex``/``StaticRotOff`` become
    ``{side}_static_plantar_flexion_rad`` and ``{side}_static_rotation_offset_rad``; each read
    in radians when ``angles_in_radians`` (the files of Vicon Nexus), in degrees otherwise
    (:data:`_VICON_ANGLES`). A 0 is "not given" and is left out.
    """
    by_key: dict[str, float] = {}
    for name, raw in params.items():
        number = _number(raw)
        if number is not None:
            by_key.setdefault(_name_key(name), number)

    def first(*names: str) -> float | None:
        for name in names:
            value = by_key.get(_name_key(name))
            if value is not None and value > 0:
                return value
        return None

    values: dict[str, float] = {}
    for key, base, sided, scale in _VICON_NAMES:
        if not sided:
            value = first(base)
            if value is not None:
                values[key] = value * scale
            continue
        for side, prefixes in _SIDE_PREFIXES.items():
            value = first(*(prefix + base for prefix in prefixes), base)
            if value is not None:
                values[f"{side}_{key}"] = value * scale
    for key, base in _VICON_ANGLES:
        for side, prefixes in _SIDE_PREFIXES.items():
            found = [by_key.get(_name_key(p + base)) for p in prefixes] + [
                by_key.get(_name_key(base))
            ]
            angle = next((v for v in found if v is not None), None)
            if angle:  # 0 means no offset: nothing to record
                values[f"{side}_{key}"] = float(angle if angles_in_radians else np.radians(angle))
    return values
