"""Fuzzing the batch with damaged C3D files: every mutant gives a result or a clean one-line error.

Mutants are made from the shared C3D files by a seeded generator (the same mutants on every run):
bytes flipped in the header, the parameter section or the data; the file truncated inside each
of them; a parameter block cut out; header counts (points, analog samples, first and last frame,
data start) and parameter values or dimensions set to extreme values. Each mutant is one trial
of a batch run on the batch's own worker processes, so a reader that crashes or hangs fails only
that trial; none may: the header and parameter checks (pipeline/io/c3d_check.py) refuse the
fields that make ezc3d crash or hang before it parses the file (issue 18 item 5), and the
isolation stays as the backstop. CI runs 500 mutants through ingestion; ``make fuzz`` runs many
more through every stage (``GAIT_FUZZ_MUTANTS``, ``GAIT_FUZZ_SEED``, ``GAIT_FUZZ_STAGES=all``),
and ``GAIT_FUZZ_OUTPUTS=csv,html,…`` writes those outputs of every mutant too (none by default:
the writers then see what every stage made of a damaged file).

C3D layout (c3d.org, "The C3D File Format User Guide", Motion Lab Systems 2008): 512-byte
blocks; header word 1 holds the first parameter block, words 2–5 the number of points, analog
measurements per frame, first and last frame, word 9 the first data block; the parameter section
starts with 4 bytes (number of blocks at byte 3, processor type at byte 4: 84 Intel, 85 DEC,
86 MIPS) followed by group and parameter records.
"""

from __future__ import annotations

import os
import random
import resource
import struct
import time
from pathlib import Path

from conftest import shared_path

from pipeline.batch.run import TrialResult, process_trial
from pipeline.batch.sessions import TrialJob
from pipeline.batch.workers import run_local
from pipeline.config import load_config

N_MUTANTS = int(os.environ.get("GAIT_FUZZ_MUTANTS", "500"))
SEED = int(os.environ.get("GAIT_FUZZ_SEED", "20261213"))
ALL_STAGES = os.environ.get("GAIT_FUZZ_STAGES", "ingest") == "all"
OUTPUTS = [name for name in os.environ.get("GAIT_FUZZ_OUTPUTS", "").split(",") if name]
TIMEOUT_S = 5.0  # these files ingest in well under 1 s; a loaded machine is slower
WORKER_MEMORY_BYTES = 4 << 30  # a mutant claiming a huge size fails alone instead of the machine

SOURCES = [
    ("ezc3d_testfiles", "FP_Type3.c3d"),
    ("c3d_org_samples", "sample_10", "TYPE-2.C3D"),
    ("c3d_org_samples", "sample_10", "TYPE-3.c3d"),
    ("btkdata", "PiG", "PiG_Calibration3_FF.c3d"),
    ("btkdata", "others", "shd01.c3d"),
    ("c3d_org_samples", "sample_01", "Eb015pr.c3d"),  # DEC floats
    ("c3d_org_samples", "sample_03", "gait-pig.c3d"),
    ("btkdata", "others", "parameterOverflow.c3d"),
    ("c3d_org_samples", "sample_00", "MotionAnalysisCorporation_Walk1.c3d"),
    ("ezc3d_testfiles", "FP_Type1.c3d"),
]
EXTREMES_16 = (0, 1, 2, 0x7FFF, 0x8000, 0xFFFF)
# Internal errors this fuzz found in other modules, each reported to the module's owner: the
# batch survives them (the trial fails alone, in one line), but the cause is not in the user's
# terms yet. Remove an entry when it is fixed; any other internal error fails the test.
KNOWN_INTERNAL_ERRORS: dict[str, str] = {}


class C3DLayout:
    """Where the header, the parameter records and the data lie in one C3D file's bytes."""

    def __init__(self, data: bytes) -> None:
        self.param_start = max(0, (data[0] - 1) * 512)
        self.big_endian = len(data) > self.param_start + 3 and data[self.param_start + 3] == 86
        self.data_start = max(self.param_start + 512, (self.word(data, 8) - 1) * 512)
        self.records = self._parameter_records(data)

    def word(self, data: bytes, index: int) -> int:
        """The unsigned 16-bit header word ``index`` (0-based)."""
        return struct.unpack_from(">H" if self.big_endian else "<H", data, 2 * index)[0]

    def _parameter_records(self, data: bytes) -> list[tuple[int, int, int]]:
        """(type byte position, dimension count position, first data byte) per parameter."""
        records, pos, order = [], self.param_start + 4, ">h" if self.big_endian else "<h"
        while pos + 4 < min(len(data), self.data_start):
            n_chars, group = abs(struct.unpack_from("b", data, pos)[0]), data[pos + 1]
            if n_chars == 0:
                break
            offset_pos = pos + 2 + n_chars
            if offset_pos + 4 > len(data):
                break
            step = struct.unpack_from(order, data, offset_pos)[0]
            if group < 128:  # a parameter (groups have negative ids)
                n_dims = data[offset_pos + 3]
                records.append((offset_pos + 2, offset_pos + 3, offset_pos + 4 + n_dims))
            if step <= 0:
                break
            pos = offset_pos + step
        return records


def mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    """One mutant of a C3D file's bytes and a short name of what was done."""
    layout = C3DLayout(data)
    buf = bytearray(data)
    sections = {
        "header": (0, 512),
        "parameters": (layout.param_start, layout.data_start),
        "data": (layout.data_start, len(data)),
    }
    kind = rng.choice(["flip", "truncate", "cut_block", "header_count", "param_value", "flip"])
    where = rng.choice(list(sections))
    lo, hi = sections[where]
    hi = max(lo + 1, min(hi, len(data)))
    if kind == "flip":
        for _ in range(rng.randint(1, 16)):
            buf[min(rng.randrange(lo, hi), len(buf) - 1)] ^= rng.randint(1, 255)
        return f"flip {where}", bytes(buf)
    if kind == "truncate":
        return f"truncate {where}", bytes(buf[: rng.randrange(lo, hi)])
    if kind == "cut_block":
        block = rng.randrange(layout.param_start, max(layout.param_start + 1, layout.data_start))
        block -= block % 512
        return "cut parameter block", bytes(buf[:block] + buf[block + 512 :])
    order = ">H" if layout.big_endian else "<H"
    if kind == "header_count":
        index = rng.choice([1, 2, 3, 4, 8, 9])  # points, analogs, first, last, data block, …
        value = rng.choice([*EXTREMES_16, layout.word(data, index) * 2 % 0x10000])
        struct.pack_into(order, buf, 2 * index, value)
        if rng.random() < 0.3:
            buf[0] = rng.choice([0, 1, 2, 255])  # first parameter block
        return f"header word {index + 1} = {value}", bytes(buf)
    if not layout.records:
        return "truncate header", bytes(buf[: rng.randrange(0, 512)])
    type_pos, dims_pos, first = rng.choice(layout.records)
    target = rng.choice(["type", "dims", "value"])
    if target == "type":
        buf[type_pos] = rng.choice([0, 3, 0x7F, 0xFE, 0xFC, 0x80])
    elif target == "dims":
        buf[dims_pos] = rng.choice([0, 1, 7, 255])
    elif first + 2 <= len(buf):
        struct.pack_into(order, buf, first, rng.choice(EXTREMES_16))
    return f"parameter {target}", bytes(buf)


def make_mutants(folder: Path, n: int, seed: int) -> list[TrialJob]:
    """``n`` mutants of the shared files in ``folder`` (one session folder per source file)."""
    rng = random.Random(seed)
    sources = [shared_path(*parts) for parts in SOURCES]
    contents = [p.read_bytes() for p in sources]
    jobs = []
    for k in range(n):
        i = rng.randrange(len(sources))
        what, mutant = mutate(contents[i], rng)
        session = folder / sources[i].stem
        session.mkdir(parents=True, exist_ok=True)
        path = session / f"m{k:05d}_{what.replace(' ', '_').replace('=', '')}.c3d"
        path.write_bytes(mutant)
        jobs.append(TrialJob(path, session, None, False))
    return jobs


def trial_with_memory_cap(job: TrialJob, *settings) -> TrialResult:
    """process_trial with the worker's address space capped."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft > WORKER_MEMORY_BYTES:
        resource.setrlimit(resource.RLIMIT_AS, (WORKER_MEMORY_BYTES, hard))
    return process_trial(job, *settings)


def test_mutants_are_deterministic(tmp_path) -> None:
    a = make_mutants(tmp_path / "a", 20, SEED)
    b = make_mutants(tmp_path / "b", 20, SEED)
    assert [j.path.name for j in a] == [j.path.name for j in b]
    assert all(x.path.read_bytes() == y.path.read_bytes() for x, y in zip(a, b, strict=True))
    originals = {p.stem: p.read_bytes() for p in (shared_path(*s) for s in SOURCES)}
    assert all(j.path.read_bytes() != originals[j.session] for j in a)


def test_every_mutant_gives_a_result_or_a_clean_one_line_error(tmp_path) -> None:
    jobs = make_mutants(tmp_path / "mutants", N_MUTANTS, SEED)
    out = tmp_path / "out"
    settings = (out, load_config(), OUTPUTS, False, not ALL_STAGES)
    start = time.monotonic()
    results: dict[int, TrialResult] = {}
    run_local(
        dict(enumerate(jobs)),
        out,
        settings,
        2,
        TIMEOUT_S,
        results.__setitem__,
        trial_with_memory_cap,
    )
    elapsed = time.monotonic() - start
    assert sorted(results) == list(range(len(jobs)))
    tally: dict[str, int] = {}
    unclean, native = [], []
    for i, r in results.items():
        assert r.status in ("ok", "partial", "failed")
        kind = r.status
        if r.status == "failed":
            assert r.cause and "\n" not in r.cause, (jobs[i].path.name, r.cause)
            name = f"{jobs[i].path.parent.name}/{jobs[i].path.name}"
            if "crashed its worker" in r.cause:
                kind = "crashed"
                native.append(f"{name}: {r.cause}")
            elif r.cause.startswith("timed out"):
                kind = "timed out"
                native.append(f"{name}: {r.cause}")
            elif r.cause.startswith("internal error"):
                known = [k for k in KNOWN_INTERNAL_ERRORS if k in r.cause]
                kind = f"known bug: {known[0]}" if known else "unclean"
                if not known:
                    unclean.append(f"{name}: {r.cause}")
        tally[kind] = tally.get(kind, 0) + 1
    print(f"{len(jobs)} mutants in {elapsed:.1f} s: {tally}")
    assert not list(out.rglob(".*partial*"))
    assert not unclean, "\n".join(unclean)
    assert not native, "parses the checks should have refused:\n" + "\n".join(native)
