"""The Rerun recording: verified by ``rerun rrd verify`` and read back with rerun's chunk reader.

The trial is the simulated walk of ``sample_data/sim_normal`` (Z-up lab, two plates, known mass)
and a real Plug-in Gait trial; what goes in (markers, COP, GRF, angles) is compared with what
the recording holds, frame by frame.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, reference_missing, shared_path

from pipeline.batch.cache import StageCache
from pipeline.batch.run import StageResults, run_stages
from pipeline.batch.sessions import discover
from pipeline.config import Settings, load_config
from pipeline.model.trial import LabAxes
from pipeline.report.rerun import lab_from_sagittal, time_series, write_recording

SIM_WALK = REPO / "sample_data" / "sim_normal" / "walk.c3d"
# the viewer rerun-sdk installs beside the interpreter running the tests (the venv's bin/)
RERUN = Path(sys.executable).parent / "rerun"


def trial_results(path: Path, cache_dir: Path) -> StageResults:
    """Every stage of one trial (stages cached for the whole test session)."""
    job = discover([path])[0]
    return run_stages(job, Settings.from_config(load_config()), StageCache(cache_dir))


@pytest.fixture(scope="session")
def stage_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp() / "stage_cache"


@pytest.fixture(scope="module")
def sim(stage_cache) -> StageResults:
    return trial_results(SIM_WALK, stage_cache)


@pytest.fixture(scope="module")
def sim_recording(sim, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "recording.rrd"
    write_recording(path, sim)
    return path


def read_entities(path: Path) -> dict[str, dict[str, list]]:
    """Entity path → {"time_ns": [...], component: [...]} over all chunks, sorted by time."""
    import rerun.chunk as rc

    out: dict[str, dict[str, list]] = {}
    for chunk in rc.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entity = out.setdefault(chunk.entity_path, {})
        names = batch.schema.names
        if "time" in names:
            entity.setdefault("time_ns", []).extend(batch.column("time").cast("int64").to_pylist())
        for name in names:
            if ":" in name:
                entity.setdefault(name, []).extend(batch.column(name).to_pylist())
    for entity in out.values():
        if "time_ns" in entity:
            order = np.argsort(entity["time_ns"], kind="stable")
            for key, values in entity.items():
                if len(values) == len(order):
                    entity[key] = [values[k] for k in order]
    return out


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    if not RERUN.exists() and shutil.which("rerun") is None:
        reference_missing("the rerun command (rerun-sdk) is not installed")
    exe = str(RERUN) if RERUN.exists() else "rerun"
    env = os.environ | {"RERUN_TELEMETRY_ENABLED": "false"}
    return subprocess.run([exe, *args], capture_output=True, text=True, env=env, timeout=120)


def test_rrd_verify_passes(sim_recording):
    done = rerun_cli("rrd", "verify", str(sim_recording))
    assert done.returncode == 0, done.stderr


def test_expected_entities_and_frame_count(sim, sim_recording):
    entities = read_entities(sim_recording)
    expected = {
        "/world",
        "/world/markers",
        "/world/joint_centres",
        "/world/legs",
        "/world/planar_model",
        "/world/plates/1",
        "/world/plates/2",
        "/world/grf/r",
        "/world/grf/l",
        "/plots/angle_deg/knee/r",
        "/plots/moment_Nm/ankle/l",
        "/plots/power_W/hip/r",
        "/plots/grf_N/y/r",
        "/plots/grf_N/x/l_est",
    }
    assert expected <= set(entities)
    n = sim.trial.n_frames
    expected_ns = np.round(sim.trial.time_s * 1e9).astype(np.int64)
    for entity in ("/world/markers", "/world/legs", "/world/grf/r", "/plots/angle_deg/knee/r"):
        assert len(entities[entity]["time_ns"]) == n, entity
        np.testing.assert_allclose(entities[entity]["time_ns"], expected_ns, atol=1)


def test_markers_read_back_equal_the_trial(sim, sim_recording):
    markers = read_entities(sim_recording)["/world/markers"]
    names = list(sim.trial.markers)
    frame = sim.trial.n_frames // 2
    stored = np.array(markers["Points3D:positions"][frame])
    labels = markers["Points3D:labels"][frame]
    expected = np.stack([sim.trial.markers[n][frame] for n in names])
    assert labels == [sim.trial.marker_labels.get(n, n) for n in names]
    np.testing.assert_allclose(stored, expected, atol=1e-6)  # float32 of metres


def test_grf_arrows_at_cop_one_metre_per_body_weight(sim, sim_recording):
    arrows = read_entities(sim_recording)["/world/grf/r"]
    load = sim.trial.feet["r"]
    weight = sim.trial.subject["mass_kg"].value * 9.80665
    present = np.array([len(v) for v in arrows["Arrows3D:vectors"]])
    loaded = np.all(np.isfinite(load.force_N), axis=1) & np.all(np.isfinite(load.cop_m), axis=1)
    np.testing.assert_array_equal(present, loaded.astype(int))  # nothing drawn in swing
    peak = int(np.nanargmax(load.force_N[:, 2]))
    np.testing.assert_allclose(arrows["Arrows3D:origins"][peak][0], load.cop_m[peak], atol=1e-6)
    np.testing.assert_allclose(
        arrows["Arrows3D:vectors"][peak][0], load.force_N[peak] / weight, rtol=1e-5
    )
    assert 0.9 < np.linalg.norm(arrows["Arrows3D:vectors"][peak][0]) < 1.5  # walking: ~1.1 BW


def test_time_series_read_back_in_degrees(sim, sim_recording):
    series = read_entities(sim_recording)["/plots/angle_deg/knee/l"]
    expected = np.degrees(sim.kinematics.angles_rad["l_knee_flexion"])
    np.testing.assert_allclose(np.ravel(series["Scalars:scalars"]), expected, rtol=1e-12)


def test_blueprint_saved_with_the_recording(sim_recording):
    import rerun.chunk as rc

    reader = rc.RrdReader(sim_recording)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1


def test_writing_recordings_leaves_no_thread_behind(sim, sim_recording, tmp_path):
    """Each recording's data and blueprint streams are closed once written: a long-lived
    process (a batch worker, a notebook) does not gather threads recording after recording
    (the SDK's own save left two per recording). Counted after the fixture's recording, which
    started the SDK's threads of its own."""

    def threads() -> int:
        return len(os.listdir("/proc/self/task"))

    if not Path("/proc/self/task").is_dir():
        pytest.skip("counting threads needs /proc (Linux)")
    before = threads()
    for k in range(4):
        write_recording(tmp_path / f"recording{k}.rrd", sim)
    assert threads() - before < 2, (before, threads())


def test_segment_frames_of_the_3d_model_as_arrows(sim, sim_recording):
    """Convention (DESIGN §4, issue 22 item 4): each 3-D segment's x, y, z axes at its origin,
    AXIS_LENGTH_M long, at every frame where the segment is defined."""
    from pipeline.model.segments import SEGMENTS_3D
    from pipeline.report.rerun import AXIS_LENGTH_M

    entities = read_entities(sim_recording)
    frame = sim.trial.n_frames // 2
    for name in SEGMENTS_3D:
        arrows = entities[f"/world/segments_3d/{name}"]
        segment = sim.model_3d.segments[name]
        np.testing.assert_allclose(
            arrows["Arrows3D:origins"][frame], [segment.origin[frame]] * 3, atol=1e-6
        )
        np.testing.assert_allclose(
            arrows["Arrows3D:vectors"][frame], segment.axes[frame].T * AXIS_LENGTH_M, atol=1e-6
        )


def test_planar_model_lies_in_the_sagittal_plane_of_the_lab(sim, sim_recording):
    legs = read_entities(sim_recording)["/world/planar_model"]
    frame = 100
    right_leg = np.array(legs["LineStrips3D:strips"][frame][0])  # HJC, KJC, AJC, heel, toe, AJC
    sagittal = sim.trial.axes.to_sagittal(right_leg)
    chain = ("hjc", "kjc", "ajc", "heel", "toe", "ajc")
    expected = np.stack([sim.kinematics.points[f"r_{p}"][frame] for p in chain])
    np.testing.assert_allclose(sagittal[:, :2], expected, atol=1e-5)
    mid_hip = (sim.centres.r_hjc[frame] + sim.centres.l_hjc[frame]) / 2
    lateral = sim.trial.axes.to_sagittal(mid_hip)[2]
    np.testing.assert_allclose(sagittal[:, 2], lateral, atol=1e-5)


def test_lab_from_sagittal_inverts_the_sagittal_rotation():
    # a Y-up lab walking toward −X: forward (−1, 0, 0), vertical (0, 1, 0), lateral = f × v
    axes = LabAxes(vertical=np.array([0.0, 1.0, 0.0]), forward=np.array([-1.0, 0.0, 0.0]))

    class Trial:  # only .axes is used
        pass

    trial = Trial()
    trial.axes = axes
    xy = np.array([[0.3, 1.1], [2.0, 0.05]])
    lab = lab_from_sagittal(xy, np.array([0.1, -0.2]), trial)
    np.testing.assert_allclose(lab, [[-0.3, 1.1, -0.1], [-2.0, 0.05, 0.2]], atol=1e-15)


def test_series_follow_the_design_units(sim):
    series = time_series(sim)
    moment, _, _ = series["plots/moment_Nm/knee/r"]
    np.testing.assert_array_equal(moment, sim.dynamics.dynamics.r_knee_moment_Nm)
    grf_x, _, _ = series["plots/grf_N/x/r"]
    forward = sim.trial.feet["r"].force_N @ sim.trial.axes.forward
    np.testing.assert_allclose(grf_x, forward, atol=1e-9)


def test_real_trial_recording_verifies(stage_cache, tmp_path):
    results = trial_results(
        shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"), stage_cache
    )
    path = tmp_path / "recording.rrd"
    write_recording(path, results)
    done = rerun_cli("rrd", "verify", str(path))
    assert done.returncode == 0, done.stderr
    entities = read_entities(path)
    assert len(entities["/world/markers"]["time_ns"]) == results.trial.n_frames


def test_gait_view_opens_the_recording_with_telemetry_off(sim_recording, monkeypatch):
    import subprocess

    from pipeline.cli import main

    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd, env: calls.append((cmd, env)) or 0)
    monkeypatch.setenv("DISPLAY", ":0")  # the native viewer needs a display (else: --web)
    assert main(["view", str(sim_recording.parent)]) == 0
    ((command, env),) = calls
    assert Path(command[0]).name == "rerun" and command[1:] == [str(sim_recording)]
    assert env["RERUN_TELEMETRY_ENABLED"] == "false"
    assert main(["view", str(sim_recording.parent / "missing")]) == 2


