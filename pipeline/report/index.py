"""``OUT/index.html``: the sessions of a batch with their session reports first, then every trial
with its status and task, the stages that ran, its cause or skipped stages, and a link to its
report (DESIGN §4, §6).

All text comes from the batch results (session and trial names are file and folder names the
user chose) and goes through the autoescaping template, so it shows as text, never as markup.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from .html import environment


def index_rows(out_root: Path, results: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per trial (a :class:`~pipeline.batch.run.TrialResult`): names, status, task, the
    stages that ran (so that a partial trial with full kinetics reads apart from one with GRF only),
    cause, and the relative link to its report when the report exists."""
    rows = []
    for r in results:
        report = out_root / r.session / r.trial / "report.html"
        rows.append(
            {
                "session": r.session,
                "trial": r.trial,
                "file": Path(r.path).name,
                "status": r.status,
                "cause": r.cause,
                "href": f"{quote(r.session)}/{quote(r.trial)}/report.html"
                if report.is_file()
                else None,
                "skipped": r.key_results.get("skipped", ""),
                "task": r.key_results.get("task", ""),
                "stages_run": r.key_results.get("stages_run", "").replace(";", " · "),
            }
        )
    return rows


def session_rows(out_root: Path, results: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per session folder of the batch, in first-trial order: its trials, the subjects
    and GPS its ``session.json`` gives, why it has no report, and the link to its report."""
    from .session_report import SESSION_JSON, SESSION_REPORT

    rows = []
    for session in dict.fromkeys(r.session for r in results):
        folder = out_root / session
        try:
            record = json.loads((folder / SESSION_JSON).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            record = {}
        rows.append(
            {
                "session": session,
                "trials": sum(r.session == session for r in results),
                "subjects": [
                    {
                        "subject": s.get("subject", ""),
                        "trials": len(s.get("trials", [])),
                        "gps": (s.get("gps") or {}).get("sagittal", {}).get("overall"),
                    }
                    for s in record.get("subjects", [])
                ],
                "reason": record.get("reason", ""),
                "href": f"{quote(session)}/{SESSION_REPORT}"
                if (folder / SESSION_REPORT).is_file()
                else None,
            }
        )
    return rows


def write_index(out_root: Path, results: Sequence[Any]) -> Path:
    """Write ``OUT/index.html`` for the batch's results; returns its path."""
    rows = index_rows(out_root, results)
    counts = {s: sum(row["status"] == s for row in rows) for s in ("ok", "partial", "failed")}
    page = (
        environment()
        .get_template("index.html.j2")
        .render(sessions=session_rows(out_root, results), rows=rows, counts=counts)
    )
    path = out_root / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
