"""Build the Cortex-M images, run them under QEMU, read their ELF files.

Everything the cross tests and the cross benchmark share: `build()` writes the recorded inputs
(gen_vectors.py), builds the QEMU plugin (qemu-plugin/, a host tool: built here, not by the
firmware's make) and runs make for a target,
`run_qemu()` runs one image with semihosting (and optionally the instruction-counting plugin) under
a timeout, killing exactly the QEMU process it started if the run does not end in time.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
BUILD = ROOT / "build" / "firmware"
PLUGIN_SRC = Path(__file__).resolve().parent / "qemu-plugin"
PLUGIN = ROOT / "build" / "cross" / "qemu-plugin" / "libinsncount.so"
HOST_GOLDEN = BUILD / "golden-host"
VECTORS = BUILD / "golden-vectors"  # cortex-m.mk's CM_VECOUT: it links the vectors written here

TARGETS = ("cortex-m4f", "cortex-m0")
# bench/test names: m4f_..., m0_...
SHORT = {"cortex-m4f": "m4f", "cortex-m0": "m0"}
MACHINE = {"cortex-m4f": ("mps2-an386", "cortex-m4"), "cortex-m0": ("microbit", None)}
JOINTS = (6, 22)
QEMU = "qemu-system-arm"
NM = "arm-none-eabi-nm"
SIZE = "arm-none-eabi-size"
OBJDUMP = "arm-none-eabi-objdump"
# Generous: the longest run (M0, 22 joints, with the plugin) takes a few seconds.
QEMU_TIMEOUT_S = 300.0
MAKE_TIMEOUT_S = 900.0


class CrossError(RuntimeError):
    """A build or an emulator run that did not work; str() says what and where."""


def tools_missing() -> list[str]:
    return [t for t in ("make", "arm-none-eabi-gcc", NM, SIZE, OBJDUMP, QEMU) if shutil.which(t) is None]


def out_dir(target: str) -> Path:
    return BUILD / target


def make(target: str, *goals: str) -> None:
    """Build through the cross makefile itself (firmware/Makefile includes the same file)."""
    cmd = ["make", "-s", "-C", str(FIRMWARE), "-f", "port/cortex-m/cortex-m.mk", f"TARGET={target}", *goals]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=MAKE_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        raise CrossError(f"{' '.join(cmd)}: no result within {MAKE_TIMEOUT_S:.0f} s") from exc
    if r.returncode != 0:
        raise CrossError(f"{' '.join(cmd)} failed (status {r.returncode}):\n{r.stdout[-4000:]}{r.stderr[-4000:]}")


def build_plugin() -> Path:
    """The instruction-counting QEMU plugin (qemu-plugin/insn_count.c), rebuilt when its sources
    are newer."""
    srcs = [PLUGIN_SRC / "insn_count.c", PLUGIN_SRC / "qemu_plugin_api.h"]
    if PLUGIN.exists() and all(s.stat().st_mtime <= PLUGIN.stat().st_mtime for s in srcs):
        return PLUGIN
    PLUGIN.parent.mkdir(parents=True, exist_ok=True)
    tmp = PLUGIN.with_suffix(".so.tmp")
    cmd = [os.environ.get("CC", "cc"), "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
           f"-I{PLUGIN_SRC}", str(srcs[0]), "-o", str(tmp)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=MAKE_TIMEOUT_S)
    if r.returncode != 0:
        raise CrossError(f"{' '.join(cmd)} failed (status {r.returncode}):\n{r.stderr[-4000:]}")
    tmp.replace(PLUGIN)
    return PLUGIN


def write_vectors() -> None:
    """The recorded inputs of the golden and benchmark images (gen_vectors.RECORDINGS), rewritten
    only when their contents change."""
    from tests.cross import gen_vectors  # needs the project's Python (teachers, numpy)
    try:
        gen_vectors.make_all(VECTORS)
    except (ValueError, OSError) as exc:
        raise CrossError(f"gen_vectors: {exc}") from exc


def build(target: str, goal: str = "cm-all") -> Path:
    """Build a target's images and the plugin: cm-all = everything (the firmware's cm-all, then
    the recorded inputs and cm-golden); cm-selftest = only the infrastructure."""
    build_plugin()
    if goal == "cm-all":
        write_vectors()
        make(target, "cm-all", "cm-golden")
    else:
        make(target, goal)
    return out_dir(target)


@dataclass
class QemuRun:
    returncode: int
    stdout: str  # the image's semihosting console
    stderr: str  # QEMU's own stdout + stderr
    cwd: Path
    counts: list[int] | None = None  # plugin intervals, in execution order
    total_insns: int | None = None


def symbol_addresses(elf: Path) -> dict[str, int]:
    r = subprocess.run([NM, str(elf)], capture_output=True, text=True, check=True, timeout=60)
    out: dict[str, int] = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3:
            out[parts[2]] = int(parts[0], 16)
    return out


def run_qemu(target: str, elf: Path, cwd: Path, cmdline: str | None = None, count: bool = False,
             timeout: float = QEMU_TIMEOUT_S, profile: bool = False) -> QemuRun:
    """Run one image to its semihosting exit. cwd receives the files the image writes.
    With count=True the plugin counts instructions between cm_mark_begin and cm_mark_end; with
    profile=True also per instruction address (cwd/insn_profile.txt)."""
    machine, cpu = MACHINE[target]
    elf, cwd = elf.resolve(), cwd.resolve()  # QEMU runs in cwd
    console = cwd / "console.txt"  # the semihosting console (the image's log), apart from QEMU's own messages
    sh = f"enable=on,target=native,chardev=shcon"
    if cmdline is not None:
        if "," in cmdline:
            raise ValueError("semihosting command lines cannot contain ','")
        sh += f",arg={cmdline}"
    cmd = [QEMU, "-M", machine]
    if cpu:
        cmd += ["-cpu", cpu]
    # no display, no monitor, no serial port, no network: only semihosting talks to the host
    if "," in str(console):
        raise ValueError(f"{console}: QEMU option values cannot contain ','")
    cmd += ["-nographic", "-monitor", "none", "-serial", "none", "-net", "none",
            "-chardev", f"file,id=shcon,path={console}", "-semihosting-config", sh]
    counts_file = cwd / "insn_counts.txt"
    if count:
        syms = symbol_addresses(elf)
        try:
            b, e = syms["cm_mark_begin"], syms["cm_mark_end"]
        except KeyError as exc:
            raise CrossError(f"{elf}: no marker symbol {exc}") from exc
        if counts_file.exists():
            counts_file.unlink()
        plug = f"{build_plugin()},begin={b:#x},end={e:#x},out={counts_file}"
        if profile:
            plug += f",profile={cwd / 'insn_profile.txt'}"
        cmd += ["-plugin", plug]
    cmd += ["-kernel", str(elf)]
    cwd.mkdir(parents=True, exist_ok=True)
    if console.exists():
        console.unlink()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()  # exactly the process we started
        out, err = proc.communicate(timeout=30)
        raise CrossError(f"{elf.name} on {machine}: no exit within {timeout:.0f} s (QEMU pid {proc.pid} killed)\n{out[-2000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    log = console.read_text(errors="replace") if console.exists() else ""
    run = QemuRun(proc.returncode, log, out + err, cwd)
    if count:
        if not counts_file.exists():
            raise CrossError(f"{elf.name}: the plugin wrote no {counts_file}")
        counts: list[int] = []
        for line in counts_file.read_text().splitlines():
            if line.startswith("total "):
                run.total_insns = int(line.split()[1])
            elif line.startswith("unpaired "):
                raise CrossError(f"{elf.name}: unpaired markers ({line})")
            else:
                counts.append(int(line))
        run.counts = counts
    return run


def log_values(text: str) -> dict[str, str]:
    """The runner's `golden: key value` lines as a dict."""
    vals: dict[str, str] = {}
    for m in re.finditer(r"^golden: (\w+) (\S+)$", text, re.MULTILINE):
        vals[m.group(1)] = m.group(2)
    return vals


@dataclass
class Sizes:
    text: int
    data: int
    bss: int


def sizes(elf: Path) -> Sizes:
    """Section sizes in bytes: text = vector table + code + read-only data (flash), data = .data
    (RAM, initialised from flash, so it costs flash too), bss = zeroed RAM variables. The reserved
    stack is its own section (.stack) and is reported by the stack figures, not here."""
    r = subprocess.run([SIZE, "-A", str(elf)], capture_output=True, text=True, check=True, timeout=60)
    sec: dict[str, int] = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    text = sec.get(".isr_vector", 0) + sec.get(".text", 0) + sec.get(".ARM.exidx", 0)
    return Sizes(text=text, data=sec.get(".data", 0), bss=sec.get(".bss", 0))


def symbol_names(elf: Path) -> set[str]:
    """Every symbol the image defines or references."""
    r = subprocess.run([NM, str(elf)], capture_output=True, text=True, check=True, timeout=60)
    return {line.split()[-1] for line in r.stdout.splitlines() if line.strip()}


def host_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("LC_ALL", "C")
    return env
