"""The batch at scale: crash and hang isolation, kill and rerun, reruns without recomputation,
a Dask LocalCluster writing the same files as a local run, and the whole shared corpus."""

from __future__ import annotations

import csv
import faulthandler
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, shared_path

from pipeline.batch import workers
from pipeline.batch.batch import run_batch, source_digest
from pipeline.batch.run import TrialResult
from pipeline.batch.sessions import TrialJob, discover
from pipeline.batch.threads import MATH_THREAD_VARS
from pipeline.batch.workers import run_local
from pipeline.cli import main
from pipeline.config import load_config

GAIT = [sys.executable, "-m", "pipeline"]


def misbehaving_task(job: TrialJob, out: Path, *settings) -> TrialResult:
    """A stand-in for process_trial whose behaviour is named by the trial: it segfaults, hangs
    after creating its temporary folder, raises, or succeeds."""
    name = job.path.stem
    if name == "crash":
        os.kill(os.getpid(), signal.SIGSEGV)
    if name == "hang":
        (out / job.session / f".{name}.partial-x").mkdir(parents=True)
        time.sleep(60)
    return TrialResult(job.session, name, str(job.path), "ok", key_results={"pid": os.getpid()})


def test_a_crash_and_a_hang_fail_only_their_own_trial(tmp_path) -> None:
    session = tmp_path / "s1"
    session.mkdir()
    names = ["ok1", "crash", "ok2", "hang", "ok3", "ok4"]
    jobs = {i: TrialJob(session / f"{n}.c3d", session, None, False) for i, n in enumerate(names)}
    settings = (tmp_path / "out", {}, [], False, False)
    start = time.monotonic()
    results: dict[int, TrialResult] = {}
    run_local(jobs, tmp_path / "out", settings, 2, 1.5, results.__setitem__, misbehaving_task)
    assert time.monotonic() - start < 15
    by_name = {names[i]: r for i, r in results.items()}
    assert sorted(by_name) == sorted(names)
    assert by_name["crash"].status == "failed" and "SIGSEGV" in by_name["crash"].cause
    assert by_name["hang"].status == "failed"
    assert by_name["hang"].cause.startswith("timed out after 1.5 s")
    assert all(by_name[n].status == "ok" for n in ("ok1", "ok2", "ok3", "ok4"))
    # the killed worker's temporary folder is gone
    assert not list((tmp_path / "out" / "s1").iterdir())


def test_a_worker_is_replaced_after_its_share_of_trials(tmp_path, monkeypatch) -> None:
    """One job, a worker replaced every 2 trials: 5 trials run on 3 processes in turn, each
    trial once."""
    monkeypatch.setattr("pipeline.batch.workers.TRIALS_PER_WORKER", 2)
    session = tmp_path / "s1"
    session.mkdir()
    jobs = {i: TrialJob(session / f"ok{i}.c3d", session, None, False) for i in range(5)}
    results: dict[int, TrialResult] = {}
    settings = (tmp_path / "out", {}, [], False, False)
    run_local(jobs, tmp_path / "out", settings, 1, 10.0, results.__setitem__, misbehaving_task)
    assert sorted(results) == list(range(5))
    pids = [results[i].key_results["pid"] for i in range(5)]
    assert pids[0] == pids[1] != pids[2] == pids[3] != pids[4]
    assert len(set(pids)) == 3 and os.getpid() not in pids


def _walk_session(tmp_path: Path, n: int) -> Path:
    """A session of ``n`` copies of the simulated walk with its static trial."""
    session = tmp_path / "lab" / "sim"
    session.mkdir(parents=True)
    sim = REPO / "sample_data" / "sim_normal"
    shutil.copy(sim / "walk_static.c3d", session / "walk_static.c3d")
    for k in range(n):
        shutil.copy(sim / "walk.c3d", session / f"walk{k:02d}.c3d")
    return session


