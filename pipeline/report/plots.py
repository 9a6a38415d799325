"""The report's figures, drawn with matplotlib and returned as SVG data URIs.

Speed matters (a report per trial, many trials per batch): there is no pyplot state; each layout
has one figure per process, built on first use with all its axes, titles, lines and the fixed
normative points; later trials only replace the data of its artists and the axis limits (making
axes and their ticks costs far more than drawing lines). Fixed margins (no tight or constrained
layout), and SVG with the text left to the browser: rendering glyphs was most of a PNG's
time, and the figures stay sharp at any zoom.
Drawing the axes and their ticks is still most of an SVG's time, so the figures over the gait
cycle, whose x axis is the same for every trial, are drawn in two layers overlaid in one SVG:
their axes, kept per set of axis limits, and their curves (:class:`_LayeredFigure`). The
timings behind these choices are in bench/figures.md.

Normative corridors (METHODS §18): the mean ± 1 SD of ``[report] normative`` (Schwartz et al.
2008's at the trial's speed class by default; :mod:`pipeline.model.normative`), shaded grey
behind the curves of level walking; they belong to the background layer, so each source and
speed class has its own figure.
"""

from __future__ import annotations

import base64
import io
import math
import re
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator, MultipleLocator

from ..model.normative import corridor
from ..stages.cycles import PERCENT
from ..stages.newton_euler import JOINTS
from .colours import SIDE_HEX

SIDE_COLOURS = SIDE_HEX
CORRIDOR_COLOUR = "#d9d9d9"  # the normative mean ± 1 SD, behind the sides' own bands
SIDE_NAMES = {"r": "right", "l": "left"}
SOURCE_MARKERS = {"plate": "s", "file": "o", "zeni": "^"}

#: Columns of the cycle figure: the pelvis, then the joints from proximal to distal.
CYCLE_COLUMNS = ("pelvis", *JOINTS)
#: Rows of the cycle figure: (variable suffix per column, axis label); a row without a column's
#: variable leaves that panel empty (the pelvis has a tilt but no joint moment or power).
CYCLE_ROWS = {
    "angle": (
        {
            "pelvis": "pelvis_tilt_deg",
            "hip": "hip_flexion_deg",
            "knee": "knee_flexion_deg",
            "ankle": "ankle_dorsiflexion_deg",
        },
        "angle (deg)",
    ),
    "moment": ({j: f"{j}_moment_Nm_kg" for j in JOINTS}, "moment (N·m/kg)"),
    "power": ({j: f"{j}_power_W_kg" for j in JOINTS}, "power (W/kg)"),
}

#: Each cycle-figure panel's y range and tick step. Clinical gait reports keep one scale per
#: variable so that reports compare at a glance: these are pyCGM2's fixed panel limits (hip
#: flexion −20…70°, knee −15…75°, ankle −30…30°, hip extensor moment −2…3 N·m/kg, hip power
#: −3…3 W/kg), each widened where a feature's ±3 SD flagging band (METHODS §12) reaches past
#: it, and ranges that hold normal gait for the others (pelvic tilt: Schwartz et al. 2008's
#: corridors ± 3 SD at every speed, −4.4…36.8°). A trial's curves beyond them widen the axis by
#: whole steps.
CYCLE_SCALES = {
    "pelvis_tilt_deg": (-10.0, 40.0, 10.0),
    "hip_flexion_deg": (-30.0, 70.0, 20.0),
    "knee_flexion_deg": (-15.0, 80.0, 20.0),
    "ankle_dorsiflexion_deg": (-35.0, 30.0, 10.0),
    "hip_moment_Nm_kg": (-2.0, 3.0, 1.0),
    "knee_moment_Nm_kg": (-1.0, 2.0, 0.5),
    "ankle_moment_Nm_kg": (-0.5, 2.0, 0.5),
    "hip_power_W_kg": (-3.0, 4.0, 1.0),
    "knee_power_W_kg": (-3.0, 3.0, 1.0),
    "ankle_power_W_kg": (-2.0, 6.0, 2.0),
}

