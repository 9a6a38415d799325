"""The Rerun recording of one trial (``recording.rrd``), written column-wise.

Everything goes through ``send_columns`` (one call per entity for the whole trial; per-frame
``log`` calls are about 80× slower), on one timeline ``time`` in seconds from the trial's time
axis. What the recording holds (entity paths):

* ``world`` — the lab frame of the file, metres, with its vertical axis declared;
  ``world/markers`` the 3-D markers (labels as written in the file), ``world/joint_centres``
  HJC, KJC, AJC, head top, heel and toe points, ``world/legs`` the 3-D legs as line strips
  (HJC → KJC → AJC → heel → toe → AJC per side, the pelvis HJC–HJC and the HAT mid-hip → head
  top), ``world/planar_model`` the 7-segment planar model from :attr:`Kinematics.points` drawn in
  its sagittal plane, placed in the lab at the lateral position of the mid-hip,
  ``world/plates`` the plate outlines (static) and ``world/grf/r|l`` the GRF arrows at the COP,
  1 m per body weight (per 1000 N when the body mass is not known); ``world/segments_3d/<segment>``
  the 3-D model's segment frames (DESIGN §7) as three arrows of :data:`AXIS_LENGTH_M` from the
  segment's origin along its x, y and z axes (colours :data:`AXIS_COLOURS`);
  ``world/moments_3d/<side>_<joint>`` the 3-D joint moments (the internal moment on the
  distal segment, METHODS §17) as lab vectors at the hip, knee and ankle centres,
  :data:`MOMENT_LENGTH_M_PER_NM_KG` per N·m/kg;
* ``plots/<quantity>/<joint>/r|l`` — joint angles (deg), moments (N·m), powers (W), and
  ``plots/grf_N/<x|y>/r|l`` the measured GRF in the sagittal frame (``r_est`` / ``l_est``: the
  GRF estimated from kinematics);
* ``video`` — the frames of the trial's own video when there is one (JPEG, downscaled; see
  :func:`pipeline.report.video.video_frames`).

A missing sample (a marker in a gap, a foot in swing) is left out of its frame rather than drawn
at zero. The blueprint (:func:`blueprint`: the 3-D view over the GRF beside the angle, moment
and power panels; the eye framing the whole walk, :func:`side_camera`; y ranges the viewer labels,
:func:`y_range`) is saved in the file as the default layout. Telemetry is switched off through
``RERUN_TELEMETRY_ENABLED=false``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..model.results import StageResults
from ..model.trial import SIDES, Trial
from ..stages.newton_euler import JOINTS
from ..stages.planar import ANGLE_NAMES
from .colours import SIDE_RGB as SIDE_COLOURS
from .scale import grf_scale_m_per_N
from .video import video_frames

TIMELINE = "time"
APPLICATION_ID = "gait_pipeline"
CENTRE_COLOUR = (70, 110, 200)
#: Rows of the time-series grid: (entity folder, columns, unit shown in the titles).
PANEL_ROWS = (
    ("angle_deg", JOINTS, "deg"),
    ("moment_Nm", JOINTS, "N·m"),
    ("power_W", JOINTS, "W"),
    ("grf_N", ("x", "y"), "N"),  # sagittal: forward, vertical
)
#: The 3-D model's segment axes in the recording: length (m) and colour of x, y, z (not the
#: sides' red and green).
AXIS_LENGTH_M = 0.1
AXIS_COLOURS = ((230, 140, 30), (150, 80, 200), (40, 110, 220))
#: Each leg as one strip through its points (the foot closed back to the AJC).
LEG_CHAIN = ("hjc", "kjc", "ajc", "heel", "toe", "ajc")
#: Length of a joint-moment arrow per N·m/kg: walking's peaks (≈ 1.5 N·m/kg) about a leg's
#: third.
MOMENT_LENGTH_M_PER_NM_KG = 0.2
#: Joint of each 3-D moment → its centre in :class:`~pipeline.model.centres.JointCentres`.
MOMENT_CENTRES = {"hip": "hjc", "knee": "kjc", "ankle": "ajc"}


def _rerun():
    """The rerun module, imported with telemetry off (the import is slow: only when needed)."""
    os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
    import rerun as rr

    return rr


def frame_lengths(finite: np.ndarray) -> np.ndarray:
    """Number of kept instances per frame, from a (T, N) mask."""
    return finite.sum(axis=1)


def send_points(rec, entity: str, index, points: np.ndarray, labels, colours) -> None:
    """Points (T, N, 3) with a label (shown on hover) and colour per instance; NaN points are
    left out."""
    rr = _rerun()
    keep = np.all(np.isfinite(points), axis=2)
    rows, cols = np.nonzero(keep)
    rec.log(entity, rr.Points3D.from_fields(show_labels=False), static=True)  # labels on hover
    rec.send_columns(
        entity,
        index,
        rr.Points3D.columns(
            positions=points[rows, cols],
            labels=np.asarray(labels, dtype=object)[cols],
            colors=np.asarray(colours, dtype=np.uint8)[cols],
        ).partition(frame_lengths(keep)),
    )


def send_strips(rec, entity: str, index, strips: np.ndarray, colours) -> None:
    """Line strips (T, S, P, 3), colour per strip; a strip with any NaN point is left out."""
    rr = _rerun()
    keep = np.all(np.isfinite(strips), axis=(2, 3))
    rows, cols = np.nonzero(keep)
    rec.send_columns(
        entity,
        index,
        rr.LineStrips3D.columns(
            strips=np.ascontiguousarray(strips[rows, cols]),  # (K, P, 3): rerun's numpy path
            colors=np.asarray(colours, dtype=np.uint8)[cols],
        ).partition(frame_lengths(keep)),
    )


def send_axes(rec, entity: str, index, origin: np.ndarray, axes: np.ndarray) -> None:
    """A segment frame (origin (T, 3), axes (T, 3, 3) as columns) as three arrows per frame;
    frames where it is undefined are left out."""
    rr = _rerun()
    keep = np.all(np.isfinite(origin), axis=1) & np.all(np.isfinite(axes), axis=(1, 2))
    vectors = np.swapaxes(axes[keep], 1, 2).reshape(-1, 3) * AXIS_LENGTH_M
    rec.send_columns(
        entity,
        index,
        rr.Arrows3D.columns(
            origins=np.repeat(origin[keep], 3, axis=0),
            vectors=vectors,
            colors=np.tile(np.asarray(AXIS_COLOURS, dtype=np.uint8), (int(keep.sum()), 1)),
        ).partition(3 * keep.astype(int)),
    )


def send_moments(rec, index, kinetics: Any, centres: Any) -> None:
    """The 3-D joint moments (:class:`~pipeline.stages.newton_euler_3d.Kinetics3D`, lab
    vectors) as one arrow per joint and frame at its centre, in the side's colour; frames
    where a moment is unknown are left out."""
    rr = _rerun()
    scale = MOMENT_LENGTH_M_PER_NM_KG / kinetics.body_mass_kg
    for key, moment in kinetics.moment_lab_Nm.items():
        side, joint = key.split("_")
        origin = centres.point(f"{side}_{MOMENT_CENTRES[joint]}")
        keep = np.all(np.isfinite(moment), axis=1) & np.all(np.isfinite(origin), axis=1)
        rec.send_columns(
            f"world/moments_3d/{key}",
            index,
            rr.Arrows3D.columns(
                origins=origin[keep],
                vectors=moment[keep] * scale,
                colors=np.tile(SIDE_COLOURS[side], (int(keep.sum()), 1)).astype(np.uint8),
            ).partition(keep.astype(int)),
        )


def lab_from_sagittal(xy: np.ndarray, lateral_m: np.ndarray, trial: Trial) -> np.ndarray:
    """Lab points (T, 3) of sagittal (T, 2) points at lateral coordinate ``lateral_m`` (T,).

    The sagittal frame shares the lab origin (``p_sag = R p_lab``), so ``p_lab = Rᵀ p_sag``.
    """
    sag = np.column_stack([xy, lateral_m])
    return sag @ trial.axes.rotation


def leg_strips(points: dict[str, np.ndarray]) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Strips (T, 4, 6, 3): right leg, left leg, pelvis and HAT; the last two repeat points.

    ``points`` maps ``r_hjc`` … ``l_toe``, ``mid_hip`` and ``head_top`` to (T, 3) arrays. All
    strips get six points so that they stack (a repeated point draws nothing).
    """
    strips = [np.stack([points[f"{side}_{name}"] for name in LEG_CHAIN], axis=1) for side in SIDES]
    pelvis = [points["r_hjc"]] * 3 + [points["l_hjc"]] * 3
    hat = [points["mid_hip"]] * 3 + [points["head_top"]] * 3
    strips += [np.stack(pelvis, axis=1), np.stack(hat, axis=1)]
    colours = [SIDE_COLOURS["r"], SIDE_COLOURS["l"], CENTRE_COLOUR, CENTRE_COLOUR]
    return np.stack(strips, axis=1), colours


