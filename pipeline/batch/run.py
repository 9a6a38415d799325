"""One trial through every stage its data allow, written atomically to its output folder.

A trial ends ``ok`` (every stage ran), ``partial`` (some stages skipped, each with its reason) or
``failed`` (with its cause in one line). Outputs are written into a hidden temporary folder beside
the final one and renamed when complete, so a failure or an interruption never leaves a partial
trial folder (DESIGN §6).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..config import Settings
from ..errors import TrialError
from ..model.results import StageResults
from ..model.subject import session_subject
from ..model.trial import Trial
from .cache import StageCache, module_sources, source_digest, stage_key
from .sessions import TrialJob

if TYPE_CHECKING:
    from ..model.centres import Calibration
    from ..stages.planar import Kinematics
    from ..stages.signal_stage import TrialSignals


@dataclass
class TrialResult:
    """What a batch needs to know about one processed trial."""

    session: str
    trial: str
    path: str
    status: str  # "ok" | "partial" | "failed"
    cause: str = ""
    key_results: dict[str, Any] = field(default_factory=dict)


@cache
def _ingestion_code_digest() -> str:
    """Digest of the code ingestion runs (:func:`module_sources` of ``stages.ingest``), once per
    process: the code a process runs is the code it imported."""
    return source_digest(module_sources("stages.ingest"))


def ingest_stage(job: TrialJob, settings: Settings, cache: StageCache) -> Trial:
    """The ingested :class:`~pipeline.model.trial.Trial`, from the cache when its inputs, settings
    and the code of ingestion (pipeline/stages/ingest.py and the modules it imports) are
    unchanged."""
    from ..stages.ingest import load_trial

    def load() -> Trial:
        return load_trial(
            job.path, settings, job.session_dir, is_static=job.is_static, subject_given=job.subject
        )

    if cache.root is None:  # no cache, no key: hashing the file would be a pass over it for nothing
        return load()
    return cache.get_or_compute("ingest", _ingest_key(job, settings), load)


def _ingest_key(job: TrialJob, settings: Settings) -> str:
    """The ingestion's cache key: the trial's file, the files beside it it may read, the settings
    ingestion reads and its code."""
    siblings = [p for p in job.path.parent.iterdir() if p.suffix.lower() in (".mot", ".vsk", ".mp")]
    given = job.subject
    toml = job.session_dir / "subject.toml" if given is None else [given.source, given.values]
    return stage_key(
        "ingest",
        job.path,
        *sorted(siblings),
        toml,
        [asdict(s) for s in (settings.ingest, settings.forceplates, settings.events)],
        asdict(settings.subject),
        settings.dynamics.gravity_m_s2,  # a given mass's weight, for the stance rule
        # the Trial holds its file's name and session: copies of one file are different trials
        [str(job.path), str(job.session_dir), job.is_static],
        _ingestion_code_digest(),
    )


#: The last static trial this process calibrated, by its key (:func:`_static_key`): the trials
#: of a session, which a worker or a session's API call processes one after another, share one
#: ingestion and one calibration of their static trial (issue 23 target 3), and only the last
#: session's is kept.
LAST_STATIC: dict[str, tuple[Trial | None, Calibration | None, str]] = {}


def static_calibration(
    job: TrialJob, trial: Trial, settings: Settings, cache: StageCache
) -> tuple[Calibration | None, str]:
    """The session's static calibration and how it was obtained (None when it cannot be used),
    computed once per session and process (:data:`LAST_STATIC`)."""
    if job.static is None:
        return None, "no static trial in the session"
    static_job = TrialJob(job.static, job.session_dir, job.static, True, job.subject)
    key = _static_key(static_job, settings)
    if key not in LAST_STATIC:
        given = trial if job.is_static else None
        LAST_STATIC.clear()
        LAST_STATIC[key] = _calibrated_static(static_job, given, settings, cache)
    static, calibration, how = LAST_STATIC[key]
    if static is not None and not job.is_static:
        ours, theirs = trial.subject.get("name"), static.subject.get("name")
        if ours and theirs and ours.value != theirs.value:
            return None, (
                f"static trial {job.static.name} is of subject {theirs.value!r}, not {ours.value!r}"
            )
    return calibration, how


def _static_key(static_job: TrialJob, settings: Settings) -> str:
    """What a static calibration depends on: the static's ingestion and the calibration's
    settings (the code is the process's own)."""
    return stage_key(
        "calibration",
        _ingest_key(static_job, settings),
        asdict(settings.joints),
        settings.dynamics.gravity_m_s2,
    )


def _calibrated_static(
    static_job: TrialJob, static: Trial | None, settings: Settings, cache: StageCache
) -> tuple[Trial | None, Calibration | None, str]:
    """The static trial (ingested unless given), its calibration and how it was obtained; the
    trial None when it cannot be ingested, the calibration None when it fails."""
    from ..stages.calibration import calibrate

    if static is None:
        try:
            static = ingest_stage(static_job, settings, cache)
        except TrialError as err:
            return None, None, f"static trial unusable: {err}"
    try:
        calibration = calibrate(static, settings.joints, settings.dynamics.gravity_m_s2)
        return static, calibration, f"static trial {static_job.path.name}"
    except TrialError as err:
        return static, None, f"static calibration failed: {err.cause}"


def run_stages(
    job: TrialJob, settings: Settings, cache: StageCache, ingest_only: bool = False
) -> StageResults:
    """Every stage the trial's data allow, then the analysis of what they gave (DESIGN §1),
    each stage with its own section of ``settings``; raises TrialError only when ingestion
    fails."""
    from ..stages.analysis import analyse

    results = _stage_chain(job, settings, cache, ingest_only)
    results.analysis = analyse(results)
    if results.kinematics is not None:  # else listed as skipped with the reason
        results.stages["analysis"] = {"status": "ok", "notes": list(results.analysis.notes)}
    return results


def _stage_chain(
    job: TrialJob, settings: Settings, cache: StageCache, ingest_only: bool
) -> StageResults:
    """The stages from ingestion to the muscles, each as far as the one before allows."""
    from ..stages.dynamics import trial_dynamics
    from ..stages.joints import joint_centres
    from ..stages.planar import planar_kinematics
    from ..stages.task import trial_task

    trial = ingest_stage(job, settings, cache)
    results = StageResults(trial, {"ingest": {"status": "ok"}})
    if ingest_only:
        return results
    results.task = trial_task(trial)
    stages = results.stages
    results.calibration, how = static_calibration(job, trial, settings, cache)
    stages["calibration"] = {"status": "ok" if results.calibration else "skipped", "reason": how}
    if results.calibration is not None:  # the static's values join the trial's (DESIGN §2)
        subject = session_subject(trial.subject, results.calibration.subject)
        trial = results.trial = replace(trial, subject=subject)
    try:
        results.centres = joint_centres(
            trial, settings.joints, results.calibration, markerset=settings.ingest.markerset
        )
    except TrialError as err:
        stages["joints"] = {"status": "skipped", "reason": err.cause}
        return results.skip_rest(f"joints did not run ({err.cause})")
    stages["joints"] = {"status": "ok", "sources": results.centres.sources}
    if results.centres.stature is not None:  # the head top's default height, flagged as such
        subject = {**trial.subject, "height_m": results.centres.stature}
        trial = results.trial = replace(trial, subject=subject)
    _model_3d_stage(results, settings)
    try:
        kin = planar_kinematics(
            results.centres,
            trial.axes,
            settings.planar,
            trial.markers,
            results.calibration,
            trial.trial_id,
        )
    except TrialError as err:
        stages["planar"] = {"status": "skipped", "reason": err.cause}
        return results.skip_rest(f"planar did not run ({err.cause})")
    results.kinematics = kin
    stages["planar"] = {
        "status": "ok",
        "method": kin.method,
        "segment_length_rms_mm": {k: 1e3 * v for k, v in kin.length_rms_m.items()},
        "rigid_chain_residuals_mm": kin.residuals_mm,
        "notes": kin.quality,
    }
    if not trial.is_static and "mass_kg" not in trial.subject:
        if settings.subject.mass_from_kinematics:
            trial = results.trial = _kinematic_mass(trial, kin, settings)
    results.signals = _signals_stage(results, settings)
    if trial.is_static:
        return results.skip_rest("static trial: processed as far as kinematics", applies=False)
    kinetics_3d = _kinetics_3d(results, settings)
    try:
        dyn = trial_dynamics(
            trial,
            kin,
            results.signals,
            dynamics_settings=settings.dynamics,
            cop_threshold_N=settings.forceplates.cop_threshold_N,
            default_sex=settings.subject.sex,
            not_level_walking=results.task.not_level_walking,
        )
    except TrialError as err:
        stages["dynamics"] = {"status": "skipped", "reason": err.cause, "kinetics_3d": kinetics_3d}
        return results.skip_rest(f"dynamics did not run ({err.cause})")
    results.dynamics = dyn
    if dyn.dynamics is None:
        stages["dynamics"] = {
            "status": "skipped",
            "reason": dyn.skipped or "no loads",
            "kinetics_3d": kinetics_3d,
        }
        results.skip_rest(f"dynamics did not run ({stages['dynamics']['reason']})")
    else:
        stages["dynamics"] = {
            "status": "ok",
            "filter": dyn.filter,
            "checks": dyn.dynamics.check_summary(),
            "rigid_link_cost_rms_Nm": dyn.rigid_link_cost_rms_Nm,
            "notes": dyn.notes,
            "kinetics_3d": kinetics_3d,
        }
        _muscle_stage(results, settings)
    return results


def _model_3d_stage(results: StageResults, settings: Settings) -> None:
    """The 3-D model beside the planar one (DESIGN §7), from the same joint centres; skipped
    with the reason when its markers are missing, as not applying to a trial without Plug-in
    Gait leg markers."""
    from ..stages.model_3d import model_3d, model_3d_applies

    trial = results.trial
    try:
        results.model_3d = model_3d(
            trial, results.centres, results.calibration, settings.joints.foot_flat
        )
    except TrialError as err:
        entry: dict[str, Any] = {"status": "skipped", "reason": err.cause}
        if not model_3d_applies(trial, results.calibration):
            entry["applies"] = False
            entry["reason"] = f"no Plug-in Gait leg markers ({err.cause})"
        results.stages["model_3d"] = entry
        return
    results.stages["model_3d"] = {"status": "ok", **results.model_3d.summary()}


def _kinetics_3d(results: StageResults, settings: Settings) -> dict[str, Any]:
    """The 3-D kinetics (METHODS §17), part of the ``dynamics`` stage: Newton–Euler on the 3-D
    model's segments with the plate loads, contacts and stance rules the planar dynamics use,
    low-passed as the signals stage chose for the dynamics (its landmarks' cutoff, Butterworth
    of ``[signals] order``). Sets ``results.kinetics_3d`` and returns the record that
    ``stages["dynamics"]["kinetics_3d"]`` keeps: ran, or skipped with the reason."""
    from ..stages.newton_euler_3d import trial_kinetics_3d

    if results.model_3d is None:
        why = results.stages["model_3d"]["reason"]
        return {"status": "skipped", "reason": f"the 3-D model did not run ({why})"}
    position = None if results.signals is None else results.signals.position
    if position is None:
        reason = results.signals.no_motion if results.signals is not None else ""
        return {"status": "skipped", "reason": reason or "no cutoff for the dynamics"}
    order = int(settings.signals.order)
    try:
        results.kinetics_3d = trial_kinetics_3d(
            results.trial,
            results.centres,
            results.model_3d.segments,
            position.cutoff_hz,
            order=order,
            gravity_m_s2=settings.dynamics.gravity_m_s2,
        )
    except TrialError as err:
        return {"status": "skipped", "reason": err.cause}
    return {
        "status": "ok",
        "filter": {"method": "butterworth", "cutoff_hz": position.cutoff_hz, "order": order},
    }


def _signals_stage(results: StageResults, settings: Settings) -> TrialSignals:
    """The signals stage (DESIGN §1): the cutoff decided once for the dynamics and
    ``kinematics.csv``, recorded in ``stages["signals"]``; a static trial's q without
    derivatives does not make it partial (no later stage needs them)."""
    from ..stages.dynamics import dynamics_missing
    from ..stages.signal_stage import trial_signals

    trial, kin = results.trial, results.kinematics
    no_dynamics = "static trial" if trial.is_static else dynamics_missing(trial, kin)
    out = trial_signals(
        trial,
        kin,
        settings.signals,
        per_signal=settings.dynamics.residual_cutoffs == "per_signal",
        no_dynamics=no_dynamics,
    )
    if out.q is None:
        entry: dict[str, Any] = {"status": "skipped", "reason": out.no_q}
        if trial.is_static:
            entry["applies"] = False
    else:
        entry = {"status": "ok", **out.summary()}
    results.stages["signals"] = entry
    return out


def _kinematic_mass(trial: Trial, kinematics: Kinematics, settings: Settings) -> Trial:
    """The trial with the body mass estimated from its single support (``[subject]
    mass_from_kinematics``, METHODS §15), flagged by its source; unchanged, with the reason in
    the quality log, when there is no single support on a plate."""
    from ..stages.body_mass import mass_from_single_support

    try:
        mass = mass_from_single_support(
            trial,
            kinematics,
            signals_settings=settings.signals,
            dynamics_settings=settings.dynamics,
        )
    except TrialError as err:
        trial.quality.add("subject", f"no kinematic body-mass estimate: {err.cause}")
        return trial
    return replace(trial, subject={**trial.subject, "mass_kg": mass})


def _muscle_stage(results: StageResults, settings: Settings) -> None:
    """Muscle forces by static optimisation from the joint moments (seed paper, METHODS §9);
    skipped as not applying when ``[muscles] enabled = false``."""
    if not settings.muscles.enabled:
        reason = "switched off in the configuration"
        results.stages["muscles"] = {"status": "skipped", "reason": reason, "applies": False}
        return
    from ..stages.muscles import muscle_forces

    kin, trial = results.kinematics, results.trial
    try:
        results.muscles = muscle_forces(
            kin.q,
            kin.link_lengths_m,
            kin.foot_geometry,
            results.dynamics.dynamics.columns(),
            kin.time_s,
            settings.muscles,
            trial=trial.files[0].name,
        )
    except TrialError as err:
        results.stages["muscles"] = {"status": "skipped", "reason": err.cause}
        return
    results.stages["muscles"] = {"status": "ok", **results.muscles.summary()}


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def process_trial(
    job: TrialJob,
    out_root: Path,
    config: dict[str, Any],
    outputs: list[str],
    use_cache: bool = True,
    ingest_only: bool = False,
    before_rename: Callable[[Path, TrialResult], None] | None = None,
) -> TrialResult:
    """Run one trial and write ``OUT/<session>/<trial>/``; never raises for a bad trial.

    ``config`` is the checked configuration (:func:`~pipeline.config.load_config`) as the batch
    carries it between processes; it becomes typed :class:`~pipeline.config.Settings` here,
    once, and the stages get their sections.

    ``ingest_only`` stops after ingestion (``gait ingest``: summary.json with the quality log).
    ``before_rename(folder, result)`` is called on the complete temporary folder just before it
    becomes the trial's folder (the batch records there that the trial is finished).
    """
    from ..report.write import key_results, write_outputs

    result = TrialResult(job.session, job.trial_id, str(job.path), "failed")
    cache = StageCache(out_root / ".cache" if use_cache else None)
    try:
        with folder_written_whole(out_root / job.session / job.trial_id) as tmp:
            stage_results = run_stages(job, Settings.from_config(config), cache, ingest_only)
            write_outputs(tmp, stage_results, outputs, config["report"]["normative"])
            result.status = stage_results.status
            result.key_results = key_results(stage_results)
            if before_rename is not None:
                before_rename(tmp, result)
    except TrialError as err:
        result.status, result.cause = "failed", err.cause
    except Exception as err:  # a bug must fail this trial only, with a readable line
        result.status = "failed"
        result.cause = write_failure_cause(err, out_root)
    return result


@contextmanager
def folder_written_whole(final: Path) -> Iterator[Path]:
    """A hidden temporary folder beside ``final`` to write into; when the block ends without an
    error it replaces ``final`` by a rename, otherwise it is removed, so ``final`` is either as
    it was or complete, never partly written (DESIGN §6)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))
    try:
        yield tmp
        if final.exists():
            shutil.rmtree(final)
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; the result is not
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_failure_cause(err: Exception, out_root: Path) -> str:
    """The one-line cause of an unexpected error while a trial ran or was written: a failure to
    write into the output folder in the user's terms (:func:`output_failure`), else the error
    named as an internal one."""
    return output_failure(err, out_root) or (
        f"internal error: {type(err).__name__}: {' '.join(str(err).split())}"
    )


def output_failure(err: Exception, out_root: Path) -> str | None:
    """The cause of a failure to write into the output folder (a full disk, a folder gone
    read-only or removed), in the user's terms; None for any other error."""
    if not isinstance(err, OSError) or err.filename is None:
        return None
    root = Path(os.path.abspath(out_root))
    if not Path(os.path.abspath(err.filename)).is_relative_to(root):
        return None
    return f"cannot write the output folder {out_root}: {err.strerror} ({err.filename})"
