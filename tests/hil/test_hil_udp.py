"""The HIL end to end on the host: the real firmware process (cpgwalk-fw --lockstep) and the
simulated robot on the host-local UDP bus. Checked against the physics (standing height measured
on the real server, tests/simspark/recordings/PROVENANCE.md), the teacher file, and the bus log read back with cantools and
python-can's own log reader (independent of sim.bus)."""
from __future__ import annotations

import itertools
import os
import signal
import threading
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil.firmware import FW_BIN
from hil.run import RunConfig, RunResult, run_hil
from sim.bus.protocol import DBC_PATH, REPO_ROOT
from sim.record import load_recording

pytestmark = pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make -C firmware)")

WALK = REPO_ROOT / "sim" / "examples" / "example_walk6.csv"   # the simulator's open-loop example gait
_ports = itertools.count(52000 + (os.getpid() % 500) * 8)


# Generous timeouts: this machine is shared, and a stalled process must not turn into a SYNC retry
# (which would add frames to the log) or a lost peer; the tests of those paths set their own.
ROBUST = {"retry_s": 2.0, "peer_timeout_s": 5.0}


def run(tmp_path: Path, name: str, **kw) -> RunResult:
    for k, v in ROBUST.items():
        kw.setdefault(k, v)
    cfg = RunConfig(bus="udp", port=next(_ports), out=tmp_path / name, pictures=False, progress=False, **kw)
    res = run_hil(cfg)
    print("\n".join(res.lines))   # shown by pytest when a test fails
    return res


def read_log(path: Path) -> list[can.Message]:
    return list(can.CanutilsLogReader(str(path)))


def test_stand_keeps_the_robot_up_and_every_tick_is_complete(tmp_path: Path) -> None:
    res = run(tmp_path, "stand", scenario="stand", seconds=3.0)
    s = res.summary
    assert res.ok, res.error
    assert s["ticks"] == 150 and s["sim_seconds"] == pytest.approx(3.0)
    assert not s["fell"]
    assert (s["lost"], s["duplicate"], s["late"], s["sync_retries"], s["malformed"]) == (0, 0, 0, 0, 0)
    fw = s["firmware_summary"]
    assert fw["ticks"] == 150 and fw["lost"] == 0 and fw["malformed"] == 0 and fw["watchdog_trips"] == 0
    db = cantools.database.load_file(str(DBC_PATH))
    frames = read_log(tmp_path / "stand" / "bus.log")
    assert len(frames) == s["frames_on_bus"]
    syncs = [db.decode_message(m.arbitration_id, m.data)["counter"] for m in frames if m.arbitration_id == 0x080]
    status = [db.decode_message(m.arbitration_id, m.data)["counter"] for m in frames if m.arbitration_id == 0x1A0]
    assert syncs == list(range(1, 151)) and status == syncs
    cmds = [m for m in frames if 0x201 <= m.arbitration_id <= 0x216]
    assert len(cmds) == 22 * 150
    assert all(db.decode_message(m.arbitration_id, m.data)["target"] == 0 for m in cmds)
    # the drives answer from the controller's NMT start on, which ends its CANopen boot before
    # SYNC 1: the initial states echo 0, then every tick 1..150
    states = [db.decode_message(m.arbitration_id, m.data) for m in frames if m.arbitration_id == 0x18D]
    assert [d["counter"] for d in states] == list(range(0, 151))
    # all joints held at 0: the real server settles the torso centre at 0.3829 m (tests/simspark/recordings/PROVENANCE.md)
    height = float(load_recording(tmp_path / "stand" / "run.npz").field("torso_pos")[-1, 2])
    assert abs(height - 0.3829) < 0.01, height


def test_learn_streams_the_teacher_and_the_controller_passes_it_through(tmp_path: Path) -> None:
    from teachers.teacher_file import read_teacher
    res = run(tmp_path, "learn", scenario="learn", seconds=4.0, teacher=WALK)
    s = res.summary
    assert res.ok, res.error
    assert s["ctrl_status"]["mode"] == 1 and s["ctrl_status"]["teacher_needed"] == 1   # still learning
    assert s["ctrl_diag"]["rx_lost"] == 0        # every teacher bank arrived fresh at every tick
    assert s["teacher_ticks"] == 200 and s["lost"] == 0
    # the targets on the bus are the teacher at each tick's instant (LEARNING passes it through)
    db = cantools.database.load_file(str(DBC_PATH))
    tch = read_teacher(WALK)
    from teachers.playback import LoopedTeacher
    ref = LoopedTeacher(tch).at(np.arange(200) * 0.02)
    node = {"rlj3": 13, "rlj4": 14, "rlj5": 15, "llj3": 19, "llj4": 20, "llj5": 21}
    frames = read_log(tmp_path / "learn" / "bus.log")
    for j, name in enumerate(tch.joints):
        got = [db.decode_message(m.arbitration_id, m.data) for m in frames if m.arbitration_id == 0x200 + node[name]]
        assert [g["counter"] for g in got] == list(range(1, 201))
        err = np.abs(np.array([g["target"] for g in got]) - ref[:, j])
        assert err.max() <= 1.5e-4, (name, err.max())    # 1e-4 rad wire resolution
    # and the robot walks that teacher through the firmware (the file's own open-loop result:
    # 4.6 m in 10 s, so a 4 s run gets well over a metre and stays up)
    assert not s["fell"] and s["distance_m"] > 1.0


