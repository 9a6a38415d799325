"""``summary.json`` of one trial (DESIGN §4): inputs with hashes, subject values with sources,
events with sources, the task, stage status, the analysis stage's records (q's derivatives, the
spatiotemporal parameters (METHODS §11), the reference-point analysis, the basis-fit dominance
of the joint angles, the dynamics with its peaks (METHODS §12); :mod:`pipeline.stages.analysis`),
the static calibration's values, the quality log and package versions. Formatting only: every
value comes from the stage results.
"""

from __future__ import annotations

import functools
import json
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

from ..batch.cache import file_sha256
from ..model.jsonable import json_ready
from ..model.results import StageResults

_PACKAGES = (
    "numpy",
    "scipy",
    "pandas",
    "ezc3d",
    "matplotlib",
    "rerun-sdk",
    "opencv-python-headless",
)


def package_versions() -> dict[str, str]:
    """Versions of Python, this package and the packages results depend on."""
    return dict(_installed_versions())


@functools.cache
def _installed_versions() -> tuple[tuple[str, str], ...]:
    """The versions, looked up once per process (each lookup scans the installed packages)."""
    versions = [("python", platform.python_version())]
    for name in ("gait-pipeline", *_PACKAGES):
        try:
            versions.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            versions.append((name, "not installed"))
    return tuple(versions)


def trial_summary(results: StageResults) -> dict[str, Any]:
    """The summary of one trial as a JSON-ready dictionary."""
    trial, status, stages, data = results.trial, results.status, results.stages, results.analysis
    derivatives = None if data.derivatives is None else data.derivatives.summary()
    return json_ready(
        {
            "trial": trial.trial_id,
            "session": trial.session,
            "status": status,
            "static": trial.is_static,
            "inputs": [{"file": p.name, "sha256": file_sha256(p)} for p in trial.files],
            "point_rate_hz": trial.point_rate_hz,
            "frames": trial.n_frames,
            "duration_s": float(trial.time_s[-1] - trial.time_s[0]) if trial.n_frames else 0.0,
            "markerset": trial.markerset,
            "axes": {"vertical": trial.axes.vertical, "forward": trial.axes.forward},
            "subject": {
                k: {"value": v.value, "source": v.source}
                | ({} if v.spread is None else {"spread": v.spread})
                for k, v in trial.subject.items()
            },
            "events": [
                {"time_s": e.time_s, "side": e.side, "kind": e.kind, "source": e.source}
                for e in trial.events
            ],
            "events_used": [
                {"time_s": e.time_s, "side": e.side, "kind": e.kind, "source": e.source}
                for e in trial.events_used
            ],
            "events_dropped": [
                {k: q[k] for k in ("time_s", "side", "event", "source")} | {"reason": q["message"]}
                for q in trial.quality.of_kind("event_sequence")
            ],
            "force_plates": [
                {"index": p.index + 1, "type": p.type, "corners_m": p.corners_m}
                for p in trial.plates
            ],
            "feet": {side: load.source for side, load in trial.feet.items()},
            "task": None if results.task is None else results.task.summary(),
            "stages": stages,
            "calibration": _calibration(results),
            "kinematics_derivatives": derivatives,
            "spatiotemporal": data.spatiotemporal,
            "dynamics": data.dynamics,
            "reference_point_hjc_difference": data.reference_point,
            "basis_dominance": data.basis_dominance,
            "quality": trial.quality.entries,
            "report_notes": data.notes,
            "versions": package_versions(),
        }
    )


def _calibration(results: StageResults) -> dict[str, Any] | None:
    """What the session's static calibrated (None without one): its trial, every subject value it
    measured with its source, and :func:`pipeline.stages.calibration.static_values`."""
    calibration = results.calibration
    if calibration is None:
        return None
    measured = {
        k: {"value": v.value, "source": v.source}
        | ({} if v.spread is None else {"spread": v.spread})
        for k, v in calibration.measured.items()
    }
    return {"trial": calibration.trial_id, "measured": measured, **calibration.values}


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    path.write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