def _send_world(rec, index, results: StageResults) -> None:
    """Markers, joint centres, legs, planar model, plates and GRF arrows in the lab frame."""
    rr = _rerun()
    trial: Trial = results.trial
    vertical = np.abs(trial.axes.vertical)
    up = (
        rr.ViewCoordinates.RIGHT_HAND_Z_UP
        if vertical[2] > 0.9
        else rr.ViewCoordinates.RIGHT_HAND_Y_UP
    )
    rec.log("world", up, static=True)
    names = list(trial.markers)
    if names:
        markers = np.stack([trial.markers[n] for n in names], axis=1)
        labels = [trial.marker_labels.get(n, n) for n in names]
        send_points(rec, "world/markers", index, markers, labels, [(150, 150, 150)] * len(names))
    for k, plate in enumerate(trial.plates):
        outline = np.vstack([plate.corners_m, plate.corners_m[:1]])
        rec.log(
            f"world/plates/{k + 1}",
            rr.LineStrips3D([outline], colors=[(90, 90, 90)], labels=[f"plate {k + 1}"]),
            static=True,
        )
    scale = grf_scale_m_per_N(trial)
    for side, load in trial.feet.items():
        keep = np.all(np.isfinite(load.force_N), axis=1) & np.all(np.isfinite(load.cop_m), axis=1)
        rec.send_columns(
            f"world/grf/{side}",
            index,
            rr.Arrows3D.columns(
                origins=load.cop_m[keep],
                vectors=load.force_N[keep] * scale,
                colors=np.tile(SIDE_COLOURS[side], (int(keep.sum()), 1)).astype(np.uint8),
            ).partition(keep.astype(int)),
        )
    if results.model_3d is not None:
        for name, frame in results.model_3d.segments.items():
            send_axes(rec, f"world/segments_3d/{name}", index, frame.origin, frame.axes)
    centres = results.centres
    if centres is None:
        return
    if results.kinetics_3d is not None:
        send_moments(rec, index, results.kinetics_3d, centres)
    lab = {f"{s}_{j}": centres.point(f"{s}_{j}") for s in SIDES for j in ("hjc", "kjc", "ajc")}
    for side in SIDES:
        lab[f"{side}_heel"] = centres.heel.get(side, np.full_like(centres.r_hjc, np.nan))
        lab[f"{side}_toe"] = centres.toe.get(side, np.full_like(centres.r_hjc, np.nan))
    lab["head_top"] = centres.head_top
    lab["mid_hip"] = (centres.r_hjc + centres.l_hjc) / 2.0
    centre_names = [n for n in lab if n != "mid_hip"]
    colours = [SIDE_COLOURS.get(n.split("_")[0], CENTRE_COLOUR) for n in centre_names]
    send_points(
        rec,
        "world/joint_centres",
        index,
        np.stack([lab[n] for n in centre_names], axis=1),
        centre_names,
        colours,
    )
    strips, strip_colours = leg_strips(lab)
    send_strips(rec, "world/legs", index, strips, strip_colours)
    kin = results.kinematics
    if kin is None:
        return
    lateral = trial.axes.to_sagittal(lab["mid_hip"])[:, 2]
    lateral = np.where(np.isfinite(lateral), lateral, np.nanmean(lateral))
    planar = {name: lab_from_sagittal(xy, lateral, trial) for name, xy in kin.points.items()}
    planar["mid_hip"] = planar["hip"]
    planar_strips, _ = leg_strips(planar)
    send_strips(rec, "world/planar_model", index, planar_strips[:, [0, 1, 3]], [(250, 170, 30)] * 3)


