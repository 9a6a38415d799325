"""The package as a user gets it: a wheel built from this checkout, installed into a fresh
virtual environment outside the checkout, and run from another folder (DESIGN §5: ``pip install
.`` gives a working ``gait`` and API; issue 19 item 6 and its must-show; CI runs it in ``make
test``).

Kind of reference: the checkout itself. The installed copy runs the same code on the same data,
so it must write byte-for-byte the CSV files the source tree writes; a data file missing from
the wheel (a default, a marker set, a template) shows as a failed or different run, and the
wheel's file list is checked against the package folder directly.

The fresh environment gets no download of the dependencies: it is made by this interpreter's
``venv`` and the wheel is installed into it with ``--no-deps``; then a ``.pth`` file names this
interpreter's site-packages, where the dependencies are (``venv --system-site-packages`` would
show the base interpreter's, not the project environment's). A ``.pth`` line only extends
``sys.path``: the project environment's editable install of the checkout stays inactive there,
and the test checks that ``pipeline`` is imported from the new environment.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from conftest import REPO

TIMEOUT_S = 600
#: The files a build reads besides the package: the metadata, the readme, the licence files.
BUILD_FILES = ("pyproject.toml", "README.md")
LICENCE_FILES = ("LICEN[CS]E*", "NOTICE*")


def _run(command: list[str | Path], cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(
        [str(c) for c in command],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, f"{' '.join(map(str, command))}:\n{done.stdout}\n{done.stderr}"
    assert "Traceback" not in done.stderr, done.stderr
    return done.stdout


def _licence_files() -> list[Path]:
    return sorted({p for pattern in LICENCE_FILES for p in REPO.glob(pattern) if p.is_file()})


class Installed:
    """The wheel, the fresh environment it is installed in, and a user's folder outside the
    checkout holding a copy of sample_data/."""

    def __init__(self, root: Path) -> None:
        source = root / "source"
        source.mkdir()
        for path in [*(REPO / name for name in BUILD_FILES), *_licence_files()]:
            shutil.copy2(path, source / path.name)
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
        shutil.copytree(REPO / "pipeline", source / "pipeline", ignore=ignore)
        dist = root / "dist"
        _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", dist, source], root)
        (self.wheel,) = dist.glob("*.whl")

        self.venv = root / "venv"
        _run([sys.executable, "-m", "venv", self.venv], root)
        self.python = self.venv / "bin" / "python"
        # Without PYTHONPATH: a checkout on it (with a setuptools egg-info) reads to pip as the
        # package already installed, and the wheel would silently not be installed.
        clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        _run([self.python, "-m", "pip", "install", "--no-deps", "-q", self.wheel], root, clean)
        site = _run(
            [self.python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], root
        )
        ours = dict.fromkeys(sysconfig.get_path(key) for key in ("purelib", "platlib"))
        Path(site.strip(), "project_dependencies.pth").write_text("\n".join(ours) + "\n")

        self.folder = root / "user"
        shutil.copytree(REPO / "sample_data", self.folder / "sample_data")
        self.env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        self.env["MPLBACKEND"] = "Agg"


def test_the_top_level_configs_folder_holds_no_second_copy() -> None:
    """configs/ at the top of the repo, where the developers' guide sends a reader, points to
    the package data and holds no copy of it that could drift from the files the code reads."""
    assert sorted(p.name for p in (REPO / "configs").iterdir()) == ["README.md"]
    readme = (REPO / "configs" / "README.md").read_text()
    packaged = REPO / "pipeline" / "configs"
    assert (packaged / "default.toml").is_file() and "pipeline/configs/default.toml" in readme


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    return Installed(tmp_path_factory.mktemp("wheel"))


@pytest.mark.slow
def test_the_wheel_holds_every_file_of_the_package_and_the_licences(installed) -> None:
    """Every file under pipeline/ (code, defaults, marker sets, templates, py.typed, notices)
    and every licence file at the root is in the wheel."""
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    package = {
        p.relative_to(REPO).as_posix()
        for p in (REPO / "pipeline").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert {"pipeline/configs/default.toml", "pipeline/configs/markersets/pig.toml"} <= package
    assert package - names == set()
    licences = {n.rsplit("/", 1)[-1] for n in names if "/licenses/" in n}
    assert {p.name for p in _licence_files()} <= licences


@pytest.mark.slow
def test_the_installed_package_reads_its_own_files(installed) -> None:
    """``import pipeline`` in the new environment, from the user's folder, is the installed
    copy, and so are the defaults and marker sets it reads (importlib.resources); a user's own
    marker set is still named by a path relative to the working directory."""
    lab = installed.folder / "lab"
    lab.mkdir(exist_ok=True)
    pig = (REPO / "pipeline" / "configs" / "markersets" / "pig.toml").read_text()
    (lab / "our_set.toml").write_text(pig.replace('name = "pig"', 'name = "our_set"', 1))
    probe = (
        "import pipeline, pipeline.config as c, pipeline.model.markersets as m\n"
        "print(pipeline.__file__); print(c.DEFAULT_CONFIG); print(m.MARKERSET_DIR)\n"
        "print(','.join(m.available_markersets()))\n"
        "c.load_config({'ingest': {'markerset': 'lab/our_set.toml'}})\n"
        "print(m.load_markerset('lab/our_set.toml').name)"
    )
    lines = _run([installed.python, "-c", probe], installed.folder, installed.env).split()
    *paths, names, own = lines
    for path in paths:
        assert Path(path).resolve().is_relative_to(installed.venv.resolve()), path
        assert not Path(path).resolve().is_relative_to(REPO), path
    assert len(paths) == 3 and "pig" in names.split(",")
    assert own == "our_set"


@pytest.mark.slow
def test_gait_run_of_the_installed_wheel_writes_what_the_checkout_writes(installed) -> None:
    """``gait run sample_data`` from the user's folder with the installed command and every
    output (the report templates are package data too), then the checkout's CSV files only
    (``python -m pipeline`` on PYTHONPATH): the same CSV files, byte for byte."""
    out = {"wheel": installed.folder / "out_wheel", "checkout": installed.folder / "out_checkout"}
    gait = installed.venv / "bin" / "gait"
    run = ["run", "sample_data", "--no-cache", "--out"]
    _run([gait, *run, out["wheel"]], installed.folder, installed.env)
    checkout = installed.env | {"PYTHONPATH": str(REPO)}
    command = [sys.executable, "-m", "pipeline", *run, out["checkout"], "--outputs", "csv"]
    _run(command, installed.folder, checkout)
    for name in ("report.html", "recording.rrd", "kinematics.csv"):
        assert (out["wheel"] / "sim_normal" / "walk" / name).is_file(), name
    written = {k: sorted(p.relative_to(o) for p in o.rglob("*.csv")) for k, o in out.items()}
    assert written["wheel"] == written["checkout"]
    differ = [
        str(name)
        for name in written["wheel"]
        if (out["wheel"] / name).read_bytes() != (out["checkout"] / name).read_bytes()
    ]
    assert differ == []


def readme_python_example() -> str | None:
    """The first ```python block of README.md, or None when it has none."""
    found = re.search(r"^```python\n(.*?)^```", (REPO / "README.md").read_text(), re.M | re.S)
    return found.group(1) if found else None


@pytest.mark.slow
def test_the_readme_python_example_runs_with_the_installed_wheel(installed) -> None:
    """The README's Python example, run by the new environment's interpreter in the user's
    folder (paths in it relative to a folder holding sample_data/)."""
    example = readme_python_example()
    if example is None:
        pytest.skip("README.md has no ```python block: the Python API's example (issue 19 item 5)")
    script = installed.folder / "readme_example.py"
    script.write_text(example)
    _run([installed.python, script], installed.folder, installed.env)
