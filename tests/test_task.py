"""The task of a trial (METHODS §16), what it switches off, and every stage listed (DESIGN §4).

References: simulated walks with known truth (``sample_data/``, level ground by construction)
and the same walks raised step by step (a stair ascent and descent, 0.17 m per step) or
sheared onto a 1:12 ramp, so the truth of each is known; the Vicon (PiG) walks and the OpenSim
treadmill trial, level walking as recorded (PROVENANCE: a lab floor and a treadmill).
"""

from __future__ import annotations

import base64
import dataclasses
import itertools
import json
import re

import numpy as np
import pytest
from conftest import REPO, dynamics_of, shared_path

from pipeline.batch import run as run_mod
from pipeline.batch.cache import StageCache
from pipeline.batch.run import process_trial, run_stages
from pipeline.batch.sessions import discover
from pipeline.config import Settings, load_config, load_settings
from pipeline.model.results import STAGES
from pipeline.model.trial import Trial
from pipeline.report.index import write_index
from pipeline.stages.events import FOOT_OFF, FOOT_STRIKE
from pipeline.stages.ingest import load_trial
from pipeline.stages.task import LEVEL_WALKING, Task, trial_task

SIM = REPO / "sample_data" / "sim_normal"
RISER_M = 0.17
FOOT = ("RHEE", "RTOE", "RANK", "LHEE", "LTOE", "LANK")
PELVIS = ("LASI", "RASI", "LPSI", "RPSI")


def _sim_walk(folder: str = "sim_normal") -> Trial:
    path = REPO / "sample_data" / folder / "walk.c3d"
    return load_trial(path, Settings.from_config(load_config()), path.parent)


def _mid_stance_x(trial: Trial) -> np.ndarray:
    """Forward positions of the foot at each mid-stance of the events used, in order."""
    forward = trial.axes.forward
    found = []
    for side in "rl":
        ordered = [e for e in trial.events_used if e.side == side]
        for a, b in itertools.pairwise(ordered):
            if (a.kind, b.kind) == (FOOT_STRIKE, FOOT_OFF):
                k = int(np.argmin(np.abs(trial.time_s - 0.5 * (a.time_s + b.time_s))))
                foot = np.mean(
                    [trial.markers[f"{side.upper()}{m}"][k] for m in "HEE TOE ANK".split()], axis=0
                )
                found.append(foot @ forward)
    return np.sort(found)


def _raised(trial: Trial, rise_per_step_m: float) -> Trial:
    """The walk on a staircase: each footfall on its own tread, ``rise_per_step_m`` above the
    last; the feet's markers raised with the tread under the foot (flat on it), every other
    marker by the same rise spread evenly along the walk (the pelvis rising one riser per step),
    the plates and the measured COPs with the tread they lie on."""
    up, forward = trial.axes.vertical, trial.axes.forward
    contacts = _mid_stance_x(trial)
    step = float(np.median(np.diff(contacts)))

    def tread(x: np.ndarray) -> np.ndarray:
        return rise_per_step_m * np.floor((x - contacts[0]) / step + 0.5)

    markers = {}
    for names in ([m for m in FOOT if m[0] == "R"], [m for m in FOOT if m[0] == "L"]):
        centroid = np.mean([trial.markers[n] for n in names], axis=0) @ forward
        for n in names:
            markers[n] = trial.markers[n] + np.outer(tread(centroid), up)
    for name, track in trial.markers.items():
        if name not in markers:
            ramp = rise_per_step_m * (track @ forward - contacts[0]) / step
            markers[name] = track + np.outer(ramp, up)
    plates = [
        dataclasses.replace(
            p,
            corners_m=p.corners_m + tread(np.array([p.corners_m.mean(axis=0) @ forward])) * up,
            cop_m=p.cop_m + np.outer(tread(p.cop_m @ forward), up),
        )
        for p in trial.plates
    ]
    return dataclasses.replace(trial, markers=markers, plates=plates)


