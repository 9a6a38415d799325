"""The analysis stage (DESIGN §1): what one trial's stage results say over its gait cycles.

Between the dynamics and the report: the gait cycles from the events used
(:mod:`pipeline.stages.cycles`), the sagittal curves normalised to 0–100 % of each cycle (and the
3-D model's, :func:`cycle_curves_3d`), the
spatiotemporal parameters (:mod:`pipeline.stages.spatiotemporal`), the reference-point table of the
measured hip centres (:func:`pipeline.stages.planar.reference_point_analysis`), the basis-function
dominance of the joint angles (Flashner et al. 1987, :mod:`pipeline.stages.basis`), the dynamics'
record with its peaks against the normative bands (:mod:`pipeline.stages.normative`, level walking
only, METHODS §16), and q's derivatives for ``kinematics.csv`` as the signals stage
(:mod:`pipeline.stages.signal_stage`) took them. The report (:mod:`pipeline.report`) formats this
and computes nothing new.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.results import Analysis, StageResults
from ..model.trial import SIDES
from . import basis
from .cycles import Cycle, gait_cycles, normalised_cycles
from .newton_euler import JOINTS
from .planar import ANGLE_NAMES, HAT_HIP, reference_point_analysis
from .spatiotemporal import spatiotemporal


def cycle_curves(results: StageResults) -> dict[str, dict[str, np.ndarray]]:
    """Per side, the (T,) sagittal curves that go into ``cycles.csv``: clinical angles (deg; the
    hip against the pelvis, and against the HAT as ``hip_flexion_hat_deg``; the pelvic tilt), and
    with dynamics the joint moments (N·m/kg) and powers (W/kg)."""
    kin = results.kinematics
    dyn = None if results.dynamics is None else results.dynamics.dynamics
    curves: dict[str, dict[str, np.ndarray]] = {}
    for side in SIDES:
        own = {
            f"{ANGLE_NAMES[j]}_deg": np.degrees(kin.angles_rad[f"{side}_{ANGLE_NAMES[j]}"])
            for j in JOINTS
        }
        own[f"{HAT_HIP}_deg"] = np.degrees(kin.angles_rad[f"{side}_{HAT_HIP}"])
        own["pelvis_tilt_deg"] = np.degrees(kin.angles_rad["pelvis_tilt"])
        if dyn is not None:
            for quantity, unit in (("moment", "Nm"), ("power", "W")):
                for j in JOINTS:
                    per_kg = getattr(dyn, f"{side}_{j}_{quantity}_{unit}") / dyn.body_mass_kg
                    own[f"{j}_{quantity}_{unit}_kg"] = per_kg
        curves[side] = own
    return curves


def cycle_curves_3d(results: StageResults) -> dict[str, dict[str, np.ndarray]]:
    """Per side, the (T,) curves of the 3-D model that go into ``cycles_3d.csv``: its
    ``kinematics_3d.csv`` angles without the side prefix (``hip_angle_x_deg`` …,
    ``foot_progression_deg``), and with its kinetics the ``dynamics_3d.csv`` moments and powers
    per kg of body mass, as the planar cycles have them (``hip_moment_x_Nm_kg`` …,
    ``hip_power_3d_W_kg``); empty when the model did not run."""
    if results.model_3d is None:
        return {}
    columns = dict(results.model_3d.angles_deg)
    kinetics = results.kinetics_3d
    if kinetics is not None:
        columns |= {
            f"{name}_kg": values / kinetics.body_mass_kg
            for name, values in kinetics.columns().items()
            if "_moment_" in name or "_power_" in name
        }
    return {
        side: {name[2:]: values for name, values in columns.items() if name.startswith(f"{side}_")}
        for side in SIDES
    }


def angle_dominance(
    time_s: np.ndarray, curves: dict[str, dict[str, np.ndarray]], cycles: dict[str, list[Cycle]]
) -> list[dict[str, Any]]:
    """Basis-function fit (5 harmonics, constant and trend; Flashner et al. 1987) of each joint
    angle over the first full cycle of each side, with its terms ranked by contribution."""
    spec = basis.BasisSpec()
    rows = []
    for side in SIDES:
        if not cycles.get(side):
            continue
        cycle = cycles[side][0]
        for j in JOINTS:
            name = f"{ANGLE_NAMES[j]}_deg"
            try:
                (fit,) = basis.fit_cycles(
                    time_s, curves[side][name], [(cycle.start_s, cycle.end_s)], spec
                )
            except ValueError:
                continue
            rows.append(
                {
                    "side": side,
                    "variable": name,
                    "cycle": cycle.index,
                    "residual_rms": fit.residual_rms,
                    "terms": basis.dominance_records(fit),
                }
            )
    return rows


def analyse(results: StageResults) -> Analysis:
    """The analysis of one trial from its stage results. Empty without kinematics; a static
    trial or one without events gets its derivatives (the signals stage's) and no cycles."""
    trial, kin = results.trial, results.kinematics
    out = Analysis()
    if kin is None:
        return out
    out.cycles = gait_cycles(trial.events_used, kin.time_s)
    if results.signals is not None:
        out.derivatives = results.signals.q
        out.pelvis_derivatives = results.signals.pelvis
        if results.signals.no_q:
            out.notes.append(results.signals.no_q)
    curves = cycle_curves(results)
    out.normalised = normalised_cycles(kin.time_s, curves, out.cycles)
    if results.model_3d is not None:
        curves_3d = cycle_curves_3d(results)
        out.normalised_3d = normalised_cycles(results.model_3d.time_s, curves_3d, out.cycles)
    if trial.is_static or not trial.events_used:
        return out
    missing = np.full(kin.time_s.shape, np.nan)
    heel_x = {
        side: kin.points[f"{side}_heel"][:, 0] if f"{side}_heel" in kin.points else missing
        for side in SIDES
    }
    out.spatiotemporal = spatiotemporal(trial.events_used, kin.time_s, heel_x)
    if kin.measured_hjc:
        out.reference_point = reference_point_analysis(kin, trial.events_used)
    out.basis_dominance = angle_dominance(kin.time_s, curves, out.cycles)
    if results.dynamics is not None:
        out.dynamics = results.dynamics.summary(
            trial.events_used, "" if results.task is None else results.task.not_level_walking
        )
    return out
