"""The Python API (DESIGN §5): a trial or a session folder through every stage, in memory.

:func:`process` runs one trial file through the same stages as ``gait run`` does
(:func:`pipeline.batch.run.run_stages`) and returns a :class:`ProcessedTrial`: its status, each
stage's status, the CSV tables as pandas DataFrames, the ``summary.json`` dictionary, and
:meth:`ProcessedTrial.write`, which writes the files ``gait run`` writes. The tables, the summary
and the files all come from one :class:`~pipeline.report.write.TrialOutputs`, the object the
batch writes each trial's folder with, so a table here is the CSV file of a command-line run.
:func:`process_session` does the same for every trial of a session folder.

Errors follow DESIGN §6: a path that does not exist, a configuration value or a subject value of
the wrong form raises :class:`~pipeline.errors.ConfigError` with one line naming it; a trial that
cannot be processed does not raise, it comes back ``failed`` with its cause.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .batch.cache import StageCache
from .batch.run import (
    StageResults,
    TrialResult,
    folder_written_whole,
    output_failure,
    run_stages,
    write_failure_cause,
)
from .batch.sessions import TRIAL_SUFFIXES, TrialJob, discover, session_trials
from .config import OUTPUTS, Settings, load_config
from .errors import ConfigError, TrialError
from .model.subject import GivenSubject

#: The source ``summary.json`` records for subject values given to :func:`process` as a mapping.
GIVEN_TO_PROCESS = "given to pipeline.process"

if TYPE_CHECKING:
    import pandas as pd

PathLike = str | os.PathLike[str]


class ProcessedTrial:
    """One trial after every stage its data allow; made by :func:`process`.

    Attributes
    ----------
    path : pathlib.Path
        The trial file.
    session : str
        The session: the name of the trial's folder.
    trial : str
        The trial: its file name without the extension.
    status : str
        ``"ok"`` (every stage that applies ran), ``"partial"`` (some stages skipped, each with
        its reason in :attr:`stages`) or ``"failed"`` (nothing computed; :attr:`cause` says why).
    cause : str
        Why a failed trial failed, in one line; empty otherwise.
    stages : dict
        Stage name → ``{"status": "ok" | "skipped", "reason": …}`` with what the stage
        recorded, as in ``summary.json``: every stage of :data:`pipeline.model.results.STAGES`
        (``"ingest"``, ``"calibration"``, ``"joints"``, ``"model_3d"``, ``"planar"``,
        ``"signals"``, ``"dynamics"``, ``"muscles"``, ``"analysis"``) in the order they run, a
        stage that does not apply to the trial (a static trial's dynamics) with
        ``"applies": False``. Empty for a failed trial.
    results : pipeline.batch.run.StageResults or None
        The stages' own results (joint centres, kinematics, dynamics, muscles); None for a
        failed trial.

    Examples
    --------
    >>> import pipeline
    >>> result = pipeline.process("sample_data/sim_normal/walk.c3d")
    >>> result.session, result.trial, result.status
    ('sim_normal', 'walk', 'ok')
    >>> result.stages["dynamics"]["status"]
    'ok'
    >>> result.stages["calibration"]["reason"]
    'static trial walk_static.c3d'
    """

    def __init__(
        self,
        job: TrialJob,
        config: dict[str, Any],
        results: StageResults | None,
        cause: str = "",
    ) -> None:
        from .report.write import TrialOutputs

        self.path = job.path
        self.session = job.session
        self.trial = job.trial_id
        self.results = results
        self.cause = cause
        self.status = "failed" if results is None else results.status
        self._config = config
        self._outputs = (
            None if results is None else TrialOutputs(results, config["report"]["normative"])
        )
        self.stages: dict[str, Any] = self.summary.get("stages", {})

    def __repr__(self) -> str:
        return f"<ProcessedTrial {self.session}/{self.trial}: {self.status}>"

    @cached_property
    def tables(self) -> dict[str, pd.DataFrame]:
        """The trial's CSV tables (DESIGN §4) as pandas DataFrames, by file name without
        ``.csv``: ``"joint_centres"``, ``"kinematics"``, ``"dynamics"``, ``"muscles"``,
        ``"grf"``, ``"cycles"``, ``"kinematics_3d"``, ``"dynamics_3d"``, ``"cycles_3d"``, those
        the trial's stages allow. Each has the columns of its file in the same order; a value
        that cannot exist (a foot in swing has no COP) is NaN (an empty cell in the file). Empty
        for a failed trial.

        Examples
        --------
        >>> import pipeline
        >>> result = pipeline.process("sample_data/sim_normal/walk.c3d")
        >>> list(result.tables)[:6]
        ['joint_centres', 'kinematics', 'dynamics', 'muscles', 'grf', 'cycles']
        >>> list(result.tables)[6:]
        ['kinematics_3d', 'dynamics_3d', 'cycles_3d']
        >>> kinematics = result.tables["kinematics"]
        >>> kinematics.columns[:4].tolist()
        ['time_s', 'head_x_m', 'head_y_m', 'hat_angle_deg']
        >>> len(kinematics) == result.summary["frames"]
        True
        """
        import pandas as pd

        if self._outputs is None:
            return {}
        return {
            name.removesuffix(".csv"): pd.DataFrame(
                {key: _labels_column(pd, values) for key, values in columns.items()}
            )
            for name, columns in self._outputs.tables().items()
        }

    @cached_property
    def summary(self) -> dict[str, Any]:
        """``summary.json`` (DESIGN §4) as a dictionary of JSON values: inputs with their
        SHA-256, subject values with their sources, events, stages, spatiotemporal parameters,
        peaks, filter choices, the quality log and package versions. Empty for a failed trial."""
        return {} if self._outputs is None else self._outputs.summary()

    def write(self, out_dir: PathLike, outputs: Sequence[str] | str | None = None) -> Path:
        """Write the trial's files into ``out_dir/<session>/<trial>/``, as ``gait run --out
        out_dir`` does.

        The files are written into a hidden temporary folder beside the trial's folder, which
        then replaces the trial's folder whole by a rename, as ``gait run`` does (DESIGN §6): the
        folder holds exactly what this call wrote, and an error midway leaves it as it was.

        Parameters
        ----------
        out_dir : str or os.PathLike
            The output folder (``gait run --out``).
        outputs : sequence of str, or str, optional
            What to write besides ``summary.json``: names from ``"csv"``, ``"html"``,
            ``"rrd"``, ``"video"``, ``"opensim"`` and ``"c3d"`` (or one comma-separated string, as
            ``gait run --outputs`` takes). Default: ``[report] outputs`` of the configuration.

        Returns
        -------
        pathlib.Path
            The trial's folder.

        Raises
        ------
        ConfigError
            An unknown output name, or an output folder that cannot be created or written.
        TrialError
            The trial failed (there is nothing to write), or a writer failed: one line naming
            the trial and the cause, as ``gait run`` records it in ``summary.csv``.

        Examples
        --------
        >>> import tempfile, pipeline
        >>> result = pipeline.process("sample_data/sim_normal/walk.c3d")
        >>> with tempfile.TemporaryDirectory() as out:
        ...     folder = result.write(out, outputs=["csv"])
        ...     sorted(p.name for p in folder.iterdir())
        ['cycles.csv', 'cycles_3d.csv', 'dynamics.csv', 'dynamics_3d.csv', 'grf.csv',
         'joint_centres.csv', 'kinematics.csv', 'kinematics_3d.csv', 'muscles.csv',
         'summary.json']
        """
        if self._outputs is None:
            raise TrialError(self.path.name, self.cause)
        names = _output_names(self._config["report"]["outputs"] if outputs is None else outputs)
        out = Path(out_dir)
        folder = out / self.session / self.trial
        try:
            with folder_written_whole(folder) as tmp:
                self._outputs.write(tmp, names)
        except Exception as err:  # the batch's rule: one line naming the trial and the cause
            cause = output_failure(err, out)
            if cause is not None:
                raise ConfigError(cause) from None
            raise TrialError(self.path.name, write_failure_cause(err, out)) from err
        return folder

    def _record(self) -> TrialResult:
        """The trial's row of ``OUT/summary.csv``: status, cause and key results."""
        from .report.write import key_results

        keys = {} if self.results is None else key_results(self.results)
        return TrialResult(self.session, self.trial, str(self.path), self.status, self.cause, keys)


class ProcessedSession:
    """Every trial of a session folder after every stage; made by :func:`process_session`.

    Attributes
    ----------
    folder : pathlib.Path
        The session folder.
    trials : list of ProcessedTrial
        One per trial file of the folder, the static trial included, in name order.
    tables : dict of pandas.DataFrame
        The session's tables: ``"session_cycles"``, as ``session_cycles.csv`` (DESIGN §4: the
        mean and SD per subject, side, variable and percent over every cycle of the
        level-walking trials, with the numbers of cycles and trials), and ``"summary"``, the
        session's rows of ``OUT/summary.csv`` (one row per trial with its status, cause, the
        stages that ran or were skipped and key results).
    session : dict
        ``session.json`` (DESIGN §4) as a dictionary: the subjects, the trials each one's means
        come from, the normative source and speed class, the gait variable and gait profile
        scores, the trial furthest from the session mean, and the trials left out with why.

    Examples
    --------
    >>> import pipeline
    >>> session = pipeline.process_session("sample_data/sim_normal")
    >>> [(t.trial, t.status) for t in session.trials]
    [('walk', 'ok'), ('walk_static', 'ok')]
    >>> session.tables["summary"][["trial", "status", "task"]].values.tolist()
    [['walk', 'ok', 'level walking'], ['walk_static', 'ok', 'unknown']]
    >>> session.session["trials"], session.session["left_out"]
    (['walk'], {'walk_static': 'static trial'})
    >>> session.session["speed_class"], sorted(session.session["gps"]["sagittal"])
    ('Free', ['l', 'overall', 'r'])
    >>> session.tables["session_cycles"].columns.tolist()
    ['subject', 'side', 'variable', 'percent', 'mean', 'sd', 'n_cycles', 'n_trials']
    """

    def __init__(self, folder: Path, trials: list[ProcessedTrial], normative: str) -> None:
        self.folder = folder
        self.trials = trials
        self._normative = normative

    def __repr__(self) -> str:
        return f"<ProcessedSession {self.folder.name}: {len(self.trials)} trials>"

    @cached_property
    def _analysis(self) -> Any:
        """The session across its trials (:func:`pipeline.stages.session.session_analysis`),
        from each trial's summary and cycle tables, as the batch takes them from its files."""
        from .report.session_report import cycles_from_long
        from .stages.session import TrialCycles, session_analysis

        trials = []
        for t in self.trials:
            long = t._outputs.tables() if t._outputs is not None else {}
            cycles = {
                name: cycles_from_long(long[f"{name}.csv"]) if f"{name}.csv" in long else {}
                for name in ("cycles", "cycles_3d")
            }
            trials.append(
                TrialCycles(
                    t.trial, t.status, t.summary, cycles["cycles"], cycles["cycles_3d"], t.cause
                )
            )
        return session_analysis(self.folder.name, trials, self._normative)

    @cached_property
    def session(self) -> dict[str, Any]:
        """``session.json`` as a dictionary of JSON values (see the class's attributes)."""
        from .report.session_report import session_json

        return session_json(self._analysis)

    @cached_property
    def tables(self) -> dict[str, pd.DataFrame]:
        """The session's tables (see the class's attributes)."""
        import pandas as pd

        from .batch.batch import summary_rows
        from .report.session_report import session_cycles_columns

        header, rows = summary_rows([t._record() for t in self.trials])
        return {
            "session_cycles": pd.DataFrame(session_cycles_columns(self._analysis)),
            "summary": pd.DataFrame(rows, columns=header),
        }

    def write(self, out_dir: PathLike, outputs: Sequence[str] | str | None = None) -> list[Path]:
        """Write every trial that did not fail into ``out_dir/<session>/<trial>/``
        (:meth:`ProcessedTrial.write`), and the session's files across them into
        ``out_dir/<session>/`` as ``gait run`` writes them. Each trial's folder is written whole
        or not at all, and the session's files each through a temporary file; an error stops the
        writing with the error of :meth:`ProcessedTrial.write`.

        Parameters
        ----------
        out_dir : str or os.PathLike
            The output folder (``gait run --out``).
        outputs : sequence of str, or str, optional
            As for :meth:`ProcessedTrial.write`.

        Returns
        -------
        list of pathlib.Path
            The trials' folders.
        """
        from .report.session_report import write_session_outputs

        names = _output_names(
            self.trials[0]._config["report"]["outputs"] if outputs is None else outputs
        )
        folders = [t.write(out_dir, names) for t in self.trials if t.status != "failed"]
        write_session_outputs(Path(out_dir) / self.folder.name, self._analysis, names)
        return folders


def process(
    path: PathLike,
    static: PathLike | None = None,
    subject: Mapping[str, Any] | PathLike | None = None,
    config: Mapping[str, Any] | PathLike | None = None,
) -> ProcessedTrial:
    """Process one trial file through every stage its data allow, as ``gait run`` does.

    Parameters
    ----------
    path : str or os.PathLike
        The trial: a ``.c3d`` file, or a ``.trc`` file with its ``.mot`` of ground reaction
        forces beside it (DESIGN §2).
    static : str or os.PathLike, optional
        The static calibration trial. Default: the one of the trial's folder, found as ``gait
        run`` finds it (by its name, or named in ``subject.toml``).
    subject : mapping or str or os.PathLike, optional
        The subject's values, instead of the ``subject.toml`` of the trial's folder: a mapping
        of ``subject.toml`` keys (``{"mass_kg": 72.6, "leg_length_mm": {"left": 940, "right":
        935}}``; lengths in mm) or the path of a TOML file of such keys. The values are passed
        to ingestion in memory (nothing is written), rank where ``subject.toml`` ranks and are
        recorded with their source: ``"given to pipeline.process"`` for a mapping, the file's
        name for a file.
    config : mapping or str or os.PathLike, optional
        Settings overriding the defaults: the path of a TOML file (as ``gait run --config``), or
        a mapping of overrides in the TOML's shape, e.g. ``{"signals": {"cutoff_hz": 6.0}}``.

    Returns
    -------
    ProcessedTrial
        Its ``status`` is ``"failed"`` (with the ``cause``) when the trial cannot be processed.

    Raises
    ------
    ConfigError
        A path that does not exist or is not a trial file, or a configuration or subject value
        of the wrong form: one line naming it.

    Examples
    --------
    >>> import pipeline
    >>> result = pipeline.process(
    ...     "sample_data/sim_normal/walk.c3d",
    ...     subject={"mass_kg": 70.0},
    ...     config={"signals": {"cutoff_hz": 6.0}},
    ... )
    >>> result.status
    'ok'
    >>> result.summary["subject"]["mass_kg"]
    {'value': 70.0, 'source': 'given to pipeline.process'}
    >>> result.summary["kinematics_derivatives"]["cutoff_hz"]
    6.0
    >>> pipeline.process("sample_data/sim_normal/missing.c3d")
    Traceback (most recent call last):
    ...
    pipeline.errors.ConfigError: sample_data/sim_normal/missing.c3d: no such file or folder
    """
    settings = load_config(config)
    path = Path(path)
    if path.is_dir():
        raise ConfigError(
            f"{path}: a folder; pipeline.process takes one trial file "
            "(pipeline.process_session takes a session folder)"
        )
    (job,) = discover([path])
    job = _with_subject(job, subject)
    if static is not None:
        job = dataclasses.replace(job, static=_trial_file(Path(static), "static"))
    return _process_job(job, settings)


def process_session(
    folder: PathLike, config: Mapping[str, Any] | PathLike | None = None
) -> ProcessedSession:
    """Process every trial of one session folder (DESIGN §2), as ``gait run folder`` does.

    Parameters
    ----------
    folder : str or os.PathLike
        The session folder: its trial files, static trial, ``subject.toml`` and ``.vsk`` files
        are found as ``gait run`` finds them. Folders inside it are not searched.
    config : mapping or str or os.PathLike, optional
        As for :func:`process`.

    Returns
    -------
    ProcessedSession
        One :class:`ProcessedTrial` per trial file; a trial that cannot be processed is
        ``failed`` with its cause, and the others are processed all the same.

    Raises
    ------
    ConfigError
        A folder that does not exist or holds no trial file, or a configuration value of the
        wrong form.

    Examples
    --------
    >>> import pipeline
    >>> session = pipeline.process_session("sample_data/sim_normal")
    >>> [t.trial for t in session.trials]
    ['walk', 'walk_static']
    """
    settings = load_config(config)
    folder = Path(folder)
    if not folder.is_dir():
        what = "not a folder" if folder.exists() else "no such folder"
        raise ConfigError(f"{folder}: {what} (pipeline.process_session takes a session folder)")
    jobs = session_trials(folder)
    if not jobs:
        raise ConfigError(
            f"{folder}: no trial files in this folder (a trial file is a motion capture "
            "recording: a .c3d or .trc file)"
        )
    trials = [_process_job(job, settings) for job in jobs]
    return ProcessedSession(folder, trials, settings["report"]["normative"])


def _labels_column(pd: Any, values: Any) -> Any:
    """A column as pandas would infer it, a text column (the side and variable of the cycle
    tables: a few labels over millions of rows) made from its distinct labels by one take
    instead of string by string."""
    if getattr(getattr(values, "dtype", None), "kind", "") != "O" or not len(values):
        return values
    codes, labels = pd.factorize(values)
    if codes.min() < 0 or not all(isinstance(label, str) for label in labels):
        return values  # a missing or non-text cell: pandas's own inference
    return pd.array(labels, dtype=str).take(codes)


def _process_job(job: TrialJob, config: dict[str, Any]) -> ProcessedTrial:
    """The stages of ``job`` (uncached), as the batch runs them for each trial."""
    try:
        results = run_stages(job, Settings.from_config(config), StageCache(None))
    except TrialError as err:
        return ProcessedTrial(job, config, None, err.cause)
    return ProcessedTrial(job, config, results)


def _trial_file(path: Path, what: str) -> Path:
    """``path`` if it is a trial file, else :class:`ConfigError` naming it as ``what``."""
    if not path.is_file():
        raise ConfigError(f"{path}: no such file (given as {what})")
    if path.suffix.lower() not in TRIAL_SUFFIXES:
        raise ConfigError(f"{path}: not a trial file (.c3d or .trc), given as {what}")
    return path


def _with_subject(job: TrialJob, subject: Mapping[str, Any] | PathLike | None) -> TrialJob:
    """``job`` with ``subject`` as its given subject values, in place of its session's
    ``subject.toml`` (:class:`~pipeline.model.subject.GivenSubject`). The values are checked
    here first: a wrong one is a :class:`ConfigError` naming the key as the user wrote it."""
    if subject is None:
        return job
    if isinstance(subject, Mapping):
        given = GivenSubject(GIVEN_TO_PROCESS, "subject", dict(subject))
    elif isinstance(subject, str | os.PathLike):
        source = Path(subject)
        try:
            with source.open("rb") as f:
                given = GivenSubject(source.name, str(source), tomllib.load(f))
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{source}: not valid TOML ({err})") from None
        except OSError as err:
            raise ConfigError(f"{source}: cannot read the subject file ({err.strerror})") from None
    else:
        raise ConfigError(
            f"subject = {subject!r}: expected a mapping of subject.toml keys or the path of one"
        )
    try:
        _, values = given.layer(job.path.name)
    except TrialError as err:
        raise ConfigError(err.cause) from None
    job = dataclasses.replace(job, subject=given)
    if "static" in values:  # as in a session's subject.toml (DESIGN §2)
        named = job.path.parent / str(values["static"])
        job = dataclasses.replace(job, static=_trial_file(named, "static in subject"))
    return job


def _output_names(outputs: Sequence[str] | str) -> list[str]:
    """The output names of ``outputs`` (a sequence, or a comma-separated string), checked."""
    names = outputs.split(",") if isinstance(outputs, str) else list(outputs)
    names = [str(n).strip() for n in names if str(n).strip()]
    unknown = sorted(set(names) - set(OUTPUTS))
    if unknown:
        raise ConfigError(
            f"outputs: unknown output {', '.join(unknown)} (choose from {','.join(OUTPUTS)})"
        )
    return names
