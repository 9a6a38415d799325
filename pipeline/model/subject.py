"""Subject parameters with their sources (DESIGN §2).

Each value is taken from the first source that has it, in this order: ``subject.toml`` in the
session folder (or, in its place, values given in memory: :class:`GivenSubject`), a Vicon ``.vsk``
beside the trial, the C3D ``PROCESSING`` group, a Vicon ``.mp`` beside the trial, a measurement on
the static trial, a measurement on the motion trial itself (:mod:`pipeline.stages.subject_measure`,
METHODS §15), then defaults (the configuration's, and knee and ankle widths proportional to the leg
length), flagged as such. Values are SI inside (lengths in metres; ``subject.toml`` and Vicon files
give millimetres, as labs measure them). Body mass has no default: without it the dynamics stage is
skipped.

Keys: ``mass_kg``, ``height_m``, ``sex``, ``marker_diameter_m``, ``asis_distance_m`` and, per
side ``r_``/``l_``: ``leg_length_m``, ``asis_trochanter_m``, ``knee_width_m``,
``ankle_width_m``; ``static`` (file name of the static trial) and ``markerset`` pass through.
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import SubjectSettings
from ..errors import TrialError
from .trial import Sourced

#: subject.toml keys (DESIGN §2) → (our key, factor to SI); pairs expand to r_/l_ keys.
_TOML_SCALARS = {
    "mass_kg": ("mass_kg", 1.0),
    "height_m": ("height_m", 1.0),
    "marker_diameter_mm": ("marker_diameter_m", 1e-3),
    "asis_distance_mm": ("asis_distance_m", 1e-3),
}
_TOML_PAIRS = {
    "leg_length_mm": "leg_length_m",
    "asis_trochanter_mm": "asis_trochanter_m",
    "knee_width_mm": "knee_width_m",
    "ankle_width_mm": "ankle_width_m",
}
_TOML_TEXT = ("sex", "static", "markerset")

#: Where a subject value can come from besides subject.toml, for the messages (DESIGN §2).
OTHER_SOURCES = "a .vsk beside the trial, the C3D PROCESSING group, or a static trial"


def toml_key(key: str) -> str:
    """The ``subject.toml`` key a user writes for one of our keys (``r_knee_width_m`` →
    ``knee_width_mm``), for the messages (DESIGN §2)."""
    base = key[2:] if key[:2] in ("r_", "l_") else key
    for toml, (ours, _) in _TOML_SCALARS.items():
        if ours == base:
            return toml
    for toml, ours in _TOML_PAIRS.items():
        if ours == base:
            return toml
    return base


def missing_value(key: str, needed_for: str, unmeasured: str = "") -> str:
    """The message for a subject value no source gave: the subject.toml key, the side, why the
    trial could not measure it (``unmeasured``, when known) and the other sources
    (``leg_length_mm`` unknown (right): needed for … )."""
    side = {"r_": " (right)", "l_": " (left)"}.get(key[:2], "")
    why = f"; not measurable on this trial: {unmeasured}" if unmeasured else ""
    return (
        f"{toml_key(key)}{side} unknown: needed for {needed_for}{why}; give it in subject.toml "
        f"or through {OTHER_SOURCES}"
    )


#: Plausible ranges (SI) for a human subject; a value outside is refused with the reason.
PLAUSIBLE = {
    "mass_kg": (2.0, 300.0),
    "height_m": (0.4, 2.6),
    "marker_diameter_m": (0.002, 0.05),
    "asis_distance_m": (0.05, 0.5),
    "leg_length_m": (0.2, 1.4),
    "asis_trochanter_m": (0.0, 0.2),
    "knee_width_m": (0.03, 0.25),
    "ankle_width_m": (0.02, 0.2),
    "thigh_rotation_rad": (-1.6, 1.6),
    "shank_rotation_rad": (-1.6, 1.6),
}


def _outside(key: str, value: float, source: str) -> str | None:
    """Why a value is not plausible for a human subject, or None when it is."""
    base = key[2:] if key[:2] in ("r_", "l_") else key
    low, high = PLAUSIBLE.get(base, (float("-inf"), float("inf")))
    if low <= value <= high:
        return None
    return f"subject value {key} = {value:g} from {source} is outside {low:g}–{high:g}"


def _plausible(key: str, value: float, source: str, trial: str) -> None:
    reason = _outside(key, value, source)
    if reason is not None:
        raise TrialError(trial, reason)


def plausible_measurements(
    measured: Mapping[str, Sourced],
) -> tuple[dict[str, Sourced], list[str]]:
    """The measured values within :data:`PLAUSIBLE`, and a note for each one left out (a
    measurement on odd markers is not used, rather than failing the trial)."""
    kept, notes = {}, []
    for key, item in measured.items():
        reason = _outside(key, float(item.value), item.source)
        if reason is None:
            kept[key] = item
        else:
            notes.append(f"{reason}: not used")
    return kept, notes


def _number(where: str, key: str, value: Any, unit: str, trial: str) -> float:
    """A subject number, or a one-line error naming where it was given, the key and the form."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TrialError(
            trial, f"{where}: {key} = {value!r} is not a number; {key} is a number in {unit}"
        )
    return float(value)


