"""Cortex-M figures (issue 6, item 3): code size, worst-case stack, exact instructions per tick.

    python -m tests.bench bench_cross          (part of `make bench`)

For each target (m4f = Cortex-M4F on QEMU mps2-an386, m0 = Cortex-M0 on QEMU microbit):
  <t>_text_bytes / _data_bytes / _bss_bytes   the controller firmware image (controller.elf: core +
                                               protocol + application + Cortex-M port; .text includes
                                               the vector table and .rodata, the reserved stack is not in .bss)
  <t>_stack_reserved_bytes                    the stack the linker script reserves (not in bss)
  <t>_core_text_bytes                         the CPG core's own code (its objects' .text + .rodata)
  <t>_stack_bytes                             worst-case stack of controller.elf from reset: -fstack-usage
                                               frames plus a call-graph walk of the linked image, plus the
                                               SysTick interrupt and its exception frame on top
  <t>_stack_golden_static_bytes / _measured_bytes  the same bound for the golden runner and what its
                                               run really used (stack painting under QEMU)
  <t>_instr_tick_<N>j_learn / _free           instructions per cpg_tick() on the recorded input, counted
                                               exactly by the TCG plugin between markers (minus the
                                               markers' own cost): mean over the learning ticks spent in
                                               the adaptation stage / over the free-running ticks; _max
                                               is the worst single tick
  <t>_instr_tick_<N>j_learn_all               mean over every tick with a teacher sample (including the
                                               lock, snap, anneal and trim stages)
  <t>_double_instr_tick_<N>j_learn / _free    the same tick in double precision (benchmark-only port,
                                               firmware/port/cortex-m/bench/), soft-float on both cores
  <t>_double_over_fixed_<N>j_learn / _free    ratio of the two
  <t>_instr_app_tick_6j_learn_all / _free / _max  the whole application's ctrl_tick() (CPG + the
                                               22 servo targets, status, diagnostics frames encoded
                                               and queued) on the recorded CAN frames of app_6j.elf
  <t>_stack_app_measured_bytes                what the application replay really used (stack painting)
  <t>_instr_hdg_tick / _stale / _max          one hdg_tick() of the heading reflex (hdg_bench.elf, gains
                                               0.5, 0.5, u_max 0.1, a random +-4 rad/s yaw rate): mean over
                                               the fresh samples, over the stale ones, worst; its outputs
                                               are checked against the same sequence run on the host. The
                                               application's tick with the reflex on costs about
                                               _instr_app_tick_* + this + the two lj1 targets' conversions
  m0_tick_share_lmul_6j                       share of the 6-joint tick's instructions spent in the 64-bit
                                               multiply helper (plugin profile mode; python -m
                                               tests.cross.profile shows the whole table)
"""
from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from tests.bench.common import report
from tests.cross import cross, golden, profile, stack


# Interrupts of controller.elf (board/cm_timer.c); a board's CAN receive interrupt joins them.
CONTROLLER_HANDLERS = ("SysTick_Handler",)


def tick_counts(run: cross.QemuRun) -> list[int]:
    assert run.counts is not None
    calib = run.counts[:golden.CALIBRATION_PAIRS]
    if len(set(calib)) != 1:
        raise cross.CrossError(f"marker calibration not constant: {calib}")
    return [c - calib[0] for c in run.counts[golden.CALIBRATION_PAIRS:]]


def classify_fixed(trace: golden.Trace) -> tuple[list[int], list[int], list[int]]:
    """Tick indices: learning in the adaptation stage (before and after the tick), every teacher
    tick, free running (before the tick)."""
    adapt, learn_all, free = [], [], []
    before = {"mode": golden.MODE_LEARNING, "stage": 1}
    for t, after in enumerate(trace.status):
        if t < trace.learn_ticks:
            learn_all.append(t)
            if before["mode"] == after["mode"] == golden.MODE_LEARNING and before["stage"] == after["stage"] == 1:
                adapt.append(t)
        elif before["mode"] == golden.MODE_FREE:
            free.append(t)
        before = after
    return adapt, learn_all, free


def mean_of(counts: list[int], idx: list[int]) -> float:
    if not idx:
        raise cross.CrossError("no ticks in this class")
    return statistics.fmean(counts[i] for i in idx)