def _send_series(
    rec, rr, time_s: np.ndarray, entity: str, values: np.ndarray, name: str, colour
) -> None:
    """One scalar time series with its name and colour; NaN samples are sent (the viewer draws
    them as gaps, so a quantity that does not exist in swing is not bridged by a line)."""
    rec.log(entity, rr.SeriesLines(colors=[colour], names=[name]), static=True)
    rec.send_columns(
        entity, [rr.TimeColumn(TIMELINE, duration=time_s)], rr.Scalars.columns(scalars=values)
    )


def time_series(results: StageResults) -> dict[str, tuple[np.ndarray, str, tuple[int, int, int]]]:
    """Entity path → (values (T,), legend name, colour) of every plotted quantity."""
    out: dict[str, tuple[np.ndarray, str, tuple[int, int, int]]] = {}
    kin, dyn = results.kinematics, results.dynamics
    for side in SIDES:
        colour = SIDE_COLOURS[side]
        for joint in JOINTS:
            if kin is not None:
                angle = np.degrees(kin.angles_rad[f"{side}_{ANGLE_NAMES[joint]}"])
                out[f"plots/angle_deg/{joint}/{side}"] = (angle, side, colour)
            if dyn is not None and dyn.dynamics is not None:
                d = dyn.dynamics
                out[f"plots/moment_Nm/{joint}/{side}"] = (
                    getattr(d, f"{side}_{joint}_moment_Nm"),
                    side,
                    colour,
                )
                out[f"plots/power_W/{joint}/{side}"] = (
                    getattr(d, f"{side}_{joint}_power_W"),
                    side,
                    colour,
                )
        load = results.trial.feet.get(side)
        if load is not None:
            force = results.trial.axes.to_sagittal(load.force_N)
            for k, axis in enumerate("xy"):
                out[f"plots/grf_N/{axis}/{side}"] = (force[:, k], side, colour)
        if dyn is not None and dyn.grf_estimate is not None:
            estimate = dyn.grf_estimate.columns()
            faint = tuple(int(0.5 * c + 127) for c in colour)
            for axis in "xy":
                values = estimate[f"{side}_grf_est_{axis}_N"]
                out[f"plots/grf_N/{axis}/{side}_est"] = (values, f"{side} estimated", faint)
    return out


