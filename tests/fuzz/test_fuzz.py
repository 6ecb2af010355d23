"""Every fuzz target, deterministically (tests/fuzz/README.md): each runs a fixed number of
libFuzzer executions from a fixed seed over its committed corpus and regressions, and must find
nothing; each committed regression input runs once on its own and must pass (a crash found once
stays fixed); each seed still is the real, valid input it stands for (so the corpus keeps reaching
the decoders' depths). A target that cannot be built or run fails the test (no skip): make test
needs clang and its runtime, and atheris (bash .ci/bootstrap.sh installs them)."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.fuzz import seeds
from tests.fuzz.targets import BUILD, TARGETS, Target, run_bounded, run_inputs

REGRESSIONS = [(t.name, p) for t in TARGETS.values() for p in t.inputs("regressions")]


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    return tmp_path


@pytest.mark.parametrize("name", list(TARGETS))
def test_bounded_run_finds_nothing(name: str, work: Path) -> None:
    t: Target = TARGETS[name]
    assert t.inputs("corpus"), f"{name}: no committed corpus in {t.corpus}"
    r = run_bounded(t, work)
    assert r.returncode == 0 and not r.crashes, f"{name}: the bounded run failed ({r.returncode}), finds {r.crashes}:\n{r.tail()}"
    assert r.stat("number_of_executed_units") == t.runs, r.tail()
    assert not list(t.corpus.glob("crash-*")) and not list(t.regressions.glob("crash-*"))


@pytest.mark.parametrize("name,runs", [("cpg_import", 5000), ("sexp", 1000)])
def test_bounded_runs_are_reproducible(name: str, runs: int, tmp_path: Path) -> None:
    """The same seed and corpus give the same executions: the same new inputs, byte for byte."""
    found = []
    for k in (1, 2):
        r = run_bounded(TARGETS[name], tmp_path / str(k), runs=runs)
        assert r.returncode == 0, r.tail()
        found.append({p.name: p.read_bytes() for p in (tmp_path / str(k) / "new").iterdir()})
    assert found[0] and found[0] == found[1]


@pytest.mark.parametrize("name,path", REGRESSIONS, ids=[f"{n}/{p.name}" for n, p in REGRESSIONS])
def test_regression_input_stays_fixed(name: str, path: Path, work: Path) -> None:
    r = run_inputs(TARGETS[name], [path], work)
    assert r.returncode == 0 and not r.crashes, f"{name}: {path.name} fails again:\n{r.tail()}"
    assert "Executed" in r.stderr


def test_udp_wire_int64_min_regression_is_the_reported_input() -> None:
    """Issue 11: the random run's find (base64 in the issue) is committed, minus its selector byte."""
    import base64
    reported = base64.b64decode("AYupdGltZWnvbl9pZNOAAAAAAAAAAAAAAAAAAAAAAK5zaXMGaQA=")
    assert (TARGETS["udp_wire"].regressions / "int64-min-negation.bin").read_bytes() == reported[1:]


def test_committed_seeds_are_current() -> None:
    """The seed-* files are what python -m tests.fuzz seeds makes today from the real data (the DBC,
    python-can, the recorded server messages, the teachers, the core's learning)."""
    stale = []
    for name in TARGETS:
        made = {f"seed-{k}.bin": v for k, v in seeds.make(name).items()}
        have = {p.name: p.read_bytes() for p in TARGETS[name].corpus.glob("seed-*")}
        stale += [f"{name}/{k}" for k in sorted(set(made) | set(have)) if made.get(k) != have.get(k)]
    assert not stale, f"seed corpus out of date (python -m tests.fuzz seeds): {stale}"


def test_seeds_reach_the_decoders(tmp_path: Path) -> None:
    """What the seeds stand for: real frames decode, datagrams decode, blobs import, recorded
    messages parse and decode, teachers read (checked here with the project's Python side)."""
    import can
    from can.interfaces.udp_multicast.utils import unpack_message

    from sim.simspark.perception import decode_message
    from sim.simspark.sexp import FrameDecoder, parse
    from teachers.teacher_file import parse_teacher
    from tests.bus import dbc_map

    db = dbc_map.load_db()
    for p in TARGETS["can_codec"].corpus.glob("seed-*"):
        b = p.read_bytes()
        db.decode_message(int.from_bytes(b[:2], "little"), b[4:4 + b[2]])
    for p in TARGETS["udp_wire"].corpus.glob("seed-*"):
        assert isinstance(unpack_message(p.read_bytes()), can.Message)
    for p in TARGETS["perception"].corpus.glob("seed-*"):
        msg = decode_message(p.read_bytes())
        assert msg.joints and math.isfinite(msg.time)
    for p in TARGETS["sexp"].corpus.glob("seed-*"):
        dec = FrameDecoder()
        dec.feed(p.read_bytes()[1:])
        frames = list(dec.frames())
        assert frames and dec.pending == 0 and all(parse(f) for f in frames)
    for p in TARGETS["teacher_file"].corpus.glob("seed-*"):
        assert parse_teacher(p.read_bytes(), p.name).n_periods >= 2


def test_seed_blobs_import_into_their_presets() -> None:
    from teachers.firmware import default_config, load
    ffi, lib = load()
    blobs = sorted(TARGETS["cpg_import"].corpus.glob("seed-*"))
    assert len(blobs) == 3 * len(seeds.CPG_PRESETS)
    for p in blobs:
        b = p.read_bytes()[:1 + ffi.sizeof("cpg_params_t")]  # the patch seeds' patch is neutral
        layout, n, lim = seeds.CPG_PRESETS[b[0] & 3]
        cfg = default_config(ffi, lib, n, layout)
        if lim is not None:
            for j in range(n):
                cfg.lim_lo_q27[j], cfg.lim_hi_q27[j] = -int(lim * 2**27), int(lim * 2**27)
        c, blob = ffi.new("cpg_t *"), ffi.new("cpg_params_t *")
        ffi.buffer(blob)[:] = b[1:]
        assert lib.cpg_init(c, cfg) == 0
        assert lib.cpg_import(c, blob) == 0, (p.name, ffi.string(lib.cpg_strerror(lib.cpg_import(c, blob))))
