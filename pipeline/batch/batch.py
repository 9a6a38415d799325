"""Batches of trials: parallel worker processes, failure isolation, reruns, the batch summary.

Each trial of a batch runs in a worker process that the batch owns (:mod:`pipeline.batch.workers`),
so a native crash of a reader, or a reader that never returns, becomes that trial's failure; with
``--scheduler`` each trial is a task on a Dask cluster instead (:mod:`pipeline.batch.distributed`).

A trial writes into a hidden temporary folder that is renamed when complete (``process_trial``);
a worker that is killed or crashes cannot clean up, so the batch removes that trial's temporary
folders itself. Ctrl-C or SIGTERM to the batch stops every worker the same way, so an
interrupted batch leaves no partial trial folder.

A trial is *finished* when its output folder holds the record written into it just before its
rename: a key made of the contents of every input file (trial, static trial, ``subject.toml``,
``.vsk``, ``.mot``, video), the configuration, the outputs asked for and the package's source
files. A rerun skips finished trials without recomputing them, so a killed batch run again
completes only the rest.

Before any trial runs, the output folder is created and tried for writing, and held with a lock
file for the whole batch (two runs never interleave in one folder); ``gait ingest`` refuses a
folder where these trials have ``gait run``'s results rather than replace them (DESIGN §6). Each
is a :class:`~pipeline.errors.ConfigError`: one line, exit status 2.

The batch ends with ``OUT/summary.csv`` (one row per trial), each session's files across its
trials (:mod:`pipeline.report.session_report`), ``OUT/index.html`` and an exit status: 0 when
no trial failed, 1 otherwise (DESIGN §5).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .cache import source_digest, stage_key
from .run import TrialResult
from .sessions import TrialJob
from .workers import FINISHED_RECORD, remove_partial_folders, run_local, worker_context

SIDE_FILES = (".mot", ".vsk", ".mp")  # read by ingestion whichever trial of the folder it is
VIDEO_FILES = (".mp4", ".avi")


# ---------------------------------------------------------------------------------------------
# Finished trials
# ---------------------------------------------------------------------------------------------


def trial_inputs(job: TrialJob) -> list[Path]:
    """Every file whose content can change the trial's outputs."""
    folder = job.path.parent
    files = [job.path, job.session_dir / "subject.toml"]
    if job.static is not None:
        files.append(job.static)
    files += sorted(p for p in folder.iterdir() if p.suffix.lower() in SIDE_FILES)
    return files + [job.path.with_suffix(s) for s in VIDEO_FILES]


def finished_key(
    job: TrialJob, config: dict[str, Any], outputs: list[str], ingest_only: bool, code: str
) -> str:
    """The key of a trial's complete run: its inputs' contents, the settings and the code."""
    return stage_key("trial", *trial_inputs(job), config, sorted(outputs), ingest_only, code)


