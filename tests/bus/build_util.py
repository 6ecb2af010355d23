"""Reads the firmware's source lists (firmware/*/sources.mk) and builds the host program, so the
tests use the same single lists as firmware/Makefile."""
from __future__ import annotations

import pathlib
import re
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"
FW_BIN = ROOT / "build" / "firmware" / "host" / "cpgwalk-fw"


def source_list(part: str, var: str) -> list[pathlib.Path]:
    """The files of `var` in firmware/<part>/sources.mk, as paths."""
    mk = FW / part / "sources.mk"
    m = re.search(rf"^{var}\s*:?=\s*(.+)$", mk.read_text(), re.M)
    if not m:
        raise RuntimeError(f"{mk}: no {var} line")
    return [FW / part / s for s in m.group(1).split()]


def strict_flags() -> list[str]:
    """The strict C flags of every firmware build (STRICT in firmware/strict.mk, their one definition)."""
    mk = FW / "strict.mk"
    m = re.search(r"^STRICT\s*:?=\s*(.+)$", mk.read_text(), re.M)
    if not m:
        raise RuntimeError(f"{mk}: no STRICT line")
    return m.group(1).split()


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
