"""Force plates: ground reaction force, centre of pressure and free moment from analog channels.

The chapter in brief (METHODS §6). A C3D file describes each plate in the FORCE_PLATFORM group:
its TYPE, the 1-based analog CHANNELs it uses, its four CORNERS in the lab frame (POINT:UNITS),
the ORIGIN offset between the transducer and the working surface, a ZERO baseline frame range,
and for type 4 a 6 × 6 CAL_MATRIX. From these we compute, per analog sample,

1. the wrench in the plate frame (x, y on the surface, z into the plate, i.e. down), with the
   moment referred to the centre of the working surface;
2. the centre of pressure (COP) on the surface, where the horizontal moments vanish, and the
   free moment T_z about the plate normal (Winter 2009, §5.2; c3d.org ``type24.htm``);
3. the same quantities in the lab frame, with R = [x̂ ŷ ẑ] built from the corners
   (corner 1 − corner 2 along x, corner 1 − corner 4 along y) and the plate centre at the mean
   of the four corners (c3d.org ``forceplatformcorners.htm``).

Channel formulas per TYPE (all in the plate frame, SI units after conversion):

* Type 1: (Fx, Fy, Fz, COPx, COPy, Tz) given; COP relative to the plate centre.
* Type 2: (Fx, Fy, Fz, Mx, My, Mz) about the transducer origin O.
* Type 4: as type 2 after [F; M] = CAL_MATRIX · [ch1 … ch6], applied to the channels as scaled
  and giving loads in the units ANALOG:UNITS lists for those channels (N, N·mm). Element (i, j)
  is at the C3D parameter index (i, j), first index fastest: on the c3d.org sample_10 pair (one
  trial stored as TYPE 2 and as TYPE 4) this reading agrees with TYPE 2 but for
  the cross-talk correction TYPE 2 leaves out, and the transposed one does not
  (tests/test_forceplates.py).
* Type 3 (Kistler, 8 channels fx12 fx34 fy14 fy23 fz1 … fz4; ORIGIN = (a, b, az0), half sensor
  spacings and the depth of the sensor plane): Kistler's formulas (Kistler type 9281/9287 manual,
  as quoted in METHODS §6.2), with the optional FPCOPPOLY correction.

Moment about the surface centre for types 2 and 4: with o = ORIGIN, the vector from the
transducer origin to the surface centre in the plate frame (o_z < 0, the surface lies above the
transducer in a z-down frame), M_C = M_O + F × o. COP = (−M_Cy/Fz, M_Cx/Fz, 0) and
T_z = M_Cz − (COP_x F_y − COP_y F_x).

Choices made here, each for a reason:

* ORIGIN with z > 0 (AMTI calibration sheets list the surface → transducer vector, which many
  Vicon files copy) is the same vector written the other way round, so all three components are
  negated (as Visual3D ``FP_ORIGIN`` does; ezc3d and BTK too). For a Kistler plate (type 3)
  only az0 is negated: a and b are half distances between sensors, positive by definition
  (Kistler; Visual3D ``FP_ORIGIN``), and negating them would mirror the COP about the plate
  centre. ezc3d negates all three for type 3 as well; the tests show the difference.
* ZERO baseline: FORCE_PLATFORM:ZERO = [first, last] are 1-based frame numbers counted from the
  first stored frame; the mean of each force and moment channel over those frames is subtracted
  (Visual3D ``FP_ZERO``). A range with first < 1 or last < first — (0, 0), Vicon's (1, 0), and
  (0, 10) — means no baseline, and so does a missing ZERO parameter. When the plate is visibly
  loaded during the baseline frames — their vertical force departs from the plate's median over
  the trial (its unloaded level in a walking trial) by more than 50 N and 10 % of its range — the
  baseline is not applied and a warning says so: subtracting a subject's weight would be far
  worse than an amplifier offset. A plate loaded for most of the trial (a static trial) makes
  the median its loaded level, so a static trial needs ZERO = (0, 0) or
  ``[forceplates] baseline = "none"``, which turns the baseline off. ezc3d applies no baseline.
* Sign: the plate measures the load the foot puts on it, and vendors differ in the sign of the
  channels. One rule decides every plate of every trial, each from its own data (METHODS §6.3,
  §16): the vertical is the trial's lab vertical (the same for all its plates; the caller
  passes it, else it is found once per file from the side of the first plate the markers are
  on), and a loaded plate's reaction pushes up, so its vertical force has one sign over its
  contacts (the samples beyond ``cop_threshold_N``). When that force sums negative over them, F
  and T are negated together so that ``force_N`` is the reaction on the subject; the COP does
  not change under the flip. Each plate's decision and the rule that gave it are reported.
* Kistler COP correction (FPCOPPOLY, 12 coefficients per plate, COP in mm): both corrections are
  computed from the *uncorrected* COP (simultaneous), because the polynomials are Kistler's fit of
  the COP error as a function of the measured position; using an already-corrected x inside the
  y polynomial (the sequential BMC form) evaluates the fit at a point it was not measured at.
  The difference is second order (products of two corrections, < 0.1 mm on a 9281).
* COP and free moment are NaN where the vertical reaction is below ``[forceplates] cop_threshold_N``
  (COP error grows as 1/Fz; METHODS §6.4).

Plates whose metadata are broken (an unknown TYPE, channels beyond the analog count, corners that
are not a plate-sized rectangle, no analog data) are skipped with a one-line warning naming the
plate; the trial goes on with the others.
"""

from __future__ import annotations

import warnings as _warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..config import ForceplatesSettings
from ..io.c3d import C3DFile
from ..model.contacts import frames_between, loaded_stretches
from ..model.geometry import unit as unit_vector
from ..model.trial import FootLoad, ForcePlate
from .signals import lowpass

_CHANNELS_PER_TYPE = {1: 6, 2: 6, 3: 8, 4: 6}
_PLATE_SIDE_RANGE_M = (0.1, 3.0)  # plausible plate edge lengths
_RECTANGLE_TOLERANCE_M = 0.02  # opposite edges of the corner quadrilateral agree to this
_LOADED_BASELINE_N = 50.0  # ZERO frames this far above the plate's usual level are loaded…
_LOADED_BASELINE_FRACTION = 0.1  # …or this fraction of the vertical-force range