def _sheared(trial: Trial, slope: float) -> Trial:
    """The walk on a ramp of ``slope`` (rise over run): every point raised by slope × its
    forward position, so the feet stand pitched to the slope."""
    up, forward = trial.axes.vertical, trial.axes.forward

    def shear(p: np.ndarray) -> np.ndarray:
        return p + np.outer(slope * (p @ forward), up)

    markers = {name: shear(track) for name, track in trial.markers.items()}
    plates = [
        dataclasses.replace(p, corners_m=shear(p.corners_m), cop_m=shear(p.cop_m))
        for p in trial.plates
    ]
    return dataclasses.replace(trial, markers=markers, plates=plates)


# --------------------------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("folder", ["sim_normal", "sim_noisy"])
def test_the_simulated_walks_are_level_walking(folder):
    """Simulated on level ground (known truth)."""
    task = trial_task(_sim_walk(folder))
    assert task.task == LEVEL_WALKING, task.evidence
    assert abs(task.evidence["pelvis_rise_m"]) < 0.15
    assert task.evidence["speed_m_s"] == pytest.approx(1.2, abs=0.1)  # the simulated speed


@pytest.mark.parametrize(
    "parts",
    [
        ("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"),
        ("btkdata", "PiG", "PiG_Motion-FlatFoot-Hole.c3d"),
        ("btkdata", "PiG", "PiG_Motion3_FF.c3d"),
        ("opensim_gait2354", "subject01_walk1.trc"),
    ],
    ids=lambda p: p[-1],
)
def test_the_shared_walks_are_level_walking(parts):
    """Recorded walks on a lab floor (Vicon) and on a treadmill (OpenSim, the pelvis does not
    travel: still level walking, METHODS §16)."""
    path = shared_path(*parts)
    task = trial_task(load_trial(path, Settings.from_config(load_config()), path.parent))
    assert task.task == LEVEL_WALKING, task.evidence
    if parts[0] == "opensim_gait2354":
        assert task.evidence["speed_m_s"] < 0.2  # a treadmill: no travel


@pytest.mark.parametrize("rise", [RISER_M, -RISER_M], ids=["ascent", "descent"])
def test_a_stair_walk_is_stairs(rise):
    """The simulated walk raised onto a staircase of 0.17 m risers (known truth): stairs, with
    the pelvis rise and the contact rises as evidence; without the raise the same walk is
    level walking, so the test can fail."""
    trial = _sim_walk()
    steps = len(_mid_stance_x(trial))
    task = trial_task(_raised(trial, rise))
    assert task.task == "stairs", task.evidence
    rises = np.array(task.evidence["contact_rises_m"])
    np.testing.assert_allclose(rises, rise, atol=0.01)  # one riser from contact to contact
    assert abs(task.evidence["pelvis_rise_m"]) > 0.5 * RISER_M * (steps - 1)
    assert np.sign(task.evidence["pelvis_rise_m"]) == np.sign(rise)


def test_a_ramp_walk_is_a_ramp():
    """The simulated walk sheared onto a 1:12 ramp (the steepest ADA ramp; known truth):
    a ramp, its contacts rising continuously by the slope times the step (< a riser)."""
    task = trial_task(_sheared(_sim_walk(), 1 / 12))
    assert task.task == "ramp", task.evidence
    rises = np.array(task.evidence["contact_rises_m"])
    assert np.all((rises > 0.03) & (rises < 0.1))
    assert task.evidence["pelvis_rise_m"] > 0.15


def test_a_flight_phase_is_running():
    """The simulated walk's events with every stance cut to 30 % of the cycle (so that neither
    foot is on the ground between one foot off and the other foot's strike): running."""
    trial = _sim_walk()
    events = []
    for side in "rl":
        strikes = [e for e in trial.events_used if e.side == side and e.kind == FOOT_STRIKE]
        for a, b in itertools.pairwise(strikes):
            off = a.time_s + 0.3 * (b.time_s - a.time_s)
            events += [a, dataclasses.replace(a, time_s=off, kind=FOOT_OFF)]
    task = trial_task(dataclasses.replace(trial, events_used=events))
    assert task.task == "running" and task.evidence["flight_phases"] >= 1, task.evidence