def readable_range(low: float, high: float) -> tuple[float, float]:
    """A panel's y range around [low, high] that the viewer labels with at least two ticks.

    The viewer labels its y axis at powers of ten only, and a step only when its lines are far
    enough apart: a range a little over a hundred N·m in a panel of the old four-row layout
    labelled only the 100s, and so showed a lone "0". The range is therefore
    widened to whole multiples of a power of ten s, the largest not above the span, or of ten
    times that when the range would hold more than :data:`MAX_TICK_STEPS` steps of s; and by
    :data:`TICK_PAD` of itself beyond both, so that its end ticks are inside and labelled."""
    span = high - low
    if not np.isfinite(span) or span <= 0.0:
        centre = 0.0 if not np.isfinite(low) else low
        return centre - 1.0, centre + 1.0
    step = 10.0 ** math.floor(math.log10(span))
    if math.ceil(high / step) - math.floor(low / step) > MAX_TICK_STEPS:
        step *= 10.0
    low, high = step * math.floor(low / step), step * math.ceil(high / step)
    pad = TICK_PAD * (high - low)
    return low - pad, high + pad


#: At most this many power-of-ten steps in a panel's range (:func:`readable_range`): a panel of
#: :func:`blueprint`'s three rows, in a window the size of docs/viewer.png, still labels every
#: step of ten (checked in the headless web viewer, docs/screenshots.py).
MAX_TICK_STEPS = 10
TICK_PAD = 0.03


def y_range(values: list[np.ndarray], edge: int = 0) -> tuple[float, float]:
    """The plotted range of a panel: the data's extent with a 5 % margin (not across zero),
    made readable (:func:`readable_range`). ``edge`` samples at each end of the record are left
    out of the extent (still drawn): the filter's end transients of the joint loads, whose
    accelerations are least certain at the ends of a record (the end-point error, Vint &
    Hinrichs 1996), would otherwise set the scale."""
    inner = [v[edge : len(v) - edge] if len(v) > 2 * edge else v for v in values]
    finite = np.concatenate([v[np.isfinite(v)] for v in inner] or [np.zeros(0)])
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    margin = 0.05 * (high - low) or 1.0
    # a margin does not cross zero: a quantity of one sign (a vertical GRF) keeps its axis
    low = low - margin if low < 0.0 else max(0.0, low - margin)
    high = high + margin if high > 0.0 else min(0.0, high + margin)
    return readable_range(low, high)