#: The 3-D model's cycle figure (DESIGN §7): a row per joint, a column per plane (sagittal,
#: frontal, transverse: Plug-in Gait's x, y, z components); the ankle's transverse panel is the
#: foot progression, as clinical reports draw it.
PLANES = ("sagittal", "frontal", "transverse")
CYCLE_ROWS_3D = {
    joint: (
        dict(zip(PLANES, [f"{joint}_angle_{a}_deg" for a in "xy"] + [transverse], strict=True)),
        f"{joint} (deg)",
    )
    for joint, transverse in (
        ("pelvis", "pelvis_angle_z_deg"),
        ("hip", "hip_angle_z_deg"),
        ("knee", "knee_angle_z_deg"),
        ("ankle", "foot_progression_deg"),
    )
}
#: With the 3-D kinetics, a row per joint moment in the same three planes (Plug-in Gait's X, Y,
#: Z: extensor / abductor / external rotator +, per kg as ``cycles_3d.csv``).
CYCLE_MOMENT_ROWS_3D = {
    f"{joint} moment": (
        dict(zip(PLANES, [f"{joint}_moment_{a}_Nm_kg" for a in "xyz"], strict=True)),
        f"{joint} moment (N·m/kg)",
    )
    for joint in JOINTS
}
#: And a row of the joints' total powers (Plug-in Gait's ``*Power`` Z, W/kg as ``cycles_3d.csv``):
#: hip, knee and ankle in the three columns, each panel titled by its joint
#: (:data:`PANEL_TITLES`).
CYCLE_POWER_ROW_3D = {
    "power": (
        {plane: f"{joint}_power_3d_W_kg" for plane, joint in zip(PLANES, JOINTS, strict=True)},
        "power (W/kg)",
    )
}
CYCLE_ROWS_3D |= CYCLE_MOMENT_ROWS_3D | CYCLE_POWER_ROW_3D
#: Panels titled otherwise than "column row".
PANEL_TITLES = {f"{joint}_power_3d_W_kg": f"{joint} power (3-D)" for joint in JOINTS}
#: The cycle figures' grids: rows (variable per column, axis label) and columns.
CYCLE_LAYOUTS = {"planar": (CYCLE_ROWS, CYCLE_COLUMNS), "3d": (CYCLE_ROWS_3D, PLANES)}
#: Its panels' y ranges and tick steps: the sagittal ones as the planar figure's, the others
#: ranges that hold normal gait (±20° obliquity and ab/adduction, ±30° rotations).
CYCLE_SCALES |= {
    "pelvis_angle_x_deg": (-10.0, 30.0, 10.0),
    "hip_angle_x_deg": CYCLE_SCALES["hip_flexion_deg"],
    "knee_angle_x_deg": CYCLE_SCALES["knee_flexion_deg"],
    "ankle_angle_x_deg": CYCLE_SCALES["ankle_dorsiflexion_deg"],
    **{f"{j}_angle_y_deg": (-20.0, 20.0, 10.0) for j in ("pelvis", "hip", "knee", "ankle")},
    **{f"{j}_angle_z_deg": (-30.0, 30.0, 10.0) for j in ("pelvis", "hip", "knee")},
    "foot_progression_deg": (-30.0, 30.0, 10.0),
    **{f"{j}_moment_x_Nm_kg": CYCLE_SCALES[f"{j}_moment_Nm_kg"] for j in JOINTS},
    "hip_moment_y_Nm_kg": (-0.5, 1.5, 0.5),
    "knee_moment_y_Nm_kg": (-0.5, 1.0, 0.5),
    "ankle_moment_y_Nm_kg": (-0.5, 0.5, 0.25),
    **{f"{j}_moment_z_Nm_kg": (-0.5, 0.5, 0.25) for j in JOINTS},
    **{f"{j}_power_3d_W_kg": CYCLE_SCALES[f"{j}_power_W_kg"] for j in JOINTS},
}

#: SVG with its text left as text (the browser sets it: no glyphs rendered or stored) and
#: fixed element ids and no date, so that the same figure gives the same bytes.
SVG_STYLE = {"svg.fonttype": "none", "svg.hashsalt": "gait-report"}


def _svg_text(fig: Figure) -> str:
    buffer = io.BytesIO()
    with rc_context(SVG_STYLE):
        fig.savefig(buffer, format="svg", metadata={"Date": None})
    return buffer.getvalue().decode("utf-8")


def _data_uri(svg: str) -> str:
    return "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")


def _svg(fig: Figure) -> str:
    return _data_uri(_svg_text(fig))


#: The attributes by which an SVG element is named or refers to another (clip paths, markers).
_SVG_NAMES = re.compile(r'(id="|url\(#|href="#)')


def _overlay(back: str, front: str, prefix: str = "curves-") -> str:
    """One SVG document: the drawing of ``front`` (a figure of the same size with a transparent
    background) over that of ``back``. The front's element names and the references to them
    are prefixed, so that every id stays unique and each clip path or marker is the front's."""

    def opening(svg: str) -> int:
        return svg.index(">", svg.index("<svg")) + 1

    if back[back.index("<svg") : opening(back)] != front[front.index("<svg") : opening(front)]:
        raise ValueError("the layers of a figure differ in size")
    body = front[opening(front) : front.rindex("</svg>")]
    if "</metadata>" in body:
        body = body[body.index("</metadata>") + len("</metadata>") :]
    body = _SVG_NAMES.sub(lambda m: m.group(1) + prefix, body)
    end = back.rindex("</svg>")
    return back[:end] + body + back[end:]


