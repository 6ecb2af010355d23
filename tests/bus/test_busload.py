"""The bus-load figure (firmware/proto/busload.py) against a hand count of the frame schedule."""
from __future__ import annotations

import subprocess
import sys

import pytest

from firmware.proto import busload
from tests.bus.build_util import ROOT


def test_frame_bits_iso11898() -> None:
    # 8-byte standard frame: 111 bits, 135 with worst-case stuffing (ISO 11898-1)
    assert busload.frame_bits(8, stuffing=False) == 111
    assert busload.frame_bits(8) == 135
    assert [busload.frame_bits(n) for n in (0, 1, 4, 7)] == [55, 65, 95, 125]
    with pytest.raises(ValueError):
        busload.frame_bits(9)


def test_load_matches_hand_count() -> None:
    # per tick: SYNC(1 B) + 22 servo states (8 B) + 22 targets (4 B) + gyro, accel (7 B)
    # + 2 feet (8 B) + status, diag (8 B) + 8 teacher banks (8 B); 26 heartbeats (1 B) and the
    # command diagnostics (8 B, sent with the controller's heartbeat) a second
    per_tick = 65 + 22 * 135 + 22 * 95 + 2 * 125 + 2 * 135 + 2 * 135 + 8 * 135
    want = (per_tick * 50 + 26 * 65 + 135) / 1e6 * 100
    assert busload.bus_load_pct(20.0) == pytest.approx(want, rel=1e-12)
    assert busload.bus_load_pct(20.0) <= 70.0
    two_banks = (per_tick - 6 * 135) * 50 + 26 * 65 + 135
    assert busload.bus_load_pct(20.0, teach_banks=2) == pytest.approx(two_banks / 1e4, rel=1e-12)
    assert busload.bus_load_pct(5.0) > 100.0  # 200 Hz does not fit (22 servos x (RPDO + TPDO) + SYNC at 1 Mbit/s)


def test_cli() -> None:
    r = subprocess.run([sys.executable, "-m", "firmware.proto.busload"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "35.2 % of 1 Mbit/s" in r.stdout
    r = subprocess.run([sys.executable, "-m", "firmware.proto.busload", "--tick-ms", "5"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1  # over 70 %
    r = subprocess.run([sys.executable, "-m", "firmware.proto.busload", "--dbc", "/nonexistent.dbc"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "/nonexistent.dbc" in r.stderr and len(r.stderr.splitlines()) == 1
