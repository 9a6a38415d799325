"""Stick-figure video and trial-video frames, decoded back with OpenCV.

A synthetic trial video whose frame k is filled with grey level 8·k tells, once decoded from the
recording, that every frame arrived, in order, at t₀ + k / fps.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_report_rerun import SIM_WALK, read_entities, stage_cache, trial_results  # noqa: F401

from pipeline.errors import TrialError
from pipeline.report.rerun import write_recording
from pipeline.report.video import (
    STICK_SIZE_PX,
    VIEW_HEIGHT_M,
    SagittalCamera,
    find_video,
    stick_frame_indices,
    video_frames,
    write_stick_video,
)

FPS = 25.0
N_VIDEO = 30


@pytest.fixture(scope="module")
def sim(stage_cache):  # noqa: F811
    return trial_results(SIM_WALK, stage_cache)


@pytest.fixture(scope="module")
def grey_video(tmp_path_factory):
    """An MJPG .avi of N_VIDEO frames, 640 × 360, frame k of uniform grey 8·k."""
    path = tmp_path_factory.mktemp("video") / "walk.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 360))
    assert writer.isOpened()
    for k in range(N_VIDEO):
        writer.write(np.full((360, 640, 3), 8 * k, np.uint8))
    writer.release()
    return path


def decode(path):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_stick_video_decodes_to_the_documented_frames(sim, tmp_path):
    path = tmp_path / "stick.mp4"
    assert sim.trial.point_rate_hz == 100.0
    expected = (sim.trial.n_frames + 3) // 4  # every 4th frame of 100 Hz, at 25 fps
    assert write_stick_video(path, sim) == expected
    frames = decode(path)
    assert len(frames) == expected
    assert frames[0].shape == (STICK_SIZE_PX[1], STICK_SIZE_PX[0], 3)
    capture = cv2.VideoCapture(str(path))
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
    capture.release()
    # the figure moves: frames differ, and the picture is not blank
    assert np.mean(np.abs(frames[12].astype(int) - frames[20].astype(int))) > 0.5
    assert (frames[12] < 128).any()


@pytest.mark.parametrize(
    "rate, n, step, fps",
    [
        (25, 7, 1, 25),
        (30, 7, 1, 30),
        (50, 7, 2, 25),
        (60, 7, 2, 30),
        (100, 7, 4, 25),
        (120, 7, 4, 30),
    ],
)
def test_stick_subsample_keeps_real_time(rate, n, step, fps):
    frames, got_fps = stick_frame_indices(n, rate)
    np.testing.assert_array_equal(frames, np.arange(0, n, step))
    assert got_fps == fps


def test_camera_maps_floor_and_height():
    camera = SagittalCamera(floor_y_m=0.02)
    width, height = STICK_SIZE_PX
    px = camera.pixels(np.array([[3.0, 0.02], [3.0, 1.02], [4.0, 0.02]]), centre_x_m=3.0)
    per_m = height / VIEW_HEIGHT_M
    np.testing.assert_array_equal(px[0], [width // 2, round(0.9 * height)])
    np.testing.assert_array_equal(px[1], [width // 2, round(0.9 * height - per_m)])
    np.testing.assert_array_equal(px[2], [round(width / 2 + per_m), round(0.9 * height)])


def test_video_frames_are_downscaled_in_order_and_timed(sim, grey_video):
    times, blobs = video_frames(grey_video, sim.trial, width_px=320)
    assert len(blobs) == N_VIDEO
    np.testing.assert_allclose(times, sim.trial.time_s[0] + np.arange(N_VIDEO) / FPS, atol=1e-12)
    for k in (0, 7, 29):
        image = cv2.imdecode(np.frombuffer(blobs[k], np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (180, 320, 3)
        assert abs(float(image.mean()) - 8 * k) < 4  # JPEG twice: a few grey levels


def test_trial_video_frames_logged_in_sync(sim, grey_video, tmp_path):
    path = tmp_path / "recording.rrd"
    write_recording(path, sim, video=grey_video)
    video = read_entities(path)["/video"]
    expected = np.round((sim.trial.time_s[0] + np.arange(N_VIDEO) / FPS) * 1e9)
    np.testing.assert_allclose(video["time_ns"], expected, atol=1)
    blob = bytes(video["EncodedImage:blob"][12][0])
    image = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
    assert abs(float(image.mean()) - 8 * 12) < 4


def test_find_video_beside_the_trial(tmp_path):
    trial = tmp_path / "walk01.c3d"
    trial.write_bytes(b"")
    (tmp_path / "walk02.mp4").write_bytes(b"")
    assert find_video(trial) is None
    (tmp_path / "walk01.AVI").write_bytes(b"")
    assert find_video(trial) == tmp_path / "walk01.AVI"


def test_unreadable_video_is_a_trial_error(sim, tmp_path):
    bad = tmp_path / "walk.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(TrialError, match=r"walk\.mp4"):
        video_frames(bad, sim.trial)
