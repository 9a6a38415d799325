"""``make bench``: stage times, scaling, memory, report outputs, start-up and batch throughput.

The first table holds issue 23's targets, each measured beside its reference in the same run
(OpenSim 4.6's planar IK + ID through ``bench/opensim_ik_id.py``, the bare ezc3d read, ``--jobs
1``) with the target and whether it holds. Every figure is a measurement on this machine,
written to ``bench/results.md``; none is asserted in a test. Times are medians of several runs
after one warm-up (in-process figures) or of a few whole processes. Simulated trials come from
:mod:`pipeline.simulation` (100 Hz markers, plates at 1 kHz; 4 plates) and are made once into
``out/bench/`` (the simulation, not the pipeline, takes most of the first ``make bench``).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import time
import tracemalloc
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.cli import MATH_THREAD_VARS

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
WORK = REPO / "out" / "bench"
GAIT = [sys.executable, "-m", "pipeline"]
CADENCE_STEPS_MIN = 110.0
# The issue asks for 10 s, 60 s and 10 min; 30 s adds a point to the scaling fit. (The 10-min
# walk reads back since the trial writer keeps its events within a parameter's 255.)
SIMULATED_S = (10, 30, 60, 600)
N_PLATES = 4
REAL_TRIALS = [
    ("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d"),
    ("btkdata", "PiG", "PiG_Motion3_FF.c3d"),
    ("ezc3d_testfiles", "Qualisys.c3d"),
]
# (module, function) of each stage as run_stages calls it; timed by wrapping the function.
STAGES = [
    ("ingest", "pipeline.stages.ingest", "load_trial"),
    ("calibration", "pipeline.stages.calibration", "calibrate"),
    ("joints", "pipeline.stages.joints", "joint_centres"),
    ("model_3d", "pipeline.stages.model_3d", "model_3d"),
    ("planar", "pipeline.stages.planar", "planar_kinematics"),
    ("signals", "pipeline.stages.signal_stage", "trial_signals"),
    ("dynamics", "pipeline.stages.dynamics", "trial_dynamics"),
    ("kinetics_3d", "pipeline.stages.newton_euler_3d", "trial_kinetics_3d"),
    ("muscles", "pipeline.stages.muscles", "muscle_forces"),
]


def machine_reference_ms() -> tuple[float, float]:
    """CPU time (ms, best of 3) of two fixed workloads, the interpreter's speed (5·10⁶ Python
    additions) and memory traffic (20 copies of a 20 MB array): the speed of this shared
    machine varies from hour to hour, and every other figure moves with these two."""
    import numpy as np

    def python_loop() -> None:
        total = 0
        for i in range(5_000_000):
            total += i

    block = np.ones(2_500_000)

    def copies() -> None:
        for _ in range(20):
            block.copy()

    return tuple(  # type: ignore[return-value]
        1e3 * min(_cpu_s(fn) for _ in range(3)) for fn in (python_loop, copies)
    )


def _cpu_s(fn: Callable[[], object]) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    """Median CPU time of ``fn`` (s) after one warm-up: CPU, not wall time, so that other work
    on a shared machine does not count."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return statistics.median(times)


# ---------------------------------------------------------------------------------------------
# Ingestion per shared file (every file of the corpus)
# ---------------------------------------------------------------------------------------------


def ingest_table(repeats: int) -> list[str]:
    import ezc3d

    from pipeline.config import load_settings
    from pipeline.errors import TrialError
    from pipeline.stages.ingest import load_trial

    config = load_settings()
    rows = [
        "| file | frames | ezc3d read (ms) | ingest (ms) | ratio | result |",
        "|---|---:|---:|---:|---:|---|",
    ]
    files = sorted(p for p in SHARED.rglob("*") if p.suffix.lower() in (".c3d", ".trc"))
    for path in files:
        rel = path.relative_to(SHARED)
        try:
            trial = load_trial(path, config)
        except TrialError as err:
            rows.append(f"| {rel} | | | | | fails: {err.cause[:60]} |")
            continue
        bare = (
            1e3 * _median_s(lambda p=path: ezc3d.c3d(str(p)), repeats)
            if path.suffix.lower() == ".c3d"
            else float("nan")
        )
        full = 1e3 * _median_s(lambda p=path: load_trial(p, config), repeats)
        rows.append(
            f"| {rel} | {trial.n_frames} | {bare:.1f} | {full:.1f} | {full / bare:.1f} | ok |"
        )
    return rows


