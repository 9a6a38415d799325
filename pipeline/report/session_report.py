"""A session's files (DESIGN §4): ``OUT/<session>/session_report.html``, ``session_cycles.csv``
and ``session.json``, from what each of its trials wrote.

The batch calls :func:`write_session_outputs` once per session folder after every trial of the
batch has its folder, the trials the cache skipped included; the session reads each trial's
``summary.json`` and ``cycles.csv`` (and the 3-D model's ``cycles_3d.csv`` when there is one)
from its folder (:func:`read_trial`), so the session files are rebuilt from all of its trials
whenever any of them changed. The CSV and JSON come with the ``csv`` output, the report with
``html``; a trial writes its ``cycles.csv`` with either (:mod:`pipeline.report.write`), and with
neither there are no session files. A session without usable cycles gets a ``session.json``
that says why, and no report. The computation is :mod:`pipeline.stages.session`'s; this module
formats it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..model import normative
from ..model.trial import SIDES
from ..stages.cycles import PERCENT
from ..stages.gait_profile import GPS_MCID_DEG
from ..stages.session import SessionAnalysis, SubjectSession, TrialCycles, session_analysis
from .tables import write_csv

SESSION_REPORT = "session_report.html"
SESSION_CYCLES = "session_cycles.csv"
SESSION_JSON = "session.json"
CYCLE_FILES = {"cycles": "cycles.csv", "cycles_3d": "cycles_3d.csv"}


# ---------------------------------------------------------------------------------------------
# What each trial wrote
# ---------------------------------------------------------------------------------------------


def cycles_from_long(columns: Mapping[str, Sequence[Any]]) -> dict[str, dict[str, np.ndarray]]:
    """The long ``cycles.csv`` columns (``side, cycle, percent, variable, value``, 101 points
    per cycle) as ``{side: {variable: (n_cycles, 101)}}``; an empty or NaN value is NaN."""
    curves: dict[tuple[str, str], dict[int, np.ndarray]] = {}
    for side, cycle, percent, variable, value in zip(
        *(columns[k] for k in ("side", "cycle", "percent", "variable", "value")), strict=True
    ):
        curve = curves.setdefault((str(side), str(variable)), {}).setdefault(
            int(cycle), np.full(PERCENT.size, np.nan)
        )
        curve[round(float(percent))] = float(value) if value not in ("", None) else math.nan
    out: dict[str, dict[str, np.ndarray]] = {}
    for (side, variable), by_cycle in curves.items():
        out.setdefault(side, {})[variable] = np.vstack([by_cycle[k] for k in sorted(by_cycle)])
    return out


def read_cycles(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """A trial's ``cycles.csv`` (or ``cycles_3d.csv``) as :func:`cycles_from_long` gives it; no
    file, no cycles."""
    if not path.is_file():
        return {}
    with path.open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    return cycles_from_long({k: [r[k] for r in rows] for k in rows[0]}) if rows else {}


def read_trial(folder: Path, trial: str, status: str, cause: str = "") -> TrialCycles:
    """One trial as its folder holds it (a failed trial has no folder: status and cause)."""
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = {}
    cycles = {key: read_cycles(folder / name) for key, name in CYCLE_FILES.items()}
    return TrialCycles(trial, status, summary, cycles["cycles"], cycles["cycles_3d"], cause)


# ---------------------------------------------------------------------------------------------
# session_cycles.csv and session.json
# ---------------------------------------------------------------------------------------------


def session_cycles_columns(analysis: SessionAnalysis) -> dict[str, np.ndarray]:
    """``session_cycles.csv`` (DESIGN §4, long format): ``subject, side, variable, percent, mean,
    sd, n_cycles, n_trials``, the 3-D model's variables after the planar ones. ``subject`` names
    the subject of the session's trials (several in one folder are never averaged)."""
    rows: list[tuple[Any, ...]] = []
    for subject in analysis.subjects:
        for stats in (subject.stats, subject.stats_3d):
            for side in SIDES:
                for variable, s in stats.get(side, {}).items():
                    rows.extend(
                        (subject.label, side, variable, p, m, d, s.n_cycles, s.n_trials)
                        for p, m, d in zip(PERCENT, s.mean, s.sd, strict=True)
                    )
    names = ("subject", "side", "variable", "percent", "mean", "sd", "n_cycles", "n_trials")
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(names)  # one per name
    kinds = (object, object, object, int, float, float, int, int)
    return {
        name: np.array(column, dtype=kind)
        for name, column, kind in zip(names, columns, kinds, strict=True)
    }


