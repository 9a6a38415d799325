"""Normative corridors behind the cycle figures (METHODS §18).

The curves are Schwartz, Rozumalski & Trost (2008, J Biomech 41:1639–1650): mean ± 1 SD over the
gait cycle of 83 typically developing children in five speed classes defined by the
dimensionless speed v̂ = v / √(g · L_leg) (Hof 1996's scaling, which the paper uses). The package
data file ``pipeline/configs/normative/schwartz2008.csv`` carries the sagittal curves the report
draws and the class means, with its licence (CC BY-SA 4.0, NOTICE item 1) in its header.

Pinzone et al. (2014, Gait Posture 40:286–290), the typically developing children of two gait
analysis services (``centre one``, ``centre two``; ``pinzone2014.csv``), is the other source a
session can be scored against (``[report] normative``): its curves have the same layout with the
centre in place of the speed class, and other names for the same Plug-in Gait angles
(:data:`PINZONE_NAMES`).

A trial's class is the one whose mean dimensionless speed is nearest to the trial's, i.e. the
class boundaries lie halfway between adjacent class means. The curves follow Plug-in Gait's
conventions, which are the pipeline's (DESIGN §3): internal moments with hip and knee extensor +
and ankle plantarflexor +, knee flexion +, dorsiflexion +, power + generated, moments in N·m/kg.
Each plotted variable maps to its Plug-in Gait counterpart with a sign (all +1 here); a variable
without a counterpart has no corridor.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..config import CONFIG_DIR

SCHWARTZ_2008 = CONFIG_DIR / "normative" / "schwartz2008.csv"
SCHWARTZ_2008_EVENTS = CONFIG_DIR / "normative" / "schwartz2008_cycle_events.csv"
PINZONE_2014 = CONFIG_DIR / "normative" / "pinzone2014.csv"
SOURCE = "Schwartz et al. 2008 (typically developing children)"
#: ``[report] normative`` → (data file, the column its curves are grouped by, the group or None
#: for the speed class, the caption naming the source).
SOURCES: dict[str, tuple[Path, str, str | None, str]] = {
    "schwartz2008": (SCHWARTZ_2008, "speed", None, SOURCE),
    "pinzone2014 centre one": (
        PINZONE_2014,
        "centre",
        "centre one",
        "Pinzone et al. 2014, centre one (typically developing children)",
    ),
    "pinzone2014 centre two": (
        PINZONE_2014,
        "centre",
        "centre two",
        "Pinzone et al. 2014, centre two (typically developing children)",
    ),
}
#: Schwartz 2008's (quantity, variable) → Pinzone 2014's name of the same Plug-in Gait curve.
PINZONE_NAMES: dict[tuple[str, str], str] = {
    ("Joint Rotations", "Pelvic Ant/Posterior Tilt"): "Pelvis Ant/Pst",
    ("Joint Rotations", "Pelvic Up/Down Obliquity"): "Pelvic Up/Dn",
    ("Joint Rotations", "Pelvic Int/External Rotation"): "Pelvic Int/Ext",
    ("Joint Rotations", "Hip Flex/Extension"): "Hip Flx/Ext",
    ("Joint Rotations", "Hip Ad/Abduction"): "Hip Add/Abd",
    ("Joint Rotations", "Hip Int/External Rotation"): "Hip Int/Ext",
    ("Joint Rotations", "Knee Flex/Extension"): "Knee Flx/Ext",
    ("Joint Rotations", "Ankle Dorsi/Plantarflexion"): "Ankle Dor/Pla",
    ("Joint Rotations", "Foot Int/External Progression"): "Foot Int/Ext",
    ("Joint Moments", "Hip Ext/Flexion"): "Hip Extensor Moment",
    ("Joint Moments", "Knee Ext/Flexion"): "Knee Extensor Moment",
    ("Joint Moments", "Ankle Dorsi/Plantarflexion"): "Plantarflexor Moment",
    ("Joint Power", "Hip"): "Hip Power",
    ("Joint Power", "Knee"): "Knee Power",
    ("Joint Power", "Ankle"): "Ankle Power",
}
#: Standard gravity, the g of the dimensionless speed v / √(g · L_leg).
STANDARD_GRAVITY_M_S2 = 9.80665
SPEED_CLASS = ("Speed Class", "Dimensionless Speed")

#: Plotted variable (column suffix, DESIGN §3) → (quantity, Schwartz 2008 variable, sign). The hip
#: angle is the pelvis-relative ``hip_flexion_deg`` (Plug-in Gait's); the seed's HAT-relative
#: ``hip_flexion_hat_deg`` has no Plug-in Gait counterpart and gets no corridor.
CORRIDOR_VARIABLES: dict[str, tuple[str, str, float]] = {
    "pelvis_tilt_deg": ("Joint Rotations", "Pelvic Ant/Posterior Tilt", 1.0),
    "hip_flexion_deg": ("Joint Rotations", "Hip Flex/Extension", 1.0),
    "knee_flexion_deg": ("Joint Rotations", "Knee Flex/Extension", 1.0),
    "ankle_dorsiflexion_deg": ("Joint Rotations", "Ankle Dorsi/Plantarflexion", 1.0),
    "hip_moment_Nm_kg": ("Joint Moments", "Hip Ext/Flexion", 1.0),
    "knee_moment_Nm_kg": ("Joint Moments", "Knee Ext/Flexion", 1.0),
    "ankle_moment_Nm_kg": ("Joint Moments", "Ankle Dorsi/Plantarflexion", 1.0),
    "hip_power_W_kg": ("Joint Power", "Hip", 1.0),
    "knee_power_W_kg": ("Joint Power", "Knee", 1.0),
    "ankle_power_W_kg": ("Joint Power", "Ankle", 1.0),
    # the 3-D model's sagittal angles (cycles_3d.csv; Plug-in Gait's, DESIGN §7)
    "pelvis_angle_x_deg": ("Joint Rotations", "Pelvic Ant/Posterior Tilt", 1.0),
    "hip_angle_x_deg": ("Joint Rotations", "Hip Flex/Extension", 1.0),
    "knee_angle_x_deg": ("Joint Rotations", "Knee Flex/Extension", 1.0),
    "ankle_angle_x_deg": ("Joint Rotations", "Ankle Dorsi/Plantarflexion", 1.0),
    # its frontal and transverse angles: Plug-in Gait's components and signs are the 3-D
    # model's (obliquity up +, adduction +, varus +, internal rotation +, foot progression
    # internal +), so every sign is +1
    "pelvis_angle_y_deg": ("Joint Rotations", "Pelvic Up/Down Obliquity", 1.0),
    "pelvis_angle_z_deg": ("Joint Rotations", "Pelvic Int/External Rotation", 1.0),
    "hip_angle_y_deg": ("Joint Rotations", "Hip Ad/Abduction", 1.0),
    "hip_angle_z_deg": ("Joint Rotations", "Hip Int/External Rotation", 1.0),
    "knee_angle_y_deg": ("Joint Rotations", "Knee Ad/Abduction", 1.0),
    "knee_angle_z_deg": ("Joint Rotations", "Knee Int/External Rotation", 1.0),
    "foot_progression_deg": ("Joint Rotations", "Foot Int/External Progression", 1.0),
    # its moments: the sagittal (X) and the hip and knee frontal (Y; abductor +, the internal
    # moment that balances the external adduction moment of stance, as Plug-in Gait signs it);
    # the file has no transverse moments
    "hip_moment_x_Nm_kg": ("Joint Moments", "Hip Ext/Flexion", 1.0),
    "knee_moment_x_Nm_kg": ("Joint Moments", "Knee Ext/Flexion", 1.0),
    "ankle_moment_x_Nm_kg": ("Joint Moments", "Ankle Dorsi/Plantarflexion", 1.0),
    "hip_moment_y_Nm_kg": ("Joint Moments", "Hip Ab/Adduction", 1.0),
    "knee_moment_y_Nm_kg": ("Joint Moments", "Knee Ab/Adduction", 1.0),
    # its total joint powers (Plug-in Gait stores the total in *Power Z; Schwartz's powers are
    # those totals)
    "hip_power_3d_W_kg": ("Joint Power", "Hip", 1.0),
    "knee_power_3d_W_kg": ("Joint Power", "Knee", 1.0),
    "ankle_power_3d_W_kg": ("Joint Power", "Ankle", 1.0),
}


@dataclass(frozen=True)
class Corridor:
    """Mean ± 1 SD of one variable over the gait cycle (``percent`` 0–100)."""

    percent: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


@cache
def _rows(path: Path = SCHWARTZ_2008) -> tuple[dict[str, str], ...]:
    """The data file's rows (its ``#`` header lines, the licence, left out)."""
    with path.open(encoding="utf-8", newline="") as f:
        return tuple(csv.DictReader(line for line in f if not line.startswith("#")))


