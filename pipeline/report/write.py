"""All the files of one trial's output folder, from its :class:`~pipeline.batch.run.StageResults`.

:class:`TrialOutputs` is the one place that decides what a run writes (DESIGN §4):
``summary.json`` always, the CSV tables with ``csv`` (the cycles with ``html`` too: the session
report is built from them, :mod:`pipeline.report.session_report`); the HTML report, the Rerun
recording, the video, the OpenSim exports and ``results.c3d`` with their output names. The batch
writes a trial's folder with it (:func:`write_outputs`) and the Python API (:mod:`pipeline.api`)
shows the same tables and summary before, or without, writing them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .summary import trial_summary, write_summary
from .tables import trial_tables, write_csv

#: The tables a trial writes with ``html`` even without ``csv``: the session report's input.
CYCLE_TABLES = {"cycles.csv", "cycles_3d.csv"}


class TrialOutputs:
    """One trial's outputs before they are files: its CSV tables as columns, its
    ``summary.json`` as a dictionary, and the writers of every output; the report's corridors
    are those of ``normative_source`` (``[report] normative``).

    The derived results every output shares are the analysis stage's
    (``results.analysis``, :mod:`pipeline.stages.analysis`): the outputs only format them.
    """

    def __init__(self, results: Any, normative_source: str = "schwartz2008") -> None:
        self.results = results
        self.data = results.analysis
        self.normative_source = normative_source

    def tables(self) -> dict[str, dict[str, np.ndarray]]:
        """CSV file name (``kinematics.csv``) → its columns in order, for the tables the
        trial's stages allow."""
        return trial_tables(self.results, self.data)

    def summary(self) -> dict[str, Any]:
        """``summary.json`` as a JSON-ready dictionary."""
        return trial_summary(self.results)

    def write(self, folder: Path, outputs: list[str]) -> None:
        """Write every requested output into ``folder`` (which exists and is empty)."""
        results = self.results
        tables = self.tables() if {"csv", "c3d", "opensim"} & set(outputs) else {}
        if "csv" in outputs:
            for name, columns in tables.items():
                write_csv(folder / name, columns)
        elif "html" in outputs:  # the cycles, which the session report is built from
            tables = self.tables()
            for name in sorted(CYCLE_TABLES & tables.keys()):
                write_csv(folder / name, tables[name])
        summary = self.summary()
        if "c3d" in outputs:
            from .c3d_results import write_results_c3d

            reason = write_results_c3d(folder / "results.c3d", results, tables)
            if reason is not None:  # the trial keeps its other outputs (DESIGN §4)
                summary["outputs_not_written"] = {"results.c3d": reason}
        write_summary(folder / "summary.json", summary)
        if "html" in outputs:
            from .html import write_report

            write_report(folder / "report.html", results, self.data, summary, self.normative_source)
        # Each writer is imported only when its output is asked for (rerun, cv2, pandas are slow).
        video = None
        if "video" in outputs:
            from .video import find_video

            video = find_video(results.trial.files[0])
        if "rrd" in outputs:
            from .rerun import write_recording

            write_recording(folder / "recording.rrd", results, video)
        if "video" in outputs and results.kinematics is not None:
            from .video import write_stick_video

            write_stick_video(folder / "stick.mp4", results)
        if "opensim" in outputs:
            from .opensim import write_opensim

            write_opensim(folder / "opensim", results, tables)


def write_outputs(
    folder: Path, results: Any, outputs: list[str], normative_source: str = "schwartz2008"
) -> None:
    """Write every requested output of one trial into ``folder`` (which exists and is empty),
    the report's corridors ``normative_source``'s (``[report] normative``)."""
    TrialOutputs(results, normative_source).write(folder, outputs)


def _skipped_outputs(results: Any) -> dict[str, str]:
    """The skipped stages and, where the 3-D model ran but its kinetics did not (a record
    inside the dynamics stage's) for another reason than the dynamics', the 3-D kinetics."""
    skipped = dict(results.skipped())
    dynamics = results.stages.get("dynamics", {})
    kinetics_3d = dynamics.get("kinetics_3d", {})
    if (
        results.stages.get("model_3d", {}).get("status") == "ok"
        and kinetics_3d.get("status") == "skipped"
        and kinetics_3d.get("reason") != skipped.get("dynamics")
    ):
        skipped["3-D kinetics"] = kinetics_3d.get("reason", "")
    return skipped


def key_results(results: Any) -> dict[str, Any]:
    """The columns of ``OUT/summary.csv`` for one trial besides its status and cause."""
    trial = results.trial
    return {
        "frames": trial.n_frames,
        "markers": len(trial.markers),
        "plates": len(trial.plates),
        "events": len(trial.events_used),
        "skipped": "; ".join(f"{n}: {why}" for n, why in _skipped_outputs(results).items()),
        "stages_run": ";".join(results.ran()),
        "task": "" if results.task is None else results.task.task,
    }
