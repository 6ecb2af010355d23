"""Signals and outputs of the hil commands, on real processes (python -m hil, cpgwalk-fw, the UDP bus).

A `python -m hil run` / `demo` in its tick loop gets SIGTERM or SIGINT from outside, as `kill`,
CI runners and Ctrl-C deliver them; checked from the files it leaves, read here on their own: the
exit status is 128 + the signal, the firmware's own exit summary is in firmware.log and in
summary.json, the bus log is kept as bus.log.failed (python-can's reader parses it), no temporary
file stays. And a failed run never leaves an earlier run's outputs beside its own.
"""
from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.firmware import FW_BIN, ERROR_PREFIX, Firmware
from hil.run import RunConfig, run_hil
from sim.bus.protocol import REPO_ROOT

pytestmark = pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make -C firmware)")

_ports = itertools.count(53000 + (os.getpid() % 500) * 8)
WAIT_S = 120.0   # hang guards on a shared machine, never timing assertions


def _start(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "hil", *args], cwd=REPO_ROOT, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_ticks(proc: subprocess.Popen, folder: Path, min_bytes: int = 20_000) -> None:
    """Until the run's temporary bus log has grown (the tick loop is running), or the guard ends."""
    tmp = folder / f".bus.log.{proc.pid}.tmp"
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"exited early with {proc.returncode}: {err[-2000:]}")
        if tmp.exists() and tmp.stat().st_size >= min_bytes:
            return
        time.sleep(0.05)
    proc.kill()
    proc.communicate()
    pytest.fail(f"{tmp} did not grow within {WAIT_S} s")


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"no exit within {WAIT_S} s after the signal: {err[-2000:]}")
    return proc.returncode, out, err


def _no_temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp") or ".tmp." in p.name]


def _check_interrupted_run(folder: Path, sig: signal.Signals) -> dict:
    s = json.loads((folder / "summary.json").read_text())
    assert s["ok"] is False and s["interrupted_by"] == sig.name and s["error"].startswith(f"interrupted by {sig.name}")
    # the firmware was stopped by the HIL (SIGTERM) and printed its exit summary: kept in both places
    log = (folder / "firmware.log").read_text()
    assert "stopped by SIGTERM" in log or "stopped by SIGINT" in log, log[-500:]
    ticks = int(log.rsplit("summary: ticks=", 1)[1].split()[0])
    assert ticks > 0 and s["firmware_summary"]["ticks"] == ticks
    # the bus log as far as it went, as a failed run's: readable by python-can, never a bus.log
    assert not (folder / "bus.log").exists()
    frames = list(can.CanutilsLogReader(str(folder / "bus.log.failed")))
    assert len(frames) == s["frames_on_bus"] > 0
    assert _no_temporaries(folder) == []
    return s


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"])
def test_hil_run_interrupted_keeps_complete_outputs_and_exits_128_plus_the_signal(
        tmp_path: Path, sig: signal.Signals, status: int) -> None:
    out = tmp_path / "run"
    proc = _start(["run", "--scenario", "stand", "--seconds", "120", "--bus", "udp", "--port", str(next(_ports)),
                   "--out", str(out), "--no-pictures"])
    _wait_for_ticks(proc, out)
    proc.send_signal(sig)
    rc, stdout, stderr = _finish(proc)
    assert rc == status, stderr[-2000:]
    assert stderr.strip().splitlines()[-1] == f"hil: error: interrupted by {sig.name}"
    assert "Traceback" not in stderr
    s = _check_interrupted_run(out, sig)
    assert 0 < s["ticks"] < 6000 and s["sim_seconds"] < 120
    assert s["firmware_status"] == 0   # it ended on the HIL's SIGTERM, cleanly


def test_hil_demo_interrupted_exits_143_and_says_so(tmp_path: Path) -> None:
    """SIGTERM while the demo learns: the learning run's outputs as above, the same exit status as
    `hil run`, one line saying what happened (not "walk walk failed"), no demo.json."""
    out = tmp_path / "demo"
    proc = _start(["demo", "--out", str(out), "--bus", "udp", "--port", str(next(_ports)), "--no-progress"])
    _wait_for_ticks(proc, out / "learn")
    proc.send_signal(signal.SIGTERM)
    rc, stdout, stderr = _finish(proc)
    assert rc == 143, stderr[-2000:]
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("hil demo: interrupted by SIGTERM;") and " failed:" not in last and "walk walk" not in stderr
    assert "Traceback" not in stderr
    _check_interrupted_run(out / "learn", signal.SIGTERM)
    assert not (out / "demo.json").exists() and _no_temporaries(out) == []


