"""Finding trials: session folders, static trials and the files of a trial (DESIGN §2)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from difflib import SequenceMatcher
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError

if TYPE_CHECKING:
    from ..model.subject import GivenSubject

_STATIC_WORDS = re.compile(r"static|calib|(?<![a-z])cal(?![a-z])", re.IGNORECASE)
TRIAL_SUFFIXES = (".c3d", ".trc")


@dataclass(frozen=True)
class TrialJob:
    """One trial to process: its file, its session folder, and that session's static trial;
    ``subject``: values given in memory in place of the session's ``subject.toml`` (DESIGN §5)."""

    path: Path
    session_dir: Path
    static: Path | None
    is_static: bool
    subject: GivenSubject | None = None

    @property
    def session(self) -> str:
        return self.session_dir.name

    @property
    def trial_id(self) -> str:
        return self.path.stem


def is_static_name(name: str) -> bool:
    """A static calibration trial by its name: 'static', 'calib', or 'cal' as a separate word."""
    return bool(_STATIC_WORDS.search(Path(name).stem))


def _static_from_toml(session_dir: Path) -> str | None:
    toml = session_dir / "subject.toml"
    if not toml.exists():
        return None
    import tomllib

    try:
        with toml.open("rb") as f:
            value = tomllib.load(f).get("static")
    except tomllib.TOMLDecodeError:
        return None  # reported when the subject values are read
    return str(value) if value else None


def session_trials(session_dir: Path) -> list[TrialJob]:
    """Every motion trial and the static trial of a session folder, in name order."""
    files = sorted(
        p for p in session_dir.iterdir() if p.is_file() and p.suffix.lower() in TRIAL_SUFFIXES
    )
    named = _static_from_toml(session_dir)
    statics = [p for p in files if (p.name == named if named else is_static_name(p.name))]
    return [TrialJob(p, session_dir, _pair_static(p, statics), p in statics) for p in files]


def _pair_static(trial: Path, statics: list[Path]) -> Path | None:
    """The static trial of a session whose name is most like the trial's (a folder may hold the
    statics of several subjects, as btkdata/PiG does); a static trial is its own static."""
    if trial in statics or len(statics) < 2:
        return trial if trial in statics else (statics[0] if statics else None)

    def core(p: Path) -> str:
        return _STATIC_WORDS.sub("", p.stem.lower())

    return max(statics, key=lambda s: SequenceMatcher(None, core(trial), core(s)).ratio())


def discover(paths: list[Path]) -> list[TrialJob]:
    """The trials named by the command line: session folders (searched recursively for folders
    that hold trials) or single trial files (whose folder gives the session context). A path
    that does not exist, or a folder without trial files, raises ConfigError (DESIGN §6)."""
    jobs: list[TrialJob] = []
    for path in paths:
        if not path.exists():
            raise ConfigError(f"{path}: no such file or folder")
        if path.is_file():
            if path.suffix.lower() not in TRIAL_SUFFIXES:
                raise ConfigError(f"{path}: not a trial file (.c3d or .trc)")
            context = {j.path: j for j in session_trials(path.parent)}
            jobs.append(
                context[path] if path in context else TrialJob(path, path.parent, None, False)
            )
            continue
        folders = sorted({p.parent for p in path.rglob("*") if p.suffix.lower() in TRIAL_SUFFIXES})
        found = [job for folder in folders for job in session_trials(folder)]
        if not found:
            raise ConfigError(
                f"{path}: no trial files in this folder or below (a trial file is a motion "
                "capture recording: a .c3d or .trc file)"
            )
        jobs.extend(found)
    return jobs