def test_trial_without_joint_centres_still_records_markers_and_loads(sim, tmp_path):
    partial = StageResults(sim.trial, {"ingest": {"status": "ok"}})
    path = tmp_path / "recording.rrd"
    write_recording(path, partial)
    assert rerun_cli("rrd", "verify", str(path)).returncode == 0
    entities = read_entities(path)
    assert {"/world/markers", "/world/grf/r", "/plots/grf_N/y/l"} <= set(entities)
    assert not {"/world/legs", "/world/planar_model", "/plots/angle_deg/hip/r"} & set(entities)


# --- the saved layout: readable y axes, the whole walk in the 3-D view (issue 20 item 4) -------


@pytest.mark.parametrize(
    ("low", "high"),
    [(-86.1, 40.2), (-31.6, 40.2), (-67.9, 57.6), (0.0, 950.0), (-0.4, 0.3), (3.0, 1234.0)],
)
def test_readable_range_holds_the_data_between_labelled_ticks(low, high):
    """Analytic: the range takes in [low, high]; without its pad its ends are whole multiples of
    a power of ten s (the viewer's labelled ticks, so at least two are inside) with at most
    MAX_TICK_STEPS steps of s, and s is the largest power of ten not above the span unless that
    would give more steps."""
    from pipeline.report.rerun import MAX_TICK_STEPS, TICK_PAD, readable_range

    a, b = readable_range(low, high)
    assert a <= low and high <= b
    inner = (b - a) / (1 + 2 * TICK_PAD)
    a, b = a + TICK_PAD * inner, b - TICK_PAD * inner
    finest = 10.0 ** np.floor(np.log10(high - low))
    step = next(s for s in (finest, 10 * finest) if round((b - a) / s) <= MAX_TICK_STEPS)
    for end in (a, b):
        assert end / step == pytest.approx(round(end / step), abs=1e-9)
    assert 1 <= round((b - a) / step) <= MAX_TICK_STEPS