# --------------------------------------------------------------------------------------------
# What the task switches off
# --------------------------------------------------------------------------------------------


def test_double_support_model_and_norms_are_for_level_walking_only():
    """Simulated walk: with the task of a stair trial the GRF estimate (the double-support
    model) is not made and the peaks are not compared with level-walking norms, each with the
    reason; as level walking both are there."""
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    config = load_config()
    results = run_stages(job, Settings.from_config(config), StageCache(None))
    assert results.task.task == LEVEL_WALKING
    assert results.dynamics.grf_estimate is not None
    level = results.dynamics.summary(results.trial.events_used)
    assert level["peaks"] and "norms" not in level
    stairs = Task("stairs").not_level_walking
    assert stairs == "not level walking (stairs)"
    dyn = dynamics_of(results.trial, results.kinematics, config, not_level_walking=stairs)
    assert dyn.grf_estimate is None
    assert any("double-support model) skipped: not level walking (stairs)" in n for n in dyn.notes)
    summary = dyn.summary(results.trial.events_used, stairs)
    assert summary["peaks"] == [] and summary["norms"] == "skipped: not level walking (stairs)"


def test_the_task_is_in_summary_json_csv_and_index(tmp_path, monkeypatch):
    """A stair task (the classifier's answer replaced) reaches summary.json with its evidence,
    the summary.csv columns and index.html, beside the status; the trial is not partial for
    it (DESIGN §6)."""
    import pipeline.stages.task

    stairs = Task("stairs", {"pelvis_rise_m": 1.02})
    monkeypatch.setattr(pipeline.stages.task, "trial_task", lambda trial: stairs)
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    result = process_trial(job, tmp_path, load_config(), ["csv"], use_cache=False)
    summary = json.loads((tmp_path / job.session / "walk" / "summary.json").read_text())
    assert summary["task"] == {"task": "stairs", "evidence": {"pelvis_rise_m": 1.02}}
    assert summary["dynamics"]["norms"] == "skipped: not level walking (stairs)"
    assert result.status == "ok" and result.key_results["task"] == "stairs"
    page = write_index(tmp_path, [result]).read_text()
    assert "<td>stairs</td>" in page


# --------------------------------------------------------------------------------------------
# Every stage listed (DESIGN §4)
# --------------------------------------------------------------------------------------------


def test_every_stage_is_listed_when_the_trial_stops_early(tmp_path, monkeypatch):
    """The simulated walk without its pelvis markers stops at the joints: summary.json still
    lists every stage, the later ones skipped because the joints did not run (with the joints'
    reason); summary.csv's stages_run and index.html name the stages that ran."""
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    config = load_config()
    trial = run_mod.ingest_stage(job, Settings.from_config(config), StageCache(None))
    bare = dataclasses.replace(
        trial, markers={k: v for k, v in trial.markers.items() if k not in PELVIS}
    )
    ingest = run_mod.ingest_stage  # the session's static trial keeps its pelvis

    def without_pelvis(j, c, cache):
        return ingest(j, c, cache) if j.is_static else bare

    monkeypatch.setattr(run_mod, "ingest_stage", without_pelvis)
    result = process_trial(job, tmp_path, config, ["csv"], use_cache=False)
    stages = json.loads((tmp_path / job.session / "walk" / "summary.json").read_text())["stages"]
    assert list(stages) == list(STAGES)
    joints = stages["joints"]
    assert joints["status"] == "skipped" and joints["reason"]
    for later in ("planar", "signals", "dynamics", "muscles", "analysis"):
        assert stages[later] == {
            "status": "skipped",
            "reason": f"joints did not run ({joints['reason']})",
        }
    assert result.status == "partial"
    assert result.key_results["stages_run"] == "ingest;calibration"
    page = write_index(tmp_path, [result]).read_text()
    assert "ingest · calibration" in page


def test_the_stages_are_those_design_5_names():
    """Convention (DESIGN §5 names the stages a trial result lists, in data-flow order; the 3-D
    model, which reads only the joint centres, right after them, DESIGN §1)."""
    design = ("ingest", "calibration", "joints", "planar", "signals", "dynamics", "muscles")
    assert tuple(s for s in STAGES if s != "model_3d") == (*design, "analysis")
    assert STAGES.index("model_3d") == STAGES.index("joints") + 1


