"""Worst-case stack depth of a Cortex-M image: GCC's -fstack-usage figures plus a call-graph walk.

    python -m tests.cross.stack build/firmware/cortex-m0/golden_6j.elf [--root Reset_Handler] [--map FILE]

Frame sizes come from the .su files the build writes next to every object (`-fstack-usage`: the
bytes a function's own frame takes, "static" = known at compile time), for the objects the linker
map lists. Functions without a .su file
(assembly start-up, libgcc and libc helpers) get an upper bound from their disassembly: every
PUSH/STMDB/VPUSH and SUB SP, #n in the body, added up. The call graph comes from the disassembly of the linked image
(`bl`/`blx label` = call, except a Thumb-1 `bl` into the middle of its own function, which GCC
uses as a far jump; `b label` into another function = tail call, counted as a call to stay
conservative). The depth of a function is its frame plus the deepest of its callees; the worst
case is the depth of the root. Recursion, indirect calls and frames that are not static are
reported as errors instead of being guessed; an indirect call (a function pointer) is taken to reach
any function whose address the image stores outside the vector table. Interrupt handlers given
with --handler add their depth plus an exception frame (8 words + alignment) on top.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

OBJDUMP = "arm-none-eabi-objdump"

_FUNC_RE = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN_RE = re.compile(r"^\s+([0-9a-f]+):\s+(?:[0-9a-f]{4}(?: [0-9a-f]{4})?\s+)?(\S+)\s*(.*)$")
_TARGET_RE = re.compile(r"^([0-9a-f]+) <([^>+]+)(\+0x[0-9a-f]+)?>")
_REGLIST_RE = re.compile(r"\{([^}]*)\}")


class StackError(ValueError):
    """The image's stack depth cannot be bounded; str() says which function and why."""


@dataclass
class Function:
    name: str
    addr: int
    insns: list[tuple[int, str, str]] = field(default_factory=list)  # (addr, mnemonic, operands)
    calls: set[str] = field(default_factory=set)
    indirect: list[str] = field(default_factory=list)
    frame: int | None = None
    frame_source: str = ""


def _reglist_bytes(ops: str) -> int:
    m = _REGLIST_RE.search(ops)
    if not m:
        return 0
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(b.strip()[1:]) - int(a.strip()[1:]) + 1
        elif part:
            n += 1
    return n


def _prologue_frame(f: Function) -> int:
    """Bytes a function without a .su file may take: the sum of every PUSH/STMDB SP!/VPUSH/SUB SP
    anywhere in its body (pops ignored), an upper bound for the straight-line library helpers it
    is used on (libgcc's Thumb-1 helpers push twice: low registers, then r8-r11 moved down)."""
    total = 0
    for _, mn, ops in f.insns:
        base = mn.split(".")[0]
        if base == "push" or (base == "stmdb" and ops.startswith("sp!")):
            total += 4 * _reglist_bytes(ops)
        elif base == "vpush":
            regs = _reglist_bytes(ops)
            total += (8 if "d" in _REGLIST_RE.search(ops).group(1) else 4) * regs  # type: ignore[union-attr]
        elif base in ("sub", "subw") and ops.startswith("sp,"):
            m = re.search(r"#(\d+)", ops)
            if m:
                total += int(m.group(1))
        else:
            m = re.search(r"\[sp, #-(\d+)\]!", ops)  # pre-indexed store with write-back (STR/STRD)
            if m and base.startswith("st"):
                total += int(m.group(1))
    return total


