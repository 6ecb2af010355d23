"""The fuzz targets, how they are built and how they are run (tests/fuzz/README.md).

Each target is a folder of tests/fuzz: fuzz.c (libFuzzer, built here with clang and ASan + UBSan,
every report fatal) or fuzz.py (atheris, run by tests.fuzz.pyrun), corpus/ (small meaningful
inputs, committed) and regressions/ (every input that ever crashed it, committed). `make test`
runs each deterministically (run_bounded: a fixed seed, a fixed number of runs, the committed
inputs only, nothing written to the repository); `make fuzz` runs random campaigns (campaign).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tests.bus.build_util import FW, ROOT, source_list

HERE = Path(__file__).resolve().parent
BUILD = ROOT / "build" / "fuzz"
CFLAGS = ["-g", "-O1", "-fno-omit-frame-pointer", "-fsanitize=fuzzer,address,undefined",
          "-fno-sanitize-recover=all", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Werror"]
INCLUDES = [FW / d for d in ("core", "proto", "port", "app", "port/host")] + [HERE]
SEED = 1  # the fixed seed of the bounded runs


@dataclass(frozen=True)
class Target:
    name: str
    kind: str       # "c" | "python"
    runs: int       # executions of the bounded run in make test
    max_len: int    # libFuzzer -max_len (bytes)
    what: str       # the decoder it feeds, one line

    @property
    def folder(self) -> Path:
        return HERE / self.name

    @property
    def source(self) -> Path:
        return self.folder / ("fuzz.c" if self.kind == "c" else "fuzz.py")

    @property
    def corpus(self) -> Path:
        return self.folder / "corpus"

    @property
    def regressions(self) -> Path:
        return self.folder / "regressions"

    def inputs(self, which: str = "both") -> list[Path]:
        dirs = {"corpus": [self.corpus], "regressions": [self.regressions],
                "both": [self.corpus, self.regressions]}[which]
        return sorted(p for d in dirs if d.is_dir() for p in d.iterdir() if p.is_file() and not p.name.startswith("."))


TARGETS = {t.name: t for t in (
    Target("can_codec", "c", 200_000, 240, "CAN frame codec (firmware/proto)"),
    Target("udp_wire", "c", 200_000, 512, "python-can UDP datagram decoder (firmware/port/host/udp_wire.c)"),
    Target("ctrl_app", "c", 20_000, 1200, "controller application on a frame stream (firmware/app)"),
    Target("cpg_import", "c", 40_000, 1800, "parameter blob import (firmware/core/cpg.c cpg_import)"),
    Target("param_file", "c", 5_000, 1700, "host port's parameter file reader + import (host_nv.c)"),
    Target("sexp", "python", 10_000, 4096, "server stream framing + S-expression parser (sim/simspark/sexp.py)"),
    Target("perception", "python", 5_000, 4096, "perception decoder (sim/simspark/perception.py)"),
    Target("teacher_file", "python", 3_000, 12_288, "teacher CSV reader (teachers/teacher_file.py)"),
)}


def c_sources() -> list[Path]:
    """Everything a C target may call: core, codec, application, the host port's decoders."""
    return (source_list("core", "CORE_SRCS") + source_list("proto", "PROTO_SRCS") + source_list("app", "APP_SRCS")
            + [FW / "port" / "host" / "udp_wire.c", FW / "port" / "host" / "host_nv.c"])