def _mean_sd(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean and SD over cycles at each percent, ignoring cycles NaN there; None if all NaN."""
    finite = np.isfinite(curves)
    if curves.size == 0 or not finite.any():
        return None
    n = finite.sum(axis=0)
    mean = np.where(n > 0, np.nansum(curves, axis=0) / np.maximum(n, 1), np.nan)
    deviation = np.where(finite, curves - mean, 0.0)
    sd = np.sqrt(np.sum(deviation**2, axis=0) / np.maximum(n - 1, 1))
    return mean, np.where(n > 1, sd, 0.0)


def _finite_range(values: Sequence[np.ndarray]) -> tuple[float, float] | None:
    """Smallest and largest finite value of all arrays given; None if there is none."""
    finite = [v[np.isfinite(v)] for v in values]
    finite = [v for v in finite if v.size]
    if not finite:
        return None
    return min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)


def _set_limits(ax: Any, values: Sequence[np.ndarray], default: tuple[float, float]) -> None:
    """y limits around every finite value given (5 % margin), else ``default``."""
    span = _finite_range(values)
    if span is None:
        ax.set_ylim(*default)
        return
    low, high = span
    margin = 0.05 * (high - low) or 1.0
    ax.set_ylim(low - margin, high + margin)


def _scale_limits(
    values: Sequence[np.ndarray], scale: tuple[float, float, float]
) -> tuple[float, float]:
    """A panel's range (``scale``: low, high, tick step) widened by whole steps to take in every
    finite value given: curves inside the range leave it as it is."""
    low, high, step = scale
    span = _finite_range(values)
    if span is not None:
        low -= step * max(0, math.ceil((low - span[0]) / step))
        high += step * max(0, math.ceil((span[1] - high) / step))
    return low, high


def _style(ax: Any, title: str, ylabel: str | None, xlabel: str | None) -> None:
    """Title, labels and ticks at fixed positions: matplotlib then skips measuring tick labels
    on every draw to place them (most of a draw's time)."""
    ax.set_title(title, fontsize=10, y=1.0, pad=3)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=9)
        ax.yaxis.set_label_coords(-0.13, 0.5)
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=9)
        ax.xaxis.set_label_coords(0.5, -0.16)
    ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.tick_params(labelsize=8)


def _band(ax: Any, x: np.ndarray, low: np.ndarray, high: np.ndarray, colour: str) -> Any:
    return ax.fill_between(x, low, high, color=colour, alpha=0.2, lw=0)


class _LayeredFigure:
    """A figure drawn in two layers of one geometry and overlaid in one SVG (:func:`_overlay`):
    the axes with their ticks, labels and legend (``back``), which depend only on the axis
    limits, and the data on transparent axes (``front``). Drawing axes and ticks is most of an
    SVG's time, so the process keeps the last backgrounds drawn, by a key of their limits."""

    BACKGROUNDS_KEPT = 8  # about 80 kB of SVG text each (the joint curves)

    def __init__(self) -> None:
        self.back, self.back_axes = self._layer()
        self.front, self.axes = self._layer()
        self.front.patch.set_visible(False)
        for ax in np.ravel(self.axes):
            ax.set_axis_off()
        self.backgrounds: dict[Any, str] = {}

    def _layer(self) -> tuple[Figure, np.ndarray]:
        """A new figure with its axes, laid out as the figure's layers share it."""
        raise NotImplementedError

    def _svg(self, key: Any, limits: Sequence[tuple[float, float]]) -> str:
        """The figure as a data URI: the front as it is now over the background of ``key``,
        drawn with these y ``limits`` (one per axes, also set on the front) if not kept."""
        for ax, (low, high) in zip(np.ravel(self.axes), limits, strict=True):
            ax.set_ylim(low, high)
        if key not in self.backgrounds:
            for ax, (low, high) in zip(np.ravel(self.back_axes), limits, strict=True):
                ax.set_ylim(low, high)
            if len(self.backgrounds) >= self.BACKGROUNDS_KEPT:
                del self.backgrounds[next(iter(self.backgrounds))]  # the oldest
            self.backgrounds[key] = _svg_text(self.back)
        return _data_uri(_overlay(self.backgrounds[key], _svg_text(self.front)))