def test_a_full_run_lists_every_stage_and_a_static_trial_stays_ok(tmp_path):
    """Simulated session: the walk runs every stage; the static trial runs as far as
    kinematics, its signals and analysis, and lists dynamics and muscles as not applying,
    without being partial; its signals entry says q was differentiated at its own cutoff."""
    jobs = {j.trial_id: j for j in discover([SIM])}
    walk = process_trial(jobs["walk"], tmp_path, load_config(), ["csv"], use_cache=False)
    assert walk.status == "ok" and walk.key_results["stages_run"] == ";".join(STAGES)
    static = process_trial(jobs["walk_static"], tmp_path, load_config(), ["csv"], use_cache=False)
    stages = json.loads(
        (tmp_path / jobs["walk_static"].session / "walk_static" / "summary.json").read_text()
    )["stages"]
    assert list(stages) == list(STAGES) and static.status == "ok"
    assert stages["dynamics"]["applies"] is False and "static trial" in stages["dynamics"]["reason"]
    assert stages["signals"]["status"] == "ok" and stages["analysis"]["status"] == "ok"
    assert stages["signals"]["q"] == "at its own cutoff (static trial)"


def test_the_cutoff_is_decided_once_for_the_dynamics_and_kinematics_csv(tmp_path, monkeypatch):
    """Simulated walk (known truth not needed: a property of the data flow): the signals stage's
    entry names the cutoff, and the dynamics' filter record and kinematics.csv's derivatives
    carry that same cutoff; no residual analysis runs over q's nine columns (no second
    decision), and the rigid-link check's q is the one kinematics.csv gets."""
    from pipeline.stages import signals

    analysed_widths = []
    residual = signals.residual_analysis

    def spy(x, *args, **kwargs):
        analysed_widths.append(np.shape(x)[1])
        return residual(x, *args, **kwargs)

    monkeypatch.setattr(signals, "residual_analysis", spy)
    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    results = run_stages(job, Settings.from_config(load_config()), StageCache(None))
    entry = results.stages["signals"]
    assert entry["status"] == "ok" and entry["cutoff_source"].startswith("residual")
    assert results.stages["dynamics"]["filter"]["cutoff_hz"] == entry["cutoff_hz"]
    assert results.analysis.derivatives.cutoff_hz == entry["cutoff_hz"]
    assert results.analysis.derivatives.cutoff_source.startswith("signals stage")
    assert np.array_equal(results.analysis.derivatives.dx, results.signals.q_dynamics.dx)
    assert analysed_widths and 9 not in analysed_widths


def test_a_trial_without_dynamics_differentiates_q_at_its_own_cutoff():
    """Simulated walk with the dynamics ruled out (the reason given): no landmark motion is
    filtered; q gets the cutoff of its own residual analysis (Winter's method, run here on q
    directly), and the stage's record says so with the reason."""
    from pipeline.stages import signals
    from pipeline.stages.newton_euler import continuous_q
    from pipeline.stages.signal_stage import trial_signals

    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    results = run_stages(job, Settings.from_config(load_config()), StageCache(None))
    settings = load_settings().signals
    out = trial_signals(
        results.trial, results.kinematics, settings, per_signal=True, no_dynamics="no body mass"
    )
    assert out.motion is None and out.position is None and out.q_dynamics is None
    own = signals.residual_analysis(
        continuous_q(results.kinematics.q),
        results.trial.point_rate_hz,
        order=int(settings.order),
        fallback_hz=settings.fallback_cutoff_hz,
    )
    assert out.q.cutoff_hz == pytest.approx(own.cutoff_hz, rel=1e-12)
    assert out.q.cutoff_hz != pytest.approx(results.signals.position.cutoff_hz, rel=1e-3)
    assert out.summary()["q"] == "at its own cutoff (no body mass)"