def _finite(value: Any) -> Any:
    """A JSON value: NaN and inf as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _subject_json(subject: SubjectSession) -> dict[str, Any]:
    profiles = {p.name: p for p in subject.profiles}
    return {
        "subject": subject.label,
        "subject_values": subject.subject,
        "trials": subject.trials,
        "normative_source": normative.SOURCES[subject.normative_source][3],
        "normative_setting": subject.normative_source,
        "speed_class": subject.speed_class,
        "dimensionless_speed": subject.dimensionless_speed,
        "gvs": {name: p.gvs for name, p in profiles.items()},
        "gps": {name: p.gps for name, p in profiles.items()},
        "gps_missing_variables": {name: p.missing for name, p in profiles.items()},
        "gps_mcid_deg": GPS_MCID_DEG,
        "ankle": "planar heel → toe foot angle against Plug-in Gait's AJC → toe ankle corridor, "
        "not offset (METHODS §18): its GVS includes their near-constant difference",
        "furthest_trial": subject.furthest_trial,
        "left_right": subject.left_right,
        "spatiotemporal": subject.spatiotemporal,
        "n_cycles": {
            side: max((s.n_cycles for s in subject.stats.get(side, {}).values()), default=0)
            for side in SIDES
        },
        "notes": subject.notes,
    }


def session_json(analysis: SessionAnalysis) -> dict[str, Any]:
    """``session.json`` (DESIGN §4): the session, its ``subjects`` (each with ``trials``,
    ``normative_source``, ``speed_class``, ``gvs`` and ``gps`` by score — ``"sagittal"``, and
    ``"nine-variable"`` where the 3-D model ran — the furthest trial), the trials ``left_out``
    with why, and ``reason`` when no trial gave usable cycles. With one subject its keys are
    also at the top level."""
    subjects = [_subject_json(s) for s in analysis.subjects]
    out: dict[str, Any] = {"session": analysis.session}
    if len(subjects) == 1:
        out.update(subjects[0])
    elif subjects:
        out["note"] = (
            f"{len(subjects)} subjects in one folder (by their names and body values): reported "
            "apart, never averaged"
        )
    out["subjects"] = subjects
    out["left_out"] = analysis.left_out
    if analysis.reason is not None:
        out["reason"] = analysis.reason
    return _finite(out)


# ---------------------------------------------------------------------------------------------
# The files
# ---------------------------------------------------------------------------------------------


def _replace(path: Path, write: Any) -> None:
    """Write ``path`` through a temporary file beside it and rename it into place."""
    tmp = path.with_name(f".{path.name}.partial")
    write(tmp)
    os.replace(tmp, path)


def write_session_outputs(folder: Path, analysis: SessionAnalysis, outputs: Sequence[str]) -> None:
    """Write a session's files into ``folder`` (``OUT/<session>``) as the output names ask
    (module docstring): nothing without ``csv`` or ``html``."""
    if "csv" not in outputs and "html" not in outputs:
        return
    folder.mkdir(parents=True, exist_ok=True)
    if "csv" in outputs:
        record = session_json(analysis)
        _replace(
            folder / SESSION_JSON,
            lambda p: p.write_text(
                json.dumps(record, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
            ),
        )
        if analysis.subjects:
            _replace(
                folder / SESSION_CYCLES, lambda p: write_csv(p, session_cycles_columns(analysis))
            )
    if "html" in outputs and analysis.subjects:
        from .session_html import render_session_report

        page = render_session_report(analysis)
        _replace(folder / SESSION_REPORT, lambda p: p.write_text(page, encoding="utf-8"))
    stale = [SESSION_CYCLES, SESSION_REPORT] if not analysis.subjects else []
    for name in stale:  # the session's own files of an earlier batch, now without cycles
        (folder / name).unlink(missing_ok=True)


def write_sessions(
    out_root: Path, results: Sequence[Any], outputs: Sequence[str], source: str
) -> dict[str, SessionAnalysis]:
    """The session files of every session folder of a batch's ``results`` (its
    :class:`~pipeline.batch.run.TrialResult` list, the trials the cache skipped included), each
    session from the folders of its trials in this batch; session name → its analysis."""
    sessions: dict[str, list[Any]] = {}
    for r in results:
        sessions.setdefault(r.session, []).append(r)
    written = {}
    for session, rows in sessions.items():
        folder = out_root / session
        trials = [read_trial(folder / r.trial, r.trial, r.status, r.cause) for r in rows]
        written[session] = session_analysis(session, trials, source)
        write_session_outputs(folder, written[session], outputs)
    return written