def end_transient_frames(results: StageResults) -> int:
    """Frames at each end of the record that the joint loads' filter leaves uncertain: one period
    of its cutoff (0 without a filtered dynamics)."""
    dyn = results.dynamics
    cutoff = None if dyn is None else dyn.filter.get("cutoff_hz")
    if not cutoff:
        return 0
    return math.ceil(results.trial.point_rate_hz / float(cutoff))


#: The 3-D view's framing (:func:`side_camera`): the viewer's vertical field of view (that of its
#: default eye, as its screenshots show a subject of known height at a known distance), the
#: width / height of its 3-D panel to plan for (the narrower of :func:`blueprint`'s layouts, the
#: one without a video, in a window the size of docs/viewer.png), and the space left around the
#: walk.
VIEW_FOV_Y_DEG = 55.0
VIEW_ASPECT = 1.25
VIEW_MARGIN_M = 0.4


def walk_extent(trial: Trial) -> tuple[np.ndarray, np.ndarray] | None:
    """The lab box (low, high corners) of every marker over the whole trial and the plates'
    outlines, by the 0.5th and 99.5th percentiles of each axis so that one stray sample does not
    set it; None without any finite point."""
    clouds = [xyz.reshape(-1, 3) for xyz in trial.markers.values()]
    clouds += [plate.corners_m for plate in trial.plates]
    points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    points = points[np.all(np.isfinite(points), axis=1)]
    if not len(points):
        return None
    return np.percentile(points, 0.5, axis=0), np.percentile(points, 99.5, axis=0)


def side_camera(results: StageResults):
    """A 3-D eye to the subject's right that frames the whole walk at once: it looks at the
    centre of the walk's extent (:func:`walk_extent`) from far enough that the extent along the
    walking direction and the vertical, plus :data:`VIEW_MARGIN_M`, fit in the field of view
    (:data:`VIEW_FOV_Y_DEG`, :data:`VIEW_ASPECT`); lab vertical up, the eye a little above the
    centre so that the floor and the plates show."""
    import rerun.blueprint as rrb

    trial: Trial = results.trial
    axes = trial.axes
    extent = walk_extent(trial)
    if extent is None:
        low = high = np.zeros(3)
    else:
        low, high = extent
    corners = np.array(
        [[a, b, c] for a in (low[0], high[0]) for b in (low[1], high[1]) for c in (low[2], high[2])]
    )
    along, up, side = (corners @ axis for axis in (axes.forward, axes.vertical, axes.lateral))
    centre = (low + high) / 2.0
    half_width = (along.max() - along.min()) / 2.0 + VIEW_MARGIN_M
    half_height = (up.max() - up.min()) / 2.0 + VIEW_MARGIN_M
    tangent = math.tan(math.radians(VIEW_FOV_Y_DEG) / 2.0)
    distance = max(half_height / tangent, half_width / (VIEW_ASPECT * tangent))
    distance += (side.max() - side.min()) / 2.0  # from the near side of the box
    position = centre + distance * axes.lateral + 0.1 * distance * axes.vertical
    return rrb.EyeControls3D(position=position, look_target=centre, eye_up=axes.vertical)


def panels(
    series: dict[str, tuple[np.ndarray, str, Any]], edges: dict[str, int] | None = None
) -> dict[str, list[tuple[str, str, tuple[float, float]]]]:
    """The time-series panels by quantity folder (:data:`PANEL_ROWS`): (entity folder, title, y
    range) of each joint (GRF: forward x and vertical y) that has data, both sides in one panel;
    y ranges by :func:`y_range` (``edges``: quantity folder → samples at each end left out of
    the range)."""
    edges = edges or {}
    out: dict[str, list[tuple[str, str, tuple[float, float]]]] = {}
    for quantity, parts, unit in PANEL_ROWS:
        for part in parts:
            folder = f"plots/{quantity}/{part}"
            values = [v for path, (v, _, _) in series.items() if path.startswith(folder + "/")]
            if values:
                what = {"x": "forward", "y": "vertical"}.get(part, part)
                title = f"{what} {quantity.split('_')[0]} ({unit})"
                out.setdefault(quantity, []).append(
                    (folder, title, y_range(values, edges.get(quantity, 0)))
                )
    return out