#: Spatiotemporal parameter (METHODS §11) → the Schwartz 2008 cycle event that is its normal
#: value and whether the parameter is 100 % minus the event. Only the parameters the paper gives
#: a mean and SD for: stance ends at ipsilateral foot off, the initial double support at
#: opposite foot off, swing is the rest of the cycle (same SD); the terminal double support and
#: single support are differences of events whose SD the paper does not give.
EVENT_NORMS: dict[str, tuple[str, bool]] = {
    "stance": ("ipsilateral_foot_off", False),
    "swing": ("ipsilateral_foot_off", True),
    "initial_double_support": ("opposite_foot_off", False),
    "double_support": ("double_support", False),
}


@cache
def spatiotemporal_norms(speed: str) -> dict[str, tuple[float, float]]:
    """Mean and SD (% of the cycle) of the parameters of :data:`EVENT_NORMS` in Schwartz 2008's
    speed class ``speed``, from their gait-cycle event timing."""
    events = {
        row["event"]: (float(row["mean"]), float(row["sd"]))
        for row in _rows(SCHWARTZ_2008_EVENTS)
        if row["speed"] == speed
    }
    if not events:
        raise ValueError(f"{SCHWARTZ_2008_EVENTS.name} has no events at {speed!r} speed")
    norms = {}
    for name, (event, complement) in EVENT_NORMS.items():
        mean, sd = events[event]
        norms[name] = (100.0 - mean if complement else mean, sd)
    return norms


