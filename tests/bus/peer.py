"""A small stand-in for the simulator side of the cpgwalk bus, for the firmware tests.

It plays 22 CiA 402 servo drives in cyclic synchronous position mode (each follows its target
with a first-order lag, in integer bus units, so runs are exactly repeatable), can stream a
teacher and commands, inject garbage, and records every frame it sees and sends. The frame flow
is the one firmware/proto/README.md describes; in lockstep it is the SYNC producer:

    TPDO(echo 0) x22, [teacher], SYNC(1)   ->  firmware: SERVO_CMD(1) x22, ..., CTRL_STATUS(1)
    apply targets, step, TPDO(echo 1), [teacher(echo 1)], SYNC(2)   ->   ...
"""
from __future__ import annotations

import collections
import dataclasses
import math
import time
from typing import Callable, Iterable

import can

N_SERVOS = 22
ID_SYNC = 0x080
ID_STATUS = 0x1A0
ID_DIAG = 0x2A0
ID_DIAG_CMD = 0x3A0
ID_CMD = 0x220
ID_TEACH = 0x320
ID_HB_CTRL = 0x720
ID_EMCY_CTRL = 0x0A0
ID_NMT = 0x000
FW_IDS = {ID_STATUS, ID_DIAG, ID_DIAG_CMD, ID_HB_CTRL, ID_EMCY_CTRL, ID_NMT} | {0x200 + n for n in range(1, N_SERVOS + 1)}
JOINTS = ["hj1", "hj2", "raj1", "raj2", "raj3", "raj4", "laj1", "laj2", "laj3", "laj4",
          "rlj1", "rlj2", "rlj3", "rlj4", "rlj5", "rlj6", "llj1", "llj2", "llj3", "llj4", "llj5", "llj6"]


class PeerError(RuntimeError):
    pass


def next_counter(c: int) -> int:
    return 1 if c >= 240 or c == 0 else c + 1


def i16(v: int) -> bytes:
    return int(v).to_bytes(2, "little", signed=True)