def _stamps(out: Path) -> dict[str, tuple[int, int]]:
    """Inode and mtime of each trial's summary.json: a recomputed trial gets new ones."""
    return {
        f"{p.parent.parent.name}/{p.parent.name}": (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in out.glob("*/*/summary.json")
    }


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_killed_batch_leaves_no_partial_folder_and_rerun_completes_the_rest(tmp_path, sig) -> None:
    session = _walk_session(tmp_path, 12)
    out = tmp_path / "out"
    command = [*GAIT, "run", str(session), "--out", str(out), "--jobs", "1", "--outputs", "csv"]
    sources = source_digest()
    batch = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _stamps(out) and time.monotonic() < deadline:
        time.sleep(0.05)
    batch.send_signal(sig)
    stdout, stderr = batch.communicate(timeout=30)
    assert batch.returncode == 130, stdout + stderr
    assert "interrupted" in stdout
    assert not list(out.glob("*/.*partial*")), "a partial trial folder was left"
    assert not (out / ".gait.lock").exists(), "the interrupted batch released its lock"
    before = _stamps(out)
    assert 1 <= len(before) < 13

    rerun = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    after = _stamps(out)
    assert len(after) == 13
    if source_digest() != sources:  # someone edited the package meanwhile (not in CI)
        pytest.skip("the package's sources changed during the test: all trials rightly rerun")
    assert {t: after[t] for t in before} == before, "a finished trial was recomputed"
    assert f"{len(before)} of 13 trials finished earlier" in rerun.stderr
    assert rerun.stderr.count("] ok") + rerun.stderr.count("] partial") == 13 - len(before)


def test_rerun_recomputes_only_the_trials_whose_inputs_changed(tmp_path) -> None:
    lab = tmp_path / "lab"
    for name in ("a", "b"):
        (lab / name).mkdir(parents=True)
        shutil.copy(
            shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"), lab / name / "t.c3d"
        )
    out = tmp_path / "out"
    jobs, config = discover([lab]), load_config()
    first = run_batch(jobs, out, config, 2, [], ingest_only=True)
    stamps = _stamps(out)
    (lab / "b" / "subject.toml").write_text("mass_kg = 60.0\n")
    second = run_batch(jobs, out, config, 2, [], ingest_only=True)
    assert [r.status for r in first] == [r.status for r in second] == ["ok", "ok"]
    again = _stamps(out)
    assert again["a/t"] == stamps["a/t"]
    assert again["b/t"] != stamps["b/t"]
    config["events"]["threshold_N"] += 1.0  # a setting the trials depend on
    run_batch(jobs, out, config, 2, [], ingest_only=True)
    third = _stamps(out)
    assert third["a/t"] != again["a/t"] and third["b/t"] != again["b/t"]


def test_a_lone_trial_is_forked_from_the_batch_and_still_isolated(tmp_path) -> None:
    """A batch of one trial forks its worker from the batch process (no fork server): a crash
    still fails only the trial, and its files and finished record are those a worker of a
    larger batch writes."""
    session = tmp_path / "s1"
    session.mkdir()
    results: dict[int, TrialResult] = {}
    crash = {0: TrialJob(session / "crash.c3d", session, None, False)}
    settings = (tmp_path / "out", {}, [], False, False)
    handler_was_on = faulthandler.is_enabled()  # the forked worker would print its traceback
    faulthandler.disable()
    try:
        run_local(crash, tmp_path / "out", settings, 2, 30.0, results.__setitem__, misbehaving_task)
    finally:
        if handler_was_on:
            faulthandler.enable()
    assert results[0].status == "failed" and "SIGSEGV" in results[0].cause

    session = _walk_session(tmp_path, 2)
    jobs, config = discover([session]), load_config()
    walk, other = [j for j in jobs if not j.is_static]
    pooled = run_batch([walk, other], tmp_path / "pooled", config, 2, ["csv"])
    (alone,) = run_batch([walk], tmp_path / "alone", config, 2, ["csv"])
    assert alone.status == pooled[0].status and alone.status in ("ok", "partial")
    assert alone.key_results == pooled[0].key_results
    folder = Path(walk.session) / walk.trial_id
    names = sorted(p.name for p in (tmp_path / "alone" / folder).iterdir())
    assert names == sorted(p.name for p in (tmp_path / "pooled" / folder).iterdir())
    assert ".finished.json" in names
    for name in names:
        if name.endswith(".csv"):
            assert (tmp_path / "alone" / folder / name).read_bytes() == (
                tmp_path / "pooled" / folder / name
            ).read_bytes()
    assert run_batch([walk], tmp_path / "alone", config, 2, ["csv"]) == [alone]  # not rerun


def test_copies_of_one_file_are_each_their_own_trial(tmp_path) -> None:
    """Identical files share their content, not their name: the stage cache must not hand one
    copy's trial (its name, its file) to the other."""
    import json

    session = _walk_session(tmp_path, 2)
    results = run_batch(discover([session]), tmp_path / "out", load_config(), 1, [], True, True)
    assert [r.status for r in results] == ["ok"] * 3
    for name in ("walk00", "walk01"):
        summary = json.loads((tmp_path / "out" / "sim" / name / "summary.json").read_text())
        assert summary["trial"] == name
        assert [i["file"] for i in summary["inputs"]] == [f"{name}.c3d"]


def test_whole_shared_corpus_finishes_names_each_failure_and_exits_1(tmp_path, capsys) -> None:
    data = shared_path()
    out = tmp_path / "out"
    status = main(["run", str(data), "--out", str(out), "--jobs", "2", "--outputs", "csv"])
    assert status == 1
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(discover([data]))
    failed = {Path(r["file"]).name: r["cause"] for r in rows if r["status"] == "failed"}
    assert "unsupported byte order" in failed.pop("Eb015si.c3d")  # SGI byte order (README)
    assert not failed, failed
    printed = capsys.readouterr().out
    assert "  failed: Eb015si.c3d: cannot read C3D" in printed
    assert not [p for p in out.rglob(".*partial*")]
    for r in rows:
        assert (out / r["session"] / r["trial"] / "summary.json").exists() == (
            r["status"] != "failed"
        )


def test_dask_local_cluster_writes_the_same_files_as_a_local_run(tmp_path) -> None:
    from distributed import LocalCluster

    lab = tmp_path / "lab"
    shutil.copytree(REPO / "sample_data" / "sim_normal", lab / "sim_normal")
    shutil.copy(shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"), lab / "pig.c3d")
    jobs, config = discover([lab]), load_config()
    local = run_batch(jobs, tmp_path / "local", config, 2, ["csv"])
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = run_batch(
            jobs, tmp_path / "dask", config, 2, ["csv"], scheduler=cluster.scheduler_address
        )
    assert [r.status for r in remote] == [r.status for r in local]
    assert {r.status for r in local} <= {"ok", "partial"}
    names = sorted(p.relative_to(tmp_path / "local") for p in (tmp_path / "local").rglob("*.csv"))
    assert len(names) > 10
    assert names == sorted(
        p.relative_to(tmp_path / "dask") for p in (tmp_path / "dask").rglob("*.csv")
    )
    for name in names:
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes()


def test_dask_workers_that_may_have_children_isolate_each_trial(tmp_path) -> None:
    """Non-daemonic Dask workers run each trial in a child process as a local batch does: the
    crash fails its trial at its first run (Dask retries nothing, its worker never died), the
    hang times out, the others pass; a daemonic worker would hang on the second forever."""
    import dask
    from distributed import Client, LocalCluster

    from pipeline.batch.distributed import run_on_cluster

    session = tmp_path / "s1"
    session.mkdir()
    names = ["ok1", "crash", "hang", "ok2"]
    jobs = {i: TrialJob(session / f"{n}.c3d", session, None, False) for i, n in enumerate(names)}
    settings = (tmp_path / "out", {}, [], False, False)
    results: dict[int, TrialResult] = {}
    with (
        dask.config.set({"distributed.worker.daemon": False}),
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
    ):
        start = time.monotonic()
        run_on_cluster(
            jobs,
            dict.fromkeys(jobs, ""),
            settings,
            cluster.scheduler_address,
            results.__setitem__,
            timeout_s=2.0,
            task=misbehaving_task,
        )
        elapsed = time.monotonic() - start
        with Client(cluster) as client:
            worker_pids = set(client.run(os.getpid).values())
    by_name = {names[i]: r for i, r in results.items()}
    assert by_name["crash"].status == "failed" and "SIGSEGV" in by_name["crash"].cause
    assert by_name["hang"].status == "failed"
    assert by_name["hang"].cause.startswith("timed out after 2 s")
    assert by_name["ok1"].status == by_name["ok2"].status == "ok"
    # each ran in a process of its own, not in a Dask worker
    assert not {by_name[n].key_results["pid"] for n in ("ok1", "ok2")} & worker_pids
    assert elapsed < 40
    assert not list((tmp_path / "out" / "s1").iterdir())  # the hung trial's folder is gone


def test_csv_only_trial_imports_no_report_library(tmp_path) -> None:
    """A CSV-only run of a whole trial (every stage, muscles included) never imports pandas,
    matplotlib, Rerun, OpenCV or jinja2: they belong to the outputs that draw (issue 8, item 5)."""
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from pipeline.config import load_config\n"
        "from pipeline.batch.run import process_trial\n"
        "from pipeline.batch.sessions import discover\n"
        f"(job,) = [j for j in discover([Path({str(REPO / 'sample_data' / 'sim_normal')!r})])"
        " if j.trial_id == 'walk']\n"
        f"result = process_trial(job, Path({str(tmp_path)!r}), load_config(), ['csv'], False)\n"
        "heavy = ('pandas', 'matplotlib', 'rerun', 'cv2', 'jinja2', 'dask')\n"
        "print(result.status, sorted(m for m in heavy if m in sys.modules), file=sys.stderr)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.stderr.strip().splitlines()[-1] == "ok []", run.stderr


def test_start_up_imports_no_heavy_module() -> None:
    """``gait --help`` and the batch's own modules leave plotting, Rerun, video, pandas and
    scipy.signal to the stages that use them."""
    code = (
        "import sys\n"
        "import pipeline.batch.batch, pipeline.batch.distributed\n"
        "from pipeline.cli import main\n"
        "try:\n    main(['run', '--help'])\n"
        "except SystemExit:\n    pass\n"
        "heavy = ('matplotlib', 'rerun', 'cv2', 'scipy.signal', 'pandas', 'dask', 'jinja2')\n"
        "print(sorted(m for m in heavy if m in sys.modules), file=sys.stderr)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "--scheduler ADDRESS" in run.stdout and "--timeout SECONDS" in run.stdout
    assert run.stderr.strip().splitlines()[-1] == "[]", run.stderr


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="counts threads in /proc (Linux)")
def test_fork_server_preload_starts_no_thread() -> None:
    """Everything a fork server imports before it forks workers (the stages and the writers of
    every output, one math thread as in a batch) leaves the process with its main thread only:
    a forked worker would have none of the others."""
    code = (
        "import importlib, os, sys\n"
        "from pipeline.batch.workers import OUTPUT_PRELOAD, WORKER_PRELOAD\n"
        "for name in [*WORKER_PRELOAD, *(m for ms in OUTPUT_PRELOAD.values() for m in ms)]:\n"
        "    importlib.import_module(name)\n"
        "print(len(os.listdir(f'/proc/{os.getpid()}/task')), file=sys.stderr)\n"
    )
    env = {**os.environ, **dict.fromkeys(MATH_THREAD_VARS, "1")}
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert run.stderr.strip().splitlines()[-1] == "1", run.stderr


def test_a_sessions_static_is_ingested_and_calibrated_once(tmp_path, monkeypatch) -> None:
    """Behaviour (issue 23 target 3), counted: the walks of one session processed one after
    another (as a worker or ``process_session`` does) share one calibration of their static
    trial, ingested for it once, and every walk is still calibrated on it; a changed static file is
    calibrated again. Simulated sessions (sample_data), calls counted on the stage functions."""
    import pipeline
    from pipeline.stages import calibration, ingest

    session = tmp_path / "sim"
    session.mkdir()
    walk = REPO / "sample_data" / "sim_normal" / "walk.c3d"
    for k in range(3):
        shutil.copy(walk, session / f"walk{k}.c3d")
    shutil.copy(walk.with_name("walk_static.c3d"), session / "walk_static.c3d")
    calls = {"calibrate": 0, "static ingestions": 0}

    def counted_calibrate(*args, **kwargs):
        calls["calibrate"] += 1
        return real_calibrate(*args, **kwargs)

    def counted_load(path, *args, **kwargs):
        calls["static ingestions"] += bool(kwargs.get("is_static"))
        return real_load(path, *args, **kwargs)

    real_calibrate, real_load = calibration.calibrate, ingest.load_trial
    monkeypatch.setattr(calibration, "calibrate", counted_calibrate)
    monkeypatch.setattr(ingest, "load_trial", counted_load)
    trials = pipeline.process_session(session).trials
    assert len(trials) == 4
    # one ingestion for the calibration, one as the session's static trial itself
    assert calls == {"calibrate": 1, "static ingestions": 2}
    for t in trials:
        assert t.stages["calibration"] == {"status": "ok", "reason": "static trial walk_static.c3d"}

    shutil.copy(REPO / "sample_data" / "sim_noisy" / "walk_static.c3d", session / "walk_static.c3d")
    pipeline.process(session / "walk0.c3d")
    assert calls == {"calibrate": 2, "static ingestions": 3}


def test_a_small_batch_starts_no_worker_it_cannot_use(tmp_path, monkeypatch) -> None:
    """Behaviour (issue 23 target 3): a one-session batch of two trials under many ``--jobs``
    starts two workers, not one per job (each worker's start is paid for nothing); counted by
    the processes that ran the trials."""
    session = tmp_path / "s1"
    session.mkdir()
    jobs = {i: TrialJob(session / f"ok{i}.c3d", session, None, False) for i in range(2)}
    settings = (tmp_path / "out", {}, [], False, False)
    results: dict[int, TrialResult] = {}
    started: list[int] = []
    real_worker = workers._Worker

    def counted(*args, **kwargs):
        worker = real_worker(*args, **kwargs)
        started.append(worker.process.pid)
        return worker

    monkeypatch.setattr(workers, "_Worker", counted)
    run_local(jobs, tmp_path / "out", settings, 8, 30.0, results.__setitem__, misbehaving_task)
    assert [r.status for r in results.values()] == ["ok", "ok"]
    assert len(started) == 2
    assert {r.key_results["pid"] for r in results.values()} <= set(started)
