"""The Python API (DESIGN §5, issue 19 item 5): ``pipeline.process`` and
``pipeline.process_session``, their documentation, and their tables against the CLI's files."""

from __future__ import annotations

import csv
import doctest
import inspect
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO, shared_path

import pipeline
import pipeline.api
from pipeline.cli import main
from pipeline.errors import ConfigError, TrialError

WALK = REPO / "sample_data" / "sim_normal" / "walk.c3d"
OPENSIM_MASS_KG = 72.6  # PROVENANCE.md of opensim_gait2354: the subject's mass in OpenSim's model


# --- documentation ----------------------------------------------------------------------------


def test_the_api_examples_run_as_doctests(monkeypatch) -> None:
    """Documentation check: every Examples section of pipeline/api.py runs from the repository
    root (the paths in the examples are relative to it) and prints what it shows."""
    monkeypatch.chdir(REPO)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    outcome = doctest.testmod(pipeline.api, optionflags=flags, verbose=False)
    assert outcome.attempted >= 20
    assert outcome.failed == 0


def _public_callables() -> dict[str, object]:
    """Every function and public method a user may call, by its dotted name."""
    found: dict[str, object] = {}
    for name in pipeline.__all__:
        value = getattr(pipeline, name)
        if inspect.isfunction(value):
            found[name] = value
        elif inspect.isclass(value) and value.__module__ == "pipeline.api":
            for attr, member in vars(value).items():
                if inspect.isfunction(member) and not attr.startswith("_"):
                    found[f"{name}.{attr}"] = member
    return found


def _documented_parameters(doc: str) -> dict[str, str]:
    """numpydoc ``Parameters`` section: parameter name → its type text."""
    lines = inspect.cleandoc(doc).splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line == "Parameters") + 2
    except StopIteration:
        return {}
    assert re.fullmatch(r"-+", lines[start - 1]), "a numpydoc underline follows 'Parameters'"
    found = {}
    for line in lines[start:]:
        if line and not line.startswith(" "):
            if line.endswith(("Returns", "Raises", "Examples", "Notes", "Yields", "See Also")):
                break
            name, _, kind = line.partition(" : ")
            found[name.strip()] = kind.strip()
    return found


def test_every_public_parameter_is_documented() -> None:
    """Documentation check: each parameter of each public function and method has an entry
    with a type in its numpydoc ``Parameters`` section, and the section names no parameter
    the signature lacks."""
    callables = _public_callables()
    assert {"process", "process_session", "ProcessedTrial.write"} <= set(callables)
    for name, function in callables.items():
        wanted = [p for p in inspect.signature(function).parameters if p != "self"]
        documented = _documented_parameters(function.__doc__ or "")
        assert list(documented) == wanted, name
        assert all(documented.values()), f"{name}: a parameter without its type"


def _readme_python_example() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Python\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)


def test_the_readme_python_example_runs(tmp_path, monkeypatch, capsys) -> None:
    """Documentation check: the README's Python example runs in a fresh folder holding the
    sample data, and writes the trial's folder where it says."""
    shutil.copytree(REPO / "sample_data", tmp_path / "sample_data")
    monkeypatch.chdir(tmp_path)
    exec(compile(_readme_python_example(), "README.md", "exec"), {})
    assert capsys.readouterr().out.startswith("ok\n")
    assert (tmp_path / "out" / "sim_normal" / "walk" / "kinematics.csv").is_file()


# --- the public face --------------------------------------------------------------------------