@dataclass(frozen=True)
class GivenSubject:
    """Subject values given in ``subject.toml``'s keys and units (DESIGN §2) from somewhere
    other than the session's ``subject.toml`` (a mapping given to :func:`pipeline.process`, or
    a TOML file of another name), ranked where ``subject.toml`` ranks and instead of it.

    ``source`` is the source name ``summary.json`` records with each value; ``where`` names the
    values in messages (the argument, or the file's path); ``values`` are subject.toml keys.
    """

    source: str
    where: str
    values: Mapping[str, Any]

    def layer(self, trial: str) -> tuple[str, dict[str, Any]]:
        """The ``(source, SI values)`` layer of :func:`resolve_subject`; a wrong key or value
        fails ``trial`` with one line naming :attr:`where` and the key."""
        return self.source, subject_values(self.values, self.where, trial)


def read_subject_toml(path: Path, trial: str) -> dict[str, Any]:
    """``subject.toml`` of a session folder, converted to SI keys (DESIGN §2).

    Every error is one line that names the file (its path), the key and the expected form; the
    trial ``trial`` (the one being read for) fails with it.
    """
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise TrialError(trial, f"{path}: not valid TOML ({err})") from err
    except OSError as err:
        raise TrialError(trial, f"{path}: cannot be read ({err.strerror})") from err
    return subject_values(raw, str(path), trial)


def subject_values(raw: Mapping[str, Any], where: str, trial: str) -> dict[str, Any]:
    """Values in ``subject.toml``'s keys and units converted to SI keys (DESIGN §2).

    Every error is one line that names ``where`` (a file's path, or the argument the values were
    given as), the key and the expected form; the trial ``trial`` fails with it.
    """
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key in _TOML_SCALARS:
            name, factor = _TOML_SCALARS[key]
            out[name] = _number(where, key, value, key.rsplit("_", 1)[1], trial) * factor
        elif key in _TOML_PAIRS:
            form = f"{key} = {{ left = …, right = … }} in mm"
            if not isinstance(value, Mapping) or not set(value) <= {"left", "right"}:
                raise TrialError(trial, f"{where}: {key} must be written {form}")
            for side, side_key in (("r", "right"), ("l", "left")):
                if side_key in value:
                    number = _number(where, f"{key}.{side_key}", value[side_key], "mm", trial)
                    out[f"{side}_{_TOML_PAIRS[key]}"] = number * 1e-3
        elif key in _TOML_TEXT:
            out[key] = str(value)
        else:
            known = [*_TOML_SCALARS, *_TOML_PAIRS, *_TOML_TEXT]
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TrialError(
                trial,
                f"{where}: unknown subject key {key!r}{hint}; the keys are {', '.join(known)}",
            )
    return out


def resolve_subject(
    layers: list[tuple[str, Mapping[str, Any]]], defaults: SubjectSettings, trial: str
) -> dict[str, Sourced]:
    """Merge subject values, first found wins; every value keeps the name of its source.

    ``layers`` are ``(source name, values)`` in precedence order; ``defaults`` is the
    ``[subject]`` section (its ``marker_diameter_mm`` and ``sex``). Knee and ankle widths no
    layer gives are defaults from the leg length (:func:`with_default_widths`).
    """
    resolved: dict[str, Sourced] = {}
    for source, values in layers:
        for key, value in values.items():
            if key in resolved or value is None:
                continue
            if isinstance(value, int | float) and not isinstance(value, bool):
                _plausible(key, float(value), source, trial)
                value = float(value)
            resolved[key] = Sourced(value, source)
    fallback = {
        "marker_diameter_m": float(defaults.marker_diameter_mm) * 1e-3,
        "sex": str(defaults.sex),
    }
    for key, value in fallback.items():
        resolved.setdefault(key, Sourced(value, "config default"))
    return with_default_widths(resolved)


