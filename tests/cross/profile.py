"""Where a Cortex-M image's marked instructions go, per function (the plugin's profile mode).

    python -m tests.cross.profile cortex-m0 build/firmware/cortex-m0/golden_6j.elf [--top 15]

Runs the image under QEMU with the instruction-counting plugin in profile mode (every instruction
executed between cm_mark_begin and cm_mark_end counted per address), maps the addresses to
functions with the symbol table, and prints each function's share of the marked instructions.
"""
from __future__ import annotations

import argparse
import bisect
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.cross import cross


def functions(elf: Path) -> list[tuple[int, int, str]]:
    r = subprocess.run([cross.NM, "-S", "--defined-only", str(elf)], capture_output=True, text=True, check=True, timeout=60)
    out = []
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            out.append((int(parts[0], 16) & ~1, int(parts[1], 16), parts[3]))
    return sorted(out)


def profile(target: str, elf: Path) -> tuple[dict[str, int], int]:
    with tempfile.TemporaryDirectory(prefix="profile_") as tmp:
        run = cross.run_qemu(target, elf, Path(tmp), count=True, profile=True)
        if run.returncode != 0:
            raise cross.CrossError(f"{elf.name} exited {run.returncode}")
        lines = (Path(tmp) / "insn_profile.txt").read_text().splitlines()
    funcs = functions(elf)
    starts = [f[0] for f in funcs]
    per: dict[str, int] = {}
    total = 0
    for line in lines:
        a, c = line.split()
        if a == "dropped":
            raise cross.CrossError(f"profile table full: {c} addresses not counted")
        addr, n = int(a, 16), int(c)
        i = bisect.bisect_right(starts, addr) - 1
        name = funcs[i][2] if i >= 0 and addr < funcs[i][0] + max(funcs[i][1], 2) else f"?{addr:#x}"
        per[name] = per.get(name, 0) + n
        total += n
    return per, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.cross.profile", description=__doc__.split("\n\n")[0])
    ap.add_argument("target", choices=cross.TARGETS)
    ap.add_argument("elf", type=Path)
    ap.add_argument("--top", type=int, default=15)
    a = ap.parse_args(argv)
    try:
        per, total = profile(a.target, a.elf)
    except (cross.CrossError, OSError, subprocess.CalledProcessError) as exc:
        print(f"profile: {exc}", file=sys.stderr)
        return 2
    print(f"profile: {total} instructions between the markers")
    for name, n in sorted(per.items(), key=lambda kv: -kv[1])[:a.top]:
        print(f"  {100.0 * n / total:5.1f} %  {n:12d}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
