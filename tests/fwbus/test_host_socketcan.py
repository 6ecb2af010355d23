"""The firmware host program over a real SocketCAN bus (vcan0), with python-can's socketcan
interface playing the simulator side (tests/fwbus/socketcan_check.py).

This machine's kernel has no CAN: the native test is skipped here with that reason, and
test_socketcan_in_guest runs the same check inside the QEMU guest of tests/guest (Debian's stock
kernel, vcan0 up). On a kernel with CAN the native test runs directly and the guest one is skipped.
"""
from __future__ import annotations

import os
import shutil
import time

import pytest

from tests.fwbus import socketcan_check
from tests.fwbus.build_util import ROOT, build_firmware
from tests.guest import have_vcan, run_on_vcan, venv_env

IFACE = "vcan0"
IN_GUEST = os.environ.get("CPGWALK_IN_GUEST") == "1"


@pytest.mark.skipif(not have_vcan(IFACE), reason=f"no usable {IFACE}: this kernel has no SocketCAN "
                    "(test_socketcan_in_guest runs the same check in a QEMU guest that has one)")
def test_socketcan_lockstep_native() -> None:
    socketcan_check.check(IFACE)


@pytest.mark.skipif(have_vcan(IFACE) or IN_GUEST, reason=f"{IFACE} exists natively: the native test ran")
def test_socketcan_in_guest() -> None:
    if shutil.which("qemu-system-x86_64") is None:
        pytest.skip("qemu-system-x86_64 missing (bash .ci/bootstrap.sh installs it)")
    build_firmware()  # on the host: the guest sees the same build/ directory
    t0 = time.monotonic()
    r = run_on_vcan([str(ROOT / ".venv" / "bin" / "python"), "-m", "tests.fwbus.socketcan_check",
                     "--channel", IFACE], timeout=400, cwd=ROOT, env=venv_env())
    print(f"guest run {time.monotonic() - t0:.1f} s (in guest: {getattr(r, 'in_guest', '?')})")
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}"
    assert "socketcan_check: OK on vcan0" in r.stdout, r.stdout
