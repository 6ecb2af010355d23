"""Benchmark of the QEMU test guest.

  guest_boot_s       wall time to run `true` (QEMU start, boot, 9p mounts, vcan0, power-off), median of 3
  guest_cmd_start_s  QEMU start until the command starts, median of 3
  guest_idle_cpu_pct host CPU used by QEMU while the guest sleeps (100 = one host core)
The kernel image and initramfs are prepared first and not timed.
"""
from __future__ import annotations

import statistics
import sys
import time

import psutil

from tests.bench.common import report

RUNS = 3
IDLE_S = 3.0


def _qemu_children() -> list[psutil.Process]:
    return [p for p in psutil.Process().children(recursive=True) if "qemu" in p.name()]


def idle_cpu_pct() -> float:
    """QEMU's CPU time over IDLE_S of wall time while the guest runs `sleep`."""
    from tests.guest import run_in_guest
    marks: dict[str, tuple[float, float]] = {}

    def on_output(stream: str, chunk: bytes) -> None:
        for word in chunk.split():
            procs = _qemu_children()
            if procs and word in (b"go", b"done"):
                t = procs[0].cpu_times()
                marks[word.decode()] = (time.monotonic(), t.user + t.system)

    r = run_in_guest(f"echo go; sleep {IDLE_S}; echo done", timeout=120, on_output=on_output)
    if r.returncode != 0 or set(marks) != {"go", "done"}:
        raise RuntimeError("idle measurement: markers not seen")
    (w0, c0), (w1, c1) = marks["go"], marks["done"]
    return 100.0 * (c1 - c0) / (w1 - w0)


def main() -> int:
    from tests.guest import GuestError, run_in_guest
    from tests.guest.initramfs import build_initramfs
    from tests.guest.kernel import find_kernel, pvh_image
    from tests.guest.runner import BUILD_DIR
    try:
        k = find_kernel()
        build_initramfs(k, BUILD_DIR)
        pvh_image(k, BUILD_DIR)
        runs = [run_in_guest(["true"], timeout=120) for _ in range(RUNS)]
        idle = idle_cpu_pct()
    except (GuestError, RuntimeError) as e:
        print(f"bench_guest: {e}", file=sys.stderr)
        return 1
    if any(r.returncode != 0 for r in runs):
        print("bench_guest: `true` did not exit 0 in the guest", file=sys.stderr)
        return 1
    report("guest_boot_s", statistics.median(r.wall_s for r in runs), "s")
    report("guest_cmd_start_s", statistics.median(r.boot_s for r in runs), "s")
    report("guest_idle_cpu_pct", idle, "%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
