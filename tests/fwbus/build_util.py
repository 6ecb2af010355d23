"""Reads the firmware's source lists (firmware/*/sources.mk) and builds the host program, so the
tests use the same single lists as firmware/Makefile."""
from __future__ import annotations

import pathlib
import subprocess

from sim.base.cbuild import make_list

ROOT = pathlib.Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"
FW_BIN = ROOT / "build" / "firmware" / "host" / "cpgwalk-fw"


def source_list(part: str, var: str) -> list[pathlib.Path]:
    """The files of `var` in firmware/<part>/sources.mk, as paths."""
    return [FW / part / s for s in make_list(FW / part / "sources.mk", var)]


def build_firmware() -> pathlib.Path:
    """make -C firmware TARGET=host (incremental); the path of cpgwalk-fw."""
    subprocess.run(["make", "-s", "-C", str(FW), "TARGET=host"], check=True, timeout=600)
    if not FW_BIN.exists():
        raise RuntimeError(f"{FW_BIN} was not built")
    return FW_BIN


def build_sanitized() -> pathlib.Path:
    """cpgwalk-fw built with AddressSanitizer and UndefinedBehaviorSanitizer (any report aborts)
    under build/firmware/host-asan, by the same firmware/Makefile."""
    out = ROOT / "build" / "firmware" / "host-asan"
    subprocess.run(["make", "-s", "-C", str(FW), "TARGET=host", f"OUT={out}",
                    "CC=gcc -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"],
                   check=True, timeout=600)
    return out / "cpgwalk-fw"
