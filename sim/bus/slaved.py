"""Real time: the controller is the SYNC producer (cpgwalk-fw without --lockstep, as on a robot)
and the simulated drives answer each SYNC as CiA 402 drives in CSP do: at SYNC(c) every drive
latches the target it received for counter c, the physics runs one tick, and the nodes send their
TPDOs echoing c (firmware/proto/README.md, "Real time"). Simulated time advances one tick per SYNC,
so the controller's clock paces the simulation.

Counted: SYNCs that never arrived (counter jumps), repeated SYNCs, answers that took longer than
a tick (late: the controller would see them a tick late). No SYNC for `peer_timeout_s` ends the
run with a one-line `PeerLost`. Unlike lockstep this is not repeatable run to run: what arrives
before each SYNC depends on the machine's timing, as it would on a real bus.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Optional

import can

from sim.bus.buslog import BusLog
from sim.bus.lockstep import ExtraFrames, LinkStats, PeerLost, Plant
from sim.bus.nodes import BusNodes
from sim.bus.protocol import FrameError, Protocol, sync_delta, sync_next


class SlavedDriver:
    def __init__(self, bus: can.BusABC, proto: Protocol, plant: Plant, nodes: BusNodes, *,
                 log: Optional[BusLog] = None, tick_s: float = 0.02, peer_timeout_s: float = 1.0,
                 connect_timeout_s: float = 10.0, peer_alive: Optional[Callable[[], Optional[str]]] = None) -> None:
        self.bus, self.proto, self.plant, self.nodes = bus, proto, plant, nodes
        self.log = log if log is not None else BusLog(None, tick_s=tick_s)
        self.tick_s = tick_s
        self.peer_timeout_s = peer_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.peer_alive = peer_alive
        self.stats = LinkStats()
        self.answer_s: list[float] = []     # SYNC received -> the last TPDO of the answer sent (wall)
        self.counter = 0
        self.k = 0
        self.last_status: Optional[dict[str, Any]] = None
        self.last_diag: Optional[dict[str, Any]] = None
        self._sensors: Any = None
        self._ctrl_ids = {i.frame_id for i in proto.by_name.values() if i.kind in ("ctrl_status", "ctrl_diag")}

    def _send(self, msg: can.Message) -> None:
        msg.timestamp = self.plant.time
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            raise PeerLost(f"bus send of 0x{msg.arbitration_id:03X} failed at tick {self.k}: {exc}") from None
        self.stats.frames_tx += 1
        self.log.frame(msg, rx=False)

    def boot(self) -> None:
        """Boot the nodes before the controller starts (it sends NMT start with its first tick)."""
        self._sensors = self.plant.sensors()
        self.nodes.set_setpoints(self._sensors.q)
        self.log.cycle(self.plant.time)
        for f in self.nodes.boot():
            self._send(f)

    def run(self, n_ticks: int, extra: Optional[ExtraFrames] = None,
            on_tick: Optional[Callable[[dict[str, Any]], None]] = None) -> None:
        """Answers SYNCs until n_ticks of them were answered."""
        start = time.monotonic()
        last = start
        alive_at = start + 0.05
        gone: Optional[str] = None   # the controller's process has ended: take what it sent, then stop
        while self.k < n_ticks:
            now = time.monotonic()
            limit = (self.connect_timeout_s if self.k == 0 else self.peer_timeout_s)
            if now - last >= limit:
                if gone is None and self.peer_alive is not None:
                    gone = self.peer_alive()
                if gone:
                    raise PeerLost(f"controller lost after tick {self.k}: {gone}")
                raise PeerLost(f"controller lost: no SYNC for {limit:g} s after tick {self.k} "
                               "(real time: is cpgwalk-fw running without --lockstep on the same bus?)")
            if now >= alive_at and gone is None:
                alive_at = now + 0.05
                if self.peer_alive is not None:
                    gone = self.peer_alive()
            try:
                m = self.bus.recv(0.0 if gone else max(0.0, min(last + limit, alive_at) - now))
            except can.CanOperationError:
                self.stats.malformed += 1
                continue
            if m is None:
                if gone:
                    raise PeerLost(f"controller lost after tick {self.k}: {gone}")
                continue
            t_rx = time.perf_counter()
            try:
                d = self.proto.decode(m)
                err = None
            except FrameError as exc:
                d, err = None, exc
            if d is not None and d.kind == "sync":
                last = time.monotonic()
                cnt = d.values["counter"]
                self._on_sync(None if cnt is None else int(cnt), m, t_rx, extra, on_tick)
                continue
            self.stats.frames_rx += 1
            self.log.frame(m, rx=True)
            for f in self.nodes.on_frame(m, d if d is not None else err):
                self._send(f)
            if d is None:
                self.stats.malformed += 1
            elif d.kind == "ctrl_status":
                self.last_status = d.values
            elif d.kind == "ctrl_diag":
                self.last_diag = d.values
            elif d.kind == "emcy" and d.node == 32:
                self.stats.ctrl_emcy += 1

    def _on_sync(self, c: Optional[int], m: can.Message, t_rx: float, extra: Optional[ExtraFrames],
                 on_tick: Optional[Callable[[dict[str, Any]], None]]) -> None:
        if c is None:
            # SYNC without the counter byte (CiA 301 allows it): the drives count cycles themselves
            c = sync_next(self.counter)
        elif self.k > 0:
            d = sync_delta(self.counter, c)
            if d == 0:
                self.stats.duplicate += 1
                self.stats.frames_rx += 1
                self.log.frame(m, rx=True)
                return
            self.stats.lost += d - 1          # SYNCs we never saw
        self.log.cycle(self.plant.time)
        self.stats.frames_rx += 1
        self.log.frame(m, rx=True)
        self.k += 1
        self.stats.ticks = self.k
        self.counter = c
        self.nodes.open_counter = c
        emcy = self.nodes.close_cycle(c, self._sensors.q)
        self.plant.set_targets(self.nodes.setpoints)
        self.plant.step(1)
        s = self._sensors = self.plant.sensors()
        frames = emcy + self.nodes.heartbeats(self.k) + self.nodes.state_frames(c, s)
        if extra is not None:
            frames += list(extra(self.k + 1, c, self.plant.time))
        for f in frames:
            self._send(f)
        took = time.perf_counter() - t_rx
        self.answer_s.append(took)
        if took > self.tick_s:
            self.stats.late += 1
        if on_tick is not None:
            on_tick({"k": self.k, "counter": c, "t": self.plant.time, "status": self.last_status})