def test_a_failed_run_never_leaves_the_earlier_runs_outputs_beside_its_own(tmp_path: Path) -> None:
    """Run 1 succeeds, run 2 into the same folder fails (the controller is killed): the folder then
    holds run 2's outputs only, and run 1's are in previous/, unchanged."""
    out = tmp_path / "same"
    common = dict(scenario="stand", bus="udp", out=out, pictures=False, progress=False, retry_s=2.0)
    r1 = run_hil(RunConfig(seconds=1.0, port=next(_ports), peer_timeout_s=5.0, **common))
    assert r1.ok, r1.error
    first = {n: (out / n).read_bytes() for n in ("bus.log", "summary.json", "firmware.log", "run.npz")}
    r2 = run_hil(RunConfig(seconds=5.0, port=next(_ports), peer_timeout_s=1.0, kill_firmware_at=20, **common))
    assert not r2.ok and "exited with status -9" in r2.error
    assert (out / "bus.log.failed").exists() and not (out / "bus.log").exists()
    assert json.loads((out / "summary.json").read_text())["ok"] is False
    assert sorted(p.name for p in (out / "previous").iterdir()) == sorted(first)
    for n, data in first.items():
        assert (out / "previous" / n).read_bytes() == data, n
    # a third run sets run 2's aside in turn: one earlier generation is kept
    r3 = run_hil(RunConfig(seconds=0.5, port=next(_ports), peer_timeout_s=5.0, **common))
    assert r3.ok and (out / "bus.log").exists() and not (out / "bus.log.failed").exists()
    assert (out / "previous" / "bus.log.failed").exists() and not (out / "previous" / "bus.log").exists()


def test_a_killed_runs_temporary_files_are_removed_by_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "k"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          timeout=60).stdout.strip()
    stale = out / f".bus.log.{dead}.tmp"
    stale.write_text("(0.000000) udp0 080#01 R\n")
    r = run_hil(RunConfig(scenario="stand", seconds=0.5, bus="udp", port=next(_ports), out=out, pictures=False,
                          progress=False, retry_s=2.0, peer_timeout_s=5.0))
    assert r.ok, r.error
    assert not stale.exists() and _no_temporaries(out) == []


def test_the_error_line_quotes_the_firmwares_error_line_not_its_last_line(tmp_path: Path) -> None:
    """cpgwalk-fw marks errors 'cpgwalk-fw: error: ' (host_main.c); an info or warning line after
    the error, or a warning that merely contains ': error: ', is never what is quoted."""
    script = tmp_path / "fake-fw"
    script.write_text("#!/bin/sh\n"
                      "echo 'cpgwalk-fw: info: lockstep on udp 239.74.163.2' >&2\n"
                      "echo 'cpgwalk-fw: error: option --joints: unknown joint xx' >&2\n"
                      "echo 'cpgwalk-fw: warn: tick 3: rx: error: frame dropped (a=1, b=2)' >&2\n"
                      "echo 'cpgwalk-fw: info: summary: ticks=0 rx=0' >&2\n"
                      "exit 2\n")
    script.chmod(0o755)
    fw = Firmware([], tmp_path / "firmware.log", script)
    assert fw.wait(30.0) == 2
    assert fw.alive_problem() == (f"firmware process {fw.pid} exited with status 2: "
                                  f"{ERROR_PREFIX}option --joints: unknown joint xx")
    quiet = tmp_path / "quiet-fw"
    quiet.write_text("#!/bin/sh\necho 'cpgwalk-fw: info: lockstep on udp' >&2\nkill -9 $$\n")
    quiet.chmod(0o755)
    fw2 = Firmware([], tmp_path / "quiet.log", quiet)
    fw2.wait(30.0)
    assert fw2.alive_problem() == (f"firmware process {fw2.pid} exited with status -9 (killed by SIGKILL), "
                                   f"no error line in {tmp_path / 'quiet.log'}")