class _CycleFigure(_LayeredFigure):
    """Pelvic tilt and the angles (and moments and powers) of hip, knee, ankle over the cycle,
    both sides: one column per :data:`CYCLE_COLUMNS`, one row per quantity; a panel whose row
    has no variable for its column is left empty. With the ``layout`` ``"3d"`` the 3-D model's
    joints by plane (:data:`CYCLE_LAYOUTS`).

    Layered (:class:`_LayeredFigure`; the axes are about 85 % of its drawing): each axis shows
    its clinical range (:data:`CYCLE_SCALES`), widened only for curves beyond it
    (:func:`_scale_limits`), so every trial whose curves stay inside those ranges shares one
    background.
    """

    #: The y range of an empty panel (never shown; the layers' axes take one range each).
    EMPTY = (0.0, 1.0)

    def __init__(
        self,
        rows: Sequence[str],
        speed_class: str | None = None,
        layout: str = "planar",
        source: str | None = "schwartz2008",
    ) -> None:
        self.rows = rows
        self.speed_class = speed_class
        self.source = source
        self.table, self.columns = CYCLE_LAYOUTS[layout]
        self.height = 2.6 * len(rows) + 0.5
        super().__init__()
        self.lines: dict[tuple[int, int, str], Any] = {}
        self.foot_off: dict[tuple[int, int, str], Any] = {}
        self.bands: dict[tuple[int, int, str], Any] = {}
        self.normative: dict[tuple[int, int], list[float]] = {}
        #: (row, column) → variable of every panel drawn
        self.panels = {
            (r, c): self.table[row][0][column]
            for r, row in enumerate(rows)
            for c, column in enumerate(self.columns)
            if column in self.table[row][0]
        }
        for r, c in np.ndindex(self.back_axes.shape):
            if (r, c) not in self.panels:
                self.back_axes[r, c].set_axis_off()
                continue
            self.normative[r, c] = self._background_axes(self.back_axes[r, c], r, c)
            ax = self.axes[r, c]
            ax.set_xlim(0, 100)
            for side, colour in SIDE_COLOURS.items():
                (self.lines[r, c, side],) = ax.plot([], [], color=colour, lw=1.5)
                self.foot_off[r, c, side] = ax.axvline(0.0, color=colour, ls=":", lw=1)
        proxies = [
            Line2D([], [], color=colour, lw=1.5, label=SIDE_NAMES[side])
            for side, colour in SIDE_COLOURS.items()
        ]
        self.back_axes[0, 0].legend(handles=proxies, fontsize=8, loc="upper right", frameon=False)

    def _layer(self) -> tuple[Figure, np.ndarray]:
        fig = Figure(figsize=(11.0, self.height), dpi=80)
        FigureCanvasAgg(fig)
        axes = fig.subplots(len(self.rows), len(self.columns), squeeze=False)
        fig.subplots_adjust(
            left=0.06,
            right=0.99,
            top=1 - 0.35 / self.height,
            bottom=0.5 / self.height,
            wspace=0.3,
            hspace=0.35,
        )
        return fig, axes

    def _background_axes(self, ax: Any, r: int, c: int) -> list[float]:
        """Title, labels, ticks and the normative corridor of panel (r, c); the corridor's y
        extent (mean ± 1 SD). The row's first panel carries its axis label, the column's last
        its % cycle axis."""
        variable = self.panels[r, c]
        extent = []
        band = None if self.source is None else corridor(variable, self.speed_class, self.source)
        if band is not None:
            low, high = band.mean - band.sd, band.mean + band.sd
            ax.fill_between(band.percent, low, high, color=CORRIDOR_COLOUR, lw=0)
            extent += [low.min(), high.max()]
        ax.axhline(0.0, color="0.8", lw=0.6)
        ax.set_xlim(0, 100)
        ax.set_xticks([0, 20, 40, 60, 80, 100])
        last = r == max(pr for pr, pc in self.panels if pc == c)
        first = c == min(pc for pr, pc in self.panels if pr == r)
        row, column = self.rows[r], self.columns[c]
        _style(
            ax,
            PANEL_TITLES.get(variable, "pelvic tilt" if column == "pelvis" else f"{column} {row}"),
            self.table[row][1] if first else None,
            "% gait cycle" if last else None,
        )
        ax.tick_params(labelbottom=last)  # one % cycle axis under each column
        ax.yaxis.set_major_locator(MultipleLocator(CYCLE_SCALES[variable][2]))
        return extent

    def draw(
        self,
        normalised: Mapping[str, Mapping[str, np.ndarray]],
        stance_percent: Mapping[str, float | None],
    ) -> str:
        limits = []
        for r, c in np.ndindex(self.axes.shape):
            variable = self.panels.get((r, c))
            if variable is None:
                limits.append(self.EMPTY)
                continue
            ax = self.axes[r, c]
            shown = [np.asarray(self.normative[r, c])]
            for side, colour in SIDE_COLOURS.items():
                key = (r, c, side)
                if key in self.bands:
                    self.bands.pop(key).remove()
                curves = normalised.get(side, {}).get(variable, np.empty((0, 101)))
                stats = _mean_sd(curves)
                if stats is None:
                    self.lines[key].set_data([], [])
                else:
                    mean, sd = stats
                    self.lines[key].set_data(PERCENT, mean)
                    self.bands[key] = _band(ax, PERCENT, mean - sd, mean + sd, colour)
                    shown += [mean - sd, mean + sd]
                off = stance_percent.get(side)
                self.foot_off[key].set_visible(off is not None)
                if off is not None:
                    self.foot_off[key].set_xdata([off, off])
            limits.append(_scale_limits(shown, CYCLE_SCALES[variable]))
        return self._svg(tuple(limits), limits)