def finished_result(out: Path, job: TrialJob, key: str) -> TrialResult | None:
    """The recorded result of a finished trial with this key, or None when it must run."""
    record = out / job.session / job.trial_id / FINISHED_RECORD
    try:
        saved = json.loads(record.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return TrialResult(**saved["result"]) if saved.get("key") == key else None


# ---------------------------------------------------------------------------------------------
# The output folder: writable, held by one run, never emptied of another command's results
# ---------------------------------------------------------------------------------------------


def prepare_output_folder(out: Path) -> None:
    """Create ``out`` and prove it writable by creating and removing a file in it, before any
    trial runs (DESIGN §6): mode bits do not stop root, a read-only file system does. Raises
    :class:`ConfigError` with one line naming the folder and the cause."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: is a file, not a folder: give --out a folder")
    blocking = next((p for p in reversed(out.parents) if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ConfigError(f"{out}: cannot be created: {blocking} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".gait-write-test-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        doing = "written" if out.is_dir() else "created"
        raise ConfigError(f"{out}: the output folder cannot be {doing} ({err.strerror})") from None


LOCK_FILE = ".gait.lock"  # in the output folder while a batch runs there


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _holder(lock: Path) -> dict[str, Any] | None:
    try:
        holder = json.loads(lock.read_text(encoding="utf-8"))
        return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None
    except (OSError, ValueError):
        return None


@contextmanager
def output_lock(out: Path, command: str) -> Iterator[None]:
    """Hold ``OUT/.gait.lock`` (created atomically with O_EXCL; it says the command, pid, host
    and start time) while the batch runs, so that two runs do not interleave in one folder
    (DESIGN §6). A second run refuses with :class:`ConfigError` ("OUT is in use by gait run
    (pid N, started …)"); a lock whose process is gone from this host (a run killed outright)
    is reported and taken over. The lock goes on every way out: a normal end, an exception,
    Ctrl-C or SIGTERM (which the batch turns into KeyboardInterrupt)."""
    lock = out / LOCK_FILE
    mine = {
        "command": command,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }
    for attempt in range(2):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            holder = _holder(lock)
            if holder is None:  # being written this instant, or not ours: leave it be
                raise ConfigError(
                    f"{out} is in use by another run (its lock {lock} is unreadable; remove it "
                    "if no run is using the folder)"
                ) from None
            who = f"{holder.get('command', 'gait')} (pid {holder['pid']}"
            here = holder.get("host") == mine["host"]
            who += "" if here else f" on {holder.get('host')}"
            who += f", started {holder.get('started', '?')})"
            if not here or _alive(holder["pid"]) or attempt:
                raise ConfigError(f"{out} is in use by {who}") from None
            if _holder(lock) == holder:  # not taken over by another run meanwhile
                print(f"gait: {out}: taking over the lock of {who}, which ended", file=sys.stderr)
                lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(mine, f)
        break
    try:
        yield
    finally:
        if _holder(lock) == mine:
            try:
                lock.unlink()
            except OSError:  # the folder went read-only meanwhile: the pid check frees it
                pass


#: What a trial folder holds after ``gait ingest``; anything more was written by ``gait run``.
INGEST_FILES = {"summary.json", FINISHED_RECORD}


def refuse_to_replace_a_run(out: Path, jobs: list[TrialJob]) -> None:
    """``gait ingest`` writes a trial folder holding only summary.json; into a folder where a
    trial already has ``gait run``'s results it refuses rather than replace them (DESIGN §6)."""
    ran = [
        f"{job.session}/{job.trial_id}"
        for job in jobs
        if (folder := out / job.session / job.trial_id).is_dir()
        and any(p.name not in INGEST_FILES for p in folder.iterdir())
    ]
    if ran:
        more = f" and {len(ran) - 1} more" if len(ran) > 1 else ""
        raise ConfigError(
            f"{out} holds the results of gait run for {ran[0]}{more}: gait ingest would replace "
            "them with summary-only folders; give gait ingest another --out"
        )


# ---------------------------------------------------------------------------------------------
# The batch
# ---------------------------------------------------------------------------------------------


class _Progress:
    """A progress bar with ETA on a terminal, plain lines in a log."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.start = total, 0, time.monotonic()
        self.bar = None
        if total and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="trial", file=sys.stderr)

    def update(self, result: TrialResult) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            if result.status == "failed":
                self.bar.write(f"failed: {Path(result.path).name}: {result.cause}")
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        line = f"[{self.done}/{self.total}] {result.status:7s} {result.session}/{result.trial}"
        if result.cause:
            line += f": {result.cause}"
        print(f"{line} (ETA {eta:.0f} s)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """SIGTERM to the batch behaves like Ctrl-C: workers are stopped and cleaned up."""

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_batch(
    jobs: list[TrialJob],
    out: Path,
    config: dict[str, Any],
    n_jobs: int,
    outputs: list[str],
    use_cache: bool = True,
    ingest_only: bool = False,
    timeout_s: float | None = None,
    scheduler: str | None = None,
) -> list[TrialResult]:
    """Process every job, in ``n_jobs`` worker processes (or on the Dask cluster at
    ``scheduler``); results in job order, also written to ``OUT/summary.csv``.

    With ``use_cache``, finished trials (see the module docstring) are not recomputed. Before
    any trial runs, the output folder is created and tried for writing
    (:func:`prepare_output_folder`) and locked (:func:`output_lock`), and ``ingest_only`` does
    not replace a run's results (:func:`refuse_to_replace_a_run`): each raises ConfigError.
    """
    prepare_output_folder(out)
    with sigterm_interrupts(), output_lock(out, "gait ingest" if ingest_only else "gait run"):
        if ingest_only:
            refuse_to_replace_a_run(out, jobs)
        return _run_locked(
            jobs, out, config, n_jobs, outputs, use_cache, ingest_only, timeout_s, scheduler
        )


def _run_locked(
    jobs: list[TrialJob],
    out: Path,
    config: dict[str, Any],
    n_jobs: int,
    outputs: list[str],
    use_cache: bool,
    ingest_only: bool,
    timeout_s: float | None,
    scheduler: str | None,
) -> list[TrialResult]:
    """:func:`run_batch` once the output folder is checked and held."""
    for job in jobs:
        remove_partial_folders(out, job)  # left by a batch that was killed outright
    code = source_digest()
    keys = {i: finished_key(job, config, outputs, ingest_only, code) for i, job in enumerate(jobs)}
    results: dict[int, TrialResult] = {}
    if use_cache:
        for i, job in enumerate(jobs):
            earlier = finished_result(out, job, keys[i])
            if earlier is not None:
                results[i] = earlier
    if results:
        print(
            f"{len(results)} of {len(jobs)} trials finished earlier with the same inputs and "
            "settings: not recomputed",
            file=sys.stderr,
        )
    todo = {i: job for i, job in enumerate(jobs) if i not in results}
    settings = (out, config, outputs, use_cache, ingest_only)
    progress = _Progress(len(todo))

    def done(i: int, result: TrialResult) -> None:
        results[i] = result
        progress.update(result)

    try:
        if todo and scheduler is not None:
            from .distributed import run_on_cluster

            run_on_cluster(todo, keys, settings, scheduler, done, timeout_s)
        elif todo:
            # a fork server keeps the writers of these outputs imported (OUTPUT_PRELOAD)
            context = worker_context(single=len(todo) == 1, outputs=outputs)
            run_local(
                todo, out, settings, max(1, n_jobs), timeout_s, done, keys=keys, context=context
            )
    finally:
        progress.close()
    ordered = [results[i] for i in sorted(results)]
    write_summary_csv(out / "summary.csv", ordered)
    from ..report.index import write_index
    from ..report.session_report import write_sessions

    try:
        if not ingest_only:
            write_sessions(out, ordered, outputs, config["report"]["normative"])
        write_index(out, ordered)
    except OSError as err:
        raise ConfigError(
            f"{out}: cannot write the batch's session files and index.html ({err.strerror})"
        ) from None
    return ordered


def write_summary_csv(path: Path, results: list[TrialResult]) -> None:
    """``OUT/summary.csv``: one row per trial with its status, cause and key results. Raises
    :class:`ConfigError` when the file cannot be written (the output folder went bad)."""
    header, rows = summary_rows(results)
    try:
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)
    except OSError as err:
        raise ConfigError(f"{path}: cannot write the batch summary ({err.strerror})") from None


def summary_rows(results: list[TrialResult]) -> tuple[list[str], list[list[Any]]]:
    """The header and rows of ``OUT/summary.csv``: session, trial, file, status, cause, then
    every key result any trial has (sorted; empty where a trial has none)."""
    keys = sorted({k for r in results for k in r.key_results})
    header = ["session", "trial", "file", "status", "cause", *keys]
    rows = [
        [r.session, r.trial, r.path, r.status, r.cause, *(r.key_results.get(k, "") for k in keys)]
        for r in results
    ]
    return header, rows


def print_summary(results: list[TrialResult], out: Path) -> int:
    """Print the end-of-batch summary; return the exit status (0 none failed, 1 some failed)."""
    counts = {s: sum(r.status == s for r in results) for s in ("ok", "partial", "failed")}
    print(
        f"{len(results)} trials: {counts['ok']} ok, {counts['partial']} partial, "
        f"{counts['failed']} failed → {out}"
    )
    for r in results:
        if r.status == "failed":
            print(f"  failed: {Path(r.path).name}: {r.cause}")
    return 1 if counts["failed"] else 0