def test_import_pipeline_is_cheap_and_names_the_public_api() -> None:
    """Structural check: ``import pipeline`` imports no numpy (the batch imports the package in
    each worker), and every name of ``__all__`` is there on first use."""
    code = (
        "import sys, pipeline\n"
        "print('numpy' in sys.modules, 'pipeline.api' in sys.modules)\n"
        "print(all(getattr(pipeline, n) is not None for n in pipeline.__all__))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout
    assert out.split() == ["False", "False", "True"]
    assert set(pipeline.__all__) <= set(dir(pipeline))
    with pytest.raises(AttributeError, match="no attribute 'run_everything'"):
        pipeline.run_everything  # noqa: B018


# --- the tables are the CLI's files ------------------------------------------------------------


def _opensim_session(root: Path) -> Path:
    """A copy of the OpenSim gait2354 session with ``subject.toml`` giving its mass (the API
    gets it as ``subject=``); the folder keeps its name, so session and trial ids are equal."""
    source = shared_path("opensim_gait2354")
    session = root / source.name
    session.mkdir(parents=True)
    for file in source.iterdir():
        if file.suffix in (".trc", ".mot"):
            shutil.copy(file, session / file.name)
    (session / "subject.toml").write_text(f"mass_kg = {OPENSIM_MASS_KG}\n", encoding="utf-8")
    return session


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory) -> Path:
    """``gait run --outputs csv --no-cache`` over the sample session, the PiG FlatFoot-Full
    walk (with its static, found by the batch) and the OpenSim walk with its mass."""
    root = tmp_path_factory.mktemp("api_cli")
    opensim = _opensim_session(root / "data")
    pig = shared_path("btkdata", "PiG", "PiG_Motion-FlatFoot-Full.c3d")
    paths = [WALK.parent, pig, opensim / "subject01_walk1.trc"]
    out = root / "out"
    argv = ["run", *map(str, paths), "--out", str(out), "--outputs", "csv", "--no-cache"]
    assert main([*argv, "--jobs", "1"]) == 0
    return out


def _api_trials() -> dict[str, pipeline.ProcessedTrial]:
    pig = shared_path("btkdata", "PiG")
    return {
        "sim_normal/walk": pipeline.process(WALK),
        "PiG/PiG_Motion-FlatFoot-Full": pipeline.process(
            pig / "PiG_Motion-FlatFoot-Full.c3d", static=pig / "PiG_Calibration-FlatFoot-Full.c3d"
        ),
        "opensim_gait2354/subject01_walk1": pipeline.process(
            shared_path("opensim_gait2354", "subject01_walk1.trc"),
            subject={"mass_kg": OPENSIM_MASS_KG},
        ),
    }