def test_lockstep_runs_give_identical_bus_logs(tmp_path: Path) -> None:
    a = run(tmp_path, "a", scenario="play", seconds=2.0, teacher=WALK)
    b = run(tmp_path, "b", scenario="play", seconds=2.0, teacher=WALK)
    assert a.ok and b.ok
    la, lb = (tmp_path / "a" / "bus.log").read_bytes(), (tmp_path / "b" / "bus.log").read_bytes()
    assert la.count(b"\n") == a.summary["frames_on_bus"] > 100 * 50
    assert la == lb
    ra, rb = np.load(tmp_path / "a" / "run.npz"), np.load(tmp_path / "b" / "run.npz")
    assert np.array_equal(ra["frames"], rb["frames"])   # and the robot moved bit for bit the same


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "frozen"])
def test_a_controller_that_dies_mid_run_is_a_one_line_error(tmp_path: Path, sig: int) -> None:
    box: dict = {}

    def go() -> None:
        box["r"] = run(tmp_path, "dead", scenario="stand", seconds=10.0, kill_firmware_at=40, kill_signal=sig,
                       peer_timeout_s=1.0)

    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(60.0)                                  # a hang guard, not a timing assertion
    assert not th.is_alive(), "the HIL hung on a dead controller"
    res: RunResult = box["r"]
    assert not res.ok and res.error and "\n" not in res.error
    if sig == signal.SIGKILL:
        assert "exited with status -9" in res.error
    else:
        assert "no CTRL_STATUS for SYNC 40" in res.error
    assert res.summary["ticks"] == 39
    assert (tmp_path / "dead" / "bus.log.failed").exists() and not (tmp_path / "dead" / "bus.log").exists()
    assert res.firmware_pid is not None and not Path(f"/proc/{res.firmware_pid}").exists()  # ended and reaped