def blueprint(
    series: dict[str, tuple[np.ndarray, str, Any]],
    with_video: bool,
    eye=None,
    edges: dict[str, int] | None = None,
):
    """The saved layout: on the left the 3-D lab view (and the video) over the GRF panels, on
    the right the angle, moment and power panels, one row each (:func:`panels`). Three rows give
    each panel the height at which the viewer labels ten steps of its y axis; the 3-D view,
    wider than high, frames the walk larger."""
    import rerun.blueprint as rrb

    rows = {
        quantity: rrb.Horizontal(
            *(
                rrb.TimeSeriesView(origin=folder, name=title, axis_y=rrb.ScalarAxis(range=span))
                for folder, title, span in row
            )
        )
        for quantity, row in panels(series, edges).items()
    }
    left = [rrb.Spatial3DView(origin="world", name="lab (3-D)", eye_controls=eye)]
    shares = [3]
    if with_video:
        left.append(rrb.Spatial2DView(origin="video", name="video"))
        shares.append(2)
    if "grf_N" in rows:
        left.append(rows.pop("grf_N"))
        shares.append(2)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left, row_shares=shares),
            rrb.Vertical(*rows.values()),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline=TIMELINE, play_state="paused", state="collapsed"),
        collapse_panels=True,
    )


def _save_with_blueprint(rr: Any, rec: Any, path: Path, layout: Any) -> None:
    """``rec.save(path, default_blueprint=layout)``, with the blueprint's own stream closed once
    its content is handed to the file.

    The SDK's ``save`` logs the blueprint into a stream of its own and leaves that stream open,
    with its threads and buffers, until the process ends (rerun-sdk 0.41; no sweep of orphaned
    recordings reaches it): a batch worker or a notebook writing many recordings would gather
    them per recording (tests/test_report_rerun.py counts the threads). This is the same
    sequence of SDK calls as ``rerun.blueprint.api.create_in_memory_blueprint`` and
    ``rerun.sinks.save``, keeping the stream to disconnect it.
    """
    from rerun.recording_stream import RecordingStream

    stream = RecordingStream._from_native(
        rr.bindings.new_blueprint(
            application_id=APPLICATION_ID,
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
        )
    )
    stream.set_time("blueprint", sequence=0)
    layout.to_blueprint()._log_to_stream(stream)
    rr.bindings.save(
        path=str(path),
        default_blueprint=stream.memory_recording().storage,
        recording=rec.to_native(),
    )
    stream.disconnect()


def write_recording(path: Path, results: StageResults, video: Path | None = None) -> None:
    """Write ``recording.rrd`` of one trial (see the module docstring for what it holds).

    ``results`` is a :class:`~pipeline.model.results.StageResults`; ``video`` the trial's own video
    file, whose frames are logged on the same timeline (frame k at t₀ + k / fps).
    """
    rr = _rerun()
    trial: Trial = results.trial
    series = time_series(results)
    frames = video_frames(video, trial) if video is not None else None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{trial.session}/{trial.trial_id}")
    edge = end_transient_frames(results)
    layout = blueprint(
        series,
        frames is not None,
        side_camera(results),
        {"moment_Nm": edge, "power_W": edge},
    )
    _save_with_blueprint(rr, rec, path, layout)
    index = [rr.TimeColumn(TIMELINE, duration=trial.time_s)]
    _send_world(rec, index, results)
    for entity, (values, name, colour) in series.items():
        _send_series(rec, rr, trial.time_s, entity, values, name, colour)
    if frames is not None:
        times, blobs = frames
        rec.send_columns(
            "video",
            [rr.TimeColumn(TIMELINE, duration=times)],
            rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)),
        )
    rec.flush()
    rec.disconnect()
    del rec
    # A stream made directly (not by rr.init) keeps its two threads and its buffers until the
    # SDK sweeps orphaned recordings, which rr.init does: sweep now, or a long-lived process
    # keeps them for every recording it has written.
    rr.bindings.flush_and_cleanup_orphaned_recordings()
