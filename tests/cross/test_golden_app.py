"""Application-level golden run: the whole controller application (CAN frames in, CPG, CAN frames
out; firmware/app) on Cortex-M4F and Cortex-M0 under QEMU, on a recorded frame sequence, against
the host (issue 6, item 2, with sensor frames).

The recording is a host run (golden/app_record.c): the application in lockstep against a scripted
bus - teacher frames, the six driven servos' states (each reporting its last commanded position),
IMU and foot frames, SYNC - with LEARN before the first tick, FREE_RUN after the CPG locked
(cortex-m.mk: CM_APP_LEARN), and a store and a hold the command policy refuses. The replay
feeds those frames through the Cortex-M CAN receive ring and collects the transmit ring.
Independent of any C code, the transmitted frames are decoded here with cantools from the DBC
(firmware/proto/cpgwalk.dbc): while the CPG learns, each driven servo's target is the teacher
sample of that tick.
"""
from __future__ import annotations

import struct
from pathlib import Path

import cantools
import pytest

from tests.cross import cross, golden

VEC = cross.BUILD / "golden-vectors"
DBC = cross.FIRMWARE / "proto" / "cpgwalk.dbc"
PITCH = ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")  # ctrl_default_config's CPG joints


def read_tx_trace(path: Path) -> tuple[int, int, list[list[tuple[int, bytes]]]]:
    raw = path.read_bytes()
    magic, version, _zero, ticks, learn = struct.unpack_from("<5I", raw, 0)
    assert magic == 0x41475043 and version == 1
    groups, off = [], 20
    while off < len(raw):
        n, = struct.unpack_from("<I", raw, off)
        off += 4
        frames = []
        for _ in range(n):
            fid, lenflags, lo, hi = struct.unpack_from("<4I", raw, off)
            off += 16
            ln = lenflags & 0xFF
            frames.append((fid, struct.pack("<II", lo, hi)[:ln]))
        groups.append(frames)
    return ticks, learn, groups


@pytest.mark.parametrize("target", cross.TARGETS)
def test_app_replay_is_bit_identical_to_the_host(built: dict[str, Path], target: str, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built[target] / "app_6j.elf", tmp_path)
    assert r.returncode == 0, r.stdout
    assert "golden: matches the host run" in r.stdout
    log = cross.log_values(r.stdout)
    ticks, _, _ = read_tx_trace(VEC / "host_trace_app_6j.bin")
    assert int(log["syncs"]) == ticks and log["rx_dropped"] == "0" and log["rx_malformed"] == "0" and log["tx_errors"] == "0"
    host = (VEC / "host_trace_app_6j.bin").read_bytes()
    assert (tmp_path / "golden_trace.bin").read_bytes() == host


def test_host_replay_reproduces_the_recording(built: dict[str, Path]) -> None:
    """Replaying the recorded frames through the rings gives exactly what the recording sent."""
    assert (VEC / "app_record_tx_6j.bin").read_bytes() == (VEC / "host_trace_app_6j.bin").read_bytes()


def test_app_perturbed_replay_fails(built: dict[str, Path], tmp_path: Path) -> None:
    r = cross.run_qemu("cortex-m0", built["cortex-m0"] / "app_6j.elf", tmp_path, "perturb")
    assert r.returncode == 6, r.stdout


def test_transmitted_targets_follow_the_teacher_while_learning(built: dict[str, Path]) -> None:
    db = cantools.database.load_file(str(DBC))
    vec = golden.read_vectors(golden.vectors_file(6))
    assert tuple(vec.names) == PITCH
    ticks, learn, groups = read_tx_trace(VEC / "host_trace_app_6j.bin")
    assert len(groups) == ticks + 1  # boot + one group per tick
    node = {name: i + 1 for i, name in enumerate(
        ["hj1", "hj2", "raj1", "raj2", "raj3", "raj4", "laj1", "laj2", "laj3", "laj4", "rlj1", "rlj2",
         "rlj3", "rlj4", "rlj5", "rlj6", "llj1", "llj2", "llj3", "llj4", "llj5", "llj6"])}
    checked, modes = 0, []
    for k, frames in enumerate(groups[1:]):
        by_id = {fid: data for fid, data in frames}
        status = db.decode_message(0x1A0, by_id[0x1A0], decode_choices=False)
        modes.append(int(status["mode"]))
        assert frames[-1][0] == 0x1A0  # CTRL_STATUS is the last frame of a tick
        if k < learn and status["mode"] == golden.MODE_LEARNING:
            for i, name in enumerate(PITCH):
                cmd = db.decode_message(0x200 + node[name], by_id[0x200 + node[name]], scaling=False)
                assert cmd["target"] == vec.teach_pos[k * 6 + i], f"tick {k} {name}"
                assert cmd["counter"] == (k % 240) + 1
            checked += 1
    assert checked > 100
    assert modes[-1] == golden.MODE_FREE


def test_the_refused_commands_of_the_recording_are_answered(built: dict[str, Path]) -> None:
    """The recording sends STORE at learn/3 and HOLD at learn/2 while the CPG learns: the command
    policy refuses both (nothing learned; the gait runs). Decoded with cantools: each tick carries
    the EMCY answer 0xFF00 | reason with the command as info, and CTRL_DIAG_CMD counts it; the
    FREE_RUN after the CPG locked is accepted."""
    db = cantools.database.load_file(str(DBC))
    ticks, learn, groups = read_tx_trace(VEC / "host_trace_app_6j.bin")
    want = {learn // 3: (4, 0xFF02, "refused_unlearned"), learn // 2: (7, 0xFF01, "refused_state")}
    for k, (cmd, code, reason) in want.items():
        by_id = {fid: data for fid, data in groups[k + 1]}   # group 0 is the boot-up
        emcy = db.decode_message(0x0A0, by_id[0x0A0])
        assert (emcy["error_code"], emcy["info"]) == (code, cmd)
        d = db.decode_message(0x3A0, by_id[0x3A0], decode_choices=False)
        assert d["last_command"] == cmd and d[reason] == 1
    free = {fid: data for fid, data in groups[learn + 1]}
    d = db.decode_message(0x3A0, free[0x3A0], decode_choices=False)
    assert (d["last_command"], d["last_result"]) == (3, 0) and 0x0A0 not in free
    emcy_ticks = [k for k, g in enumerate(groups[1:]) if any(fid == 0x0A0 for fid, _ in g)]
    assert emcy_ticks == sorted(want)