class _TimelineFigure:
    """Gait events on the time axis, one lane per foot."""

    def __init__(self) -> None:
        self.fig = Figure(figsize=(11.0, 1.9), dpi=80)
        FigureCanvasAgg(self.fig)
        self.ax = self.fig.subplots()
        self.fig.subplots_adjust(left=0.07, right=0.99, top=0.88, bottom=0.28)
        ax = self.ax
        self.stance = {
            side: ax.plot([], [], color=colour, lw=6, alpha=0.35)[0]
            for side, colour in SIDE_COLOURS.items()
        }
        self.points: dict[tuple[str, str, str], Any] = {}
        for source, marker in SOURCE_MARKERS.items():
            for side, colour in SIDE_COLOURS.items():
                for kind in ("foot_strike", "foot_off"):
                    face = colour if kind == "foot_strike" else "white"
                    self.points[source, side, kind] = ax.plot(
                        [], [], marker, ls="none", ms=7, color=colour, mfc=face
                    )[0]
        handles = [
            ax.plot([], [], m, ls="none", ms=7, color="0.3", label=s)[0]
            for s, m in SOURCE_MARKERS.items()
        ]
        ax.legend(handles=handles, fontsize=8, loc="upper right", ncol=3, frameon=False)
        ax.set_ylim(-0.5, 1.45)
        _style(ax, "", None, "time (s)")
        ax.set_yticks([0.0, 1.0], ["left", "right"])
        ax.xaxis.set_label_coords(0.5, -0.3)

    def draw(self, events: Sequence[Any], used: Sequence[Any], span: tuple[float, float]) -> str:
        lanes = {"r": 1.0, "l": 0.0}
        for side, y in lanes.items():
            own = sorted((e for e in used if e.side == side), key=lambda e: e.time_s)
            xs: list[float] = []
            start = span[0] if own and own[0].kind == "foot_off" else None
            for e in own:
                if e.kind == "foot_strike":
                    start = e.time_s
                elif start is not None:
                    xs += [start, e.time_s, np.nan]
                    start = None
            if start is not None:
                xs += [start, span[1], np.nan]
            self.stance[side].set_data(xs, np.full(len(xs), y))
        chosen = {(e.time_s, e.side, e.kind, e.source) for e in used}
        for (source, side, kind), line in self.points.items():
            mine = [e for e in events if (e.source, e.side, e.kind) == (source, side, kind)]
            line.set_data(
                [e.time_s for e in mine],
                [
                    lanes[side] - (0.0 if (e.time_s, side, kind, source) in chosen else 0.25)
                    for e in mine
                ],
            )
        self.ax.set_xlim(*span)
        return _svg(self.fig)


class _GrfFigure:
    """Forward and vertical GRF per foot: measured solid, estimated from kinematics dashed."""

    def __init__(self) -> None:
        self.fig = Figure(figsize=(11.0, 4.4), dpi=80)
        FigureCanvasAgg(self.fig)
        self.axes = self.fig.subplots(2, 2)
        self.fig.subplots_adjust(left=0.07, right=0.99, top=0.93, bottom=0.11, hspace=0.35)
        self.lines: dict[tuple[str, str, str], Any] = {}
        for c, side in enumerate(("r", "l")):
            for r, (axis, name) in enumerate((("x", "forward"), ("y", "vertical"))):
                ax = self.axes[r, c]
                self.lines[side, axis, "measured"] = ax.plot(
                    [], [], color=SIDE_COLOURS[side], lw=1.3, label="measured"
                )[0]
                self.lines[side, axis, "est"] = ax.plot(
                    [], [], color="k", ls="--", lw=1.0, label="from kinematics"
                )[0]
                ax.axhline(0.0, color="0.8", lw=0.6)
                _style(
                    ax,
                    f"{SIDE_NAMES[side]} foot, {name}",
                    "GRF (N)",
                    "time (s)" if r == 1 else None,
                )
        self.axes[0, 0].legend(fontsize=8, loc="upper right", frameon=False)

    def draw(self, time_s: np.ndarray, grf: Mapping[str, np.ndarray]) -> str:
        empty = np.full(time_s.shape, np.nan)
        for c, side in enumerate(("r", "l")):
            for r, axis in enumerate("xy"):
                measured = grf.get(f"{side}_grf_{axis}_N", empty)
                estimated = grf.get(f"{side}_grf_est_{axis}_N", empty)
                self.lines[side, axis, "measured"].set_data(time_s, measured)
                self.lines[side, axis, "est"].set_data(time_s, estimated)
                ax = self.axes[r, c]
                ax.set_xlim(float(time_s[0]), float(time_s[-1]))
                _set_limits(ax, [measured, estimated], (-1.0, 1.0))
        return _svg(self.fig)