def _assert_close(ours: object, theirs: object, where: str) -> None:
    """JSON values equal, numbers to a relative 1e-6."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        assert list(ours) == list(theirs), where
        for key in ours:
            _assert_close(ours[key], theirs[key], f"{where}.{key}")
    elif isinstance(ours, list) and isinstance(theirs, list):
        assert len(ours) == len(theirs), where
        for k, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            _assert_close(a, b, f"{where}[{k}]")
    elif isinstance(ours, float) or isinstance(theirs, float):
        assert math.isclose(ours, theirs, rel_tol=1e-6), where
    else:
        assert ours == theirs, where


def test_every_table_is_its_csv_file_of_the_cli_run(cli_run) -> None:
    """Cross-check against the command line (issue 19, must show): for the sample walk, the
    PiG FlatFoot-Full walk with its static and the OpenSim walk with its mass given as
    ``subject=``, each of ``result.tables`` is the CSV file of ``gait run`` of that name, read
    back: the same files, the same columns in the same order, the same rows, the same labels,
    numbers to a relative 1e-6 (the files hold 9 significant digits) and the same empty
    cells; ``result.summary`` is its summary.json, but for the source of the mass given to
    the API, which it names."""
    for name, result in _api_trials().items():
        folder = cli_run / name
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        if name.startswith("opensim"):  # given as subject= to the API, in subject.toml to gait
            assert summary["subject"]["mass_kg"]["source"] == "subject.toml"
            summary["subject"]["mass_kg"]["source"] = "given to pipeline.process"
        assert summary["status"] == result.status == "ok", name
        assert summary["stages"]["calibration"]["status"] == "ok", name
        _assert_close(result.summary, summary, name)
        files = sorted(p.stem for p in folder.glob("*.csv"))
        assert sorted(result.tables) == files, name
        for table, ours in result.tables.items():
            theirs = pd.read_csv(folder / f"{table}.csv")
            where = f"{name}/{table}.csv"
            assert ours.columns.tolist() == theirs.columns.tolist(), where
            assert ours.shape == theirs.shape, where
            for column in ours.columns:
                a, b = ours[column].to_numpy(), theirs[column].to_numpy()
                if a.dtype.kind in "fiu":
                    np.testing.assert_allclose(a, b, rtol=1e-6, atol=0, err_msg=f"{where}:{column}")
                else:
                    assert a.astype(str).tolist() == b.astype(str).tolist(), f"{where}:{column}"


def test_the_session_summary_table_is_the_cli_summary_csv(cli_run) -> None:
    """Cross-check against the command line: ``process_session(folder).tables["summary"]`` is
    the session's rows of the batch's OUT/summary.csv (every column, as text)."""
    session = pipeline.process_session(WALK.parent)
    with (cli_run / "summary.csv").open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["session"] == "sim_normal"]
    table = session.tables["summary"]
    assert table.columns.tolist() == list(rows[0])
    assert table.astype(str).to_dict("records") == rows
    assert [t.trial for t in session.trials] == ["walk", "walk_static"]


def test_write_writes_the_cli_files(cli_run, tmp_path) -> None:
    """Cross-check against the command line: ``result.write(out, outputs=["csv"])`` writes the
    same files, byte for byte, as ``gait run --outputs csv`` (summary.json bar the versions,
    equal in one process)."""
    folder = pipeline.process(WALK).write(tmp_path, outputs="csv")
    assert folder == tmp_path / "sim_normal" / "walk"
    theirs = cli_run / "sim_normal" / "walk"
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        p.name for p in theirs.iterdir() if not p.name.startswith(".")
    )
    for file in folder.glob("*.csv"):
        assert file.read_bytes() == (theirs / file.name).read_bytes(), file.name


# --- arguments and bad input ------------------------------------------------------------------


def test_subject_and_config_arguments_reach_the_stages(tmp_path) -> None:
    """Analytic check of the arguments' effect on the simulated walk: with the kinematics and
    the measured GRF fixed, the Newton–Euler joint moments are affine in the body mass (each
    segment's mass and inertia are fractions of it; Winter 2009), so the moments at 70, 75 and
    80 kg (given as a mapping, or as a subject.toml file) are equally spaced and differ; the
    configured cutoff is the one recorded."""
    fixed = {"signals": {"cutoff_hz": 6}}
    toml = tmp_path / "subject.toml"
    toml.write_text("mass_kg = 80.0\n", encoding="utf-8")
    trials = [pipeline.process(WALK, subject={"mass_kg": m}, config=fixed) for m in (70.0, 75.0)]
    trials.append(pipeline.process(WALK, subject=toml, config=fixed))
    assert trials[2].summary["subject"]["mass_kg"] == {"value": 80.0, "source": "subject.toml"}
    assert trials[0].summary["kinematics_derivatives"]["cutoff_hz"] == 6.0
    for column in ("r_hip_moment_Nm", "r_knee_moment_Nm", "l_ankle_moment_Nm"):
        m70, m75, m80 = (t.tables["dynamics"][column].to_numpy() for t in trials)
        scale = np.nanmax(np.abs(m75))
        np.testing.assert_allclose(m80 - m75, m75 - m70, rtol=0, atol=1e-6 * scale)
        assert np.nanmax(np.abs(m80 - m75)) > 1e-3 * scale, column


def test_bad_arguments_are_one_line_config_errors(tmp_path) -> None:
    """Bad input (DESIGN §6): each wrong argument raises ConfigError with one line naming it."""
    cases = [
        (lambda: pipeline.process(tmp_path / "nope.c3d"), "nope.c3d: no such file"),
        (lambda: pipeline.process(WALK.parent), "pipeline.process_session takes a session"),
        (lambda: pipeline.process(WALK, static=tmp_path / "s.c3d"), "given as static"),
        (lambda: pipeline.process(WALK, subject={"mass": 70}), "unknown subject key 'mass'"),
        (lambda: pipeline.process(WALK, subject={"mass_kg": "heavy"}), "subject: mass_kg ="),
        (lambda: pipeline.process(WALK, subject=42), "subject = 42: expected a mapping"),
        (lambda: pipeline.process(WALK, config={"signals": {"cutoff_hz": "x"}}), "cutoff_hz"),
        (lambda: pipeline.process_session(tmp_path), "no trial files"),
        (lambda: pipeline.process(WALK).write(tmp_path, outputs=["pdf"]), "unknown output pdf"),
    ]
    for call, words in cases:
        with pytest.raises(ConfigError) as err:
            call()
        assert words in str(err.value) and "\n" not in str(err.value)
        assert str(tmp_path / "gait-subject") not in str(err.value)


def test_a_trial_that_cannot_be_read_comes_back_failed(tmp_path) -> None:
    """Bad input (DESIGN §6): a truncated C3D does not raise; its result is ``failed`` with the
    cause, holds nothing, and in a session the other trials are processed and written."""
    session = tmp_path / "s1"
    session.mkdir()
    shutil.copy(WALK, session / "walk.c3d")
    (session / "walk02.c3d").write_bytes(WALK.read_bytes()[:3000])
    bad = pipeline.process(session / "walk02.c3d")
    assert bad.status == "failed" and bad.cause
    assert bad.tables == {} and bad.summary == {} and bad.stages == {}
    with pytest.raises(TrialError):
        bad.write(tmp_path / "out")
    both = pipeline.process_session(session)
    # the walk without its static trial: partial, the calibration skipped for that reason
    assert [(t.trial, t.status) for t in both.trials] == [("walk", "partial"), ("walk02", "failed")]
    assert both.trials[0].stages["calibration"]["reason"] == "no static trial in the session"
    assert both.write(tmp_path / "out", outputs=[]) == [tmp_path / "out" / "s1" / "walk"]


# --- subject values in memory; writing whole or not at all ------------------------------------

#: subject.toml keys of DESIGN §2 with plausible values unlike the sample walk's own (so each
#: one decides what it feeds: the dynamics' mass, the hip centres' leg lengths and ASIS width).
GIVEN_SUBJECT = {
    "mass_kg": 71.5,
    "leg_length_mm": {"left": 905.0, "right": 910.0},
    "asis_distance_mm": 240.0,
    "knee_width_mm": {"left": 104.0, "right": 106.0},
}


def _csv_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.csv"))}


def test_a_subject_mapping_is_passed_in_memory_as_subject_toml_would_be(
    tmp_path, monkeypatch
) -> None:
    """Cross-check of two routes in (DESIGN §2, §5): the sample walk with the subject values
    given as a mapping to ``pipeline.process`` and the same walk in a copy of its session with
    a ``subject.toml`` of those keys give byte-identical CSV files and the same summary.json
    but for each given value's source, which names the route ("given to pipeline.process"
    against "subject.toml"); the mapping reaches ingestion without a file written anywhere."""
    session = tmp_path / "data" / WALK.parent.name
    session.mkdir(parents=True)
    for file in WALK.parent.glob("*.c3d"):
        shutil.copy(file, session / file.name)
    lines = [
        f"{k} = {{ left = {v['left']}, right = {v['right']} }}"
        if isinstance(v, dict)
        else f"{k} = {v}"
        for k, v in GIVEN_SUBJECT.items()
    ]
    (session / "subject.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    from_toml = pipeline.process(session / WALK.name)

    def no_writing(*args, **kwargs):
        raise AssertionError("pipeline.process wrote a file for the subject values")

    with monkeypatch.context() as m:
        for name in ("mkdtemp", "mkstemp", "NamedTemporaryFile", "TemporaryDirectory"):
            m.setattr(f"tempfile.{name}", no_writing)
        for name in ("write_text", "write_bytes", "mkdir"):
            m.setattr(f"pathlib.Path.{name}", no_writing)
        given = pipeline.process(WALK, subject=GIVEN_SUBJECT)
    assert given.status == from_toml.status == "ok"

    ours, theirs = given.summary, from_toml.summary
    keys = {"mass_kg", "asis_distance_m"} | {
        f"{s}_{k}" for s in "rl" for k in ("leg_length_m", "knee_width_m")
    }
    for key in keys:
        assert ours["subject"][key]["source"] == "given to pipeline.process", key
        assert theirs["subject"][key]["source"] == "subject.toml", key
        assert ours["subject"][key]["value"] == theirs["subject"][key]["value"], key
        theirs["subject"][key]["source"] = "given to pipeline.process"
    assert ours["subject"]["mass_kg"]["value"] == GIVEN_SUBJECT["mass_kg"]
    assert ours == theirs

    a = _csv_bytes(given.write(tmp_path / "a", outputs="csv"))
    b = _csv_bytes(from_toml.write(tmp_path / "b", outputs="csv"))
    assert len(a) == 9 and a == b
    # and the values matter: without them the walk's tables are not these
    assert _csv_bytes(pipeline.process(WALK).write(tmp_path / "c", outputs="csv")) != a


def test_a_writer_failing_midway_leaves_no_partial_folder(tmp_path, monkeypatch) -> None:
    """Bad input (DESIGN §6: write into a temporary folder and rename): when a writer raises
    after the CSV files are written, ``write`` raises one line naming the trial and the cause,
    a trial folder that did not exist is not made, one that did is left as it was, and no
    temporary folder is left beside it; the session's ``write`` likewise."""
    result = pipeline.process(WALK)
    out = tmp_path / "out"
    trial_dir = out / "sim_normal" / "walk"

    def broken_writer(path, summary):
        raise RuntimeError("disk\nfull")

    monkeypatch.setattr("pipeline.report.write.write_summary", broken_writer)
    with pytest.raises(TrialError) as err:
        result.write(out, outputs="csv")
    assert str(err.value) == "walk.c3d: internal error: RuntimeError: disk full"
    assert not trial_dir.exists()
    assert list((out / "sim_normal").iterdir()) == []
    with pytest.raises(TrialError):
        pipeline.process_session(WALK.parent).write(out, outputs="csv")
    assert list((out / "sim_normal").iterdir()) == []

    monkeypatch.undo()
    result.write(out, outputs="csv")
    before = {p.name: p.read_bytes() for p in trial_dir.iterdir()}
    assert "summary.json" in before and len(before) == 10
    monkeypatch.setattr("pipeline.report.write.write_summary", broken_writer)
    with pytest.raises(TrialError):
        result.write(out, outputs="csv")
    assert {p.name: p.read_bytes() for p in trial_dir.iterdir()} == before
    assert [p.name for p in (out / "sim_normal").iterdir()] == ["walk"]


def test_an_output_folder_that_cannot_be_written_is_a_config_error(tmp_path) -> None:
    """Bad input (DESIGN §6: an output folder that cannot be written is a usage error): a file
    where the output folder should be gives one line naming the folder, and no traceback."""
    blocking = tmp_path / "out"
    blocking.write_text("not a folder\n", encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        pipeline.process(WALK).write(blocking, outputs="csv")
    assert "cannot write the output folder" in str(err.value) and str(blocking) in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "values",
    [["r", "l", "r", "r"], ["r", None, "l", "l"], [1, "l", 2.5, "r"], []],
)
def test_text_columns_are_what_pandas_infers(values):
    """Reference: pandas's own inference from the object array (``pd.DataFrame``): the
    tables' text columns, made from their distinct labels, have the same dtype and values, with
    a missing or non-text cell left to pandas."""
    import pandas as pd

    from pipeline.api import _labels_column

    column = np.array(values, dtype=object)
    ours = pd.DataFrame({"c": _labels_column(pd, column)})
    theirs = pd.DataFrame({"c": column})
    assert ours["c"].dtype == theirs["c"].dtype
    pd.testing.assert_frame_equal(ours, theirs)