def test_end_transient_does_not_set_the_scale_of_a_real_trial(stage_cache):
    """PiG FlatFoot-Full (real data): the right hip moment's first frames are the filter's end
    transient (−86 N·m beside ±35 N·m over the rest of the trial); the panel's range leaves the
    samples within one cutoff period of the record's ends out, so that it labels tens, not a
    lone "0" (the defect seen in the web viewer)."""
    from pipeline.report.rerun import end_transient_frames, panels

    results = trial_results(
        shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"), stage_cache
    )
    hip = results.dynamics.dynamics.r_hip_moment_Nm
    edge = end_transient_frames(results)
    assert edge >= 1 and np.nanmin(hip[:edge]) < 2 * np.nanmin(hip[edge:-edge])
    rows = panels(time_series(results), {"moment_Nm": edge, "power_W": edge})
    (low, high) = next(span for folder, _, span in rows["moment_Nm"] if folder.endswith("/hip"))
    assert np.nanmin(hip[:edge]) < low < np.nanmin(hip[edge:-edge])
    assert high - low <= 120.0  # tens labelled: at most MAX_TICK_STEPS steps of 10 (+ pad)


def test_every_panel_of_the_sim_has_labelled_ticks(sim):
    """Every time-series panel of the simulated walk spans 2 to MAX_TICK_STEPS + 1 multiples of
    a power of ten (the viewer's labels), and the vertical GRF's axis does not cross below
    zero by its margin alone."""
    from pipeline.report.rerun import MAX_TICK_STEPS, TICK_PAD, panels

    for row in panels(time_series(sim)).values():
        for folder, _, (a, b) in row:
            inner = (b - a) / (1 + 2 * TICK_PAD)
            step = 10.0 ** np.floor(np.log10(inner / MAX_TICK_STEPS * 0.999))
            step = next(s for s in (step, 10 * step, 100 * step) if inner / s <= MAX_TICK_STEPS)
            ticks = np.arange(np.ceil(a / step), np.floor(b / step) + 1)
            assert 2 <= len(ticks) <= MAX_TICK_STEPS + 1, (folder, a, b)
            if folder == "plots/grf_N/y":
                assert a > -0.1 * (b - a)


