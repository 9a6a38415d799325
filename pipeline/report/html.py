"""``report.html``: one self-contained page per trial (DESIGN §4).

The page is a Jinja2 template with autoescaping on, so every text that comes from an input file
(marker labels, subject values, file names, messages) is shown as text, never as markup. Plots
are SVG data URIs in image tags (no script in them runs) and the CSS is inline: the page needs
no network and no other file.
"""

from __future__ import annotations

import warnings
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape

from ..model import normative
from ..model.results import Analysis, StageResults
from ..model.subject import as_float, source_kind
from ..model.trial import SIDES
from ..stages.spatiotemporal import PARAMETERS
from .colours import SIDE_HEX

TEMPLATES = Path(__file__).parent / "templates"
#: A mean is shaded when it lies more than this many SDs from the normal mean (about the 95 %
#: reference interval of a normal distribution).
NORMAL_SD_LIMIT = 2.0
GAP_KINDS = ("gap_filled", "gap_unfilled", "marker_absent")


@cache
def environment() -> Environment:
    """The template environment; autoescape is on for every template."""
    env = Environment(
        loader=FileSystemLoader(TEMPLATES),
        autoescape=select_autoescape(default=True, default_for_string=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = _number
    env.filters["fixed"] = _fixed
    env.filters["subject_kind"] = source_kind
    env.globals["side_colours"] = SIDE_HEX
    return env


def _number(value: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; an empty cell for None or NaN."""
    if value is None or isinstance(value, str):
        return "" if value is None else value
    value = float(value)
    return "" if not np.isfinite(value) else f"{value:.{digits}g}"


def _fixed(value: Any, decimals: int = 1) -> str:
    """A number with ``decimals`` digits after the point (angles, millimetres), "-0.0" as
    "0.0"; an empty cell for None or NaN."""
    if value is None or not np.isfinite(float(value)):
        return ""
    text = f"{float(value):.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _outside(mean: float | None, normal: tuple[float, float] | None) -> bool:
    return (
        normal is not None
        and mean is not None
        and abs(mean - normal[0]) > NORMAL_SD_LIMIT * normal[1]
    )


def _spatiotemporal_rows(table: dict[str, Any], corridors: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per parameter: per side mean ± SD (n), the normal mean ± SD and a flag for a mean
    more than :data:`NORMAL_SD_LIMIT` SDs from it. The one normal source is Schwartz et al.
    (2008) in the trial's speed class (METHODS §11, §18): their event timing for stance, swing
    and double support, their class's dimensionless speed for the speed scaled by leg length;
    the other parameters have no norm."""
    speed = corridors.get("speed_class")
    norms = {} if speed is None else normative.spatiotemporal_norms(speed)
    rows = []
    for name, unit in PARAMETERS.items():
        normal = norms.get(name)
        row: dict[str, Any] = {"name": name.replace("_", " "), "unit": unit, "normal": normal}
        for side in SIDES:
            stats = table[side]["mean"][name]
            row[side] = {**stats, "outside": _outside(stats["mean"], normal)}
        rows.append(row)
        if name == "speed" and speed is not None:
            rows.append(_dimensionless_row(table, corridors["leg_length_m"], speed))
    return rows


def _dimensionless_row(table: dict[str, Any], leg_length_m: float, speed: str) -> dict[str, Any]:
    """Each side's speed over √(g · leg length) against its speed class (Hof 1996)."""
    normal = normative.speed_classes()[speed]
    scale = normative.dimensionless_speed(1.0, leg_length_m)
    row: dict[str, Any] = {"name": "dimensionless speed", "unit": "", "normal": normal}
    for side in SIDES:
        stats = table[side]["mean"]["speed"]
        scaled = {
            "n": stats["n"],
            "mean": None if stats["mean"] is None else stats["mean"] * scale,
            "sd": None if stats["sd"] is None else stats["sd"] * scale,
        }
        row[side] = {**scaled, "outside": _outside(scaled["mean"], normal)}
    return row


def _event_rows(events: list[dict[str, Any]], used: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Events grouped by source and side: the strike and off times, each marked if used."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for e in sorted(events, key=lambda e: e["time_s"]):
        row = rows.setdefault(
            (e["source"], e["side"]),
            {"source": e["source"], "side": e["side"], "foot_strike": [], "foot_off": []},
        )
        row[e["kind"]].append({"time_s": e["time_s"], "used": e in used})
    return [rows[key] for key in sorted(rows, key=lambda k: (k[0], k[1] != "r"))]


def _stance_percent(data: Analysis) -> dict[str, float | None]:
    if data.spatiotemporal is None:
        return {}
    return {side: data.spatiotemporal[side]["mean"]["stance"]["mean"] for side in SIDES}


def static_context(results: StageResults, summary: dict[str, Any]) -> dict[str, Any] | None:
    """What a static trial's report shows of its calibration (None for other trials, or a static
    that could not calibrate): each subject value it measured beside the value the session uses
    (a given value wins, DESIGN §2), and the calibration's values (``summary["calibration"]``)."""
    calibration = summary.get("calibration")
    if not results.trial.is_static or calibration is None:
        return None
    used = summary["subject"]
    measured = [
        {
            "key": key,
            "measured": value,
            "used": used.get(key),
            "taken": used.get(key, {}).get("source") == value["source"],
        }
        for key, value in calibration["measured"].items()
    ]
    return {**calibration, "measured_rows": measured}


def standing_posture(results: StageResults) -> str:
    """The standing figure of a static (:func:`pipeline.report.plots.standing_figure`): the mean
    of its frames, joint centres from the calibration and every marker."""
    from . import plots

    trial, centres = results.trial, results.calibration.static_centres
    names = [f"{side}_{joint}" for side in SIDES for joint in plots.STANDING_LEG] + ["head_top"]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker never seen: left out below
        mean = {name: np.nanmean(centres.point(name), axis=0) for name in names}
        markers = [np.nanmean(xyz, axis=0) for xyz in trial.markers.values()]
    seen = [m for m in markers if np.all(np.isfinite(m))]
    return plots.standing_figure(mean, np.array(seen) if seen else None, trial.axes)


def corridor_choice(
    results: StageResults, data: Analysis, source: str = "schwartz2008"
) -> dict[str, Any]:
    """The normative corridors of a trial's cycle figure (METHODS §18): the curves of ``source``
    (``[report] normative``, ``normative`` with its caption ``curves``) and Schwartz et al.
    (2008)'s speed class nearest the trial's dimensionless speed (mean speed over the sides'
    cycles; mean leg length of the subject values, the static's where the trial has none), which
    chooses Schwartz's curves and gives the spatiotemporal normal values, or why there are none
    (``reason``): they are level walking's (METHODS §16)."""
    if results.task is not None and not results.task.level_walking:
        return {"reason": results.task.not_level_walking}
    curves = {"normative": source, "curves": normative.SOURCES[source][3]}
    speeds = [
        v
        for side in SIDES
        if data.spatiotemporal is not None
        and (v := data.spatiotemporal[side]["mean"]["speed"]["mean"]) is not None
    ]
    subjects = [results.trial.subject]
    if results.calibration is not None:
        subjects.append(results.calibration.subject)
    legs = next(
        (
            found
            for subject in subjects
            if (found := [v for side in SIDES if (v := as_float(subject, f"{side}_leg_length_m"))])
        ),
        [],
    )
    if not speeds or not legs:
        missing = " and ".join(
            name for name, known in (("walking speed", speeds), ("leg length", legs)) if not known
        )
        reason = f"no {missing} to choose the speed class by"
        if normative.SOURCES[source][2] is None:  # the speed class chooses the source's curves
            return {"reason": reason}
        return {**curves, "reason": reason}
    dimensionless = normative.dimensionless_speed(float(np.mean(speeds)), float(np.mean(legs)))
    return {
        **curves,
        "source": normative.SOURCE,
        "speed_class": normative.speed_class(dimensionless),
        "dimensionless_speed": dimensionless,
        "leg_length_m": float(np.mean(legs)),
    }


def report_context(
    results: StageResults,
    data: Analysis,
    summary: dict[str, Any],
    normative_source: str = "schwartz2008",
) -> dict[str, Any]:
    """Everything the template shows, figures included (as data URIs), the corridors those of
    ``normative_source`` (``[report] normative``)."""
    from . import plots

    trial = results.trial
    dyn = None if results.dynamics is None else results.dynamics.dynamics
    figures: dict[str, str] = {}
    corridors = corridor_choice(results, data, normative_source)
    if trial.n_frames and (trial.events or trial.events_used):
        span = (float(trial.time_s[0]), float(trial.time_s[-1]))
        figures["timeline"] = plots.timeline_figure(trial.events, trial.events_used, span)
    if any(t.shape[0] for side in data.normalised.values() for t in side.values()):
        stance = _stance_percent(data)
        figures["cycles"] = plots.cycle_figure(
            data.normalised,
            stance,
            dyn is not None,
            corridors.get("speed_class"),
            corridors.get("normative"),
        )
    static = static_context(results, summary)
    if static is not None:
        figures["standing"] = standing_posture(results)
    if any(t.shape[0] for side in data.normalised_3d.values() for t in side.values()):
        figures["cycles_3d"] = plots.cycle_3d_figure(
            data.normalised_3d,
            _stance_percent(data),
            corridors.get("speed_class"),
            corridors.get("normative"),
        )
    grf = summary_grf(results)
    if grf:
        figures["grf"] = plots.grf_figure(trial.time_s, grf)
    if dyn is not None:
        hat = np.hypot(dyn.hat_residual_force_x_N, dyn.hat_residual_force_y_N)
        whole = np.hypot(dyn.whole_body_error_force_x_N, dyn.whole_body_error_force_y_N)
        figures["residual"] = plots.residual_figure(
            dyn.time_s, dyn.percent_body_weight(hat), dyn.percent_body_weight(whole)
        )
    if results.muscles is not None:
        best = {side: results.muscles.best_cycle(cycles) for side, cycles in data.cycles.items()}
        shown = {side: c for side, c in best.items() if c is not None}
        if shown:
            figures["muscles"] = plots.muscle_figure(results.muscles, shown)
    quality = summary["quality"]
    markerset = next((e for e in quality if e["kind"] == "markerset"), None)
    return {
        "s": summary,
        "figures": figures,
        "static": static,
        "marker_labels": sorted(trial.marker_labels.items()),
        "unused_labels": [] if markerset is None else markerset.get("unused", []),
        "spatiotemporal": (
            None
            if data.spatiotemporal is None
            else _spatiotemporal_rows(data.spatiotemporal, corridors)
        ),
        "normal_sd_limit": NORMAL_SD_LIMIT,
        "corridors": corridors,
        "event_rows": _event_rows(summary["events"], summary["events_used"]),
        "gaps": [e for e in quality if e["kind"] in GAP_KINDS],
        "warnings": [e for e in quality if e["kind"] not in GAP_KINDS],
        "skipped": results.skipped(),
        "n_cycles": {side: len(data.cycles.get(side, [])) for side in SIDES},
    }


def summary_grf(results: StageResults) -> dict[str, np.ndarray]:
    """Measured and estimated GRF columns (sagittal frame) when the trial has any."""
    from .tables import measured_grf_columns

    trial, dyn = results.trial, results.dynamics
    columns: dict[str, np.ndarray] = {}
    if trial.feet:
        columns |= measured_grf_columns(trial)
    if dyn is not None and dyn.grf_estimate is not None:
        columns |= dyn.grf_estimate.columns()
    return columns


def render_report(
    results: StageResults,
    data: Analysis,
    summary: dict[str, Any],
    normative_source: str = "schwartz2008",
) -> str:
    """The report page of one trial as HTML text, its corridors ``normative_source``'s."""
    context = report_context(results, data, summary, normative_source)
    return environment().get_template("report.html.j2").render(context)


def write_report(
    path: Path,
    results: StageResults,
    data: Analysis,
    summary: dict[str, Any],
    normative_source: str = "schwartz2008",
) -> None:
    """Write ``report.html`` (UTF-8), its corridors ``normative_source``'s."""
    path.write_text(render_report(results, data, summary, normative_source), encoding="utf-8")
