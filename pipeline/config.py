"""Configuration: ``pipeline/configs/default.toml`` overridden by a user's TOML file, checked once.

``pipeline/configs/default.toml`` (package data) is the one place of the default values;
:data:`SCHEMA` is the one place that says what each key may be (its type, range or allowed
values, with a line of what it does).
:func:`load_config` checks every key of both files against it before any trial runs, so a wrong
value ends the command with one line naming the file, the section and key, the value and what is
allowed (DESIGN §1, §6), e.g.::

    settings.toml: [signals] cutoff_hz = "eight": expected "residual" or a number of Hz > 0

The checked dict (every key of the schema present) is what the batch hands its workers and what
the cache keys hash; :class:`Settings` is the same configuration typed, one frozen dataclass per
section built from it (:meth:`Settings.from_config`), and a stage receives its own section or
plain values from it (DESIGN §1). Ingestion and the joint centres still read their sections
from the dict.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ConfigError


def _package_folder(name: str) -> Path:
    """The folder ``name`` of the package's data, found through :mod:`importlib.resources` so
    that an installed wheel reads its own copy whatever the working directory. The package is
    installed as files (pip unpacks a wheel), which the ingest cache hashes by path."""
    folder = resources.files("pipeline").joinpath(name)
    if not isinstance(folder, Path):
        raise ImportError(f"pipeline/{name} is not a folder of files: install the package unzipped")
    return folder.resolve()


#: The defaults and the marker sets, package data (pipeline/configs/; configs/README.md).
CONFIG_DIR = _package_folder("configs")
DEFAULT_CONFIG = CONFIG_DIR / "default.toml"
MARKERSET_DIR = CONFIG_DIR / "markersets"

#: What ``gait run --outputs`` and ``[report] outputs`` may name (written by pipeline.report.write).
OUTPUTS = ("csv", "html", "rrd", "video", "opensim", "c3d")


@dataclass(frozen=True)
class Key:
    """What one configuration key may be: ``accepts(value)`` and the words an error uses."""

    expected: str
    accepts: Callable[[Any], bool]
    doc: str


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def number(unit: str, low: float, *, inclusive: bool = False, doc: str) -> Key:
    """A number (TOML integer or float) above ``low`` (or at it, ``inclusive``)."""
    sign = "≥" if inclusive else ">"
    of = f" of {unit}" if unit else ""
    return Key(
        f"a number{of} {sign} {low:g}",
        lambda v: _is_number(v) and (v >= low if inclusive else v > low),
        doc,
    )


def integer(low: int, doc: str) -> Key:
    """A TOML integer ≥ ``low``."""
    return Key(
        f"an integer ≥ {low}",
        lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low,
        doc,
    )


def choice(*values: str, doc: str) -> Key:
    """One of the strings ``values``."""
    return Key(_one_of(values), lambda v: isinstance(v, str) and v in values, doc)


def word_or_number(word: str, unit: str, doc: str) -> Key:
    """The string ``word``, or a number of ``unit`` > 0."""
    positive = number(unit, 0, doc=doc)
    return Key(f'"{word}" or {positive.expected}', lambda v: v == word or positive.accepts(v), doc)


def boolean(doc: str) -> Key:
    return Key("true or false", lambda v: isinstance(v, bool), doc)


def subset(*values: str, allow_empty: bool, doc: str) -> Key:
    """A list of distinct strings, each one of ``values``."""

    def accepts(v: Any) -> bool:
        return (
            isinstance(v, list)
            and (allow_empty or bool(v))
            and all(isinstance(x, str) and x in values for x in v)
            and len(set(v)) == len(v)
        )

    some = "a list of" if allow_empty else "a non-empty list of"
    return Key(f"{some} distinct names from {_one_of(values)}", accepts, doc)


def _one_of(values: tuple[str, ...]) -> str:
    quoted = [f'"{v}"' for v in values]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _markerset(value: Any) -> bool:
    """``"auto"``, a marker set of :data:`MARKERSET_DIR` by name, or a path to a ``.toml``."""
    if not isinstance(value, str):
        return False
    if value == "auto" or (MARKERSET_DIR / f"{value}.toml").is_file():
        return True
    return value.endswith(".toml") and Path(value).is_file()


def _window(value: Any) -> bool:
    """A window SciPy designs (``scipy.signal.get_window``): a name, or ``[name, parameter…]``."""
    if not (isinstance(value, str) or (isinstance(value, list) and value)):
        return False
    from scipy.signal import get_window

    try:
        get_window(tuple(value) if isinstance(value, list) else value, 9, fftbins=False)
    except (ValueError, TypeError):
        return False
    return True


# Usui & Amidror (1982) Table I kernels, as pipeline.stages.signals.USUI_AMIDROR_KERNELS names them.
_USUI_KERNELS = ("central", "lanczos2", "lanczos3", "1f3", "2f3", "2f5", "3f3")

#: Section → key → what the key may be. ``pipeline/configs/default.toml`` gives each key its
#: value.
SCHEMA: dict[str, dict[str, Key]] = {
    "ingest": {
        "markerset": Key(
            '"auto", a name in pipeline/configs/markersets/ or a path to a .toml file',
            _markerset,
            "marker set of the trials; auto: the set matching most labels",
        ),
        "max_gap_s": number("seconds", 0, inclusive=True, doc="gaps up to this long are filled"),
        "static_pattern": choice("auto", doc="static trial found by its name or subject.toml"),
    },
    "forceplates": {
        "cop_threshold_N": number("N", 0, doc="COP and free moment masked below this force"),
        "lowpass_hz": number("Hz", 0, doc="GRF low-pass cutoff"),
        "lowpass_order": integer(1, "GRF low-pass Butterworth order"),
        "baseline": choice("zero", "none", doc="subtract the FORCE_PLATFORM:ZERO baseline"),
        "foot_margin_m": number("m", 0, inclusive=True, doc="foot outside a plate by more: no"),
        "min_stance_s": number("seconds", 0, doc="shortest plate contact that is a stance"),
        "min_stance_peak_fraction": Key(
            "a number > 0 and ≤ 1",
            lambda v: _is_number(v) and 0 < v <= 1,
            "peak of a stance, of body weight or of the trial's largest contact",
        ),
    },
    "events": {
        "order": subset("plate", "file", "zeni", allow_empty=False, doc="event sources by rank"),
        "threshold_N": number("N", 0, doc="vertical force of a plate contact"),
        "hysteresis_N": number("N", 0, inclusive=True, doc="contact ends this far below"),
        "min_contact_s": number("seconds", 0, doc="shortest contact that is a stance"),
        "min_unloaded_s": number("seconds", 0, doc="shortest unloaded time between contacts"),
        "zeni_lowpass_hz": number("Hz", 0, doc="marker low-pass before Zeni's extrema"),
        "zeni_min_separation_s": number(
            "seconds", 0, doc="same events of one foot at least this apart"
        ),
        "zeni_refine_strike": boolean("move each Zeni strike to the heel's landing"),
    },
    "subject": {
        "marker_diameter_mm": number("mm", 0, inclusive=True, doc="marker diameter if not given"),
        "sex": choice("male", "female", doc="sex for the anthropometric tables if not given"),
        "mass_from_kinematics": boolean(
            doc="body mass from single support on a plate (METHODS §15), flagged as estimated"
        ),
    },
    "joints": {
        "hjc": choice("davis", "harrington", doc="hip joint centre regression"),
        "davis_angles": choice(
            "pig", "paper", doc="Davis angles θ, β: Plug-in Gait's or the paper's"
        ),
        "knee_cluster": choice("thigh", "shank", doc="cluster carrying a static-calibrated knee"),
        "ankle_cluster": choice("foot", "shank", doc="cluster carrying a static-calibrated ankle"),
        "foot_flat": boolean("3-D model: the static's heel taken at the toe's height"),
    },
    "planar": {
        "method": choice("rigid_chain", "joint_centres", doc="how q is found"),
        "zero_ankle_at_static": boolean("ankle angle zero at the static trial's posture"),
    },
    "signals": {
        "method": choice(
            "butterworth", "usui_amidror", "fir", "savgol", "basis", doc="low-pass differentiator"
        ),
        "cutoff_hz": word_or_number("residual", "Hz", "cutoff, or Winter's residual analysis"),
        "fallback_cutoff_hz": number("Hz", 0, doc="cutoff when no white-noise floor is found"),
        "order": integer(1, "Butterworth order (residual analysis too)"),
        "usui_kernel": choice("auto", *_USUI_KERNELS, doc="Usui–Amidror kernel"),
        "savgol_polyorder": integer(2, "Savitzky–Golay polynomial order"),
        "fir_periods": number("periods", 0, doc="windowed-FIR length in periods of the cutoff"),
        "fir_window": Key(
            'a window name of scipy.signal.get_window ("hamming") or [name, parameter]',
            _window,
            "windowed-FIR taper",
        ),
    },
    "dynamics": {
        "anthropometry": choice("winter", "deleva", doc="segment inertia table"),
        "gravity_m_s2": number("m/s²", 0, doc="gravitational acceleration"),
        "estimate_grf_without_plates": boolean("GRF from kinematics when there are no plates"),
        "grf_estimate_cutoff_hz": word_or_number("signals", "Hz", "whole-body motion low-pass"),
        "residual_cutoffs": choice("per_signal", "group", doc="residual analysis per signal"),
        "grf_estimate_hat_com": choice("upper_body", "hat", doc="HAT COM of the GRF estimate"),
    },
    "muscles": {
        "enabled": boolean("run the static optimisation (off: the stage is skipped)"),
        "cost": choice("normalised_force_squared", "force_squared", doc="optimisation criterion"),
        "reserve_weight": number("", 0, doc="reserve-torque weight in mean muscle weights"),
        "reserve_onset_Nm": number("N·m", 0, inclusive=True, doc="reserves zero below this"),
    },
    "report": {
        "outputs": subset(*OUTPUTS, allow_empty=True, doc="outputs gait run writes by default"),
        "normative": choice(
            "schwartz2008",
            "pinzone2014 centre one",
            "pinzone2014 centre two",
            doc="normative curves of the reports and the gait profile score",
        ),
    },
}


#: (section, smaller, larger): keys whose values must keep this order in the merged
#: configuration (a hysteresis of the threshold or more would put the "unloaded" level at or
#: below 0 N, where a plate's force never goes; METHODS §7).
ORDERED = (("events", "hysteresis_N", "threshold_N"),)


def _toml(value: Any) -> str:
    """``value`` written as in a TOML file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return str(value)