#: OpenSim's residual guidance (RRA; Hicks et al. 2015, J Biomech Eng 137:020905): peak residual
#: forces below about 5 % of the peak external force, in walking about 5 % of body weight, are
#: good (METHODS §8.5); the residual panel draws it as a line.
RESIDUAL_GOOD_PERCENT_BW = 5.0


class _ResidualFigure:
    """HAT residual force and whole-body error, % body weight, over time. The axis runs from 0 to
    a round value above the larger peak and above twice OpenSim's 5 % guidance (drawn dashed),
    so the whole curve and the guidance show."""

    def __init__(self) -> None:
        self.fig = Figure(figsize=(11.0, 2.2), dpi=80)
        FigureCanvasAgg(self.fig)
        self.ax = self.fig.subplots()
        self.fig.subplots_adjust(left=0.07, right=0.99, top=0.92, bottom=0.22)
        self.lines = [
            self.ax.plot([], [], color=colour, lw=1.0, label=name)[0]
            for name, colour in (("HAT residual force", "k"), ("whole-body error force", "0.55"))
        ]
        self.ax.axhline(
            RESIDUAL_GOOD_PERCENT_BW,
            color="0.3",
            lw=0.8,
            ls="--",
            label=f"{RESIDUAL_GOOD_PERCENT_BW:g} % (OpenSim RRA: below is good)",
        )
        _style(self.ax, "", "% body weight", "time (s)")
        self.ax.yaxis.set_label_coords(-0.045, 0.5)
        self.ax.xaxis.set_label_coords(0.5, -0.25)
        self.ax.legend(fontsize=8, loc="upper right", frameon=False)

    def draw(self, time_s: np.ndarray, hat: np.ndarray, whole_body: np.ndarray) -> str:
        for line, values in zip(self.lines, (hat, whole_body), strict=True):
            line.set_data(time_s, values)
        self.ax.set_xlim(float(time_s[0]), float(time_s[-1]))
        span = _finite_range([hat, whole_body])
        peak = 0.0 if span is None else span[1]
        self.ax.set_ylim(0.0, _nice_ceil(max(1.1 * peak, 2.0 * RESIDUAL_GOOD_PERCENT_BW)))
        return _svg(self.fig)


def _bars(spans: Sequence[tuple[float, float]], y: float, height: float) -> list[np.ndarray]:
    """Rectangles (start %, end %) × [y − height/2, y + height/2] as polygon vertices."""
    low, high = y - height / 2.0, y + height / 2.0
    return [np.array([(a, low), (b, low), (b, high), (a, high)]) for a, b in spans]


def _nice_ceil(x: float) -> float:
    """The smallest of 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8 × 10ᵏ at or above ``x`` (> 0)."""
    scale = 10.0 ** math.floor(math.log10(x))
    return next(m * scale for m in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10) if m * scale >= x)


