"""What the stages computed for one trial (DESIGN §1): the typed result of each stage, and
which stages ran or were skipped with the reason; the report writers read only this."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .trial import Trial

if TYPE_CHECKING:  # the stages are imported where they run (a batch worker imports them once)
    from ..stages.cycles import Cycle
    from ..stages.dynamics import TrialDynamics
    from ..stages.model_3d import Model3D
    from ..stages.muscles import MuscleForces
    from ..stages.newton_euler_3d import Kinetics3D
    from ..stages.planar import Kinematics
    from ..stages.signal_stage import TrialSignals
    from ..stages.signals import Derivatives
    from ..stages.task import Task
    from .centres import Calibration, JointCentres

#: The stages of a trial in the order they run (DESIGN §1, §5); ``summary.json`` lists each.
STAGES = (
    "ingest",
    "calibration",
    "joints",
    "model_3d",
    "planar",
    "signals",
    "dynamics",
    "muscles",
    "analysis",
)


@dataclass
class Analysis:
    """The analysis stage's result for one trial (:func:`pipeline.stages.analysis.analyse`); every
    field optional: empty or None when the stages did not allow it.

    ``derivatives``: q with q̇ and q̈ (kinematics.csv); ``pelvis_derivatives`` likewise the
    pelvic tilt and the pelvis-relative hip flexions
    (:data:`pipeline.stages.planar.PELVIS_ANGLES`). ``cycles[side]``: the gait cycles.
    ``normalised[side][variable]`` is an (n_cycles, 101) array; variables are
    ``hip_flexion_deg`` (against the pelvis), ``hip_flexion_hat_deg`` (against the HAT),
    ``pelvis_tilt_deg``, ``knee_flexion_deg`` …, ``hip_moment_Nm_kg`` …, ``hip_power_W_kg`` … .
    ``spatiotemporal``,
    ``reference_point``, ``basis_dominance`` and ``dynamics`` (with its normative peaks) are the
    records ``summary.json`` holds; ``notes`` says what could not be computed and why.
    ``normalised_3d`` is ``normalised``'s counterpart for the 3-D model (``cycles_3d.csv``:
    ``pelvis_angle_x_deg`` … ``foot_progression_deg``), empty when it did not run.
    """

    derivatives: Derivatives | None = None
    pelvis_derivatives: Derivatives | None = None
    cycles: dict[str, list[Cycle]] = field(default_factory=dict)
    normalised: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    spatiotemporal: dict[str, Any] | None = None
    reference_point: dict[str, Any] | None = None
    basis_dominance: list[dict[str, Any]] = field(default_factory=list)
    dynamics: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    normalised_3d: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


@dataclass
class StageResults:
    """Everything the stages computed for one trial; the report writers read only this.

    ``stages`` maps each stage name to ``{"status": "ok"|"skipped", "reason": …, …}`` as it goes
    into ``summary.json``: after a full run every stage of :data:`STAGES` is there, a stage
    that did not run with the reason (its own, or that of the stage it needed). A stage that
    does not apply to the trial (a static trial's dynamics) is skipped with ``"applies":
    False`` and does not make the trial partial. A stage that could not run leaves its result
    None. ``kinetics_3d`` is the 3-D model's kinetics, computed in the ``dynamics`` stage
    (``stages["dynamics"]["kinetics_3d"]`` says whether they ran). ``task`` is the trial's task
    (:mod:`pipeline.stages.task`); ``analysis`` what the analysis stage made of them (empty
    until it runs).
    """

    trial: Trial
    stages: dict[str, dict[str, Any]]
    calibration: Calibration | None = None
    centres: JointCentres | None = None
    model_3d: Model3D | None = None
    kinematics: Kinematics | None = None
    signals: TrialSignals | None = None
    dynamics: TrialDynamics | None = None
    kinetics_3d: Kinetics3D | None = None
    muscles: MuscleForces | None = None
    task: Task | None = None
    analysis: Analysis = field(default_factory=Analysis)

    @property
    def status(self) -> str:
        skipped = any(
            s["status"] == "skipped" and s.get("applies", True) for s in self.stages.values()
        )
        return "partial" if skipped else "ok"

    def skipped(self) -> dict[str, str]:
        """Stage → reason, for the stages that were skipped (not those that do not apply)."""
        return {
            n: s.get("reason", "")
            for n, s in self.stages.items()
            if s["status"] == "skipped" and s.get("applies", True)
        }

    def ran(self) -> list[str]:
        """The stages that ran, in their order (``summary.csv`` ``stages_run``)."""
        return [n for n, s in self.stages.items() if s["status"] == "ok"]

    def skip_rest(self, reason: str, applies: bool = True) -> StageResults:
        """List every stage not yet run as skipped for ``reason``; returns self."""
        for name in STAGES:
            if name not in self.stages:
                entry: dict[str, Any] = {"status": "skipped", "reason": reason}
                if not applies:
                    entry["applies"] = False
                self.stages[name] = entry
        return self