# ---------------------------------------------------------------------------------------------
# Simulated trials
# ---------------------------------------------------------------------------------------------


def simulated_session(seconds: int) -> Path:
    """A simulated session (walk + static) of about ``seconds`` of walking, made once per
    version of the simulation code (a stamp of its sources' hash sits beside the files)."""
    import hashlib

    from pipeline.simulation.cli import simulate_command

    sources = sorted((Path(__file__).parents[1] / "pipeline" / "simulation").glob("*.py"))
    version = hashlib.sha256(b"".join(f.read_bytes() for f in sources)).hexdigest()
    folder = WORK / f"sim_{seconds}s"
    stamp = folder / "simulation.sha256"
    if not stamp.exists() or stamp.read_text() != version:
        strides = max(3, round(seconds * CADENCE_STEPS_MIN / 120.0))
        shutil.rmtree(folder, ignore_errors=True)
        simulate_command(
            folder, strides=strides, cadence=CADENCE_STEPS_MIN, n_plates=N_PLATES, seed=1
        )
        stamp.write_text(version)
    return folder


# ---------------------------------------------------------------------------------------------
# Stage times in process
# ---------------------------------------------------------------------------------------------


@contextmanager
def timed_stages(trial_path: Path, into: dict[str, float]) -> Iterator[None]:
    """Time each stage function while run_stages calls it (the static trial's ingestion is
    counted with its calibration)."""
    import importlib

    originals = []
    for stage, module_name, name in STAGES:
        module = importlib.import_module(module_name)
        original = getattr(module, name)

        def wrapper(*args, _f=original, _stage=stage, **kwargs):
            start = time.process_time()
            try:
                return _f(*args, **kwargs)
            finally:
                is_static = _stage == "ingest" and Path(args[0]) != trial_path
                key = "calibration" if is_static else _stage
                into[key] = into.get(key, 0.0) + time.process_time() - start

        setattr(module, name, wrapper)
        originals.append((module, name, original))
    try:
        yield
    finally:
        for module, name, original in originals:
            setattr(module, name, original)


def stage_row(label: str, path: Path, repeats: int) -> tuple[list[str], int, float]:
    """One table row of stage times (ms) for the trial at ``path``; also its frames and the
    ingest→dynamics time in seconds."""
    import ezc3d

    from pipeline.batch.cache import StageCache
    from pipeline.batch.run import run_stages
    from pipeline.batch.sessions import discover
    from pipeline.config import load_settings

    config = load_settings()
    job = next(j for j in discover([path.parent]) if j.path == path)
    runs: list[dict[str, float]] = []
    for _ in range(repeats + 1):
        times: dict[str, float] = {}
        with timed_stages(path, times):
            results = run_stages(job, config, StageCache(None))
        runs.append(times)
    runs = runs[1:]  # the first run warms up
    median = {s: statistics.median(r.get(s, 0.0) for r in runs) for s, _, _ in STAGES}
    total = sum(median.values())
    own = total - median["calibration"] - median["muscles"]  # ingest → dynamics
    bare = _median_s(lambda: ezc3d.c3d(str(path)), repeats)
    tracemalloc.start()
    run_stages(job, config, StageCache(None))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    size = path.stat().st_size
    trial = results.trial
    cells = [f"{1e3 * median[s]:.1f}" for s, _, _ in STAGES]
    row = (
        f"| {label} | {trial.n_frames} | {len(trial.plates)} | {1e3 * bare:.1f} | "
        + " | ".join(cells)
        + f" | {1e6 * median['dynamics'] / trial.n_frames:.1f}"
        + f" | {1e3 * own:.1f} | {own / bare:.2f} | {peak / 2**20:.1f} | {size / 2**20:.1f} |"
        + f" {peak / size:.1f} | {results.status} |"
    )
    return [row], trial.n_frames, own


