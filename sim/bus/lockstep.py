"""Lockstep: the simulator side is the SYNC producer and simulated time advances only when the
controller's tick is done (firmware/proto/README.md, "Frame flow", lockstep).

One cycle k (SYNC counter c_k, previous c_{k-1}; 0 before the first):

    [states echoing c_{k-1}, heartbeats, EMCY, extra frames (teacher, commands)]  -> bus
    SYNC(c_k)                                                                      -> bus
    <- NMT, SERVO_CMD(c_k) x22, [EMCY], [HB], [CTRL_DIAG_CMD(c_k)], CTRL_DIAG(c_k), CTRL_STATUS(c_k)    (the controller's tick)
    drives latch the targets of c_k; physics steps one tick; states echo c_k ...

What PX4/ArduPilot users learned the hard way is built in: every timed frame carries a
counter; the answer for SYNC c is only taken with counter c (older counters are *late*, a second
copy is a *duplicate*, a missing target at the end of the tick is *lost*, all counted); a tick
whose answer does not come within `retry_s` gets its SYNC again (the controller answers a repeated
SYNC with the same frames, no second tick), and a tick whose targets were partly lost is asked
once more; a controller that stays silent for `peer_timeout_s`, or whose process has died
(`peer_alive`), ends the run with a one-line `PeerLost`, never a hang; nothing before the
controller's first heartbeat advances simulated time. The physics never sees the wall clock, so
the frames on the bus (and the log, stamped with simulated time) do not depend on the machine.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Optional, Protocol as TypingProtocol, Sequence

import can
import numpy as np

from sim.bus.buslog import BusLog
from sim.bus.nodes import BusNodes, SensorFrame
from sim.bus.protocol import FC_HB, HB_PREOP, NMT_START, NODE_CTRL, FrameError, Protocol, sync_next

ID_HB_CTRL = FC_HB + NODE_CTRL


class LockstepError(RuntimeError):
    """The lockstep run cannot go on (one line)."""


class PeerLost(LockstepError):
    """The controller stopped answering (one line, says which tick and for how long)."""


class BusConflict(LockstepError):
    """Someone else produces SYNC on the bus: lockstep needs the simulator to be the only producer."""


class Plant(TypingProtocol):
    """The physics the drives act on (sim.world.World fits)."""
    def set_targets(self, targets: np.ndarray) -> None: ...
    def step(self, n: int = 1) -> int: ...
    def sensors(self) -> SensorFrame: ...
    @property
    def time(self) -> float: ...


@dataclasses.dataclass
class TickAnswer:
    """What the controller answered to one SYNC."""
    k: int                     # tick number 1, 2, ...
    counter: int               # SYNC counter
    t: float                   # simulated time of the tick (s)
    targets: dict[int, float]  # node -> target (rad)
    status: dict[str, Any]     # CTRL_STATUS values
    diag: Optional[dict[str, Any]]
    emcy: list[dict[str, Any]]
    rtt_s: float               # wall time SYNC sent -> CTRL_STATUS received


@dataclasses.dataclass
class LinkStats:
    ticks: int = 0
    frames_tx: int = 0
    frames_rx: int = 0
    sync_retries: int = 0        # SYNC sent again (no answer within retry_s, or targets missing)
    lost: int = 0                # controller frames of a tick missing at its end (targets, diag)
    duplicate: int = 0           # a second copy of a tick's frame
    late: int = 0                # a frame carrying an older tick's counter
    malformed: int = 0           # frames that are not valid protocol messages
    foreign: int = 0             # a SYNC or one of our ids from another producer
    preop_heartbeats: int = 0    # the controller's wall-clock-paced pre-operational heartbeats (not logged)
    ctrl_emcy: int = 0
    rtt_s: list[float] = dataclasses.field(default_factory=list)

    def rtt_percentile_us(self, p: float) -> float:
        return float(np.percentile(np.array(self.rtt_s) * 1e6, p)) if self.rtt_s else float("nan")


# extra(k, echo, t) -> frames to send before SYNC of tick k (teacher sample, commands)
ExtraFrames = Callable[[int, int, float], Sequence[can.Message]]


class LockstepDriver:
    def __init__(self, bus: can.BusABC, proto: Protocol, plant: Plant, nodes: BusNodes, *,
                 log: Optional[BusLog] = None, tick_s: float = 0.02, retry_s: float = 0.4,
                 peer_timeout_s: float = 1.0, connect_timeout_s: float = 10.0,
                 peer_alive: Optional[Callable[[], Optional[str]]] = None, canopen_boot: bool = False) -> None:
        """canopen_boot: the controller boots the drives as a CANopen master (cpgwalk-fw
        --canopen-boot full/enable): connect() then serves its NMT and SDO requests until its NMT
        start, before the first SYNC."""
        self.bus, self.proto, self.plant, self.nodes = bus, proto, plant, nodes
        self.canopen_boot = canopen_boot
        self.boot_frames = 0        # frames on the bus during the controller's CANopen boot
        self.log = log if log is not None else BusLog(None, tick_s=tick_s)
        self.tick_s = tick_s
        self.retry_s = retry_s
        self.peer_timeout_s = peer_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.peer_alive = peer_alive
        self.stats = LinkStats()
        self.counter = 0          # the last SYNC sent
        self.k = 0                # ticks done
        self.ctrl_heartbeats: list[int] = []
        self.last_status: Optional[dict[str, Any]] = None
        self.last_diag: Optional[dict[str, Any]] = None
        self.last_cmd_diag: Optional[dict[str, Any]] = None   # CTRL_DIAG_CMD: what became of commands
        self._pending: list[can.Message] = []   # frames to send before the next SYNC
        self._sensors: Any = None
        self._ctrl_started = False
        self._cmd_ids = {i.frame_id for i in proto.by_name.values() if i.kind == "servo_cmd"}
        self._id_status = proto.by_name["CTRL_STATUS"].frame_id
        self._id_diag = proto.by_name["CTRL_DIAG"].frame_id
        self._id_sync = proto.by_name["SYNC"].frame_id
        self._id_emcy_ctrl = proto.by_name["EMCY_CTRL"].frame_id

    # ------------------------------------------------------------------ bus helpers
    def _send(self, msg: can.Message) -> None:
        msg.timestamp = self.plant.time
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            raise PeerLost(f"bus send of 0x{msg.arbitration_id:03X} failed at tick {self.k + 1}: {exc}") from None
        self.stats.frames_tx += 1
        self.log.frame(msg, rx=False)

    def _alive_or_raise(self, what: str) -> None:
        if self.peer_alive is not None:
            why = self.peer_alive()
            if why:
                raise PeerLost(f"controller lost {what}: {why}")

    def _recv(self, timeout: float) -> Optional[can.Message]:
        try:
            return self.bus.recv(max(0.0, timeout))
        except can.CanOperationError:
            # a datagram/frame python-can cannot turn into a message: garbage on the bus
            self.stats.malformed += 1
            return None

    # ------------------------------------------------------------------ start
    def connect(self) -> int:
        """Waits for the controller's boot-up or pre-operational heartbeat (simulated time does not
        run before it), then boots the simulated nodes. Returns the heartbeat state seen."""
        end = time.monotonic() + self.connect_timeout_s
        next_alive = time.monotonic() + 0.05
        while True:
            now = time.monotonic()
            if now >= end:
                raise PeerLost(f"no controller on the bus: no heartbeat (0x{ID_HB_CTRL:03X}) within "
                               f"{self.connect_timeout_s:g} s; is cpgwalk-fw running --lockstep on the same bus?")
            if now >= next_alive:
                self._alive_or_raise("before its first heartbeat")
                next_alive = now + 0.05
            m = self._recv(min(end, next_alive) - now)
            if m is None or m.arbitration_id != ID_HB_CTRL or m.is_extended_id or len(m.data) != 1:
                continue
            state = int(m.data[0])
            self.stats.frames_rx += 1
            self.log.cycle(self.plant.time)
            self.log.frame(m, rx=True)
            self.ctrl_heartbeats.append(state)
            break
        self._sensors = self.plant.sensors()
        self.nodes.set_setpoints(self._sensors.q)
        boot = self.nodes.boot()
        if self.canopen_boot:
            self._serve_boot(end)   # the nodes' boot-ups answer the master's NMT reset
        else:
            for f in boot:
                self._send(f)
        self._pending = list(self.nodes.state_frames(0, self._sensors))
        return state

    def _serve_boot(self, end: float) -> None:
        """The controller's CANopen boot (NMT reset, SDO configuration, CiA 402 enable): every
        request is answered at once, in order; it ends with the controller's NMT start. Simulated
        time does not run. Bounded by the connect timeout; a dead controller is reported."""
        next_alive = time.monotonic() + 0.05
        n0 = self.stats.frames_tx + self.stats.frames_rx
        while True:
            now = time.monotonic()
            if now >= end:
                raise PeerLost(f"the controller's CANopen boot did not end (no NMT start) within "
                               f"{self.connect_timeout_s:g} s; see its log")
            if now >= next_alive:
                self._alive_or_raise("during its CANopen boot")
                next_alive = now + 0.05
            m = self._recv(min(end, next_alive) - now)
            if m is None:
                continue
            fid = m.arbitration_id
            if fid == ID_HB_CTRL and len(m.data) == 1 and m.data[0] == HB_PREOP:
                self.stats.preop_heartbeats += 1  # wall-clock paced: not logged
                continue
            self.stats.frames_rx += 1
            self.log.frame(m, rx=True)
            try:
                d: Any = self.proto.decode(m)
            except FrameError as exc:
                self.stats.malformed += 1
                d = exc
            if not isinstance(d, FrameError) and d.kind == "sync":
                self.stats.foreign += 1
                raise BusConflict(f"another SYNC producer on the bus (SYNC {d.values['counter']} seen during the "
                                  "controller's CANopen boot): is the controller running without --lockstep?")
            for f in self.nodes.on_frame(m, d):
                self._send(f)
            if not isinstance(d, FrameError) and d.kind == "nmt" and d.values["command"] == NMT_START \
                    and d.values["node"] == 0:
                self.boot_frames = self.stats.frames_tx + self.stats.frames_rx - n0
                self.log.boot_end()
                return

    # ------------------------------------------------------------------ the cycle
    def tick(self, extra: Optional[ExtraFrames] = None) -> TickAnswer:
        """One lockstep cycle: pending frames, SYNC, the controller's answer, latch, step."""
        k = self.k + 1
        t = self.plant.time
        frames = list(self._pending)
        if extra is not None:
            frames += list(extra(k, self.counter, t))
        self._pending = []
        self.log.cycle(t)
        for f in frames:
            self._send(f)
        c = sync_next(self.counter)
        self.nodes.open_counter = c
        answer = self._exchange(k, c, t)
        self.counter = c
        self.k = k
        self.stats.ticks = k
        # the cycle closes: the drives latch, the physics runs one tick, the nodes answer
        emcy = self.nodes.close_cycle(c, self._sensors.q)
        self.plant.set_targets(self.nodes.setpoints)
        self.plant.step(1)
        s = self._sensors = self.plant.sensors()
        self._pending = emcy + self.nodes.heartbeats(k) + self.nodes.state_frames(c, s)
        return answer

    def _exchange(self, k: int, c: int, t: float) -> TickAnswer:
        sync = self.proto.encode("SYNC", {"counter": c})
        targets: dict[int, float] = {}
        status: Optional[dict[str, Any]] = None
        diag: Optional[dict[str, Any]] = None
        emcy: list[dict[str, Any]] = []
        asked_again = False
        t_sync = time.perf_counter()
        self._send(sync)
        start = time.monotonic()
        retry_at = start + self.retry_s
        lost_at = start + self.peer_timeout_s
        alive_at = start + 0.05
        gone: Optional[str] = None
        while True:
            now = time.monotonic()
            if status is not None:
                missing = len(self._cmd_ids) - len(targets)
                if missing and not asked_again:
                    # targets of this tick were lost on the way: ask for the tick once more
                    asked_again = True
                    status = None
                    self.stats.sync_retries += 1
                    self._send(sync)
                    retry_at = now + self.retry_s
                    continue
                self.stats.lost += missing + (0 if diag is not None else 1)
                rtt = time.perf_counter() - t_sync
                self.stats.rtt_s.append(rtt)
                self.last_status = status
                if diag is not None:
                    self.last_diag = diag
                return TickAnswer(k, c, t, targets, status, diag, emcy, rtt)
            m = self._recv(0.0)   # what has arrived comes first: a timeout is only a timeout on an empty queue
            if m is None:
                if gone:
                    raise PeerLost(f"controller lost at tick {k}: {gone}")
                if now >= lost_at:
                    self._alive_or_raise(f"at tick {k}")
                    raise PeerLost(f"controller lost at tick {k}: no CTRL_STATUS for SYNC {c} within "
                                   f"{self.peer_timeout_s:g} s ({self.stats.sync_retries} SYNC retries so far)")
                if now >= alive_at:
                    alive_at = now + 0.05
                    if self.peer_alive is not None:
                        gone = self.peer_alive()   # if it ended, take what it sent first, then stop
                    continue
                if now >= retry_at:
                    self.stats.sync_retries += 1
                    self._send(sync)
                    retry_at = now + self.retry_s
                    continue
                m = self._recv(min(retry_at, lost_at, alive_at) - now)
                if m is None:
                    continue
            fid = m.arbitration_id
            if fid == ID_HB_CTRL and not self._ctrl_started and len(m.data) == 1 and m.data[0] == HB_PREOP:
                self.stats.preop_heartbeats += 1  # wall-clock paced before the first tick: not logged
                continue
            self.stats.frames_rx += 1
            self.log.frame(m, rx=True)
            try:
                d = self.proto.decode(m)
            except FrameError as exc:
                self.stats.malformed += 1
                for f in self.nodes.on_frame(m, exc):
                    self._send(f)
                continue
            for f in self.nodes.on_frame(m, d):
                self._send(f)
            v = d.values
            if d.kind == "servo_cmd":
                if v["counter"] != c:
                    self.stats.late += 1
                elif d.node in targets:
                    self.stats.duplicate += 1
                else:
                    targets[d.node] = float(v["target"])
            elif d.kind == "ctrl_status":
                if v["counter"] != c:
                    self.stats.late += 1
                else:
                    status = v
                    self._ctrl_started = True
            elif d.kind == "ctrl_diag":
                if v["counter"] != c:
                    self.stats.late += 1
                elif diag is not None:
                    self.stats.duplicate += 1
                else:
                    diag = v
            elif d.kind == "ctrl_diag_cmd":
                if v["counter"] != c:
                    self.stats.late += 1
                else:
                    self.last_cmd_diag = v
            elif d.kind == "emcy" and fid == self._id_emcy_ctrl:
                emcy.append(v)
                self.stats.ctrl_emcy += 1
            elif d.kind == "hb" and fid == ID_HB_CTRL:
                self.ctrl_heartbeats.append(int(v["state"]))
            elif d.kind == "sync":
                self.stats.foreign += 1
                raise BusConflict(f"another SYNC producer on the bus (SYNC {v['counter']} seen at tick {k}): "
                                  "is the controller running without --lockstep, or a second simulator?")
            elif fid in self.nodes._own_ids:
                self.stats.foreign += 1

    def run(self, n_ticks: int, extra: Optional[ExtraFrames] = None,
            on_tick: Optional[Callable[[TickAnswer], None]] = None,
            progress: Optional[Callable[[int], None]] = None) -> None:
        for _ in range(n_ticks):
            a = self.tick(extra)
            if on_tick is not None:
                on_tick(a)
            if progress is not None:
                progress(1)

    def flush(self) -> None:
        """Sends the states that answer the last tick (so the log ends with the drives' answer)."""
        self.log.cycle(self.plant.time)
        for f in self._pending:
            self._send(f)
        self._pending = []