class _MuscleFigure(_LayeredFigure):
    """Forces of each leg's muscles over one gait cycle, in % cycle; below the curves, per
    muscle, the published normal EMG on-intervals (pipeline.stages.muscles.normal_emg_intervals,
    fitted to the cycle's foot off; light band) and the model's activity (force above 10 % of
    its cycle peak, pipeline.stages.muscles.active_intervals; dark band). The EMG band is a
    comparison, not a truth.

    Layered (:class:`_LayeredFigure`): each leg's force axis ends at a round value above 1.3 ×
    its peak force (:func:`_nice_ceil`), so legs of similar strength share a background; the
    legend, in the first leg's panel, sits in the space above the peak.
    """

    def __init__(self, sides: tuple[str, ...]) -> None:
        from ..stages.muscles import MUSCLE_NAMES

        self.names = MUSCLE_NAMES
        self.sides = sides
        super().__init__()
        self.colours = [f"C{k % 10}" for k in range(len(self.names))]  # matplotlib's cycle
        self.lines: dict[str, list[Any]] = {}
        self.normal: dict[str, Any] = {}  # one collection of bars per side and kind
        self.active: dict[str, Any] = {}
        for side, ax, back in zip(sides, self.axes, self.back_axes, strict=True):
            self.lines[side] = [ax.plot([], [], lw=1.4, color=c)[0] for c in self.colours]
            self.normal[side] = ax.add_collection(PolyCollection([], alpha=0.25, lw=0))
            self.active[side] = ax.add_collection(PolyCollection([], lw=0))
            ax.set_xlim(0.0, 100.0)
            back.axhline(0.0, color="0.3", lw=0.6)
            back.set_xlim(0.0, 100.0)
            back.set_xticks([0, 20, 40, 60, 80, 100])
            back.yaxis.set_major_locator(MaxNLocator(5))
            back.tick_params(labelsize=8)
            back.set_xlabel("gait cycle (%)", fontsize=9)
            back.set_ylabel(f"{side} muscle force (N)", fontsize=9)
            back.set_title(
                f"{side} leg · light: normal EMG on (pyCGM2 table) · dark: force > 10 % of peak",
                fontsize=9,
            )
        # the legs share the muscles' colours: one legend, in the first leg's panel
        proxies = [
            Line2D([], [], lw=1.4, color=colour, label=name.replace("_", " "))
            for name, colour in zip(self.names, self.colours, strict=True)
        ]
        self.back_axes[0].legend(handles=proxies, fontsize=7, ncol=3, loc="upper right")

    def _layer(self) -> tuple[Figure, np.ndarray]:
        fig = Figure(figsize=(11.0, 4.6), dpi=80)
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, len(self.sides), squeeze=False)[0]
        fig.subplots_adjust(left=0.07, right=0.99, bottom=0.11, top=0.93, wspace=0.2)
        return fig, axes

    def draw(self, forces: Any, cycles: Mapping[str, Any]) -> str:
        from ..stages.muscles import active_intervals, normal_emg_intervals

        t = forces.time_s
        limits = []
        for side in self.sides:
            c = cycles[side]
            inside = (t >= c.start_s) & (t <= c.end_s)
            percent = 100.0 * (t[inside] - c.start_s) / (c.end_s - c.start_s)
            stance = (
                None
                if c.foot_off_s is None
                else 100.0 * (c.foot_off_s - c.start_s) / (c.end_s - c.start_s)
            )
            f = forces.force_N[side][inside]
            peak = float(np.nanmax(f)) if np.isfinite(f).any() else 0.0
            top = _nice_ceil(1.3 * peak) if peak > 0 else 1.0
            lane = 0.06 * top / 1.3
            normal, active = [], []
            for k, name in enumerate(self.names):
                self.lines[side][k].set_data(percent, f[:, k])
                normal.append(normal_emg_intervals(name, stance))
                active.append(active_intervals(percent, f[:, k]))
            self._set_bars(self.normal[side], normal, lane, 0.8)
            self._set_bars(self.active[side], active, lane, 0.24)
            limits.append((-(len(self.names) + 1) * lane, top))
        return self._svg(tuple(limits), limits)

    def _set_bars(
        self, collection: Any, spans: list[list[tuple[float, float]]], lane: float, height: float
    ) -> None:
        """Muscle k's ``spans`` (% cycle) as bars on its lane below the curves (centred at
        −(k + 1) · ``lane``, ``height`` lanes high) in its colour: one collection for all."""
        verts: list[np.ndarray] = []
        colours: list[str] = []
        for k, muscle_spans in enumerate(spans):
            verts += _bars(muscle_spans, -(k + 1) * lane, height * lane)
            colours += [self.colours[k]] * len(muscle_spans)
        collection.set_verts(verts)
        collection.set_facecolor(colours)


@cache
def _cached(kind: type, *args: Any) -> Any:
    """One figure object per layout and process."""
    return kind(*args)


def cycle_figure(
    normalised: Mapping[str, Mapping[str, np.ndarray]],
    stance_percent: Mapping[str, float | None],
    with_dynamics: bool,
    speed_class: str | None = None,
    source: str | None = "schwartz2008",
) -> str:
    """Joint angles (and moments and powers) over the gait cycle: mean ± SD over cycles per side
    over the normative corridors of ``source`` (``[report] normative``; Schwartz et al. 2008's
    at ``speed_class``; None: no corridor, as for tasks other than level walking, METHODS §16
    and §18); a dotted line at each side's mean foot off."""
    rows = ("angle", "moment", "power") if with_dynamics else ("angle",)
    return _cached(_CycleFigure, rows, speed_class, "planar", source).draw(
        normalised, stance_percent
    )


