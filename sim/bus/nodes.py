"""The simulated robot's bus nodes: 22 CiA 402 servo drives, the IMU and the two foot sensors.

Pure frame logic, no I/O and no physics: frames go in (`BusNodes.on_frame`), the cycle is closed
(`close_cycle`: every drive latches its target for that SYNC counter, as a synchronous RPDO is
actuated), the physics steps elsewhere, and the nodes answer (`state_frames`: TPDOs echoing the
counter). The caller decides what "closing a cycle" is: in lockstep it is the controller's
CTRL_STATUS(k) (end of its tick k), in real time the controller's SYNC(k); see
firmware/proto/README.md, "Frame flow".

CANopen behaviour modelled (CiA 301 / CiA 402):
- NMT: nodes boot (boot-up message, heartbeat state 0) into pre-operational; PDOs only in
  operational; NMT start/stop/pre-operational/reset node/reset communication, for one node or all
  (node 0). Heartbeats every GenMsgCycleTime of the DBC's HB_* (1000 ms), on simulated time.
- Servo (CSP): the target of the RPDO that carries the cycle's counter becomes the position
  setpoint at the cycle's close; control bits: enable (off = drive disabled: it holds the position
  it had, status bit enabled = 0), hold (CiA 402 halt: keep the setpoint, ignore new targets),
  fault reset. A cycle without its RPDO keeps the last setpoint, counts a lost frame and raises
  EMCY 0x8250 once (error reset, EMCY 0x0000, when RPDOs come back). A second RPDO for the same
  counter is a duplicate (counted; the later one wins, as on a real bus). An RPDO with an older
  counter is late (counted, not used). An RPDO of the wrong length gives EMCY 0x8210, an
  out-of-range target EMCY 0x8200 (both: frame dropped).
- Following error (CiA 402 0x8611): position more than `follow_err_rad` from the setpoint for
  `follow_err_cycles` cycles sets the fault bit and sends EMCY once; the drive keeps controlling
  (fault reaction "continue", so a tripped robot is not dropped limp); fault reset clears it when
  the error is back inside the window.
- Status bits: enabled, fault, target_reached (|q - setpoint| < `reached_rad`), limit_active
  (angle within `limit_band_rad` of a joint stop).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Protocol as TypingProtocol, Sequence

import can
import numpy as np

from sim.bus.protocol import (EMCY_FOLLOWING, EMCY_NO_ERROR, EMCY_PDO_LENGTH, EMCY_PROTOCOL, EMCY_REG_COMM,
                              EMCY_REG_GENERIC, EMCY_REG_PROFILE, EMCY_RPDO_TIMEOUT, FC_HB, FC_RPDO1,
                              HB_BOOTUP, NMT_PREOP, NMT_RESET_COMM, NMT_RESET_NODE, NMT_START, NMT_STOP,
                              NODE_FOOT_L, NODE_FOOT_R, NODE_IMU, SYNC_MAX, Decoded, FrameError, Joint, Protocol,
                              sync_delta)


class NmtState(enum.IntEnum):
    STOPPED = 4
    OPERATIONAL = 5
    PREOP = 127


class SensorFrame(TypingProtocol):
    """What the nodes read from the simulator (sim.world.Sensors has these fields)."""
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    foot_force: np.ndarray
    foot_cop: np.ndarray
    foot_contacts: np.ndarray


@dataclass
class NodeStats:
    """Per-node receive counters (the servo's view of its RPDO stream)."""
    rpdo_ok: int = 0
    rpdo_lost: int = 0        # cycles closed without this node's RPDO for the counter
    rpdo_duplicate: int = 0   # a second RPDO with the same counter
    rpdo_late: int = 0        # an RPDO carrying an older counter than the open cycle
    rx_malformed: int = 0     # RPDO with a wrong length or an out-of-range value
    emcy_sent: int = 0


class Node:
    """CiA 301 basics shared by every node: NMT state, boot-up, heartbeat, EMCY."""

    def __init__(self, proto: Protocol, node_id: int, name: str) -> None:
        self.proto = proto
        self.node_id = node_id
        self.name = name
        self.state = NmtState.PREOP
        self.stats = NodeStats()
        self._hb = proto.name_of(FC_HB + node_id, "heartbeat")
        self._emcy = f"EMCY_{name.upper()}"
        self.last_counter = 0  # the last SYNC counter this node answered (EMCY echo)

    @property
    def operational(self) -> bool:
        return self.state == NmtState.OPERATIONAL

    def boot(self) -> list[can.Message]:
        self.state = NmtState.PREOP
        return [self.proto.encode(self._hb, {"state": HB_BOOTUP})]

    def heartbeat(self) -> can.Message:
        return self.proto.encode(self._hb, {"state": int(self.state)})

    def emcy(self, code: int, register: int, info: int = 0) -> can.Message:
        self.stats.emcy_sent += 1
        return self.proto.encode(self._emcy, {"error_code": code, "error_register": register, "info": info & 0xFF,
                                              "counter": self.last_counter})

    def nmt(self, command: int) -> list[can.Message]:
        if command == NMT_START:
            self.state = NmtState.OPERATIONAL
        elif command == NMT_STOP:
            self.state = NmtState.STOPPED
        elif command == NMT_PREOP:
            self.state = NmtState.PREOP
        elif command in (NMT_RESET_NODE, NMT_RESET_COMM):
            self.on_reset(command)
            return self.boot()
        return []

    def on_reset(self, command: int) -> None:
        """Application reset hook (reset node); communication reset keeps the application."""


class ServoNode(Node):
    """One CiA 402 drive in cyclic synchronous position mode."""

    def __init__(self, proto: Protocol, joint: Joint, *, follow_err_rad: float = 0.35, follow_err_cycles: int = 25,
                 reached_rad: float = 0.01, limit_band_rad: float = 0.005) -> None:
        super().__init__(proto, joint.node, joint.name)
        self.joint = joint
        self._state_msg = f"SERVO_STATE_{joint.name.upper()}"
        self.setpoint = 0.0
        self.enabled = True      # power stage on at boot, holding the setpoint (see module doc)
        self.hold = False
        self.fault = False
        self._pending: tuple[int, float, int] | None = None   # (counter, target, control)
        self._timeout = False     # EMCY 0x8250 raised and not yet reset
        self._follow_cycles = 0
        self.follow_err_rad = follow_err_rad
        self.follow_err_cycles = follow_err_cycles
        self.reached_rad = reached_rad
        self.limit_band_rad = limit_band_rad

    def on_reset(self, command: int) -> None:
        if command == NMT_RESET_NODE:
            self.fault = False
            self.hold = False
            self._pending = None
            self._timeout = False
            self._follow_cycles = 0

    def on_rpdo(self, d: Decoded, open_counter: int) -> None:
        """An RPDO for this drive (decoded and range-checked). open_counter: the counter of the
        cycle now open (the SYNC being answered), 0 when unknown."""
        if not self.operational:
            return  # CiA 301: no PDO processing outside operational
        v = d.values
        c = int(v["counter"])
        if self._pending is not None and self._pending[0] == c:
            self.stats.rpdo_duplicate += 1
        elif open_counter and 0 < sync_delta(c, open_counter) < SYNC_MAX // 2:
            # behind the open cycle (lockstep expects the open counter, real time the next one)
            self.stats.rpdo_late += 1
            return
        ctl = (int(v["enable"]) & 1) | (int(v["hold"]) & 1) << 1 | (int(v["fault_reset"]) & 1) << 2
        self._pending = (c, float(v["target"]), ctl)

    def close_cycle(self, counter: int, q: float) -> list[can.Message]:
        """The cycle `counter` ends: latch its target. q: the joint angle now (rad)."""
        out: list[can.Message] = []
        self.last_counter = counter
        if not self.operational:
            return out
        p = self._pending
        if p is not None and p[0] == counter:
            _, target, ctl = p
            self.stats.rpdo_ok += 1
            if self._timeout:
                self._timeout = False
                out.append(self.emcy(EMCY_NO_ERROR, 0))
            enable = bool(ctl & 1)
            if enable and not self.enabled:
                self.setpoint = q          # re-enabled: start from where the joint is
            self.enabled = enable
            self.hold = bool(ctl & 2)
            if (ctl & 4) and self.fault and abs(q - self.setpoint) < self.follow_err_rad:
                self.fault = False
                self._follow_cycles = 0
                out.append(self.emcy(EMCY_NO_ERROR, 0))
            if self.enabled and not self.hold:
                self.setpoint = target
        else:
            self.stats.rpdo_lost += 1
            if not self._timeout:
                self._timeout = True
                out.append(self.emcy(EMCY_RPDO_TIMEOUT, EMCY_REG_GENERIC | EMCY_REG_COMM, self.node_id))
        self._pending = None
        return out

    def check_following(self, q: float) -> list[can.Message]:
        """After the physics step: the following-error window."""
        if not self.operational or not self.enabled:
            self._follow_cycles = 0
            return []
        if abs(q - self.setpoint) > self.follow_err_rad:
            self._follow_cycles += 1
            if self._follow_cycles == self.follow_err_cycles and not self.fault:
                self.fault = True
                return [self.emcy(EMCY_FOLLOWING, EMCY_REG_GENERIC | EMCY_REG_PROFILE, self.node_id)]
        else:
            self._follow_cycles = 0
        return []

    def state_frame(self, counter: int, q: float, dq: float, effort: float) -> can.Message:
        j = self.joint
        at_limit = q <= j.lo + self.limit_band_rad or q >= j.hi - self.limit_band_rad
        return self.proto.encode(self._state_msg, {
            "position": q, "velocity": dq, "effort": effort, "enabled": int(self.enabled and self.operational),
            "fault": int(self.fault), "target_reached": int(abs(q - self.setpoint) < self.reached_rad),
            "limit_active": int(at_limit), "counter": counter}, saturate=True)

    def malformed(self, err: FrameError) -> list[can.Message]:
        self.stats.rx_malformed += 1
        if not self.operational:
            return []
        code = EMCY_PDO_LENGTH if err.reason == "length" else EMCY_PROTOCOL
        return [self.emcy(code, EMCY_REG_GENERIC | EMCY_REG_COMM, self.node_id)]


class ImuNode(Node):
    def state_frames(self, counter: int, s: SensorFrame) -> list[can.Message]:
        g, a = s.gyro, s.acc
        return [self.proto.encode("IMU_GYRO", {"x": g[0], "y": g[1], "z": g[2], "counter": counter}, saturate=True),
                self.proto.encode("IMU_ACCEL", {"x": a[0], "y": a[1], "z": a[2], "counter": counter}, saturate=True)]


class FootNode(Node):
    def __init__(self, proto: Protocol, node_id: int, name: str, side: int) -> None:
        super().__init__(proto, node_id, name)
        self.side = side  # 0 right, 1 left (sim's foot order)
        self._msg = name.upper()

    def state_frames(self, counter: int, s: SensorFrame) -> list[can.Message]:
        f, c, n = s.foot_force[self.side], s.foot_cop[self.side], int(s.foot_contacts[self.side])
        return [self.proto.encode(self._msg, {"force_z": f[2], "cop_x": c[0], "cop_y": c[1], "contact": int(n > 0),
                                              "counter": counter}, saturate=True)]


@dataclass
class BusStats:
    """Frames the node set saw that belong to no node or to nobody."""
    rx_frames: int = 0
    rx_malformed: int = 0     # unknown id, wrong length, out of range, extended/remote/error
    rx_foreign: int = 0       # valid frames from another producer of *our* ids (a second simulator)
    malformed_by_reason: dict[str, int] = field(default_factory=dict)


class BusNodes:
    """All nodes of the simulated robot (servos 1..22, IMU 23, feet 24/25)."""

    def __init__(self, proto: Protocol, *, autostart: bool = False, tick_s: float = 0.02,
                 **servo_options: Any) -> None:
        self.proto = proto
        self.servos = [ServoNode(proto, j, **servo_options) for j in proto.joints]
        self.imu = ImuNode(proto, NODE_IMU, "imu")
        self.feet = [FootNode(proto, NODE_FOOT_R, "foot_r", 0), FootNode(proto, NODE_FOOT_L, "foot_l", 1)]
        self.nodes: list[Node] = [*self.servos, self.imu, *self.feet]
        self._by_id = {n.node_id: n for n in self.nodes}
        self.autostart = autostart
        self.stats = BusStats()
        hb_ms = proto.cycle_ms(proto.name_of(FC_HB + 1))
        self.hb_cycles = max(1, round((hb_ms or 1000) / 1000.0 / tick_s))
        self.open_counter = 0   # the SYNC counter of the cycle being answered
        self.emcy_log: list[tuple[int, int]] = []   # (node, code) of every EMCY sent
        self._own_ids = {m.frame_id for m in proto.by_name.values()
                         if m.kind in ("servo_state", "imu_gyro", "imu_accel", "foot")
                         or (m.kind in ("emcy", "hb") and m.node in self._by_id)}

    # ------------------------------------------------------------------ lifecycle
    def boot(self) -> list[can.Message]:
        out = [m for n in self.nodes for m in n.boot()]
        if self.autostart:
            for n in self.nodes:
                n.nmt(NMT_START)
        return out

    @property
    def setpoints(self) -> np.ndarray:
        return np.array([s.setpoint for s in self.servos])

    def set_setpoints(self, q: Sequence[float]) -> None:
        """Initial setpoints (the posture the drives hold before the first target)."""
        for s, v in zip(self.servos, q):
            s.setpoint = float(v)

    # ------------------------------------------------------------------ receive
    def on_frame(self, msg: can.Message, decoded: Decoded | FrameError | None = None) -> list[can.Message]:
        """A frame from the bus (not our own). Returns frames to send now (EMCY, boot-ups).
        decoded: the caller's Protocol.decode(msg) result (or its FrameError), to decode once."""
        self.stats.rx_frames += 1
        if decoded is None:
            try:
                decoded = self.proto.decode(msg)
            except FrameError as exc:
                decoded = exc
        d = decoded
        if isinstance(d, FrameError):
            err = d
            self._count_malformed(err.reason)
            node = err.frame_id - FC_RPDO1
            if err.reason in ("length", "range") and 1 <= node <= len(self.servos):
                return self._track(self.servos[node - 1].malformed(err))
            return []
        if d.kind == "servo_cmd":
            self.servos[d.node - 1].on_rpdo(d, self.open_counter)
            return []
        if d.kind == "nmt":
            target = int(d.values["node"])
            out: list[can.Message] = []
            for n in self.nodes:
                if target in (0, n.node_id):
                    out += n.nmt(int(d.values["command"]))
            return out
        if msg.arbitration_id in self._own_ids:
            self.stats.rx_foreign += 1
        return []

    def _count_malformed(self, reason: str) -> None:
        self.stats.rx_malformed += 1
        self.stats.malformed_by_reason[reason] = self.stats.malformed_by_reason.get(reason, 0) + 1

    def _track(self, frames: list[can.Message]) -> list[can.Message]:
        for m in frames:
            if m.dlc == 8 and 0x81 <= m.arbitration_id <= 0xFF:
                self.emcy_log.append((m.arbitration_id - 0x80, int.from_bytes(bytes(m.data[0:2]), "little")))
        return frames

    # ------------------------------------------------------------------ the cycle
    def close_cycle(self, counter: int, q: np.ndarray) -> list[can.Message]:
        """Cycle `counter` ends: every operational drive latches its target. Returns EMCYs."""
        out: list[can.Message] = []
        for s in self.servos:
            out += s.close_cycle(counter, float(q[s.joint.index]))
        for n in (self.imu, *self.feet):
            n.last_counter = counter
        return self._track(out)

    def state_frames(self, counter: int, s: SensorFrame) -> list[can.Message]:
        """After the step: following-error EMCYs, then the TPDOs of every operational node
        (servos in node order, IMU, right foot, left foot), all echoing `counter`."""
        out: list[can.Message] = []
        for sv in self.servos:
            out += self._track(sv.check_following(float(s.q[sv.joint.index])))
        for sv in self.servos:
            if sv.operational:
                i = sv.joint.index
                out.append(sv.state_frame(counter, float(s.q[i]), float(s.dq[i]), float(s.effort[i])))
        if self.imu.operational:
            out += self.imu.state_frames(counter, s)
        for f in self.feet:
            if f.operational:
                out += f.state_frames(counter, s)
        return out

    def heartbeats(self, cycle: int) -> list[can.Message]:
        """Heartbeats of every node when cycle (1, 2, ...) is a multiple of the heartbeat period."""
        if cycle % self.hb_cycles != 0:
            return []
        return [n.heartbeat() for n in self.nodes]

    def totals(self) -> NodeStats:
        t = NodeStats()
        for n in self.nodes:
            for k in vars(t):
                setattr(t, k, getattr(t, k) + getattr(n.stats, k))
        return t
