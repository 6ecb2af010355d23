"""Reads a HIL bus log (candump -L, simulated-time stamps; sim/bus/buslog.py) back into per-tick
arrays: what the controller sent to the servos, what the teacher player sent to the controller,
and the controller's status. Decoded with the one protocol description (the DBC, through
sim.bus.protocol), independently of what the HIL recorded while it ran.

    from hil.bustrace import read_bus_log
    bt = read_bus_log("out/demo/learn/bus.log")
    bt.t, bt.targets[:, node - 1], bt.teacher[:, joint], bt.mode, bt.omega, bt.k, bt.err

Tick k starts with the simulator's SYNC k (a repeated SYNC with the same counter is a retry of the
same tick). The teacher sample of tick k is the CTRL_TEACH frames sent before SYNC k (they echo
the previous counter); the targets and the status of tick k are the controller's SERVO_CMD /
CTRL_STATUS frames carrying SYNC k's counter. A tick's time is its cycle start on the log's
simulated clock (the stamp of SYNC k rounded down to the tick grid).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import can
import numpy as np

from sim.base.robot import TICK_S
from sim.bus.protocol import FrameError, Protocol

N_SERVOS = 22


class BusLogError(ValueError):
    """A bus log that cannot be read (one line: file and what)."""


@dataclass
class BusTrace:
    tick_s: float
    joint_names: tuple[str, ...]      # servo node n is joint_names[n - 1]
    t: np.ndarray                     # (n,) s, simulated time of each tick (SYNC 1 at 0)
    targets: np.ndarray               # (n, 22) rad, SERVO_CMD targets (nan: none seen)
    teacher: np.ndarray               # (n, 22) rad, CTRL_TEACH samples for the tick (nan: none)
    mode: np.ndarray                  # (n,) CTRL_STATUS mode (-1: none)
    stage: np.ndarray
    teacher_needed: np.ndarray
    omega: np.ndarray                 # rad/s
    k: np.ndarray
    err: np.ndarray                   # fraction of amplitude
    commands: list[tuple[int, int, int]]   # (tick the command was sent before, command, arg)
    gyro_z: np.ndarray = field(default_factory=lambda: np.zeros(0))   # (n,) rad/s, the IMU_GYRO z
    #                                  the controller had fresh for the tick (it echoes the previous SYNC; nan: none)

    def col(self, joint: str) -> int:
        return self.joint_names.index(joint)

    @property
    def n(self) -> int:
        return int(self.t.size)


class _Frame:
    """One log line as proto.decode reads a can.Message."""
    __slots__ = ("timestamp", "arbitration_id", "data")
    is_extended_id = is_remote_frame = is_error_frame = is_fd = False

    def __init__(self, timestamp: float, arbitration_id: int, data: bytes) -> None:
        self.timestamp, self.arbitration_id, self.data = timestamp, arbitration_id, data


def read_frames(path: Path, ids: Optional[set[int]] = None) -> list:
    """The frames of a candump -L log (only those with an id in `ids`, if given). The lines the HIL
    writes (classic frames with a standard id: `(t) chan III#DATA R|T`) are split here, several
    times faster than python-can's reader; a log with any other line (extended, remote, error, FD)
    is read by python-can's CanutilsLogReader."""
    out: list = []
    with open(path, encoding="ascii", errors="replace") as f:
        for line in f:
            p = line.split()
            if len(p) != 4 or len(p[2]) < 4 or p[2][3] != "#" or p[3] not in ("R", "T") or p[0][:1] != "(":
                if not p:
                    continue
                return _python_can(path, ids)
            try:
                fid = int(p[2][:3], 16)
                if ids is None or fid in ids:
                    out.append(_Frame(float(p[0][1:-1]), fid, bytes.fromhex(p[2][4:])))
            except ValueError:
                return _python_can(path, ids)   # python-can says what is wrong
    return out