def cycle_3d_figure(
    normalised: Mapping[str, Mapping[str, np.ndarray]],
    stance_percent: Mapping[str, float | None],
    speed_class: str | None = None,
    source: str | None = "schwartz2008",
) -> str:
    """The 3-D model's angles over the gait cycle (DESIGN §7): pelvis, hip, knee and ankle in
    the three planes (:data:`CYCLE_ROWS_3D`), and with its kinetics the joint moments
    (:data:`CYCLE_MOMENT_ROWS_3D`) and powers (:data:`CYCLE_POWER_ROW_3D`), mean ± SD per side,
    over the normative corridors of the variables the normative data holds (Schwartz 2008: the
    angles, the sagittal and the hip and knee frontal moments, the powers), as
    :func:`cycle_figure`."""
    moments = any("hip_moment_x_Nm_kg" in curves for curves in normalised.values())
    kinetics = CYCLE_MOMENT_ROWS_3D | CYCLE_POWER_ROW_3D
    rows = tuple(r for r in CYCLE_ROWS_3D if moments or r not in kinetics)
    figure = _cached(_CycleFigure, rows, speed_class, "3d", source)
    return figure.draw(normalised, stance_percent)


def timeline_figure(
    events: Sequence[Any], used: Sequence[Any], time_range_s: tuple[float, float]
) -> str:
    """Gait events on the trial's time axis, one lane per foot: strikes filled, offs open,
    the marker shape by source; used events on the lane, the others below it; stance (strike →
    off of the used events) as a bar."""
    return _cached(_TimelineFigure).draw(events, used, time_range_s)


def grf_figure(time_s: np.ndarray, grf: Mapping[str, np.ndarray]) -> str:
    """Forward and vertical GRF per foot (N): measured solid, estimated from kinematics dashed."""
    return _cached(_GrfFigure).draw(time_s, grf)


def muscle_figure(forces: Any, cycles: Mapping[str, Any]) -> str:
    """Muscle forces of each leg over one gait cycle (``cycles``: side → its
    pipeline.stages.cycles.Cycle), with the published normal EMG on-bands and the model's activity
    (:class:`_MuscleFigure`)."""
    return _cached(_MuscleFigure, tuple(cycles)).draw(forces, cycles)


def residual_figure(time_s: np.ndarray, hat: np.ndarray, whole_body: np.ndarray) -> str:
    """The HAT residual force and the whole-body error, % body weight, over time."""
    return _cached(_ResidualFigure).draw(time_s, hat, whole_body)


#: The standing figure's chains: each leg HJC → KJC → AJC → heel → toe → AJC (the leg strips of
#: the Rerun recording), the pelvis HJC–HJC and the HAT mid-hip → head top.
STANDING_LEG = ("hjc", "kjc", "ajc", "heel", "toe", "ajc")
TRUNK_COLOUR = "0.35"


def standing_figure(
    centres: Mapping[str, np.ndarray], markers: np.ndarray | None, axes: Any
) -> str:
    """The static's mean standing frame as two stick figures: sagittal (forward, up) and frontal
    seen from behind (lateral to the right, up); joint centres as dots in the side colours, the
    markers grey. ``centres`` maps ``r_hjc`` … ``l_toe`` and ``head_top`` to lab points (3,),
    ``markers`` (N, 3) or None, ``axes`` the trial's :class:`~pipeline.model.trial.LabAxes`."""
    fig = Figure(figsize=(7.0, 5.2), dpi=80)
    FigureCanvasAgg(fig)
    panels = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.1, wspace=0.3)
    sag = {name: axes.to_sagittal(p) for name, p in centres.items()}
    grey = None if markers is None else axes.to_sagittal(markers)
    mid_hip = (sag["r_hjc"] + sag["l_hjc"]) / 2.0
    for ax, (title, h) in zip(
        panels,
        (("sagittal (forward →)", 0), ("frontal, seen from behind (right →)", 2)),
        strict=True,
    ):
        if grey is not None:
            ax.plot(grey[:, h], grey[:, 1], "o", ms=3, color="0.7", ls="none")
        trunk = np.array([sag["r_hjc"], sag["l_hjc"], mid_hip, sag["head_top"]])
        ax.plot(trunk[[0, 1], h], trunk[[0, 1], 1], color=TRUNK_COLOUR, lw=2)
        ax.plot(trunk[[2, 3], h], trunk[[2, 3], 1], color=TRUNK_COLOUR, lw=2)
        ax.plot(sag["head_top"][h], sag["head_top"][1], "o", ms=6, color=TRUNK_COLOUR)
        for side, colour in SIDE_COLOURS.items():
            chain = np.array([sag[f"{side}_{name}"] for name in STANDING_LEG])
            ax.plot(chain[:, h], chain[:, 1], color=colour, lw=2, label=SIDE_NAMES[side])
            ax.plot(chain[:3, h], chain[:3, 1], "o", ms=6, color=colour)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("m", fontsize=9)
        ax.tick_params(labelsize=8)
    panels[0].set_ylabel("height (m)", fontsize=9)
    panels[0].legend(fontsize=8, loc="upper right", frameon=False)
    return _svg(fig)