def test_cli_bad_input_is_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys
    bad = tmp_path / "bad.csv"
    bad.write_text("# source: x\n# period: 0.5\nt,rlj3\n0,0.1\n0.01,abc\n")
    r = subprocess.run([sys.executable, "-m", "hil", "run", "--scenario", "play", "--teacher", str(bad),
                        "--bus", "udp", "--port", str(next(_ports)), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120, cwd=REPO_ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hil: error:") and str(bad) in lines[0]
    assert not (tmp_path / "o" / "bus.log").exists()


def test_realtime_the_drives_answer_every_sync_of_the_controller(tmp_path: Path) -> None:
    """cpgwalk-fw produces SYNC on its own clock; each SYNC(c) must be answered by the 22 drives,
    the IMU and the feet echoing c (CiA 402 CSP). Timing on a loaded machine may trip the
    controller's watchdog (that is its job); the frame logic checked here does not depend on it."""
    res = run(tmp_path, "rt", scenario="stand", seconds=2.0, realtime=True)
    assert res.ok, res.error
    assert res.summary["ticks"] == 100 and res.summary["firmware_summary"]["ticks"] == 100
    db = cantools.database.load_file(str(DBC_PATH))
    frames = read_log(tmp_path / "rt" / "bus.log")
    answered: dict[int, set[int]] = {}
    current = None
    for m in frames:
        if m.arbitration_id == 0x080:
            current = db.decode_message(0x080, m.data)["counter"]
            answered[current] = set()
        elif current is not None and (0x181 <= m.arbitration_id <= 0x199 or m.arbitration_id == 0x297):
            d = db.decode_message(m.arbitration_id, m.data)
            assert d["counter"] == current            # the answer echoes the SYNC it follows
            answered[current].add(m.arbitration_id)
    expected = set(range(0x181, 0x197)) | {0x197, 0x297, 0x198, 0x199}
    assert sorted(answered) == list(range(1, 101))
    assert all(ids == expected for ids in answered.values())


@pytest.mark.slow
def test_learn_store_then_free_run_walks_from_the_stored_parameters(tmp_path: Path) -> None:
    """The product end to end over the bus: the controller learns the example gait from the
    streamed teacher, stores its parameters (CTRL_CMD store), and a fresh controller loaded from
    them (--load) walks the robot on its own, with no teacher on the bus."""
    nv = tmp_path / "nv"
    learn = run(tmp_path, "learn", scenario="learn", seconds=90.0, teacher=WALK, nv_dir=nv)
    assert learn.ok, learn.error
    s = learn.summary
    assert s["switched_to_free_at_s"] is not None and s["ctrl_status"]["mode"] == 3
    # the generator runs at the teacher's frequency: 2 pi / period of the file
    from teachers.teacher_file import read_teacher
    assert s["ctrl_status"]["omega"] == pytest.approx(2 * np.pi / read_teacher(WALK).period, rel=2e-3)
    assert (nv / "cpg_params_0.bin").exists()
    free = run(tmp_path, "free", scenario="free", seconds=10.0, teacher=WALK, nv_dir=nv)
    assert free.ok, free.error
    f = free.summary
    assert f["ctrl_status"]["mode"] == 3 and f["teacher_ticks"] == 0
    db = cantools.database.load_file(str(DBC_PATH))
    frames = read_log(tmp_path / "free" / "bus.log")
    assert not any(m.arbitration_id == 0x320 for m in frames)          # no teacher on the bus
    knee = np.array([db.decode_message(m.arbitration_id, m.data)["target"] for m in frames if m.arbitration_id == 0x20E])
    assert knee.size == 500 and np.ptp(knee[100:]) > 0.3                # the CPG moves the knee
    assert not f["fell"] and f["distance_m"] > 1.0


def test_garbage_on_the_bus_is_counted_and_moves_no_joint(tmp_path: Path) -> None:
    """A third party floods the bus during a stand: unknown ids, wrong lengths, an out-of-range
    target and a wrong-length target for the rlj3 drive, extended frames, datagrams that are not
    frames. Both ends count and ignore them; the rlj3 drive answers each bad RPDO with an EMCY
    (0x8200 range, 0x8210 length) and its setpoint never moves."""
    from sim.bus.udp_loopback import LoopbackUdpBus
    port = next(_ports)
    bad = [can.Message(arbitration_id=0x555, data=b"\x01\x02", is_extended_id=False),            # unknown id
           can.Message(arbitration_id=0x20D, data=b"\x00\x01", is_extended_id=False),            # rlj3 RPDO, 2 bytes
           can.Message(arbitration_id=0x20D, data=(20000).to_bytes(2, "little", signed=True) + b"\x01\x05",
                       is_extended_id=False),                                                    # rlj3 target 2 rad
           can.Message(arbitration_id=0x18D, data=b"\x00", is_extended_id=False),                # short servo state
           can.Message(arbitration_id=0x1ABCDEF, data=b"\x00" * 8, is_extended_id=True)]         # extended
    tool = LoopbackUdpBus("239.74.163.2", port)
    injected = {"frames": 0, "ticks": 0}

    def flood(a) -> None:
        if 10 <= a.k < 20:
            for m in bad:
                tool.send(m)
            tool.send_raw(b"\xc1 not a frame")
            injected["frames"] += len(bad)
            injected["ticks"] += 1

    try:
        res = run_hil(RunConfig(bus="udp", port=port, out=tmp_path / "g", pictures=False, progress=False,
                                scenario="stand", seconds=1.0, **ROBUST), on_tick=flood)
    finally:
        tool.shutdown()
    print("\n".join(res.lines))
    s = res.summary
    assert res.ok, res.error
    assert injected["ticks"] == 10
    assert s["malformed"] == injected["frames"]          # every bad frame seen and counted by the simulator side
    assert s["node_emcy"] == 2 * 10                       # rlj3: one EMCY per bad RPDO
    assert s["ctrl_diag"]["rx_malformed"] >= 4 * 10       # the controller counts them too (and the 2 rad target)
    assert not s["fell"]
    tgt = load_recording(tmp_path / "g" / "run.npz").field("target")[:, 12]
    assert np.all(tgt == 0.0)                             # rlj3's setpoint never left the controller's 0
    db = cantools.database.load_file(str(DBC_PATH))
    emcy = [db.decode_message(m.arbitration_id, m.data) for m in read_log(tmp_path / "g" / "bus.log")
            if m.arbitration_id == 0x08D]
    assert sorted({e["error_code"] for e in emcy}) == [0x8200, 0x8210]


def test_a_controller_not_in_lockstep_is_a_clear_error(tmp_path: Path) -> None:
    """A controller started by hand in real time (it produces SYNC itself) with the HIL in lockstep:
    two SYNC producers on one bus is refused with one line, not a confused run."""
    from hil.firmware import Firmware
    port = next(_ports)
    # --canopen-boot none: it produces SYNC at once (its boot would wait for drives first)
    fw = Firmware(["--bus", "udp", "--port", str(port), "--ticks", "500", "--canopen-boot", "none"], tmp_path / "fw.log")
    try:
        res = run_hil(RunConfig(bus="udp", port=port, out=tmp_path / "c", pictures=False, progress=False,
                                scenario="stand", seconds=2.0, external_controller=True, **ROBUST))
    finally:
        fw.stop()
    print("\n".join(res.lines))
    assert not res.ok and "another SYNC producer" in res.error and "\n" not in res.error
