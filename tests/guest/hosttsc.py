"""Measures the host's TSC frequency, which is also the guest's under QEMU's software emulation.

Why: QEMU TCG (x86 guest on an x86-64 host, no icount) returns the host's RDTSC plus an offset to
the guest, so the guest TSC ticks at the host rate. The guest kernel normally calibrates the TSC
against the emulated PIT in a ~10 ms window; on a loaded 2-core machine that window is stretched by
emulation stalls and the calibration fails, after which the 6.1 kernel sits with no usable clock.
Passing the measured value as `tsc_early_khz=` skips that calibration, so boots are reliable.
"""
from __future__ import annotations

import ctypes
import mmap
import platform
import time

# rdtsc; shl rdx, 32; or rax, rdx; ret   (x86-64 System V: result in rax)
_RDTSC_CODE = bytes.fromhex("0f31" "48c1e220" "4809d0" "c3")

_cached: int | None = None


def _rdtsc_function():
    buf = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    buf.write(_RDTSC_CODE)
    addr = ctypes.addressof(ctypes.c_char.from_buffer(buf))
    fn = ctypes.CFUNCTYPE(ctypes.c_uint64)(addr)
    return fn, buf  # keep buf alive as long as fn is used


def host_tsc_khz(window_s: float = 0.05) -> int | None:
    """TSC kHz measured against CLOCK_MONOTONIC over `window_s`; None where it cannot be measured
    (not x86-64, or executable memory refused). Best of 3 windows: preemption only lengthens one."""
    global _cached
    if _cached is not None:
        return _cached
    if platform.machine() not in ("x86_64", "AMD64"):
        return None
    try:
        rdtsc, keep = _rdtsc_function()
    except (OSError, ValueError, AttributeError):
        return None
    estimates = []
    for _ in range(3):
        t0 = time.perf_counter_ns()
        c0 = rdtsc()
        t1 = time.perf_counter_ns()
        time.sleep(window_s)
        t2 = time.perf_counter_ns()
        c1 = rdtsc()
        t3 = time.perf_counter_ns()
        # bracket each read by clock reads; use the midpoints; the bracket width bounds the error
        dt_ns = (t2 + t3) / 2 - (t0 + t1) / 2
        if dt_ns > 0 and c1 > c0:
            estimates.append(((t3 - t2) + (t1 - t0), (c1 - c0) * 1e6 / dt_ns))
    del keep
    if not estimates:
        return None
    _cached = int(round(min(estimates)[1]))
    return _cached
