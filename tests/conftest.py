"""Shared fixtures. Tests needing ../shared/data, the committed sample_data/, or a reference
package of the dev extra (OpenSim) skip without it, unless GAIT_REQUIRE_SHARED=1 (CI), where a
missing reference fails the test instead of hiding it."""

from __future__ import annotations

import dataclasses
import importlib
import os
from pathlib import Path
from types import ModuleType
from typing import NoReturn

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("GAIT_SHARED_DATA", REPO.parent / "shared" / "data"))


def reference_missing(reason: str) -> NoReturn:
    """Skip the test for a missing reference, or fail it under GAIT_REQUIRE_SHARED=1."""
    if os.environ.get("GAIT_REQUIRE_SHARED") == "1":
        pytest.fail(reason + " (GAIT_REQUIRE_SHARED=1)")
    pytest.skip(reason)


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data; skips the test (or fails in CI) when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        reference_missing(f"shared reference data not found: {path}")
    return path


@pytest.fixture
def shared() -> type:
    """``shared("btkdata", "PiG", "x.c3d")`` returns the path or skips."""
    return shared_path


def reference_module(name: str) -> ModuleType:
    """A reference package of the dev extra (``opensim``), imported; skips the test without it,
    or fails under GAIT_REQUIRE_SHARED=1, where the cross-check must run."""
    try:
        return importlib.import_module(name)
    except ImportError as error:
        reference_missing(
            f"reference package {name!r} not importable ({error}); pip install -e '.[dev]'"
        )


def signals_settings(**keys: object):
    """The default ``[signals]`` section (configs/default.toml) with ``keys`` replaced, unchecked
    (so that a test can hand a stage a value the schema would refuse)."""
    from pipeline.config import load_settings

    return dataclasses.replace(load_settings().signals, **keys)


def dynamics_of(trial, kinematics, config, **keywords):
    """``trial_dynamics`` after ``trial_signals``, with the sections of a full configuration
    dict, as ``run_stages`` passes them."""
    from pipeline.config import Settings
    from pipeline.stages.dynamics import dynamics_missing, trial_dynamics
    from pipeline.stages.signal_stage import trial_signals

    settings = Settings.from_config(config)
    missing = dynamics_missing(trial, kinematics)  # (the stage's own reason, tested through it)
    motion = None
    if not missing:
        motion = trial_signals(
            trial,
            kinematics,
            settings.signals,
            per_signal=settings.dynamics.residual_cutoffs == "per_signal",
        )
    return trial_dynamics(
        trial,
        kinematics,
        motion,
        dynamics_settings=settings.dynamics,
        cop_threshold_N=settings.forceplates.cop_threshold_N,
        default_sex=settings.subject.sex,
        **keywords,
    )


def planar_settings(**keys: object):
    """The default ``[planar]`` section with ``keys`` replaced, unchecked."""
    from pipeline.config import load_settings

    return dataclasses.replace(load_settings().planar, **keys)


def joints_settings(config):
    """The ``[joints]`` section of a configuration dict (a partial one: over the defaults,
    unchecked), as ``run_stages`` passes it to ``joint_centres``."""
    from pipeline.config import load_settings

    return dataclasses.replace(load_settings().joints, **config.get("joints", {}))


def calibration_of(static, config):
    """``calibrate`` with the ``[joints]`` keys of a configuration dict (a partial one: over the
    defaults, unchecked) and its ``[dynamics]`` gravity, as ``run_stages`` passes them."""
    from pipeline.config import load_settings
    from pipeline.stages.calibration import calibrate

    defaults = load_settings()
    joints = joints_settings(config)
    gravity = config.get("dynamics", {}).get("gravity_m_s2", defaults.dynamics.gravity_m_s2)
    return calibrate(static, joints, gravity)


def opensim_inverse_dynamics(
    model_path: Path,
    coordinates: Path,
    external_loads: Path,
    time_range_s: tuple[float, float],
    results_dir: Path,
    cutoff_hz: float,
):
    """OpenSim's own InverseDynamicsTool, the reference of the cross-checks: ``model_path``
    posed by the IK ``coordinates`` under ``external_loads``, muscles excluded, the coordinates
    low-passed at ``cutoff_hz``; its generalised forces (``<coordinate>_moment``, N·m) read
    back as a DataFrame."""
    from pipeline.io.mot import read_mot

    osim = reference_module("opensim")
    model = osim.Model(str(model_path))  # kept alive while the tool runs
    tool = osim.InverseDynamicsTool()
    tool.setModel(model)
    tool.setCoordinatesFileName(str(coordinates))
    tool.setExternalLoadsFileName(str(external_loads))
    tool.setLowpassCutoffFrequency(cutoff_hz)
    tool.setStartTime(float(time_range_s[0]))
    tool.setEndTime(float(time_range_s[1]))
    tool.setResultsDir(str(results_dir))
    tool.setOutputGenForceFileName("opensim_inverse_dynamics.sto")
    excluded = osim.ArrayStr()
    excluded.append("Muscles")
    tool.setExcludedForces(excluded)
    assert tool.run(), "OpenSim's InverseDynamicsTool failed"
    table, _ = read_mot(results_dir / "opensim_inverse_dynamics.sto")
    return table