def test_the_eye_frames_the_whole_walk(sim):
    """Geometry of the saved eye: every marker at the first and the last frame of the simulated
    walk projects inside the planned field of view (VIEW_FOV_Y_DEG, VIEW_ASPECT) of a camera at
    the eye's position looking at its target with the lab vertical up, from the subject's right
    (+ lateral), so the viewer opens with the whole walk in view, none of it at an edge."""
    from pipeline.report.rerun import VIEW_ASPECT, VIEW_FOV_Y_DEG, side_camera

    eye = side_camera(sim)
    position = np.asarray(eye.position.as_arrow_array().to_pylist()[0])
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0])
    axes = sim.trial.axes
    look = (target - position) / np.linalg.norm(target - position)
    assert np.dot(-look, axes.lateral) > 0.9  # from the right, nearly level
    right = np.cross(look, axes.vertical)
    right /= np.linalg.norm(right)
    up = np.cross(right, look)
    tangent = np.tan(np.radians(VIEW_FOV_Y_DEG) / 2)
    for frame in (0, -1):
        points = np.stack([m[frame] for m in sim.trial.markers.values()])
        rel = points[np.all(np.isfinite(points), axis=1)] - position
        depth = rel @ look
        x = (rel @ right) / (depth * tangent * VIEW_ASPECT)
        y = (rel @ up) / (depth * tangent)
        assert np.all(np.abs(x) < 0.95) and np.all(np.abs(y) < 0.95), frame