def disassemble(elf: Path) -> dict[str, Function]:
    r = subprocess.run([OBJDUMP, "-d", "--no-show-raw-insn", str(elf)], capture_output=True, text=True,
                       check=True, timeout=120)
    funcs: dict[str, Function] = {}
    cur: Function | None = None
    for line in r.stdout.splitlines():
        m = _FUNC_RE.match(line)
        if m:
            cur = Function(m.group(2), int(m.group(1), 16))
            funcs[cur.name] = cur
            continue
        if cur is None:
            continue
        m = _INSN_RE.match(line)
        if m:
            cur.insns.append((int(m.group(1), 16), m.group(2), m.group(3).strip()))
    by_addr = {f.addr: f.name for f in funcs.values()}
    for f in funcs.values():
        for _, mn, ops in f.insns:
            base = mn.split(".")[0]
            tm = _TARGET_RE.match(ops)
            if base in ("bl", "blx"):
                if tm and tm.group(2) == f.name and tm.group(3) is not None:
                    pass  # Thumb-1 far branch inside the function (BL has the longer range)
                elif tm:
                    f.calls.add(tm.group(2))
                else:
                    f.indirect.append(f"{mn} {ops}")
            elif base == "b" or (len(base) == 3 and base.startswith("b") and base not in ("bic", "bkp")):
                # b / conditional b: a jump to another function's start is a tail call
                if tm and tm.group(3) is None and tm.group(2) != f.name and int(tm.group(1), 16) in by_addr:
                    f.calls.add(tm.group(2))
            elif base == "bx" and ops != "lr":
                f.indirect.append(f"{mn} {ops}")
            elif base in ("mov", "ldr", "pop", "ldm") and re.search(r"\bpc\b", ops.split(",")[0] + ops):
                # pop {.., pc} / ldr pc, .. return or jump: only a problem when not a return
                if base in ("mov",) and ops.startswith("pc"):
                    f.indirect.append(f"{mn} {ops}")
    return funcs


def linked_su_files(map_file: Path) -> list[Path]:
    """The .su files of exactly the objects the linker map says went into the image (GCC writes
    X.su next to X.o); library members have none."""
    objs = set(re.findall(r"(/\S+?\.o)\b", map_file.read_text()))
    return sorted(p for p in (Path(o).with_suffix(".su") for o in objs) if p.exists())


def read_su(su_files: list[Path]) -> dict[str, tuple[int, str]]:
    """name -> (bytes, qualifier) from the .su files (largest on a clash of static names)."""
    out: dict[str, tuple[int, str]] = {}
    for su in su_files:
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) != 3:
                continue
            name = parts[0].rsplit(":", 1)[-1]
            size, qual = int(parts[1]), parts[2].strip()
            if name not in out or out[name][0] < size:
                out[name] = (size, qual)
    return out


# Helpers whose only computed branch is part of their contract (GCC's Thumb-1 switch tables:
# they return to an address computed from the caller's table; no call happens).
_COMPUTED_BRANCH_OK = re.compile(r"^__gnu_thumb1_case_")


@dataclass
class Result:
    depth: int
    path: list[tuple[str, int]]  # (function, its frame) along the deepest path
    frames: dict[str, tuple[int, str]]
    handler_bytes: int = 0  # of depth: the deepest interrupt handler + its exception frame


# Exception entry pushes 8 words (r0-r3, r12, lr, pc, xPSR), plus up to 4 bytes of alignment;
# with an active FP context (CONTROL.FPCA) 18 more words - the controller path is compiled with
# -mgeneral-regs-only, so it never has one.
EXCEPTION_FRAME_BYTES = 8 * 4 + 4


def _loaded_words(elf: Path) -> list[tuple[int, int]]:
    """(address, value) of every aligned 32-bit word the ELF loads (PT_LOAD file contents)."""
    import struct

    raw = elf.read_bytes()
    if raw[:4] != b"\x7fELF" or raw[4] != 1 or raw[5] != 1:
        raise StackError(f"{elf}: not a little-endian ELF32 file")
    phoff, = struct.unpack_from("<I", raw, 28)
    phentsize, phnum = struct.unpack_from("<HH", raw, 42)
    words = []
    for i in range(phnum):
        p_type, p_offset, p_vaddr, _p_paddr, p_filesz = struct.unpack_from("<IIIII", raw, phoff + i * phentsize)
        if p_type != 1:
            continue
        for off in range(0, p_filesz - 3, 4):
            words.append((p_vaddr + off, struct.unpack_from("<I", raw, p_offset + off)[0]))
    return words


def _vector_table_end(elf: Path) -> int:
    """End address of the vector table (cm_vector_table's address + size, from nm -S); words
    below it are exception handlers' addresses, not function pointers."""
    r = subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], capture_output=True, text=True, check=True, timeout=60)
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == "cm_vector_table":
            return int(parts[0], 16) + int(parts[1], 16)
    raise StackError(f"{elf}: no cm_vector_table symbol")