def test_a_pelvis_bouncing_beyond_any_gait_is_unknown():
    """The simulated walk with its pelvis markers moved up and down by ±0.15 m once a second
    (a 0.3 m range within each stride, no net rise): no gait does that, so the task is unknown
    with the reason, not running or level walking."""
    trial = _sim_walk()
    bounce = 0.15 * np.sin(2 * np.pi * trial.time_s)
    markers = {
        name: track + (np.outer(bounce, trial.axes.vertical) if name in PELVIS else 0.0)
        for name, track in trial.markers.items()
    }
    task = trial_task(dataclasses.replace(trial, markers=markers))
    assert task.task == "unknown" and "within a stride" in task.evidence["reason"]


def test_a_walk_along_a_quarter_circle_is_turning():
    """The simulated walk bent onto a path turning 90° (every frame's markers rotated about
    the vertical through the lab origin by an angle growing 0 → 90° over the trial; known
    truth): the pelvis heading changes by about 90°, so turning; level walking unbent."""
    trial = _sim_walk()
    up = trial.axes.vertical
    angle = np.radians(90.0) * (trial.time_s - trial.time_s[0]) / np.ptp(trial.time_s)

    def rotated(track: np.ndarray) -> np.ndarray:
        along = np.outer(track @ up, up)
        flat = track - along
        cross = np.cross(up, flat)
        return along + flat * np.cos(angle)[:, None] + cross * np.sin(angle)[:, None]

    markers = {name: rotated(track) for name, track in trial.markers.items()}
    task = trial_task(dataclasses.replace(trial, markers=markers))
    assert task.task == "turning", task.evidence
    assert task.evidence["direction_change_deg"] == pytest.approx(90.0 * 0.9, abs=10.0)


def test_report_of_a_stair_trial_draws_no_level_walking_norms(tmp_path, monkeypatch):
    """The same walk with a stair task: the report's cycle figure has no normative corridor
    (the level-walking one has Schwartz 2008's, shaded) and its caption says why (METHODS §16,
    §18)."""
    import pipeline.stages.task
    from pipeline.report.plots import CORRIDOR_COLOUR

    (job,) = [j for j in discover([SIM]) if j.trial_id == "walk"]
    pages = {}
    for task in ("level walking", "stairs"):
        monkeypatch.setattr(pipeline.stages.task, "trial_task", lambda trial, t=task: Task(t))
        process_trial(job, tmp_path / task, load_config(), ["html"], use_cache=False)
        pages[task] = (tmp_path / task / job.session / "walk" / "report.html").read_text()
    assert "Grey: normative corridor" in pages["level walking"]
    assert "Grey: normative corridor" not in pages["stairs"]
    assert "No normative corridor: not level walking (stairs)" in pages["stairs"]
    shaded = {t: CORRIDOR_COLOUR in _svg(_cycle_figure(p)) for t, p in pages.items()}
    assert shaded == {"level walking": True, "stairs": False}
    assert "so the figure above shows none" in pages["stairs"]
    figure = {t: re.search(r'data-plot="cycles"', p) for t, p in pages.items()}
    assert all(figure.values())
    assert _cycle_figure(pages["stairs"]) != _cycle_figure(pages["level walking"])


def _svg(uri: str) -> str:
    """The SVG text of a data URI."""
    return base64.b64decode(uri.split(",", 1)[1]).decode("utf-8")


def _cycle_figure(page: str) -> str:
    """The data URI of the report's cycle figure."""
    return re.search(r'<img src="([^"]+)" alt="joint curves over the gait cycle"', page).group(1)


def test_quiet_standing_is_not_level_walking():
    """others/Res16bits.c3d is 1 s of quiet standing (its pelvis moves under 5 mm): its feet do
    not move, so it is not level walking but unknown, with the reason; the simulated walk's
    feet move by more than a step."""
    trial = load_trial(shared_path("btkdata", "others", "Res16bits.c3d"))
    task = trial_task(trial)
    assert task.task == "unknown" and task.evidence["reason"].startswith("standing")
    walk = trial_task(load_trial(SIM / "walk.c3d"))
    assert walk.task == LEVEL_WALKING and min(walk.evidence["foot_excursion_m"].values()) > 0.5