def msg(fid: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


@dataclasses.dataclass
class Tick:
    """What the firmware answered to one SYNC."""
    counter: int
    targets: dict[int, int]       # node -> target (1e-4 rad)
    control: dict[int, int]       # node -> control bits
    target_counters: set[int]
    status: bytes
    diag: bytes | None
    emcy: list[bytes]
    order: list[int]              # ids in arrival order
    diag_cmd: bytes | None = None  # CTRL_DIAG_CMD, when the tick sent one


def teach_frames(counter: int, sample: dict[str, int]) -> list[can.Message]:
    """CTRL_TEACH frames carrying `sample` (joint name -> 1e-4 rad), bank by bank."""
    out = []
    for bank in range(8):
        names = JOINTS[3 * bank:3 * bank + 3]
        if not any(n in sample for n in names):
            continue
        vals = [sample.get(n, 0) for n in names] + [0] * (3 - len(names))
        out.append(msg(ID_TEACH, bytes([bank, counter]) + b"".join(i16(v) for v in vals)))
    return out


class Peer:
    def __init__(self, bus: can.BusABC, *, port: int = 0, lag_num: int = 1, lag_den: int = 2) -> None:
        self.bus = bus
        self.port = port  # the UDP port (for raw garbage datagrams), 0 when not UDP
        self.pos = [0] * N_SERVOS          # servo positions, 1e-4 rad
        self.target = [0] * N_SERVOS
        self.lag = (lag_num, lag_den)
        self.log: list[tuple[str, int, bytes]] = []
        self.ticks: list[Tick] = []
        self.heartbeats: list[bytes] = []
        self.undecodable = 0
        self.retries = 0
        # python-can's udp_multicast bus receives its own frames (multicast loopback) and does not
        # say who sent a datagram: frames we sent with a firmware id are expected back once each
        self._own: collections.Counter[tuple[int, bytes]] = collections.Counter()

    # -- bus helpers --
    def send(self, m: can.Message) -> None:
        self.bus.send(m)
        if m.arbitration_id in FW_IDS and self.port:
            self._own[(m.arbitration_id, bytes(m.data))] += 1
        self.log.append(("tx", m.arbitration_id, bytes(m.data)))

    def recv_fw(self, timeout: float) -> can.Message | None:
        """Next frame sent by the firmware (own frames, looped back by the bus, are skipped)."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            try:
                m = self.bus.recv(left)
            except can.CanOperationError:
                # python-can raises on a datagram that is not a frame map (garbage on the bus):
                # a bus node must survive it, like the firmware does
                self.undecodable += 1
                continue
            if m is None:
                return None
            key = (m.arbitration_id, bytes(m.data))
            if self._own[key] > 0:
                self._own[key] -= 1
                continue
            if m.arbitration_id in FW_IDS and not m.is_extended_id:
                self.log.append(("rx", m.arbitration_id, bytes(m.data)))
                return m

    def wait_boot(self, timeout: float = 10.0) -> bytes:
        """Waits for the controller's boot-up or heartbeat."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv_fw(end - time.monotonic())
            if m is not None and m.arbitration_id == ID_HB_CTRL:
                self.heartbeats.append(bytes(m.data))
                return bytes(m.data)
        raise PeerError(f"no heartbeat from the controller within {timeout} s")

    def send_states(self, echo: int, skip: Iterable[int] = ()) -> None:
        skip = set(skip)
        for j in range(N_SERVOS):
            if j + 1 in skip:
                continue
            data = i16(self.pos[j]) + i16(0) + i16(0) + bytes([0x01, echo])
            self.send(msg(0x180 + j + 1, data))

    def step(self) -> None:
        num, den = self.lag
        for j in range(N_SERVOS):
            self.pos[j] += (self.target[j] - self.pos[j]) * num // den

    def collect(self, counter: int, timeout: float, retry: float = 0.5) -> Tick:
        """Frames of the firmware's tick `counter`, up to its CTRL_STATUS (the end marker).
        Without an answer for `retry` s SYNC is sent again (the firmware answers a repeated SYNC
        with the same frames); frames of an older tick (such a repeated answer) are skipped."""
        t = Tick(counter, {}, {}, set(), b"", None, [], [])
        end = time.monotonic() + timeout
        next_retry = time.monotonic() + retry if retry > 0 else float("inf")
        while True:
            now = time.monotonic()
            if now >= end:
                raise PeerError(f"no CTRL_STATUS for SYNC {counter} within {timeout} s")
            m = self.recv_fw(min(end, next_retry) - now)
            if m is None:
                if time.monotonic() >= next_retry:
                    self.send(msg(ID_SYNC, bytes([counter])))  # lost? ask again: same answer
                    self.retries += 1
                    next_retry = time.monotonic() + retry
                continue
            fid, d = m.arbitration_id, bytes(m.data)
            if fid in (ID_STATUS, ID_DIAG, ID_DIAG_CMD) and len(d) == 8 and d[7] != counter:
                continue  # the answer to an older SYNC
            if 0x201 <= fid <= 0x216 and len(d) == 4 and d[3] != counter:
                continue
            t.order.append(fid)
            if 0x201 <= fid <= 0x216:
                node = fid - 0x200
                t.targets[node] = int.from_bytes(d[0:2], "little", signed=True)
                t.control[node] = d[2]
                t.target_counters.add(d[3])
            elif fid == ID_DIAG:
                t.diag = d
            elif fid == ID_DIAG_CMD:
                t.diag_cmd = d
            elif fid == ID_EMCY_CTRL:
                t.emcy.append(d)
            elif fid == ID_HB_CTRL:
                self.heartbeats.append(d)
            elif fid == ID_STATUS:
                t.status = d
                return t

    # -- the scenario runner --
    def run_lockstep(self, n_ticks: int, *,
                     teacher: Callable[[int], dict[str, int]] | None = None,
                     commands: dict[int, list[tuple[int, int]]] | None = None,
                     states: Callable[[int], bool] | None = None,
                     extra: Callable[["Peer", int], None] | None = None,
                     timeout: float = 2.0) -> list[Tick]:
        """n_ticks lockstep cycles. teacher(k) gives the sample for tick k (joint -> 1e-4 rad);
        commands[k] are sent just before SYNC k; when states(k) is false no servo states are
        sent before SYNC k (a dead drive bus); extra(peer, k) may inject frames before SYNC k."""
        counter = 0
        for k in range(1, n_ticks + 1):
            if states is None or states(k):
                self.send_states(counter)
            if teacher is not None:
                for m in teach_frames(counter, teacher(k)):
                    self.send(m)
            for cmd, arg in (commands or {}).get(k, []):
                self.send(msg(ID_CMD, bytes([cmd, arg, counter])))
            if extra is not None:
                extra(self, k)
            counter = next_counter(counter)
            self.send(msg(ID_SYNC, bytes([counter])))
            tick = self.collect(counter, timeout)
            self.ticks.append(tick)
            for node, v in tick.targets.items():
                self.target[node - 1] = v
            self.step()
        return self.ticks


def sine_teacher(joints: dict[str, tuple[int, int]], period_ticks: float) -> Callable[[int], dict[str, int]]:
    """joint -> (offset, amplitude) in 1e-4 rad; sample of tick k, rounded to integers."""
    def sample(k: int) -> dict[str, int]:
        ph = 2 * math.pi * k / period_ticks
        return {j: round(o + a * math.sin(ph)) for j, (o, a) in joints.items()}
    return sample