def as_float(subject: Mapping[str, Sourced], key: str) -> float | None:
    """The numeric value of a subject key, or None when it is not known."""
    item = subject.get(key)
    return None if item is None else float(item.value)


#: Default knee and ankle widths as fractions of the leg length [derived]: the mean femoral
#: biepicondylar breadth (97.8 mm; Heinz et al. 2003, J Stat Educ 11(2), 507 active adults) and
#: bimalleolar breadth (72.8 mm; ANSUR 1988, Gordon et al. 1989) of adult men — both
#: **[unverified]** transcriptions — over a leg length of (0.530 − 0.039)·H = 0.491 H at a
#: stature H of 1777 mm (hip and ankle heights: Winter 2009, Fig. 4.1, after Drillis & Contini
#: 1966). Used only when no source gives a width and no medial marker measures it; flagged.
WIDTH_PER_LEG_LENGTH = {"knee_width_m": 0.112, "ankle_width_m": 0.084}
#: Start of the source of every default subject value (flagged as such in the report).
DEFAULT_SOURCE = "default: "
_WIDTH_KEYS = {f"{side}_{key}" for side in ("r", "l") for key in WIDTH_PER_LEG_LENGTH}


def source_rank(source: str) -> int:
    """Precedence of a source (DESIGN §2), lower first: 0 given (subject.toml, .vsk,
    PROCESSING, .mp), 1 measured on the static, 2 measured on the motion trial, 3 defaults."""
    if source.startswith("static:"):
        return 1
    if source.startswith("motion:"):
        return 2
    if source.startswith((DEFAULT_SOURCE, "config default")):
        return 3
    return 0


def source_kind(source: str) -> str:
    """How the report flags a value: ``"given"``, ``"measured"`` (on the static or the motion
    trial's markers or plates) or ``"default"``."""
    return ("given", "measured", "measured", "default")[source_rank(source)]


def _rank(item: Any) -> int:
    return source_rank(item.source) if isinstance(item, Sourced) else 0


def _missing(item: Any) -> bool:
    value = getattr(item, "value", item)
    return value is None or (isinstance(value, int | float) and value == 0)


def with_default_widths(subject: Mapping[str, Any]) -> dict[str, Any]:
    """``subject`` with the knee and ankle widths that no source gives set from the side's leg
    length × :data:`WIDTH_PER_LEG_LENGTH` (source ``default: …``); earlier defaults are
    recomputed, so they follow the leg length that won."""
    out = {
        k: v
        for k, v in subject.items()
        if not (k in _WIDTH_KEYS and str(getattr(v, "source", "")).startswith(DEFAULT_SOURCE))
    }
    for side in ("r", "l"):
        leg = out.get(f"{side}_leg_length_m")
        if leg is None or _missing(leg):
            continue
        for key, fraction in WIDTH_PER_LEG_LENGTH.items():
            if _missing(out.get(f"{side}_{key}")):
                out[f"{side}_{key}"] = Sourced(
                    fraction * float(getattr(leg, "value", leg)),
                    f"{DEFAULT_SOURCE}{fraction:g} × leg length (adult proportions; give "
                    f"{toml_key(key)} in subject.toml)",
                )
    return out


def session_subject(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """The subject values of a trial with its session's: per key the value of the best-ranked
    source (:func:`source_rank`; between equals, the earlier layer), a 0 counting as missing
    (Vicon's "not measured"); then the width defaults (:func:`with_default_widths`).

    Typically ``session_subject(trial.subject, calibration.subject)``: the trial's own given
    values, then the static's given and measured values, then the trial's own measurements.
    """
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, item in layer.items():
            if _missing(item):
                merged.setdefault(key, item)
            elif key not in merged or _missing(merged[key]) or _rank(item) < _rank(merged[key]):
                merged[key] = item
    return with_default_widths(merged)