# Units written in ANALOG:UNITS for forces and moments (lower case, spaces removed).
_FORCE_UNITS = {"n": 1.0, "nt": 1.0, "newton": 1.0, "newtons": 1.0, "kn": 1000.0}
_MOMENT_UNITS = {
    "nmm": 1e-3,
    "n.mm": 1e-3,
    "n-mm": 1e-3,
    "n*mm": 1e-3,
    "ntmm": 1e-3,
    "nm": 1.0,
    "n.m": 1.0,
    "n-m": 1.0,
    "n*m": 1.0,
    "ntm": 1.0,
}
_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}

#: A plate's loads in its own frame: force (Ta, 3), COP (Ta, 3) relative to the surface centre,
#: and the free moment T_z (Ta,).
Wrench = tuple[np.ndarray, np.ndarray, np.ndarray]


class _BrokenPlate(Exception):
    """A plate whose metadata or data cannot give loads; the message is the cause."""


@dataclass(frozen=True)
class PlateContact:
    """One stretch of load on one plate and the foot it was assigned to.

    ``plate`` is the 0-based index in FORCE_PLATFORM (``"plate 1"`` in messages is index 0).
    ``start_s`` and ``end_s`` are the first and last analog sample times with the low-passed
    vertical force above the threshold. ``side`` is ``"r"``, ``"l"`` or None when no foot was
    found on the plate; ``valid`` is False (with ``reason``) when the load is not one foot's
    stance (:func:`contacts`: both feet on the plate, too short, too light, the foot partly off
    the plate or across two, no foot found). ``peak_N``: the low-passed vertical force's peak.
    """

    plate: int
    side: str | None
    start_s: float
    end_s: float
    valid: bool
    reason: str = ""
    peak_N: float = float("nan")


# --------------------------------------------------------------------------------------------
# Plates from the analog channels
# --------------------------------------------------------------------------------------------


def plates_from_c3d(
    c3d: C3DFile, settings: ForceplatesSettings, up: np.ndarray | None = None
) -> tuple[list[ForcePlate], list[str]]:
    """Every usable force plate of a C3D file, in the lab frame at the analog rate.

    ``settings`` is the ``[forceplates]`` section (``cop_threshold_N``, ``baseline``); ``up`` the
    trial's lab vertical (unit vector; by default found once from the markers, see
    :func:`iter_plates`). Returns the plates and one-line notes (plates skipped and why, units
    assumed, baselines not applied, each plate's sign and the rule that fired; the sign notes
    contain :data:`SIGN_RULE`) for the quality log. Never raises for a broken plate.
    """
    warnings: list[str] = []
    return list(iter_plates(c3d, settings, warnings, up)), warnings


def iter_plates(
    c3d: C3DFile, settings: ForceplatesSettings, warnings: list[str], up: np.ndarray | None = None
) -> Iterator[ForcePlate]:
    """The plates of :func:`plates_from_c3d` one at a time, each built when asked for (a trial's
    plates at the analog rate are its largest arrays); the warnings are appended as they come.

    ``up`` is the lab vertical every plate's sign is decided along (ingest passes the trial's,
    from the pelvis above the feet). Without it, one vertical is found for the whole file: the
    normal of the first plate whose corners read, on the side the median marker lies.
    """
    fp = c3d.parameters.get("FORCE_PLATFORM", {})
    used = int(np.asarray(fp.get("USED", [0])).ravel()[0]) if "USED" in fp else 0
    if up is None:
        up = _file_up(c3d, fp, used)
    for index in range(used):
        notes: list[str] = []
        try:
            plate = _plate(c3d, fp, index, settings, np.asarray(up, dtype=float), notes)
        except _BrokenPlate as skip:
            warnings.append(f"force plate {index + 1}: {skip} {PLATE_SKIPPED}")
            continue
        except (ValueError, TypeError, IndexError, ZeroDivisionError) as err:  # odd parameters
            cause = " ".join(str(err).split()) or type(err).__name__
            warnings.append(
                f"force plate {index + 1}: unreadable metadata ({cause}) {PLATE_SKIPPED}"
            )
            continue
        warnings += [f"force plate {index + 1}: {note}" for note in notes]
        yield plate
        del plate  # before the next one is built: one plate at the analog rate at a time