def _check(table: Mapping[str, Any], where: str, base: Mapping[str, Any]) -> None:
    """Every section and key of ``table`` (read from ``where``) against :data:`SCHEMA`; a key
    the schema does not describe must at least be one of ``base`` with the same TOML type."""
    for section, keys in table.items():
        if section not in base:
            known = ", ".join(base)
            raise ConfigError(f"{where}: [{section}]: unknown section (known: {known})")
        if not isinstance(keys, Mapping):
            raise ConfigError(f"{where}: {section} = {_toml(keys)}: expected a [{section}] table")
        for key, value in keys.items():
            rule = SCHEMA.get(section, {}).get(key)
            if key not in base[section] and rule is None:
                known = ", ".join(base[section])
                raise ConfigError(f"{where}: [{section}] {key}: unknown key (known: {known})")
            if rule is None:  # a key added to default.toml before its schema line
                default = base[section][key]
                ok = type(value) is type(default) or (_is_number(value) and _is_number(default))
                expected = f"a value like the default {_toml(default)}"
            else:
                ok, expected = rule.accepts(value), rule.expected
            if not ok:
                raise ConfigError(
                    f"{where}: [{section}] {key} = {_toml(value)}: expected {expected}"
                )


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a configuration file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the configuration file ({err.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from None


def load_config(source: str | Path | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The default configuration with the keys of ``source`` overriding it, every key checked.

    ``source`` is a TOML file (``gait run --config FILE``) or a mapping of overrides in the
    TOML's shape (``{"signals": {"cutoff_hz": 6.0}}``). Raises :class:`ConfigError` naming the
    file, the section and key, the value and what is allowed.
    """
    config = _read_toml(DEFAULT_CONFIG)
    _check(config, DEFAULT_CONFIG.name, config)
    if source is None:
        user, where = {}, DEFAULT_CONFIG.name
    elif isinstance(source, Mapping):
        user, where = copy.deepcopy(dict(source)), "configuration"
    else:
        user, where = _read_toml(Path(source)), str(source)
    _check(user, where, config)
    for section, keys in user.items():
        config[section].update(keys)
    for section, smaller, larger in ORDERED:
        low, high = config[section][smaller], config[section][larger]
        if not low < high:
            named = smaller if smaller in user.get(section, {}) else larger
            raise ConfigError(
                f"{where}: [{section}] {named} = {_toml(config[section][named])}: expected "
                f"{smaller} < {larger} ({_toml(low)} and {_toml(high)} here)"
            )
    return config


# ---------------------------------------------------------------------------------------------
# Typed settings: the checked configuration as frozen dataclasses, one per section (DESIGN §1)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IngestSettings:
    """``[ingest]``: marker set, gap filling, static trial (keys as :data:`SCHEMA` describes)."""

    markerset: str
    max_gap_s: float
    static_pattern: str


@dataclass(frozen=True)
class ForceplatesSettings:
    """``[forceplates]``: COP threshold, GRF low-pass (the ``"uncorrected"`` convention of
    :func:`pipeline.stages.signals.design_hz`), baseline, foot assignment and stance rules."""

    cop_threshold_N: float
    lowpass_hz: float
    lowpass_order: int
    baseline: str
    foot_margin_m: float
    min_stance_s: float
    min_stance_peak_fraction: float


@dataclass(frozen=True)
class EventsSettings:
    """``[events]``: event sources by rank, plate thresholds, Zeni's marker method."""

    order: tuple[str, ...]
    threshold_N: float
    hysteresis_N: float
    min_contact_s: float
    min_unloaded_s: float
    zeni_lowpass_hz: float
    zeni_min_separation_s: float
    zeni_refine_strike: bool


@dataclass(frozen=True)
class SubjectSettings:
    """``[subject]``: values used when neither the subject nor a static trial gives them."""

    marker_diameter_mm: float
    sex: str
    mass_from_kinematics: bool


@dataclass(frozen=True)
class JointsSettings:
    """``[joints]``: hip-centre regression, the clusters of static-calibrated centres and the
    3-D model's static foot."""

    hjc: str
    davis_angles: str
    knee_cluster: str
    ankle_cluster: str
    foot_flat: bool


@dataclass(frozen=True)
class PlanarSettings:
    """``[planar]``: how q is found, and the ankle's zero."""

    method: str
    zero_ankle_at_static: bool


@dataclass(frozen=True)
class SignalsSettings:
    """``[signals]``: the low-pass differentiator and its cutoff (``"residual"`` or Hz, the
    ``"corrected"`` convention of :func:`pipeline.stages.signals.design_hz` for the Butterworth)."""

    method: str
    cutoff_hz: float | str
    fallback_cutoff_hz: float
    order: int
    usui_kernel: str
    savgol_polyorder: int
    fir_periods: float
    fir_window: str | tuple[str | float, ...]


@dataclass(frozen=True)
class DynamicsSettings:
    """``[dynamics]``: inertia table, gravity, the GRF estimate and how cutoffs are grouped."""

    anthropometry: str
    gravity_m_s2: float
    estimate_grf_without_plates: bool
    grf_estimate_cutoff_hz: float | str
    residual_cutoffs: str
    grf_estimate_hat_com: str


@dataclass(frozen=True)
class MusclesSettings:
    """``[muscles]``: whether the static optimisation runs, its criterion and reserve torques."""

    enabled: bool
    cost: str
    reserve_weight: float
    reserve_onset_Nm: float


@dataclass(frozen=True)
class ReportSettings:
    """``[report]``: the outputs ``gait run`` writes by default, and the normative curves the
    trial and session reports draw and the session scores against
    (:data:`pipeline.model.normative.SOURCES`)."""

    outputs: tuple[str, ...]
    normative: str


@dataclass(frozen=True)
class Settings:
    """The whole checked configuration, one typed section per TOML table, made once from the
    dict at the edge (CLI, API, a batch's trial); a stage receives its own section (or plain
    values from it), never the dict. Only the ingestion, which reads four sections and the
    gravity, and the stage chain that hands each stage its own take this whole object."""

    ingest: IngestSettings
    forceplates: ForceplatesSettings
    events: EventsSettings
    subject: SubjectSettings
    joints: JointsSettings
    planar: PlanarSettings
    signals: SignalsSettings
    dynamics: DynamicsSettings
    muscles: MusclesSettings
    report: ReportSettings

    @classmethod
    def from_config(cls, config: Mapping[str, Mapping[str, Any]]) -> Settings:
        """The settings of a configuration :func:`load_config` returned (checked, complete):
        each section's keys become its fields, TOML arrays become tuples."""
        sections = {}
        for f in fields(cls):
            section_type = _SECTION_TYPES[f.name]
            values = config[f.name]
            sections[f.name] = section_type(
                **{k.name: _frozen(values[k.name]) for k in fields(section_type)}
            )
        return cls(**sections)


_SECTION_TYPES: dict[str, type] = {
    "ingest": IngestSettings,
    "forceplates": ForceplatesSettings,
    "events": EventsSettings,
    "subject": SubjectSettings,
    "joints": JointsSettings,
    "planar": PlanarSettings,
    "signals": SignalsSettings,
    "dynamics": DynamicsSettings,
    "muscles": MusclesSettings,
    "report": ReportSettings,
}


def _frozen(value: Any) -> Any:
    """A TOML value as an immutable one: arrays as tuples."""
    return tuple(_frozen(v) for v in value) if isinstance(value, list) else value


def load_settings(source: str | Path | Mapping[str, Any] | None = None) -> Settings:
    """:func:`load_config` of ``source``, as typed :class:`Settings`."""
    return Settings.from_config(load_config(source))