@cache
def speed_classes() -> dict[str, tuple[float, float]]:
    """Schwartz 2008's speed classes, slowest first: name → (mean, SD) dimensionless speed."""
    return {
        row["speed"]: (float(row["mean"]), float(row["sd"]))
        for row in _rows()
        if (row["quantity"], row["variable"]) == SPEED_CLASS
    }


def dimensionless_speed(speed_m_s: float, leg_length_m: float) -> float:
    """Walking speed over √(g · leg length) (Hof 1996; Schwartz et al. 2008)."""
    return speed_m_s / math.sqrt(STANDARD_GRAVITY_M_S2 * leg_length_m)


def speed_class(dimensionless: float) -> str:
    """The speed class whose mean dimensionless speed is nearest (boundaries halfway between
    adjacent class means)."""
    classes = speed_classes()
    return min(classes, key=lambda name: abs(classes[name][0] - dimensionless))


@cache
def corridor(variable: str, speed: str | None, source: str = "schwartz2008") -> Corridor | None:
    """The corridor of a plotted ``variable`` (:data:`CORRIDOR_VARIABLES`) in ``source`` (a key
    of :data:`SOURCES`; for Schwartz 2008 at speed class ``speed``), in the pipeline's sign;
    None where the variable has no counterpart, where Schwartz's curves have no speed class to
    be chosen by, or where the source has no such curve."""
    if variable not in CORRIDOR_VARIABLES or (speed is None and SOURCES[source][2] is None):
        return None
    quantity, name, sign = CORRIDOR_VARIABLES[variable]
    try:
        band = reference_curve(source, quantity, name, speed or "")
    except ValueError:
        return None
    return Corridor(band.percent, sign * band.mean, band.sd)


@cache
def reference_curve(source: str, quantity: str, name: str, speed: str) -> Corridor:
    """The mean ± SD curve of ``quantity`` ``name`` (Schwartz 2008's names) in ``source`` (a
    key of :data:`SOURCES`): at speed class ``speed`` for Schwartz 2008, at the source's centre
    for Pinzone 2014 (where the speed class does not choose). Raises ValueError when the source
    has no such curve."""
    path, column, group, _ = SOURCES[source]
    if path == PINZONE_2014:
        name = PINZONE_NAMES.get((quantity, name), name)
    group = speed if group is None else group
    rows = [
        r
        for r in _rows(path)
        if (r["quantity"], r["variable"], r[column]) == (quantity, name, group)
    ]
    if not rows:
        raise ValueError(f"{path.name} has no {quantity} {name!r} at {group!r}")
    rows.sort(key=lambda r: float(r["percent"]))
    percent, mean, sd = (np.array([float(r[k]) for r in rows]) for k in ("percent", "mean", "sd"))
    return Corridor(percent, mean, np.abs(sd))