def main() -> int:
    missing = cross.tools_missing()
    if missing:
        print(f"bench_cross: missing tools: {', '.join(missing)}", file=sys.stderr)
        return 1
    try:
        with tempfile.TemporaryDirectory(prefix="bench_cross_") as tmp:
            for target in cross.TARGETS:
                bench_target(target, Path(tmp) / target)
    except (cross.CrossError, stack.StackError, OSError, ValueError) as exc:
        print(f"bench_cross: {exc}", file=sys.stderr)
        return 1
    return 0


def bench_target(target: str, tmp: Path) -> None:
    p = cross.SHORT[target]
    out = cross.build(target)
    ctrl = out / "controller.elf"
    if ctrl.exists():
        sz = cross.sizes(ctrl)
        report(f"{p}_text_bytes", sz.text, "bytes")
        report(f"{p}_data_bytes", sz.data, "bytes")
        report(f"{p}_bss_bytes", sz.bss, "bytes")
        report(f"{p}_stack_bytes", stack.analyse(ctrl, handlers=CONTROLLER_HANDLERS).depth, "bytes")
        report(f"{p}_stack_reserved_bytes", cross.symbol_addresses(ctrl)["__stack_size"], "bytes")
    report(f"{p}_core_text_bytes", core_text(out), "bytes")
    g22 = out / "golden_22j.elf"
    report(f"{p}_stack_golden_static_bytes", stack.analyse(g22).depth, "bytes")
    report(f"{p}_stack_tick_bytes", stack.analyse(g22, root="cpg_tick").depth, "bytes")
    for n in cross.JOINTS:
        fixed = cross.run_qemu(target, out / f"golden_{n}j.elf", tmp / f"fixed{n}", count=True)
        if fixed.returncode != 0:
            raise cross.CrossError(f"{target} golden_{n}j exited {fixed.returncode}: {fixed.stdout[-500:]}")
        if n == 22:
            report(f"{p}_stack_measured_bytes", int(cross.log_values(fixed.stdout)["stack_high_water_bytes"]), "bytes")
        fc = tick_counts(fixed)
        tr = golden.read_trace(fixed.cwd / "golden_trace.bin")
        adapt, learn_all, free = classify_fixed(tr)
        f_learn, f_free = mean_of(fc, adapt), mean_of(fc, free)
        report(f"{p}_instr_tick_{n}j_learn", round(f_learn, 1), "instr")
        report(f"{p}_instr_tick_{n}j_learn_max", max(fc[i] for i in adapt), "instr")
        report(f"{p}_instr_tick_{n}j_learn_all", round(mean_of(fc, learn_all), 1), "instr")
        report(f"{p}_instr_tick_{n}j_free", round(f_free, 1), "instr")
        report(f"{p}_instr_tick_{n}j_free_max", max(fc[i] for i in free), "instr")

        dbl = cross.run_qemu(target, out / f"double_{n}j.elf", tmp / f"double{n}", count=True)
        if dbl.returncode != 0:
            raise cross.CrossError(f"{target} double_{n}j exited {dbl.returncode}: {dbl.stdout[-500:]}")
        dc = tick_counts(dbl)
        d_learn = statistics.fmean(dc[1:tr.learn_ticks])  # tick 0 has no previous sample
        d_free = statistics.fmean(dc[tr.learn_ticks:])
        report(f"{p}_double_instr_tick_{n}j_learn", round(d_learn, 1), "instr")
        report(f"{p}_double_instr_tick_{n}j_free", round(d_free, 1), "instr")
        report(f"{p}_double_over_fixed_{n}j_learn", round(d_learn / f_learn, 2), "x")
        report(f"{p}_double_over_fixed_{n}j_free", round(d_free / f_free, 2), "x")
    bench_app(target, out, tmp)
    bench_hdg(target, out, tmp)
    if target == "cortex-m0":
        # where the 6-joint tick's instructions go: the 64-bit multiply helper's share (ARMv6-M has
        # no 32x32->64 multiply; the M4F does it inline with SMULL)
        per, total = profile.profile(target, out / "golden_6j.elf")
        lmul = sum(n for name, n in per.items() if name in ("__muldi3", "__aeabi_lmul"))
        report(f"{p}_tick_share_lmul_6j", round(100.0 * lmul / total, 1), "%")