def stage_tables(repeats: int, simulated: list[tuple[int, Path]]) -> list[str]:
    from pipeline.errors import TrialError

    head = " | ".join(f"{s} (ms)" for s, _, _ in STAGES)
    lines = [
        "| trial | frames | plates | bare ezc3d read (ms) | " + head + " | dynamics per 1000 "
        "frames (ms) | ingest→dynamics without static (ms) | ÷ ezc3d read | peak traced memory "
        "(MiB) | file (MiB) | peak ÷ file | status |",
        "|---|" + "---:|" * (9 + len(STAGES)) + "---|",
    ]
    for parts in REAL_TRIALS:
        path = SHARED.joinpath(*parts)
        if path.exists():
            rows, _, _ = stage_row(parts[-1], path, repeats)
            lines += rows
    points = []
    for seconds, folder in simulated:
        label = f"simulated {seconds} s"
        try:
            rows, frames, own = stage_row(
                label, folder / "walk.c3d", max(1, repeats // (1 + seconds // 60))
            )
        except TrialError as err:
            lines.append(f"| {label} | fails: {err.cause} |")
            continue
        lines += rows
        points.append((frames, own))
    if len(points) >= 2:
        xs = [math.log(f) for f, _ in points]
        ys = [math.log(t) for _, t in points]
        mx, my = statistics.fmean(xs), statistics.fmean(ys)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum(
            (x - mx) ** 2 for x in xs
        )
        lines += [
            "",
            f"Scaling: ingest→dynamics time ∝ frames^{slope:.2f} over the simulated trials "
            f"({', '.join(str(f) for f, _ in points)} frames; least-squares slope of log time "
            "on log frames).",
        ]
    return lines


# ---------------------------------------------------------------------------------------------
# Report outputs per trial
# ---------------------------------------------------------------------------------------------


def report_lines(trials: list[tuple[str, Path]], repeats: int) -> list[str]:
    """Time and size of each output writer on computed stage results (issue 7).

    "first" is the wall time of the first call in this process (imports, figure set-up);
    "warm" the median CPU time of later calls. Each call also writes summary.json (the shared
    report data are computed every time), so the csv row is the floor under the others.
    """
    from pipeline.batch.cache import StageCache
    from pipeline.batch.run import run_stages
    from pipeline.batch.sessions import discover
    from pipeline.config import OUTPUTS, load_settings
    from pipeline.report.write import write_outputs

    config = load_settings()
    rows = [
        "| trial | frames | output | first call (s) | warm (CPU ms) | files (kB) |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for label, path in trials:
        job = next(j for j in discover([path.parent]) if j.path == path)
        results = run_stages(job, config, StageCache(None))
        for output in OUTPUTS:
            folder = WORK / "outputs" / path.stem / output

            def write(folder: Path = folder, output: str = output, results=results) -> None:
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir(parents=True)
                write_outputs(folder, results, [output])

            start = time.perf_counter()
            write()
            first = time.perf_counter() - start
            warm = _median_s(write, repeats)
            size = sum(
                f.stat().st_size
                for f in folder.rglob("*")
                if f.is_file() and f.name != "summary.json"
            )
            rows.append(
                f"| {label} | {results.trial.n_frames} | {output} | {first:.2f} | "
                f"{1e3 * warm:.0f} | {size / 1e3:.0f} |"
            )
    return rows


# ---------------------------------------------------------------------------------------------
# Whole processes
# ---------------------------------------------------------------------------------------------


def _process_s(command: list[str], repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time (s) of ``command`` as a whole process, the CPU of
    the process and of every descendant it or its children waited for."""
    import resource

    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(command, check=False, capture_output=True)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return statistics.median(walls), statistics.median(cpus)


#: What a one-trial CSV-only run imports (its floor: the batch process imports them and forks
#: the trial's worker from itself, see pipeline.batch.batch).
CSV_RUN_IMPORTS = (
    "pipeline.batch.batch, pipeline.stages.ingest, pipeline.stages.calibration, "
    "pipeline.stages.joints, pipeline.stages.model_3d, pipeline.stages.planar, "
    "pipeline.stages.signal_stage, "
    "pipeline.stages.dynamics, pipeline.stages.muscles, pipeline.report.write, "
    "pipeline.report.summary, pipeline.report.tables, ezc3d"
)


def startup_lines(trial: Path, repeats: int) -> list[str]:
    out = WORK / "startup_out"
    help_wall, help_cpu = _process_s([*GAIT, "--help"], repeats)
    run = [*GAIT, "run", str(trial), "--out", str(out), "--outputs", "csv", "--no-cache"]
    run_wall, run_cpu = _process_s(run, repeats)
    imports_wall, imports_cpu = _process_s([sys.executable, "-c", f"import {CSV_RUN_IMPORTS}"], 3)
    scipy_wall, scipy_cpu = _process_s([sys.executable, "-c", "import scipy.signal"], 3)
    return [
        f"- `gait --help` as a whole process: {1e3 * help_wall:.0f} ms wall, "
        f"{1e3 * help_cpu:.0f} ms CPU",
        f"- one-trial CSV-only `gait run` ({trial.parent.name}/{trial.name}, no cache) as a whole"
        f" process: {run_wall:.2f} s wall, {run_cpu:.2f} s CPU (its worker forked from the batch "
        "process)",
        f"- its imports alone (`python -c 'import …'` of the modules such a run loads): "
        f"{imports_wall:.2f} s wall, {imports_cpu:.2f} s CPU; of which `import scipy.signal` "
        f"(it imports scipy.stats, interpolate, optimize, linalg): {scipy_wall:.2f} s wall, "
        f"{scipy_cpu:.2f} s CPU",
    ]


def batch_lines(source: Path, counts: list[int], n_jobs: int) -> tuple[list[str], float]:
    """Throughput of batches of copies of one simulated 10-s trial, cold stage cache: CSV only,
    every output but the video, and every output (the default ``[report] outputs``); also the
    seconds per trial per core of the last batch with every output (issue 23 target 3: with the
    default sizes the largest, its workers' start spread over the most trials)."""
    lines = [
        "| trials | jobs | outputs | wall (s) | s per trial per core | peak RSS batch process "
        "(MiB) | peak RSS largest worker (MiB) | exit |",
        "|---:|---:|---|---:|---:|---:|---:|---|",
    ]
    from pipeline.config import load_config

    every = load_config()["report"]["outputs"]
    per_trial = math.nan
    for n in counts:
        session = WORK / f"batch_{n}" / "sim"
        if not session.exists():
            session.mkdir(parents=True)
            shutil.copy(source.parent / "walk_static.c3d", session / "walk_static.c3d")
            for k in range(n - 1):
                shutil.copy(source, session / f"walk{k:04d}.c3d")
        for outputs in ("csv", "csv,html,rrd,opensim", ",".join(every)):
            out = WORK / f"batch_{n}_out"
            shutil.rmtree(out, ignore_errors=True)
            command = [*GAIT, "run", str(session), "--out", str(out), "--jobs", str(n_jobs)]
            start = time.perf_counter()
            returncode, parent, worker = _run_watching_memory([*command, "--outputs", outputs])
            wall = time.perf_counter() - start
            lines.append(
                f"| {n} | {n_jobs} | {outputs} | {wall:.1f} | {wall * n_jobs / n:.2f} | "
                f"{parent:.0f} | {worker:.0f} | {returncode} |"
            )
            per_trial = wall * n_jobs / n
    return lines, per_trial


def _run_watching_memory(command: list[str]) -> tuple[int, float, float]:
    """Run ``command``; return its exit status and the peak resident sets (MiB) seen, sampled
    every 0.1 s, of the process itself and of the largest of its descendants (the workers)."""
    import psutil

    process = psutil.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = worker = 0.0
    while process.poll() is None:
        try:
            parent = max(parent, process.memory_info().rss / 2**20)
            for child in process.children(recursive=True):
                worker = max(worker, child.memory_info().rss / 2**20)
        except psutil.Error:  # a worker ended between listing and reading
            pass
        time.sleep(0.1)
    return process.returncode, parent, worker


# ---------------------------------------------------------------------------------------------
# The targets of issue 23, side by side in this run
# ---------------------------------------------------------------------------------------------


def _verdict(ratio: float, target: float) -> str:
    return "holds" if ratio <= target else "misses"


def _opensim_trial() -> Path:
    """OpenSim's subject01 walk with its static, in a session folder of its own with the
    subject's mass and height from OpenSim's scale setup (72.6 kg, 1.803 m), as the tests take
    them."""
    folder = WORK / "opensim" / "subject01"
    if not folder.exists():
        shutil.copytree(SHARED / "opensim_gait2354", folder)
        (folder / "subject.toml").write_text("mass_kg = 72.6\nheight_m = 1.803\n")
    return folder / "subject01_walk1.trc"


def _process_cpu_s(path: Path, repeats: int, config: dict | None = None) -> float:
    """Median CPU time (s) of ``pipeline.process`` of ``path`` through every stage to its tables,
    the session's static ingested and calibrated every time (the once-per-session memory of
    :data:`pipeline.batch.run.LAST_STATIC` emptied before each run)."""
    import pipeline
    from pipeline.batch.run import LAST_STATIC

    def once() -> None:
        LAST_STATIC.clear()
        assert pipeline.process(path, config=config).tables

    return _median_s(once, repeats)


def opensim_ik_id_s(repeats: int) -> tuple[float, float]:
    """Median CPU and wall time (s) of OpenSim 4.6's planar IK + ID (``bench/opensim_ik_id.py``,
    model loading included, import excluded), each run in a process of its own."""
    import json

    runs = []
    for _ in range(repeats):
        done = subprocess.run(
            [sys.executable, "-m", "bench.opensim_ik_id"],
            capture_output=True,
            text=True,
            check=True,
            cwd=REPO,
        )
        runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return (
        statistics.median(r["cpu_s"] for r in runs),
        statistics.median(r["wall_s"] for r in runs),
    )


def _bare_read_s(path: Path, repeats: int) -> float:
    """Median CPU time (s) of ezc3d's read of the whole file: points and analogs, no plate
    extraction."""
    import ezc3d

    return _median_s(lambda: ezc3d.c3d(str(path), extract_forceplat_data=False), repeats)


def target_lines(repeats: int, simulated: list[tuple[int, Path]]) -> list[str]:
    """The rows of issue 23's targets, each with its target and whether it holds."""
    import pipeline
    from pipeline.batch.run import LAST_STATIC

    rows = ["| target | measured | target | verdict |", "|---|---|---|---|"]
    try:
        trial = _opensim_trial()
        ours = _process_cpu_s(trial, repeats)
        osim_cpu, osim_wall = opensim_ik_id_s(max(3, repeats // 2))
        rows.append(
            f"| 1. `pipeline.process` of OpenSim's subject01 walk, every stage to its tables, "
            f"static included ÷ OpenSim 4.6 gait10dof18musc IK + ID | {1e3 * ours:.0f} ms ÷ "
            f"{1e3 * osim_cpu:.0f} ms CPU ({1e3 * osim_wall:.0f} ms wall) = {ours / osim_cpu:.2f}"
            f" | ≤ 0.1 | {_verdict(ours / osim_cpu, 0.1)} |"
        )
    except (subprocess.CalledProcessError, ImportError) as err:
        rows.append(f"| 1. OpenSim IK + ID | not measured: {err} | ≤ 0.1 | |")

    off = {"muscles": {"enabled": False}}
    per_frame = []
    for seconds, folder in simulated:
        path = folder / "walk.c3d"
        n = max(1, repeats // (1 + seconds // 60))
        frames = _frames(path)
        ours = _process_cpu_s(path, n, off)
        per_frame.append((seconds, frames, ours))
        if seconds != simulated[-1][0]:
            continue
        bare = _bare_read_s(path, n)
        rows.append(
            f"| 2. {seconds}-s simulated walk, `pipeline.process` with `[muscles] enabled = "
            f"false`, its tables made, ÷ bare ezc3d read | {ours:.2f} s ÷ {bare:.2f} s CPU = "
            f"{ours / bare:.2f} | "
            f"≤ 1.5 | {_verdict(ours / bare, 1.5)} |"
        )
        with_muscles = _process_cpu_s(path, n)
        rows.append(
            f"| 2. the muscle stage of that walk (process with it − without) | "
            f"{with_muscles - ours:.2f} s CPU | (own row) | |"
        )
        LAST_STATIC.clear()
        tracemalloc.start()
        processed = pipeline.process(path, config=off)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        assert processed.tables
        with_tables = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        del processed
        size = path.stat().st_size
        rows.append(
            f"| 2. peak traced memory of that `pipeline.process` ÷ the file (numpy and Python "
            f"allocations; ezc3d's own arrays are not traced) | {peak / 2**20:.0f} MiB ÷ "
            f"{size / 2**20:.0f} MiB = {peak / size:.1f}; with its tables made "
            f"{with_tables / 2**20:.0f} MiB = {with_tables / size:.1f} | ≤ 3 | "
            f"{_verdict(peak / size, 3)} |"
        )
    if len(per_frame) >= 2:
        us = [1e6 * t / f for _, f, t in per_frame]
        cells = ", ".join(f"{s} s: {u:.0f} µs" for (s, _, _), u in zip(per_frame, us, strict=True))
        spread = us[-1] / us[0]
        rows.append(
            f"| 2. CPU per frame (static included) | {cells}; longest ÷ shortest {spread:.2f} | "
            "linear (per-frame time flat or falling) | "
            f"{'holds' if spread <= 1.1 else 'misses'} |"
        )
    return rows


def _frames(path: Path) -> int:
    from pipeline.io.c3d import read_c3d

    return read_c3d(path).points.shape[0]


def batch_target_rows(folder: Path) -> list[str]:
    """Target 3's rows: the static calibrations a session's walks made, the default ``--jobs``
    against ``--jobs 1`` on a one-session run (wall time, median of three, side by side)."""
    import pipeline
    from pipeline.stages import calibration

    session = WORK / "static_once" / "sim"
    if not session.exists():
        session.mkdir(parents=True)
        shutil.copy(folder / "walk_static.c3d", session / "walk_static.c3d")
        for k in range(5):
            shutil.copy(folder / "walk.c3d", session / f"walk{k}.c3d")
    calls = []
    real = calibration.calibrate

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    calibration.calibrate = counted
    try:
        processed = pipeline.process_session(session)
    finally:
        calibration.calibrate = real
    rows = [
        f"| 3. static calibrations of a session of {len(processed.trials)} trials "
        f"(`process_session`; a batch worker does the same) | {len(calls)} | 1 | "
        f"{'holds' if len(calls) == 1 else 'misses'} |"
    ]
    out = WORK / "jobs_out"
    walls: dict[str, list[float]] = {"default": [], "1": []}
    for _ in range(3):
        for jobs in walls:
            shutil.rmtree(out, ignore_errors=True)
            command = [*GAIT, "run", str(folder), "--out", str(out), "--no-cache"]
            start = time.perf_counter()
            extra = [] if jobs == "default" else ["--jobs", jobs]
            subprocess.run([*command, *extra], check=False, capture_output=True)
            walls[jobs].append(time.perf_counter() - start)
    ratio = statistics.median(walls["default"]) / statistics.median(walls["1"])
    rows.append(
        f"| 3. one-session run (`gait run {folder.name}`, every output), default `--jobs` "
        f"({os.cpu_count()}) ÷ `--jobs 1`, wall | {statistics.median(walls['default']):.2f} s "
        f"÷ {statistics.median(walls['1']):.2f} s = {ratio:.2f} | ≤ 1.05 | "
        f"{_verdict(ratio, 1.05)} |"
    )
    return rows


def whole_process_rows() -> list[str]:
    """Target 4 (no target): a one-trial CSV-only ``gait run`` of OpenSim's subject01 walk as a
    whole process beside OpenSim's IK + ID as a whole process (its import included)."""
    out = WORK / "whole_out"
    ours_wall, ours_cpu = _process_s(
        [*GAIT, "run", str(_opensim_trial()), "--out", str(out), "--outputs", "csv", "--no-cache"],
        3,
    )
    osim_wall, osim_cpu = _process_s([sys.executable, "-m", "bench.opensim_ik_id"], 3)
    return [
        f"| 4. whole process: `gait run` of the subject01 walk, CSV only ÷ OpenSim's IK + ID "
        f"script | {ours_cpu:.2f} s ÷ {osim_cpu:.2f} s CPU ({ours_wall:.2f} s ÷ {osim_wall:.2f}"
        f" s wall) = {ours_cpu / osim_cpu:.2f} | (none) | |"
    ]


def _real_report_trials() -> list[tuple[str, Path]]:
    path = SHARED.joinpath(*REAL_TRIALS[0])
    return [(REAL_TRIALS[0][-1], path)] if path.exists() else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results.md")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, nargs="+", default=[20, 200], help="batch sizes")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--longest", type=int, default=600, help="longest simulated trial (s)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    for var in MATH_THREAD_VARS:  # before numpy loads: one math thread, as in a batch worker
        os.environ.setdefault(var, "1")
    if not SHARED.exists():
        raise SystemExit(f"bench needs the shared data at {SHARED}")
    WORK.mkdir(parents=True, exist_ok=True)
    simulated = [(s, simulated_session(s)) for s in SIMULATED_S if s <= args.longest]
    ten_s = simulated[0][1] / "walk.c3d"
    load_before = os.getloadavg()[0]
    reference_before = machine_reference_ms()
    batches, per_trial = batch_lines(ten_s, args.batch, args.jobs)
    targets = [
        *target_lines(args.repeats, simulated),
        f"| 3. warm batch, every output, {args.batch[-1]} copies of the 10-s trial, {args.jobs} "
        f"jobs: wall × jobs ÷ trials | {per_trial:.2f} s per trial per core | ≤ 0.5 | "
        f"{_verdict(per_trial, 0.5)} |",
        *batch_target_rows(ten_s.parent),
        *whole_process_rows(),
    ]
    sections = [
        "## Issue 23 targets, side by side in this run",
        "",
        "CPU times unless marked wall; every pair measured in this run, so their ratio holds "
        "when the machine's speed (above) moves. The batch rows are wall times of whole "
        "processes, which other work on the machine lengthens.",
        "",
        *targets,
        "",
        "## Stage times in process (median CPU ms), bare ezc3d read beside, peak memory",
        "",
        "CPU times (this process, one math thread as in a batch worker), with the stage cache "
        "off. Calibration includes ingesting the session's static trial. Peak memory is what "
        "tracemalloc saw allocated (numpy arrays included) during one ingest→dynamics run, "
        "beside the size of the file.",
        "",
        *stage_tables(args.repeats, simulated),
        "",
        "## Report outputs per trial",
        "",
        *report_lines(
            [("simulated 10 s", ten_s), *_real_report_trials()], max(1, args.repeats // 2)
        ),
        "",
        "## Start-up",
        "",
        *startup_lines(ten_s, 3),
        "",
        "## Batch throughput",
        "",
        "Copies of the simulated 10-s trial (plus its static) in one session, `gait run` as a "
        "whole process with a cold stage cache (so every trial is computed). Memory is flat in "
        "batch size when the peaks of the larger batch match the smaller's.",
        "",
        *batches,
        "",
        "## Ingestion per shared file (median of runs, ms)",
        "",
        *ingest_table(args.repeats),
    ]
    lines = [
        "# Benchmarks",
        "",
        f"Measured by `make bench` on this machine ({args.jobs} jobs for batches); never "
        f"asserted in tests. Load average (1 min) before and after: {load_before:.1f} and "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: other work on the machine slows "
        "every figure, CPU times too (shared caches), so compare ratios within one run.",
        "",
        "Machine speed, CPU time of two fixed workloads (5·10⁶ Python additions / 20 copies "
        "of a 20 MB array): {:.0f} / {:.0f} ms before the run, {:.0f} / {:.0f} ms after "
        "(figures of runs at different speeds compare in proportion).".format(
            *reference_before, *machine_reference_ms()
        ),
        "",
        *sections,
    ]
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