def _python_can(path: Path, ids: Optional[set[int]]) -> list:
    return [m for m in can.CanutilsLogReader(str(path)) if ids is None or m.arbitration_id in ids]


def read_bus_log(path: str | Path, tick_s: float = TICK_S, proto: Protocol | None = None) -> BusTrace:
    path = Path(path)
    proto = proto or Protocol()
    id_sync = proto.by_name["SYNC"].frame_id
    id_status = proto.by_name["CTRL_STATUS"].frame_id
    id_teach = proto.by_name["CTRL_TEACH"].frame_id
    id_cmd = proto.by_name["CTRL_CMD"].frame_id
    id_gyro = proto.by_name["IMU_GYRO"].frame_id
    cmd_ids = {i.frame_id for i in proto.by_name.values() if i.kind == "servo_cmd"}
    wanted = cmd_ids | {id_sync, id_status, id_teach, id_cmd, id_gyro}
    try:
        msgs = read_frames(path, wanted)
    except (OSError, ValueError) as exc:
        raise BusLogError(f"{path}: cannot read the bus log: {exc}") from None

    ts: list[float] = []
    tgt: list[np.ndarray] = []
    tch: list[np.ndarray] = []
    stat: list[tuple[float, ...]] = []
    commands: list[tuple[int, int, int]] = []
    gyro: list[float] = []
    pending_teach = np.full(N_SERVOS, np.nan)
    pending_gyro = (None, math.nan)   # (counter it echoes, z) of the last IMU_GYRO before a SYNC
    counter = None
    for m in msgs:
        fid = m.arbitration_id
        if fid not in wanted:
            continue
        try:
            d = proto.decode(m)
        except FrameError:
            continue   # malformed frames are counted by both ends during the run; not data
        v = d.values
        if fid == id_sync:
            c = int(v["counter"])
            if c == counter:
                continue   # a retry of the same tick
            # the controller's rule: the gyro is fresh when it echoes the previous SYNC (0 before the first)
            gyro.append(pending_gyro[1] if pending_gyro[0] == (counter if counter is not None else 0) else math.nan)
            counter = c
            ts.append(math.floor(float(m.timestamp) / tick_s + 1e-6) * tick_s)
            tgt.append(np.full(N_SERVOS, np.nan))
            tch.append(pending_teach)
            pending_teach = np.full(N_SERVOS, np.nan)
            stat.append((-1, -1, -1, np.nan, np.nan, np.nan))
        elif fid == id_teach:
            b = int(v["bank"])
            for j, bank in proto.teach_bank_of.items():
                if bank == b and f"teach_{j}" in v:
                    pending_teach[proto.joint_names.index(j)] = float(v[f"teach_{j}"])
        elif fid == id_cmd:
            commands.append((len(ts) + 1, int(v["command"]), int(v["arg"])))
        elif fid == id_gyro:
            pending_gyro = (int(v["counter"]), float(v["z"]))
        elif not ts or int(v.get("counter", -1)) != counter:
            continue   # before the first SYNC, or late
        elif fid in cmd_ids:
            tgt[-1][d.node - 1] = float(v["target"])
        elif fid == id_status:
            stat[-1] = (int(v["mode"]), int(v["stage"]), int(v["teacher_needed"]), float(v["omega"]),
                        float(v["k"]), float(v["error"]))
    if not ts:
        raise BusLogError(f"{path}: no SYNC in the log")
    s = np.array(stat, dtype=float)
    # the controller's CANopen boot comes before simulated time runs; the log stamps the cycles after it
    # by whole ticks (sim/bus/buslog.py boot_end): SYNC 1 is the run's t = 0
    t = np.array(ts) - ts[0]
    return BusTrace(tick_s, proto.joint_names, t, np.array(tgt), np.array(tch),
                    s[:, 0].astype(int), s[:, 1].astype(int), s[:, 2].astype(int), s[:, 3], s[:, 4], s[:, 5],
                    commands, np.array(gyro))
