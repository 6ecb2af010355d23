"""One HIL scenario over a real SocketCAN vcan0: natively where the kernel has CAN, else inside the
QEMU guest of tests/guest (Debian's stock kernel, the host's filesystem shared in). The lockstep
result must not depend on the transport: the vcan0 bus log equals the host's UDP bus log of the
same scenario frame for frame (only the channel column differs)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from hil.firmware import FW_BIN
from hil.run import RunConfig, run_hil
from sim.bus.protocol import REPO_ROOT

WALK = REPO_ROOT / "sim" / "examples" / "example_walk6.csv"

try:
    from tests.guest import GuestError, GuestTimeout, run_on_vcan, venv_env
    _GUEST = None
except ImportError as exc:  # the guest tool is another part of the tree
    _GUEST = f"tests/guest is missing ({exc}); cannot get a kernel with vcan"

pytestmark = [pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make -C firmware)"),
              pytest.mark.skipif(_GUEST is not None, reason=_GUEST or "")]


def frames_of(log: Path) -> list[str]:
    """`(stamp) channel id#data dir` -> `(stamp) id#data dir` (drop the channel name)."""
    out = []
    for line in log.read_text().splitlines():
        stamp, _chan, rest = line.split(" ", 2)
        out.append(f"{stamp} {rest}")
    return out


@pytest.mark.slow
def test_hil_play_over_vcan0_matches_the_udp_run(tmp_path: Path) -> None:
    out, made = tmp_path / "vcan", tmp_path / "made"
    # in the guest (a throwaway kernel, root) also let the HIL create an interface itself: --bus vcan1
    cmd = (f"python -m hil run --bus vcan0 --scenario play --teacher {WALK} --seconds 1 --out {out} "
           f"--no-pictures --connect-timeout 60 --retry 2 --peer-timeout 5 && if [ -n \"$CPGWALK_IN_GUEST\" ]; then "
           f"python -m hil run --bus vcan1 --seconds 0.2 --out {made} --no-pictures --connect-timeout 60 --retry 2 "
           f"--peer-timeout 5; fi")   # generous: the emulated guest on a loaded machine can stall for a second
    try:
        r = run_on_vcan(cmd, timeout=400, cwd=REPO_ROOT, env=venv_env(), rw_dirs=[tmp_path])
    except GuestTimeout as exc:
        pytest.fail(f"guest timed out: {exc}; stdout so far: {exc.stdout!r}")
    except GuestError as exc:
        pytest.fail(f"guest failed: {exc}")
    assert r.returncode == 0, f"stdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    s = json.loads((out / "summary.json").read_text())
    assert s["bus"] == "vcan0" and s["ok"]
    assert s["ticks"] == 50 and (s["lost"], s["duplicate"], s["late"], s["malformed"]) == (0, 0, 0, 0)
    assert s["firmware_summary"]["ticks"] == 50 and s["firmware_summary"]["lost"] == 0
    if getattr(r, "in_guest", False):
        m = json.loads((made / "summary.json").read_text())
        assert m["ok"] and m["bus"] == "vcan1" and m["bus_choice"] == "created vcan1" and m["ticks"] == 10

    port = 56000 + os.getpid() % 1000
    udp = run_hil(RunConfig(scenario="play", teacher=WALK, seconds=1.0, bus="udp", port=port,
                            out=tmp_path / "udp", pictures=False, progress=False, retry_s=2.0, peer_timeout_s=5.0))
    assert udp.ok, udp.error
    a, b = frames_of(out / "bus.log"), frames_of(tmp_path / "udp" / "bus.log")
    assert len(a) == s["frames_on_bus"] > 50 * 50
    assert a == b