def bench_app(target: str, out: Path, tmp: Path) -> None:
    """Instructions per ctrl_tick() of the whole application on the recorded frames (decode is
    not in it: ctrl_on_frame runs outside the markers)."""
    p = cross.SHORT[target]
    run = cross.run_qemu(target, out / "app_6j.elf", tmp / "app6", count=True)
    if run.returncode != 0:
        raise cross.CrossError(f"{target} app_6j exited {run.returncode}: {run.stdout[-500:]}")
    counts = tick_counts(run)
    log = cross.log_values(run.stdout)
    learn = int(log["learn_ticks"])
    report(f"{p}_instr_app_tick_6j_learn_all", round(statistics.fmean(counts[1:learn]), 1), "instr")
    report(f"{p}_instr_app_tick_6j_free", round(statistics.fmean(counts[learn + 1:]), 1), "instr")
    report(f"{p}_instr_app_tick_6j_max", max(counts), "instr")
    report(f"{p}_stack_app_measured_bytes", int(log["stack_high_water_bytes"]), "bytes")


HDG_TICKS = 3000  # hdg_runner.c: HDG_BENCH_TICKS


def hdg_reference() -> dict[str, int]:
    """hdg_runner.c's sequence through the host build of the same core (sim.base.core)."""
    from sim.base.core import load

    ffi, lib = load()
    cfg = ffi.new("hdg_config_t *", {"gain_q24": 1 << 23, "gain_i_q24": 1 << 23, "u_max_q27": 13421773,
                                      "tick_us": 20000})
    h = ffi.new("hdg_t *")
    if lib.hdg_init(h, cfg) != 0:
        raise ValueError("hdg_init refused the benchmark's configuration")
    u = ffi.new("int32_t *")
    x, u_sum = 12345, 0
    for t in range(HDG_TICKS):
        x = (x * 1664525 + 1013904223) & 0xFFFFFFFF
        lib.hdg_tick(h, ((x >> 16) & 0x1FFF) - 4096, int((t & 15) != 15), u)
        u_sum = (u_sum + (u[0] & 0xFFFFFFFF)) & 0xFFFFFFFF
    st = ffi.new("hdg_status_t *")
    lib.hdg_get_status(h, st)
    return {"ticks": HDG_TICKS, "u_sum": u_sum, "psi_q27": st.psi_q27, "u_q27": u[0]}


def bench_hdg(target: str, out: Path, tmp: Path) -> None:
    """Instructions per hdg_tick() (the heading reflex) on the target."""
    import re

    p = cross.SHORT[target]
    run = cross.run_qemu(target, out / "hdg_bench.elf", tmp / "hdg", count=True)
    if run.returncode != 0:
        raise cross.CrossError(f"{target} hdg_bench exited {run.returncode}: {run.stdout[-500:]}")
    m = re.search(r"hdg: (.*)", run.stdout)
    got = {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", m.group(1))} if m else {}
    want = hdg_reference()
    if got != want:
        raise cross.CrossError(f"{target} hdg_bench computed {got}, the host build {want}")
    counts = tick_counts(run)
    fresh = [c for t, c in enumerate(counts) if (t & 15) != 15]
    stale = [c for t, c in enumerate(counts) if (t & 15) == 15]
    report(f"{p}_instr_hdg_tick", round(statistics.fmean(fresh), 1), "instr")
    report(f"{p}_instr_hdg_tick_stale", round(statistics.fmean(stale), 1), "instr")
    report(f"{p}_instr_hdg_tick_max", max(counts), "instr")


def core_text(out: Path) -> int:
    """.text + .rodata of the core's objects as compiled for the target (before linking)."""
    import subprocess

    total = 0
    for o in sorted((out / "obj" / "core").glob("*.o")):
        r = subprocess.run([cross.SIZE, "-A", str(o)], capture_output=True, text=True, check=True, timeout=60)
        for line in r.stdout.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[1].isdigit() and (parts[0].startswith(".text") or parts[0].startswith(".rodata")):
                total += int(parts[1])
    return total


if __name__ == "__main__":
    sys.exit(main())