def _file_up(c3d: C3DFile, fp: dict[str, Any], used: int) -> np.ndarray:
    """One lab vertical for every plate of a file when the caller knows none: the normal of the
    first plate whose corners read, pointing to the side of it where the median marker lies
    (the subject walks on the plates); +Z without plates or markers."""
    points = c3d.points * c3d.point_scale_m if c3d.points.size else np.zeros((0, 0, 3))
    flat = points.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1) & np.any(flat != 0, axis=1)]
    flat = flat[:: max(1, len(flat) // 20000)]
    for index in range(used):
        try:
            corners = _corners_m(fp, index, c3d.point_scale_m)
        except (_BrokenPlate, ValueError, TypeError, IndexError):
            continue
        normal = unit_vector(np.cross(corners[0] - corners[1], corners[0] - corners[3]))
        if len(flat) and np.median((flat - corners.mean(axis=0)) @ normal) < 0:
            return -normal
        return normal
    return np.array([0.0, 0.0, 1.0])


def _param_column(fp: dict[str, Any], name: str, shape: tuple[int, ...], index: int) -> np.ndarray:
    """Plate ``index``'s block of a FORCE_PLATFORM parameter whose per-plate block is ``shape``."""
    if name not in fp:
        raise _BrokenPlate(f"FORCE_PLATFORM:{name} is missing")
    flat = np.asarray(fp[name]).ravel(order="F")
    size = int(np.prod(shape))
    if flat.size < size * (index + 1):
        raise _BrokenPlate(f"FORCE_PLATFORM:{name} has no entry for this plate")
    return flat[size * index : size * (index + 1)].reshape(shape, order="F").astype(float)


def _plate(
    c3d: C3DFile,
    fp: dict[str, Any],
    index: int,
    settings: ForceplatesSettings,
    up_lab: np.ndarray,
    notes: list[str],
) -> ForcePlate:
    """Plate ``index`` of the file (module docstring: the steps and the choices)."""
    plate_type = int(_param_column(fp, "TYPE", (1,), index)[0])
    if plate_type not in _CHANNELS_PER_TYPE:
        raise _BrokenPlate(f"TYPE {plate_type} is not supported (types 1-4 are)")
    n_channels = _CHANNELS_PER_TYPE[plate_type]
    if c3d.analogs.size == 0 or c3d.analog_rate_hz <= 0:
        raise _BrokenPlate("the file has no analog data")
    channel_rows = np.asarray(fp.get("CHANNEL", np.zeros((0, 0))))
    if channel_rows.ndim == 1:  # a single plate's column stored flat
        channel_rows = channel_rows.reshape(-1, 1)
    rows = channel_rows.shape[0] if channel_rows.ndim == 2 else 0
    if rows < n_channels:
        raise _BrokenPlate(
            f"TYPE {plate_type} needs {n_channels} channels but FORCE_PLATFORM:CHANNEL has {rows}"
        )
    channels = _param_column(fp, "CHANNEL", (rows,), index)[:n_channels].astype(int)
    n_analog = c3d.analogs.shape[1]
    bad = [int(ch) for ch in channels if not 1 <= ch <= n_analog]
    if bad:
        raise _BrokenPlate(f"channel {bad[0]} does not exist (the file has {n_analog})")
    values = c3d.analogs[:, channels - 1]  # a copy: scaled in place below
    if plate_type == 4:  # the matrix maps the channels to loads in the channels' stated units
        values = values @ _cal_matrix(fp, index, notes).T
    units = [c3d.analog_units[ch - 1] for ch in channels]
    point_scale = c3d.point_scale_m
    factors = _channel_factors(plate_type, units, point_scale, notes)
    values *= factors

    corners = _corners_m(fp, index, point_scale)
    x_axis = unit_vector(corners[0] - corners[1])
    z_axis = unit_vector(np.cross(x_axis, corners[0] - corners[3]))
    rotation = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])  # R = [x̂ ŷ ẑ]
    centre = corners.mean(axis=0)

    origin_m = _param_column(fp, "ORIGIN", (3,), index) * point_scale
    poly = _cop_polynomial(fp, index) if plate_type == 3 else None

    def plate_wrench(v: np.ndarray) -> Wrench:
        return _plate_frame_loads(plate_type, v, origin_m, poly)

    if settings.baseline == "zero":
        values = _apply_zero_baseline(c3d, fp, plate_type, values, notes)
    wrench = plate_wrench(values)
    if plate_type in (2, 4):
        half_size = np.abs((corners - centre) @ rotation[:, :2]).max(axis=0)
        wrench = _check_moment_unit(
            values,
            wrench,
            factors[3],
            half_size,
            point_scale,
            settings.cop_threshold_N,
            plate_wrench,
            notes,
        )
    force_p, cop_p, tz = wrench
    with np.errstate(invalid="ignore"):  # COP of unloaded samples: masked below
        cop = cop_p @ rotation.T + centre
        free_moment = np.outer(tz, z_axis)
    up = z_axis if z_axis @ up_lab > 0 else -z_axis  # the plate normal on the lab's up side
    force = force_p @ rotation.T
    vertical = force @ up
    flip, rule = reaction_sign(vertical, c3d.analog_rate_hz, settings.cop_threshold_N)
    if flip:
        for array in (force, free_moment, vertical):
            np.negative(array, out=array)
    notes.append(rule)
    unloaded = ~(vertical > settings.cop_threshold_N)
    cop[unloaded] = np.nan
    free_moment[unloaded] = np.nan
    return ForcePlate(
        index=index,
        type=plate_type,
        corners_m=corners,
        rate_hz=c3d.analog_rate_hz,
        force_N=force,
        cop_m=cop,
        free_moment_Nm=free_moment,
        channels=tuple(c3d.analog_labels[ch - 1] for ch in channels),
    )


def _unit_key(unit: str) -> str:
    return unit.strip().lower().replace(" ", "").replace("·", ".")


def _channel_factors(
    plate_type: int, units: list[str], point_scale_m: float, notes: list[str]
) -> np.ndarray:
    """Factor per channel from ANALOG:UNITS to N, N·m or m.

    A force channel in an unknown unit (volts in files whose SCALE already gives newtons) is
    read as N; a moment channel in an unknown unit as N·(POINT:UNITS), the unit the C3D
    calibration uses when nothing else is said; each assumption is reported.
    """
    kinds = {
        1: ["force"] * 3 + ["length"] * 2 + ["moment"],
        2: ["force"] * 3 + ["moment"] * 3,
        3: ["force"] * 8,
        4: ["force"] * 3 + ["moment"] * 3,
    }[plate_type]
    defaults = {"force": 1.0, "moment": point_scale_m, "length": point_scale_m}
    tables = {"force": _FORCE_UNITS, "moment": _MOMENT_UNITS, "length": _LENGTH_UNITS}
    shown = {
        "force": "N",
        "moment": f"N·{_point_unit_name(point_scale_m)}",
        "length": "POINT:UNITS",
    }
    factors = np.empty(len(kinds))
    assumed: dict[str, set[str]] = {}
    for k, (kind, unit) in enumerate(zip(kinds, units, strict=True)):
        key = _unit_key(unit)
        if key in tables[kind]:
            factors[k] = tables[kind][key]
        else:
            factors[k] = defaults[kind]
            assumed.setdefault(kind, set()).add(unit or "(none)")
    for kind, found in assumed.items():
        notes.append(f"{kind} channel unit {', '.join(sorted(found))!r} read as {shown[kind]}")
    return factors


def _cop_off_plate(wrench: Wrench, half_size: np.ndarray, threshold_N: float) -> float:
    """Median over loaded samples of how far the COP lies out, in plate half-sizes (≤ 1 on)."""
    force, cop, _ = wrench
    loaded = np.abs(force[:, 2]) > threshold_N
    if not loaded.any():
        return 0.0
    return float(np.median(np.max(np.abs(cop[loaded, :2]) / half_size, axis=1)))