def address_taken(elf: Path, funcs: dict[str, "Function"], vector_table_end: int) -> set[str]:
    """Functions whose Thumb address (address | 1) is stored anywhere in the image outside the
    vector table: in literal pools (code that takes the address) or in data (function tables).
    Every indirect call is assumed to reach any of them - conservative, and exact enough for
    this firmware, whose only function pointers are the port table's."""
    by_thumb = {f.addr | 1: f.name for f in funcs.values()}
    return {by_thumb[v] for a, v in _loaded_words(elf) if a >= vector_table_end and v in by_thumb}


def analyse(elf: Path, root: str = "Reset_Handler", map_file: Path | None = None,
            handlers: tuple[str, ...] = ()) -> Result:
    """Worst case from root; the .su files are found through the image's linker map. handlers:
    interrupt handlers that can preempt it (one at a time: they share a priority), each adding
    its own depth and an exception frame on top of the deepest point."""
    funcs = disassemble(elf)
    targets = sorted(address_taken(elf, funcs, _vector_table_end(elf)))
    for f in funcs.values():
        if f.indirect and not _COMPUTED_BRANCH_OK.match(f.name):
            f.calls |= set(targets)
    su_files = linked_su_files(map_file or elf.with_suffix(".map"))
    if not su_files:
        raise StackError(f"{elf}: no .su files for its objects (built without -fstack-usage?)")
    su = read_su(su_files)
    if root not in funcs:
        raise StackError(f"{elf}: no function {root}")
    memo: dict[str, tuple[int, list[tuple[str, int]]]] = {}
    onstack: set[str] = set()
    frames: dict[str, tuple[int, str]] = {}

    def frame_of(f: Function) -> int:
        if f.name in su:
            size, qual = su[f.name]
            if qual != "static":
                raise StackError(f"{elf.name}: {f.name} has a {qual} stack frame ({size} bytes)")
            frames[f.name] = (size, "su")
            return size
        size = _prologue_frame(f)
        frames[f.name] = (size, "prologue")
        return size

    def depth(name: str) -> tuple[int, list[tuple[str, int]]]:
        if name in memo:
            return memo[name]
        if name in onstack:
            raise StackError(f"{elf.name}: recursion through {name}: no static bound")
        f = funcs.get(name)
        if f is None:
            raise StackError(f"{elf.name}: call to {name}, which is not in the image")
        if f.indirect and not targets and not _COMPUTED_BRANCH_OK.match(name):
            raise StackError(f"{elf.name}: {name} makes an indirect call ({f.indirect[0]}) and no function's "
                             "address is taken: no static bound")
        onstack.add(name)
        own = frame_of(f)
        best: tuple[int, list[tuple[str, int]]] = (0, [])
        for c in sorted(f.calls):
            d = depth(c)
            if d[0] > best[0]:
                best = d
        onstack.discard(name)
        memo[name] = (own + best[0], [(name, own)] + best[1])
        return memo[name]

    total, path = depth(root)
    extra = 0
    for h in handlers:
        extra = max(extra, depth(h)[0] + EXCEPTION_FRAME_BYTES)
    return Result(total + extra, path, frames, extra)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.cross.stack", description=__doc__.split("\n\n")[0])
    ap.add_argument("elf", type=Path)
    ap.add_argument("--root", default="Reset_Handler", help="entry function (default Reset_Handler)")
    ap.add_argument("--map", type=Path, help="the image's linker map (default: ELF with .map)")
    ap.add_argument("--handler", action="append", default=[], help="an interrupt handler that can preempt (repeatable)")
    a = ap.parse_args(argv)
    try:
        res = analyse(a.elf, a.root, a.map, tuple(a.handler))
    except (StackError, subprocess.CalledProcessError, OSError) as exc:
        print(f"stack: {exc}", file=sys.stderr)
        return 2
    print(f"stack: worst case from {a.root}: {res.depth} bytes"
          + (f" (of which {res.handler_bytes} for an interrupt)" if res.handler_bytes else ""))
    for name, own in res.path:
        print(f"  {own:5d}  {name}  ({res.frames[name][1]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
