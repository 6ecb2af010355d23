"""A scripted stand-in for the controller firmware in lockstep, for the sim/bus unit tests.

It answers each new SYNC(c) the way firmware/proto/README.md says the firmware does (NMT start on
the first tick, SERVO_CMD(c) x22, CTRL_DIAG(c), CTRL_STATUS(c) last; a repeated SYNC gets the
same frames again), with raw bytes written here by hand (not through sim.bus.protocol, so the
tests check the simulator side against an independent encoder). Faults can be scripted: drop a
frame once, send a duplicate or a late frame, go silent from a tick on.
"""
from __future__ import annotations

import math
import threading
from typing import Callable, Optional

import can

N = 22
LIMITS = {13: (-4363, 17453)}  # node 13 = rlj3, 1e-4 rad (the DBC's range)


def target_of(k: int, node: int) -> int:
    """The raw target (1e-4 rad) the fake sends at tick k to a node: a slow sine on rlj3, 0 elsewhere."""
    if node == 13:
        return round(3000 * math.sin(0.3 * k))
    return 0


def i16(v: int) -> bytes:
    return int(v).to_bytes(2, "little", signed=True)


class FakeController(threading.Thread):
    def __init__(self, channel: str, *, silent_from: Optional[int] = None, drop_once: Optional[tuple[int, int]] = None,
                 duplicate_at: Optional[int] = None, late_at: Optional[int] = None, boot: bool = True,
                 targets: Callable[[int, int], int] = target_of) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.silent_from = silent_from
        self.drop_once = drop_once      # (tick, node): that target frame is not sent the first time
        self.duplicate_at = duplicate_at
        self.late_at = late_at
        self.targets = targets
        self.boot = boot
        self.stop_evt = threading.Event()
        self.k = 0
        self.counter = 0
        self.last: list[can.Message] = []
        self.states: dict[int, list[tuple[int, int]]] = {}   # node -> [(echo, raw position)]
        self.rx_ids: list[int] = []
        self.teach: list[bytes] = []
        self.error: Optional[BaseException] = None

    def send(self, fid: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def run(self) -> None:
        try:
            if self.boot:
                self.send(0x720, b"\x00")
            while True:
                stopping = self.stop_evt.is_set()
                m = self.bus.recv(0.0 if stopping else 0.02)
                if m is None:
                    if stopping:
                        break      # stopped and drained
                    continue
                self.rx_ids.append(m.arbitration_id)
                fid, d = m.arbitration_id, bytes(m.data)
                if 0x181 <= fid <= 0x196:
                    self.states.setdefault(fid - 0x180, []).append((d[7], int.from_bytes(d[0:2], "little", signed=True)))
                elif fid == 0x320:
                    self.teach.append(d)
                elif fid == 0x080 and len(d) == 1:
                    self.on_sync(d[0])
        except BaseException as exc:  # surfaced by the test
            self.error = exc
        finally:
            self.bus.shutdown()

    def on_sync(self, c: int) -> None:
        if c == self.counter and self.k > 0:
            for f in self.last:              # a repeated SYNC: the same answer, no new tick
                self.bus.send(f)
            return
        self.k += 1
        self.counter = c
        k = self.k
        if self.silent_from is not None and k >= self.silent_from:
            return
        out = []
        if k == 1:
            out.append((0x000, bytes([1, 0])))
        for node in range(1, N + 1):
            out.append((0x200 + node, i16(self.targets(k, node)) + bytes([0x01, c])))
        out.append((0x2A0, bytes(7) + bytes([c])))
        out.append((0x1A0, bytes([0, 0, 0, 0, 0, 0, 0, c])))
        self.last = [can.Message(arbitration_id=f, data=d, is_extended_id=False) for f, d in out]
        for f, d in out:
            if self.drop_once == (k, f - 0x200):
                continue
            self.send(f, d)
            if self.duplicate_at == k and f == 0x201:
                self.send(f, d)
        if self.late_at == k:
            self.send(0x1A0, bytes([0, 0, 0, 0, 0, 0, 0, (c - 2) % 240 + 1]))  # an old tick's status, again

    def stop(self) -> None:
        self.stop_evt.set()
        self.join(5.0)