def _check_moment_unit(
    values: np.ndarray,
    wrench: Wrench,
    stated_factor: float,
    half_size: np.ndarray,
    point_scale_m: float,
    threshold_N: float,
    plate_wrench: Callable[[np.ndarray], Wrench],
    notes: list[str],
) -> Wrench:
    """The plate-frame loads, with the moments in N·(POINT:UNITS) when the stated moment unit
    puts the COP off the plate (``wrench``: the loads of ``values`` as stated).

    Some files label moment channels "Nm" while the values are N·mm (the c3d.org Vicon 370
    sample_03: a COP 78 m from the plate as labelled, on the plate in N·mm). The COP of a real
    load lies on the plate, so the stated unit is kept unless the COP it gives is off the plate
    (median beyond 1.5 half-sizes) and N·(POINT:UNITS) puts it on.
    """
    if _cop_off_plate(wrench, half_size, threshold_N) <= 1.5:
        return wrench
    if stated_factor != point_scale_m:
        rescaled = values.copy()
        rescaled[:, 3:6] *= point_scale_m / stated_factor
        rescaled_wrench = plate_wrench(rescaled)
        if _cop_off_plate(rescaled_wrench, half_size, threshold_N) <= 1.5:
            notes.append(
                "moment channels in the stated unit put the COP off the plate; "
                f"read as N·{_point_unit_name(point_scale_m)}"
            )
            return rescaled_wrench
    notes.append("the COP lies off the plate (check CORNERS, ORIGIN and the moment units)")
    return wrench


def _point_unit_name(scale: float) -> str:
    return {1e-3: "mm", 1e-2: "cm", 1.0: "m"}.get(scale, "POINT unit")


def _corners_m(fp: dict[str, Any], index: int, point_scale_m: float) -> np.ndarray:
    """The (4, 3) corners in metres, checked to be a plate-sized rectangle."""
    corners = _param_column(fp, "CORNERS", (3, 4), index).T * point_scale_m
    if not np.all(np.isfinite(corners)):
        raise _BrokenPlate("FORCE_PLATFORM:CORNERS are not finite numbers")
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)  # 1-2, 2-3, 3-4, 4-1
    low, high = _PLATE_SIDE_RANGE_M
    if not (np.all(edges >= low) and np.all(edges <= high)):
        raise _BrokenPlate(
            "FORCE_PLATFORM:CORNERS do not describe a plate "
            f"(edges {', '.join(f'{e:.3g}' for e in edges)} m)"
        )
    if (
        abs(edges[0] - edges[2]) > _RECTANGLE_TOLERANCE_M
        or abs(edges[1] - edges[3]) > _RECTANGLE_TOLERANCE_M
    ):
        raise _BrokenPlate("FORCE_PLATFORM:CORNERS are not a rectangle")
    return corners


def _cal_matrix(fp: dict[str, Any], index: int, notes: list[str]) -> np.ndarray:
    """Type 4 calibration matrix, element (i, j) at C3D index (i, j) (first index fastest)."""
    if np.asarray(fp.get("CAL_MATRIX", [])).size == 0:
        notes.append("TYPE 4 without CAL_MATRIX: identity used")
        return np.eye(6)
    return _param_column(fp, "CAL_MATRIX", (6, 6), index)


def _cop_polynomial(fp: dict[str, Any], index: int) -> np.ndarray | None:
    """Kistler FPCOPPOLY coefficients P0 … P11 of this plate, or None when absent or all zero."""
    if np.asarray(fp.get("FPCOPPOLY", [])).size < 12 * (index + 1):
        return None
    poly = _param_column(fp, "FPCOPPOLY", (12,), index)
    return poly if np.any(poly != 0) else None


def _origin_vector(plate_type: int, origin_m: np.ndarray) -> np.ndarray:
    """ORIGIN with the sign convention of the module docstring (z ≤ 0 afterwards)."""
    if origin_m[2] <= 0:
        return origin_m
    if plate_type == 3:
        return origin_m * np.array([1.0, 1.0, -1.0])
    return -origin_m


def _plate_fz(plate_type: int, values: np.ndarray) -> np.ndarray:
    """The plate-frame vertical force of the channels: Fz, or Kistler's fz1 + … + fz4."""
    if plate_type == 3:
        return values[:, 4] + values[:, 5] + values[:, 6] + values[:, 7]
    return values[:, 2]


def _plate_frame_loads(
    plate_type: int,
    values: np.ndarray,
    origin_m: np.ndarray,
    poly: np.ndarray | None,
) -> Wrench:
    """Force (Ta, 3), COP (Ta, 3) relative to the surface centre, and T_z (Ta,), plate frame."""
    origin = _origin_vector(plate_type, origin_m)
    if plate_type == 1:
        force = values[:, 0:3]
        cop = np.column_stack([values[:, 3], values[:, 4], np.zeros(len(values))])
        return force, cop, values[:, 5]
    if plate_type == 3:
        force, moment = _kistler_wrench(values, origin)
    else:
        force, moment = values[:, 0:3], values[:, 3:6] + np.cross(values[:, 0:3], origin)
    with np.errstate(divide="ignore", invalid="ignore"):  # Fz = 0: COP undefined, masked later
        cop_x = -moment[:, 1] / force[:, 2]
        cop_y = moment[:, 0] / force[:, 2]
        if poly is not None:
            cop_x, cop_y = _kistler_cop_correction(cop_x, cop_y, poly)
        tz = moment[:, 2] - (cop_x * force[:, 1] - cop_y * force[:, 0])
    return force, np.column_stack([cop_x, cop_y, np.zeros(len(values))]), tz


