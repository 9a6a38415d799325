"""``session_report.html``: one self-contained page per session folder (DESIGN §4, METHODS §18).

For each subject of the session (:mod:`pipeline.stages.session`): a figure with, per variable,
every cycle of every trial per side (consistency) and the mean ± SD per side over the normative
corridor; the left–right table; the spatiotemporal parameters over the trials; the trial
furthest from the session mean; the gait variable and gait profile scores with the minimal
clinically important difference for reading them. The page goes through the same autoescaping
environment as the trial reports (names from the user's files show as text) and its figures
are SVG data URIs: no network, no other file.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..model import normative
from ..model.trial import SIDES
from ..stages.cycles import PERCENT
from ..stages.gait_profile import GPS_MCID_DEG
from ..stages.session import SessionAnalysis, SubjectSession
from ..stages.spatiotemporal import PARAMETERS
from .colours import SIDE_HEX
from .html import environment
from .plots import CORRIDOR_COLOUR, CYCLE_SCALES, SIDE_NAMES, _band, _scale_limits, _style, _svg

#: The figure's rows: variable (cycles.csv name) → panel title and unit, in reading order.
SESSION_VARIABLES: dict[str, tuple[str, str]] = {
    "pelvis_tilt_deg": ("pelvic tilt (anterior +)", "deg"),
    "hip_flexion_deg": ("hip flexion (pelvis-relative)", "deg"),
    "knee_flexion_deg": ("knee flexion", "deg"),
    "ankle_dorsiflexion_deg": ("ankle dorsiflexion", "deg"),
    "hip_moment_Nm_kg": ("hip moment (extensor +)", "N·m/kg"),
    "knee_moment_Nm_kg": ("knee moment (extensor +)", "N·m/kg"),
    "ankle_moment_Nm_kg": ("ankle moment (plantarflexor +)", "N·m/kg"),
    "hip_power_W_kg": ("hip power (generation +)", "W/kg"),
    "knee_power_W_kg": ("knee power (generation +)", "W/kg"),
    "ankle_power_W_kg": ("ankle power (generation +)", "W/kg"),
}
PELVIS_SCALE = (-10.0, 30.0, 10.0)
#: The 3-D model's scored variables (cycles_3d.csv names) in the tables, with Plug-in Gait's
#: signs (METHODS §17).
TITLES_3D = {
    "pelvis_angle_x_deg": "pelvic tilt (anterior +)",
    "pelvis_angle_y_deg": "pelvic obliquity (up +)",
    "pelvis_angle_z_deg": "pelvic rotation (internal +)",
    "hip_angle_x_deg": "hip flexion",
    "hip_angle_y_deg": "hip adduction",
    "hip_angle_z_deg": "hip internal rotation",
    "knee_angle_x_deg": "knee flexion",
    "ankle_angle_x_deg": "ankle dorsiflexion",
    "foot_progression_deg": "foot progression (internal +)",
}


def session_figure(subject: SubjectSession) -> str:
    """Per variable: every cycle of every trial, right and left (one colour per side, DESIGN
    §3), and both sides' mean ± SD over the normative corridor (grey), as an SVG data URI."""
    rows = [v for v in SESSION_VARIABLES if any(v in subject.stats.get(s, {}) for s in SIDES)]
    fig = Figure(figsize=(10.5, 2.1 * len(rows) + 0.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), 3, squeeze=False, sharex=True)
    fig.subplots_adjust(left=0.08, right=0.98, top=1 - 0.25 / fig.get_figheight(), bottom=0.06)
    fig.subplots_adjust(hspace=0.45, wspace=0.28)
    for row, variable in zip(axes, rows, strict=True):
        title, unit = SESSION_VARIABLES[variable]
        values = []
        for ax, side in zip(row[:2], SIDES, strict=True):
            for by_side in subject.cycles.values():
                table = by_side.get(side, {}).get(variable)
                if table is not None and table.size:
                    ax.plot(PERCENT, table.T, color=SIDE_HEX[side], lw=0.6, alpha=0.45)
                    values.append(table)
            _style(ax, f"{title}: {SIDE_NAMES[side]}", unit, None)
        ax = row[2]
        band = normative.corridor(variable, subject.speed_class, subject.normative_source)
        if band is not None:
            _band(ax, band.percent, band.mean - band.sd, band.mean + band.sd, CORRIDOR_COLOUR)
            ax.collections[-1].set_alpha(1.0)
            values.append(band.mean)
        for side in SIDES:
            stats = subject.stats.get(side, {}).get(variable)
            if stats is None:
                continue
            sd = np.nan_to_num(stats.sd)
            _band(ax, PERCENT, stats.mean - sd, stats.mean + sd, SIDE_HEX[side])
            ax.plot(PERCENT, stats.mean, color=SIDE_HEX[side], lw=1.4, label=SIDE_NAMES[side])
        _style(ax, f"{title}: mean ± SD", unit, None)
        scale = CYCLE_SCALES.get(variable, PELVIS_SCALE)
        low, high = _scale_limits(values, scale)
        for ax in row:
            ax.set_xlim(0, 100)
            ax.set_ylim(low, high)
            ax.axhline(0.0, color="#999999", lw=0.5)
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle", fontsize=9)
    return _svg(fig)


def _title(variable: str) -> str:
    """A variable's name in the tables: its panel title (or its 3-D model name), with the
    column name beside it."""
    if variable in SESSION_VARIABLES:
        return f"{SESSION_VARIABLES[variable][0]} ({variable})"
    if variable in TITLES_3D:
        return f"{TITLES_3D[variable]} ({variable})"
    return variable


def _spatiotemporal_rows(subject: SubjectSession) -> list[dict[str, Any]]:
    return [
        {"name": name.replace("_", " "), "unit": unit, **subject.spatiotemporal[name]}
        for name, unit in PARAMETERS.items()
    ]


def _score_rows(subject: SubjectSession) -> list[dict[str, Any]]:
    """One table per score (sagittal, nine-variable): GVS per variable and side, then GPS."""
    tables = []
    for profile in subject.profiles:
        rows = [
            {"variable": _title(v), **{side: profile.gvs.get(side, {}).get(v) for side in SIDES}}
            for v in profile.variables
        ]
        tables.append({"name": profile.name, "rows": rows, "gps": profile.gps})
    return tables


def subject_context(subject: SubjectSession) -> dict[str, Any]:
    """What the template shows of one subject."""
    return {
        "s": subject,
        "figure": session_figure(subject),
        "source": normative.SOURCES[subject.normative_source][3],
        "spatiotemporal": _spatiotemporal_rows(subject),
        "scores": _score_rows(subject),
        "left_right": {_title(v): lr for v, lr in subject.left_right.items()},
        "n_cycles": {
            side: max((s.n_cycles for s in subject.stats.get(side, {}).values()), default=0)
            for side in SIDES
        },
    }


def render_session_report(analysis: SessionAnalysis) -> str:
    """The session report page as HTML text."""
    return (
        environment()
        .get_template("session_report.html.j2")
        .render(
            session=analysis.session,
            subjects=[subject_context(s) for s in analysis.subjects],
            left_out=analysis.left_out,
            mcid=GPS_MCID_DEG,
        )
    )