def _digest(files: list[Path], *extra: object) -> str:
    h = hashlib.sha256(repr(extra).encode())
    for p in sorted(set(files)):
        h.update(str(p.relative_to(ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _clang() -> str:
    clang = shutil.which("clang")
    if clang is None:
        raise RuntimeError("clang is not installed (bash .ci/bootstrap.sh installs it and its runtime)")
    return clang


def _compile(cmd: list[str], what: str) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"building {what} failed:\n{r.stderr[-4000:]}")


def _firmware_lib(clang: str) -> Path:
    """The firmware sources the targets call, compiled once with the sanitizers and libFuzzer's
    coverage instrumentation (fuzzer-no-link) into build/fuzz/lib/<hash>/libfw.a."""
    srcs = c_sources()
    headers = [q for d in INCLUDES[:-1] for q in d.glob("*.h")]
    flags = [f.replace("-fsanitize=fuzzer,", "-fsanitize=fuzzer-no-link,") for f in CFLAGS]
    out = BUILD / "lib" / _digest(srcs + headers, clang, flags) / "libfw.a"
    if out.exists():
        return out
    BUILD.mkdir(parents=True, exist_ok=True)   # a fresh clone has no build/ yet
    tmp = Path(tempfile.mkdtemp(prefix=".lib-", dir=BUILD))
    try:
        objs = []
        for i, src in enumerate(srcs):
            obj = tmp / f"{i:02d}_{src.stem}.o"
            _compile([clang, *flags, *(f"-I{d}" for d in INCLUDES), "-c", str(src), "-o", str(obj)], src.name)
            objs.append(str(obj))
        _compile(["ar", "rcs", str(tmp / "libfw.a"), *objs], "libfw.a")
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / "libfw.a", out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def build(t: Target) -> Path:
    """The target's libFuzzer binary under build/fuzz/bin/, rebuilt when any source, header or flag
    changed (content hashes in the names); built in temporary files renamed into place."""
    if t.kind != "c":
        raise ValueError(f"{t.name} is not a C target")
    clang = _clang()
    lib = _firmware_lib(clang)
    out = BUILD / "bin" / f"{t.name}-{_digest([t.source, *HERE.glob('*.h')], clang, CFLAGS, lib.parent.name)}"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{t.name}-", dir=out.parent)
    os.close(fd)
    try:
        _compile([clang, *CFLAGS, *(f"-I{d}" for d in INCLUDES), str(t.source), str(lib), "-o", tmp], f"fuzz target {t.name}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def command(t: Target) -> list[str]:
    """The argv prefix that runs the target (libFuzzer options and inputs follow)."""
    if t.kind == "c":
        return [str(build(t))]
    return [sys.executable, "-m", "tests.fuzz.pyrun", t.name]


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONHASHSEED"] = "0"  # the same runs every time for the Python targets too
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


@dataclass
class Result:
    returncode: int
    stderr: str
    crashes: list[Path]

    def tail(self, n: int = 30) -> str:
        return "\n".join(self.stderr.splitlines()[-n:])

    def stat(self, key: str) -> int | None:
        for line in self.stderr.splitlines():
            if line.startswith(f"stat::{key}:"):
                return int(line.split(":")[-1])
        return None


def run(t: Target, options: list[str], inputs: list[Path], artifacts: Path, timeout: float,
        fixed_layout: bool = False) -> Result:
    """One libFuzzer process. fixed_layout: without address-space randomisation (setarch -R), so
    that pointer values compared in the code, which libFuzzer's comparison tracing feeds back into
    its mutations, are the same in every run."""
    artifacts.mkdir(parents=True, exist_ok=True)
    before = set(artifacts.iterdir())
    argv = [*command(t), f"-max_len={t.max_len}", "-timeout=20", "-rss_limit_mb=2048",
            f"-artifact_prefix={artifacts}/", "-print_final_stats=1", *options, *map(str, inputs)]
    if fixed_layout:
        setarch = shutil.which("setarch")
        if setarch is None:
            raise RuntimeError("setarch (util-linux) is missing: needed for reproducible fuzz runs")
        argv = [setarch, "-R", *argv]
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env())
        rc, err = p.returncode, p.stderr
    except subprocess.TimeoutExpired as e:
        rc, err = -1, (e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or ""))
        err += f"\n(killed after {timeout:.0f} s)"
    crashes = sorted(set(artifacts.iterdir()) - before)
    return Result(rc, err, crashes)


def run_bounded(t: Target, work: Path, runs: int | None = None, timeout: float = 600) -> Result:
    """make test's run: seed SEED, `runs` executions, starting from the committed corpus and
    regressions (libFuzzer writes new inputs only into `work`, a scratch folder first in the list),
    no corpus reloading, a fixed address layout: the same inputs every time, on any machine speed."""
    scratch = work / "new"
    scratch.mkdir(parents=True, exist_ok=True)
    dirs = [scratch] + [d for d in (t.corpus, t.regressions) if d.is_dir() and any(d.iterdir())]
    # -reload=0: libFuzzer otherwise re-reads the corpus folders on a timer, which makes the runs
    # depend on the machine's speed
    return run(t, [f"-seed={SEED}", f"-runs={runs or t.runs}", "-reload=0"], dirs, work / "artifacts", timeout,
               fixed_layout=True)


def run_inputs(t: Target, files: list[Path], work: Path, timeout: float = 300) -> Result:
    """Each file run once (libFuzzer's reproduce mode): the regression check."""
    return run(t, [], files, work / "artifacts", timeout)


def campaign(t: Target, seconds: int, out: Path) -> Result:
    """A random campaign (make fuzz): random seed, `seconds` long, a working corpus under
    out/corpus/<target> (seeded from the committed corpus, kept between campaigns), finds under
    out/finds/<target>. Nothing is written into tests/fuzz."""
    work = out / "corpus" / t.name
    work.mkdir(parents=True, exist_ok=True)
    dirs = [work] + [d for d in (t.corpus, t.regressions) if d.is_dir() and any(d.iterdir())]
    return run(t, ["-seed=0", f"-max_total_time={seconds}"], dirs, out / "finds" / t.name, seconds + 300)