def _kistler_wrench(ch: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kistler 8-channel force and moment about the surface centre (METHODS §6.2)."""
    a, b, az0 = origin
    fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4 = ch.T
    force = np.column_stack([fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4])
    mx = b * (fz1 + fz2 - fz3 - fz4) + force[:, 1] * az0
    my = a * (-fz1 + fz2 + fz3 - fz4) - force[:, 0] * az0
    mz = b * (-fx12 + fx34) + a * (fy14 - fy23)
    return force, np.column_stack([mx, my, mz])


def _kistler_cop_correction(
    cop_x: np.ndarray, cop_y: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kistler COP correction, both offsets from the uncorrected COP in mm (see module doc)."""
    x, y = cop_x * 1e3, cop_y * 1e3
    dx = (p[0] * y**4 + p[1] * y**2 + p[2]) * x**3 + (p[3] * y**4 + p[4] * y**2 + p[5]) * x
    dy = (p[6] * x**4 + p[7] * x**2 + p[8]) * y**3 + (p[9] * x**4 + p[10] * x**2 + p[11]) * y
    return (x - dx) * 1e-3, (y - dy) * 1e-3


def _apply_zero_baseline(
    c3d: C3DFile, fp: dict[str, Any], plate_type: int, values: np.ndarray, notes: list[str]
) -> np.ndarray:
    """Subtract the mean of the ZERO frames from the force and moment channels (module doc)."""
    zero = np.asarray(fp.get("ZERO", [0, 0])).ravel()
    if zero.size < 2:
        return values
    first, last = int(zero[0]), int(zero[1])
    if first < 1 or last < first:
        return values
    per_frame = max(1, round(c3d.analog_rate_hz / c3d.point_rate_hz))
    window = slice((first - 1) * per_frame, min(last * per_frame, len(values)))
    if window.start >= len(values):
        notes.append(f"ZERO frames {first}-{last} are beyond the data; no baseline")
        return values
    offsets = values[window].mean(axis=0)
    if plate_type == 1:
        offsets[3:5] = 0.0  # COP channels are positions, not offsets
    fz = _plate_fz(plate_type, values)
    unloaded_level = np.median(fz)  # in a walking trial a plate is unloaded most of the time
    departure = abs(fz[window].mean() - unloaded_level)
    if departure > max(_LOADED_BASELINE_N, _LOADED_BASELINE_FRACTION * np.ptp(fz)):
        notes.append(
            f"loaded during ZERO frames {first}-{last} ({departure:.0f} N above its usual "
            "level); no baseline"
        )
        return values
    values -= offsets  # our own copy of the channels (see _plate)
    return values


#: The words that end the note of a plate left out (the quality log files it as
#: ``plate_rejected``; a note on a plate that is used is a ``plate_note``).
PLATE_SKIPPED = "(plate skipped)"
#: Words every plate-sign note contains (the quality log files them as ``plate_sign``).
SIGN_RULE = "over its contacts"


def reaction_sign(vertical_N: np.ndarray, rate_hz: float, threshold_N: float) -> tuple[bool, str]:
    """Whether a plate's channels must be negated to give the reaction on the subject, and the
    rule that decided it, in words (METHODS §6.3, §16).

    The reaction of the floor on a loading foot pushes up, so over a loaded plate's contacts
    (the samples whose vertical force is beyond ``threshold_N`` either way) its vertical force
    has one sign; the sign of its sum there (the vertical impulse) decides, the same rule for
    every plate. A plate never loaded beyond the threshold has no contact to tell: kept.
    """
    loaded = np.abs(vertical_N) > threshold_N
    if not loaded.any():
        return False, f"never loaded beyond {threshold_N:g} N: no contact {SIGN_RULE} to tell"
    seconds = f"{loaded.sum() / rate_hz:.2f} s loaded"
    if np.sum(vertical_N[loaded]) < 0:
        return True, f"vertical force negative {SIGN_RULE} ({seconds}): F and M flipped"
    return False, f"vertical force positive (up) {SIGN_RULE} ({seconds}): kept"


# --------------------------------------------------------------------------------------------
# Loads per foot
# --------------------------------------------------------------------------------------------

_MIN_CONTACT_S = 0.02  # shorter supra-threshold stretches are noise, not foot contacts
_FOOT_HEIGHT_M = 0.15  # foot markers of a foot standing on the plate lie below this
_FOOT_SPEED_M_S = 1.5  # a foot standing on the plate moves slower than this (swing: 3-5 m/s)
_ON_PLATE_FRACTION = 0.5  # the assigned foot is on the plate for at least this part of contact
_BOTH_FEET_FRACTION = 0.1  # the other foot on the plate this long makes the contact invalid
_COP_TOLERANCE_M = 0.01  # a COP this far outside the outline is not a load on the plate alone
_PARTLY_OFF = "foot partly off the plate"


#: Added to the loads before their low-pass and taken off after it. A plate that reads exactly
#: zero for long stretches (unloaded; simulated trials) otherwise sends the filter's decaying
#: response into subnormal numbers, where it lingers and the arithmetic runs far slower
#: (timings in bench/figures.md). The offset lies below the
#: last digit of any value above 1e-280 in size, so those outputs are unchanged to the bit, and
#: a column of zeros is set back to exact zeros.
_SUBNORMAL_GUARD = 1e-300


def lowpass_loads(signal: np.ndarray, rate_hz: float, settings: ForceplatesSettings) -> np.ndarray:
    """Zero-lag Butterworth of plate loads (T, K) along axis 0 ([forceplates] lowpass_hz and
    lowpass_order; the "uncorrected" convention of :func:`pipeline.stages.signals.design_hz`: order
    doubled, cut-off at −6 dB), also used for .mot forces."""
    nyquist = 0.5 * rate_hz
    if settings.lowpass_hz >= nyquist or len(signal) <= 3 * (2 * settings.lowpass_order + 1):
        return signal.copy()
    order = int(settings.lowpass_order)
    guarded = signal + _SUBNORMAL_GUARD
    smooth = lowpass(guarded, rate_hz, settings.lowpass_hz, order, convention="uncorrected")
    smooth -= _SUBNORMAL_GUARD
    smooth[:, ~np.any(signal != 0, axis=0)] = 0.0
    return smooth


@dataclass
class _FilteredPlate:
    """A plate's loads low-passed at the analog rate, with its contact stretches."""

    time_s: np.ndarray
    force_N: np.ndarray
    cop_m: np.ndarray
    free_moment_Nm: np.ndarray
    stretches: list[tuple[int, int]]


def _filter_plate(
    plate: ForcePlate, vertical: np.ndarray, t0_s: float, settings: ForceplatesSettings
) -> _FilteredPlate:
    """Low-pass a plate's force over the whole record and its COP and free moment per contact.

    The force is a continuous signal (about zero in swing), so it is filtered over the whole
    trial. The COP and free moment exist only while the foot loads the plate: NaN elsewhere, and
    unbounded as Fz → 0. Filtering them across the gaps (or filtering COP·Fz products and
    dividing back) would smear edge values into the stance; so each contact stretch — a run of
    the low-passed vertical force above the threshold — is filtered on its own (filtfilt's odd
    extension at both ends), after filling the few raw samples below the threshold inside it.
    The stretches are :func:`pipeline.model.contacts.loaded_stretches` of the low-passed force above
    ``[forceplates] cop_threshold_N`` (no hysteresis: they bound where a COP exists), at least
    ``_MIN_CONTACT_S`` long.
    """
    rate = plate.rate_hz
    time_s = t0_s + np.arange(len(plate.force_N)) / rate
    force = lowpass_loads(plate.force_N, rate, settings)
    fz = force @ vertical
    n, min_len = len(fz), max(1, round(_MIN_CONTACT_S * rate))
    found = loaded_stretches(
        np.where(np.isfinite(fz), fz, 0.0),  # a sample without a reading loads nothing
        rate,
        threshold_N=settings.cop_threshold_N,
        min_contact_s=_MIN_CONTACT_S,
    )
    # cut by the record's edge: from its first or to its last sample, kept when long enough
    bounded = [(0 if a is None else a, n if b is None else b) for a, b in found]
    stretches = [(a, b) for a, b in bounded if b - a >= min_len]
    cop = np.full_like(plate.cop_m, np.nan)
    free = np.full_like(plate.free_moment_Nm, np.nan)
    kept = []
    for a, b in stretches:
        valid = np.all(np.isfinite(plate.cop_m[a:b]), axis=1)
        if not valid.any():
            continue
        kept.append((a, b))
        idx = np.arange(a, b)
        for target, source in ((cop, plate.cop_m), (free, plate.free_moment_Nm)):
            filled = np.column_stack(
                [np.interp(idx, idx[valid], source[a:b][valid, k]) for k in range(3)]
            )
            target[a:b] = lowpass_loads(filled, rate, settings)
    return _FilteredPlate(time_s, force, cop, free, kept)


def _foot_state(
    markers: dict[str, np.ndarray],
    names: list[str],
    time_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: the foot markers (T, M, 3), their centroid (T, 3) and centroid speed (T,)."""
    present = [markers[n] for n in names if n in markers]
    if not present:
        nan = np.full((len(time_s), 3), np.nan)
        return nan[:, None, :], nan, np.full(len(time_s), np.nan)
    stack = np.stack(present, axis=1)
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", RuntimeWarning)  # frames with every marker missing
        centroid = np.nanmean(stack, axis=1)
    speed = (
        np.linalg.norm(np.gradient(centroid, time_s, axis=0), axis=1)
        if len(time_s) > 1
        else np.full(len(time_s), np.nan)
    )
    return stack, centroid, speed


def _plate_coordinates(plate: ForcePlate, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (…, 3) in the plate's surface frame: (x, y) from the centre, and the corners'."""
    corners = plate.corners_m
    x_axis = unit_vector(corners[0] - corners[1])
    z_axis = unit_vector(np.cross(x_axis, corners[0] - corners[3]))
    y_axis = np.cross(z_axis, x_axis)
    centre = corners.mean(axis=0)
    basis = np.column_stack([x_axis, y_axis])
    return (points - centre) @ basis, (corners - centre) @ basis


def _outside_by(plate: ForcePlate, points: np.ndarray) -> np.ndarray:
    """How far (m) each point (…, 3) lies outside the plate outline (≤ 0 inside)."""
    local, corner_xy = _plate_coordinates(plate, points)
    half = np.abs(corner_xy).max(axis=0)
    return np.max(np.abs(local) - half, axis=-1)


def _on_plate(
    plate: ForcePlate,
    feet: tuple[np.ndarray, np.ndarray, np.ndarray],
    vertical: np.ndarray,
) -> np.ndarray:
    """Frames where the foot stands on the plate: a foot marker inside, the foot low and still."""
    stack, centroid, speed = feet
    surface = plate.corners_m.mean(axis=0)
    height = (centroid - surface) @ vertical
    with np.errstate(invalid="ignore"):
        inside = np.any(_outside_by(plate, stack) <= 0, axis=1)
        return inside & (height < _FOOT_HEIGHT_M) & (speed < _FOOT_SPEED_M_S)


def _assign(
    plate: ForcePlate,
    frames: np.ndarray,
    flat_frames: np.ndarray,
    feet: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    on_plate: dict[str, np.ndarray],
    margin_m: float,
) -> tuple[str | None, bool, str]:
    """Side, validity and reason for one contact whose point frames are ``frames``
    (``on_plate``: each side's :func:`_on_plate` frames; ``flat_frames``: the middle of the
    contact, where the whole sole is down)."""
    fraction = {
        side: float(np.mean(on_plate[side][frames])) if len(frames) else 0.0 for side in feet
    }
    if not fraction or max(fraction.values()) < _ON_PLATE_FRACTION:
        shown = ", ".join(f"{s} {f:.0%}" for s, f in fraction.items())
        return None, False, f"no foot on the plate during the contact ({shown or 'no markers'})"
    side = max(fraction, key=fraction.__getitem__)
    others = [s for s in fraction if s != side and fraction[s] >= _BOTH_FEET_FRACTION]
    if others:
        return (
            side,
            False,
            f"both feet on the plate ({side} {fraction[side]:.0%}, "
            + ", ".join(f"{s} {fraction[s]:.0%}" for s in others)
            + ")",
        )
    overhang = _outside_by(plate, feet[side][0][flat_frames])
    if np.any(overhang > margin_m):
        return (
            side,
            False,
            f"{_PARTLY_OFF} at mid-stance ({np.nanmax(overhang):.3f} m): heel or toe on the edge",
        )
    if not np.all(np.isfinite(overhang)):
        return side, False, "foot markers missing at mid-stance"
    return side, True, ""


def contacts(
    plates: list[ForcePlate],
    markers: dict[str, np.ndarray],
    point_time_s: np.ndarray,
    vertical: np.ndarray,
    settings: ForceplatesSettings,
    foot_markers: dict[str, list[str]],
    body_weight_N: float | None = None,
) -> list[PlateContact]:
    """Contact stretches of every plate with the foot on it and whether the load is a stance.

    A contact is a run of the low-passed vertical force above ``cop_threshold_N`` lasting at
    least 20 ms. Its foot is the one that stands on the plate — a foot marker inside the outline,
    the foot-marker centroid lower than 0.15 m above the surface and slower than 1.5 m/s (a foot
    swinging over the plate is fast) — for at least half of the contact frames (pyCGM2's
    foot-to-plate matching uses the heel and toe inside the corners; METHODS §7).

    It is a stance, usable for kinetics and events, only when it passes the rules of METHODS
    §16 (Kirtley 2006, ch. 5), each failure given as the contact's reason:

    * one foot alone: the other foot standing on the plate for 10 % of the contact or more
      makes it invalid;
    * long enough: above the threshold for ``min_stance_s`` (0.2 s; the shortest stance of fast
      walking is about 0.35 s), unless cut by the record's start or end;
    * heavy enough: a peak of at least ``min_stance_peak_fraction`` (0.5) of ``body_weight_N``
      (a whole foot peaks at 1.0-1.3 body weights in walking), or without a known body weight
      of the trial's largest contact peak;
    * on the plate: the COP, while the force is above half its peak, inside the outline, and no
      foot marker (heel, toe, ankle) outside it by more than ``foot_margin_m`` (default 5 cm)
      over the middle third of the contact, where the whole sole is down; a foot partly off two
      plates at once is named as across them. The margin is that large because markers are not
      the sole: the heel marker's centre sits 2–3 cm behind the heel's skin (marker radius,
      base, shoe) and above the rounded heel pad, so a heel marker 4.5 cm past the edge
      (PiG_Motion-FlatFoot-Full, right foot, a contact Vicon kept) still has the heel's load on
      the plate.
    """
    feet = _feet(markers, point_time_s, foot_markers)
    found = [
        c
        for plate in plates
        for c in _plate_contacts(plate, feet, point_time_s, vertical, settings)[1]
    ]
    return _trial_stance_rules(found, settings, body_weight_N)


def _feet(
    markers: dict[str, np.ndarray], point_time_s: np.ndarray, foot_markers: dict[str, list[str]]
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each side's foot state (:func:`_foot_state`), computed once for every plate."""
    return {side: _foot_state(markers, names, point_time_s) for side, names in foot_markers.items()}


def _plate_contacts(
    plate: ForcePlate,
    feet: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    point_time_s: np.ndarray,
    vertical: np.ndarray,
    settings: ForceplatesSettings,
) -> tuple[_FilteredPlate, list[PlateContact]]:
    """One plate's contacts with the rules a plate decides alone (:func:`contacts`)."""
    filtered = _filter_plate(plate, vertical, float(point_time_s[0]), settings)
    frame = np.arange(len(point_time_s))
    contact_frames = [
        frame[frames_between(point_time_s, filtered.time_s[a], filtered.time_s[b - 1])]
        for a, b in filtered.stretches
    ]
    # where each foot stands on the plate, judged on the contacts' frames only (frame by frame)
    judged = np.unique(np.concatenate([np.zeros(0, dtype=int), *contact_frames]))
    on_plate = {}
    for side, state in feet.items():
        on_plate[side] = np.zeros(len(point_time_s), dtype=bool)
        on_plate[side][judged] = _on_plate(plate, tuple(a[judged] for a in state), vertical)
    margin = float(settings.foot_margin_m)
    min_stance_s = float(settings.min_stance_s)
    fz = filtered.force_N @ vertical
    last = len(fz)
    found = []
    for (a, b), frames in zip(filtered.stretches, contact_frames, strict=True):
        start, end = filtered.time_s[a], filtered.time_s[b - 1]
        from_mid = np.abs(point_time_s - 0.5 * (start + end))
        flat = np.flatnonzero(from_mid <= (end - start) / 6.0)  # the middle third
        if not len(flat):
            flat = np.array([int(np.argmin(from_mid))])
        side, valid, reason = _assign(plate, frames, flat, feet, on_plate, margin)
        peak = float(fz[a:b].max())
        cut = a == 0 or b == last  # loaded at the record's edge: its length is unknown
        if valid and not cut and end - start < min_stance_s:
            valid, reason = (
                False,
                f"too short for a stance ({end - start:.2f} s < {min_stance_s:g} s)",
            )
        if valid:
            strong = fz[a:b] > 0.5 * peak
            off_by = _outside_by(plate, filtered.cop_m[a:b][strong])
            if np.any(off_by > _COP_TOLERANCE_M):
                valid, reason = False, f"COP off the plate ({np.nanmax(off_by):.3f} m)"
        found.append(PlateContact(plate.index, side, float(start), float(end), valid, reason, peak))
    return filtered, found


def _trial_stance_rules(
    found: list[PlateContact], settings: ForceplatesSettings, body_weight_N: float | None
) -> list[PlateContact]:
    """The rules that need every plate's contacts (:func:`contacts`): the peak against body
    weight or the trial's largest contact peak, and a foot partly off two plates at once."""
    fraction = float(settings.min_stance_peak_fraction)
    if body_weight_N:
        reference, of_what = float(body_weight_N), "body weight"
    else:
        peaks = [c.peak_N for c in found if np.isfinite(c.peak_N)]
        reference, of_what = (max(peaks) if peaks else 0.0), "the trial's largest contact peak"
    out = []
    for c in found:
        if c.valid and c.peak_N < fraction * reference:
            c = replace(
                c,
                valid=False,
                reason=f"too light for a stance (peak {c.peak_N:.0f} N < {fraction:.0%} of "
                f"{of_what}, {reference:.0f} N)",
            )
        elif c.reason.startswith(_PARTLY_OFF):
            across = sorted(
                {
                    o.plate + 1
                    for o in found
                    if o.plate != c.plate
                    and o.side == c.side
                    and o.reason.startswith(_PARTLY_OFF)
                    and o.start_s <= c.end_s
                    and o.end_s >= c.start_s
                }
            )
            if across:
                plates = " and ".join(map(str, sorted({c.plate + 1, *across})))
                c = replace(c, reason=f"foot across plates {plates}: a partial contact on each")
        out.append(c)
    return out


def foot_loads(
    plates: Iterable[ForcePlate],
    markers: dict[str, np.ndarray],
    point_time_s: np.ndarray,
    vertical: np.ndarray,
    settings: ForceplatesSettings,
    foot_markers: dict[str, list[str]],
    each_plate: Callable[[ForcePlate, list[PlateContact]], None] | None = None,
    body_weight_N: float | None = None,
) -> tuple[dict[str, FootLoad], list[PlateContact], list[str], list[ForcePlate]]:
    """Ground reaction force, COP and free moment per foot at the point rate (lab frame).

    Each plate is low-passed (see :func:`_filter_plate`), its contacts assigned to a foot and
    judged as stances (:func:`contacts`), and the low-passed loads sampled at the frame times:
    the analog samples of frame k start at the frame time, so plate sample i is at
    ``point_time_s[0] + i / rate``. Several valid plates of one foot are summed: forces add, the
    COP is the vertical-force-weighted mean of the plate COPs, and the free moment is the
    vertical part of Σ T_i + (COP_i − COP) × F_i. A foot without any valid contact is absent
    from the result.

    ``plates`` may be a generator (:func:`iter_plates`): each plate is done with before the next
    is built, so one plate's loads at the analog rate are in memory at a time; its vertical force
    at the analog rate is kept until every plate's contacts are judged. ``each_plate(plate,
    contacts)`` then sees each plate with that vertical force (``force_N``, at the analog rate
    ``rate_hz``; its COP and free moment are the point-rate ones) and its judged contacts: what
    the plate events need. Returns the loads, the contacts (with side and validity, for the
    events), warnings for invalid contacts, and each plate at the point rate (its low-passed
    loads at the frame times, as the feet have them).
    """
    vertical = unit_vector(np.asarray(vertical, dtype=float))
    n = len(point_time_s)
    feet = _feet(markers, point_time_s, foot_markers)
    judged: list[tuple[ForcePlate, np.ndarray, float, list[PlateContact]]] = []
    for plate in plates:
        filtered, found = _plate_contacts(plate, feet, point_time_s, vertical, settings)
        analog_vertical = plate.force_N @ vertical
        reduced = _at_point_rate(plate, filtered, point_time_s)
        judged.append((reduced, analog_vertical, plate.rate_hz, found))
        del plate, filtered  # before the generator builds the next plate
    verdicts = iter(
        _trial_stance_rules([c for *_, f in judged for c in f], settings, body_weight_N)
    )
    parts: dict[str, list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {}
    all_contacts: list[PlateContact] = []
    warnings: list[str] = []
    for reduced, analog_vertical, rate_hz, found in judged:
        found = [next(verdicts) for _ in found]
        if each_plate is not None:
            force = np.outer(analog_vertical, vertical)
            each_plate(replace(reduced, rate_hz=rate_hz, force_N=force), found)
        all_contacts += found
        for contact in found:
            if not contact.valid:
                warnings.append(
                    f"force plate {reduced.index + 1}, contact {contact.start_s:.3f}-"
                    f"{contact.end_s:.3f} s: {contact.reason} (not used)"
                )
                continue
            inside = np.zeros(n, dtype=bool)
            inside[frames_between(point_time_s, contact.start_s, contact.end_s)] = True
            parts.setdefault(contact.side, []).append(
                (reduced.index, inside, reduced.force_N, reduced.cop_m, reduced.free_moment_Nm)
            )
    feet = {side: _sum_plates(items, n, vertical) for side, items in parts.items()}
    return feet, all_contacts, warnings, [reduced for reduced, *_ in judged]


def _at_point_rate(
    plate: ForcePlate, filtered: _FilteredPlate, point_time_s: np.ndarray
) -> ForcePlate:
    """The plate with its low-passed loads sampled at the frame times (NaN COP and free moment
    where the filtered ones are)."""

    def at_frames(signal: np.ndarray) -> np.ndarray:
        return np.column_stack(
            [np.interp(point_time_s, filtered.time_s, signal[:, k]) for k in range(3)]
        )

    frame_s = float(np.median(np.diff(point_time_s))) if len(point_time_s) > 1 else 0.0
    return replace(
        plate,
        rate_hz=1.0 / frame_s if frame_s > 0 else plate.rate_hz,
        force_N=at_frames(filtered.force_N),
        cop_m=at_frames(filtered.cop_m),
        free_moment_Nm=at_frames(filtered.free_moment_Nm),
    )


def _sum_plates(
    items: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    n: int,
    vertical: np.ndarray,
) -> FootLoad:
    """One foot's load from its valid plate contacts (resultant wrench on the floor plane)."""
    contact = np.zeros(n, dtype=bool)
    force = np.zeros((n, 3))
    weighted_cop = np.zeros((n, 3))
    weight = np.zeros(n)
    for _, inside, f, cop, _ in items:
        contact |= inside
        force[inside] += f[inside]
        fz = f[inside] @ vertical
        weighted_cop[inside] += cop[inside] * fz[:, None]
        weight[inside] += fz
    with np.errstate(invalid="ignore", divide="ignore"):
        cop = weighted_cop / weight[:, None]
    free = np.zeros((n, 3))
    for _, inside, f, plate_cop, t in items:
        free[inside] += t[inside] + np.cross(plate_cop[inside] - cop[inside], f[inside])
    free = np.outer(free @ vertical, vertical)
    for array in (force, cop, free):
        array[~contact] = np.nan
    indices = sorted({index + 1 for index, *_ in items})
    source = ("plate " if len(indices) == 1 else "plates ") + "+".join(map(str, indices))
    return FootLoad(force_N=force, cop_m=cop, free_moment_Nm=free, contact=contact, source=source)
