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
  `follow_err_cycles` cycles puts the drive in FAULT and sends EMCY once; it holds its setpoint
  (a brake: a tripped robot is not dropped limp); fault reset, when the error is back inside the
  window, goes to SWITCH ON DISABLED (CiA 402), and a master enables it again.
- Each drive is a CANopen device (sim/bus/codrive.py: object dictionary from the EDS, the canopen
  library's SDO server) with the CiA 402 state machine (sim/bus/cia402.py); see ServoNode.
- Status bits: enabled, fault, target_reached (|q - setpoint| < `reached_rad`), limit_active
  (angle within `limit_band_rad` of a joint stop).
"""
from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import Any, Protocol as TypingProtocol, Sequence

import can
import numpy as np

from canopen.sdo import SdoAbortedError

from sim.bus.cia402 import CW_HALT, Drive402, State
from sim.bus.codrive import ABORT_VALUE_RANGE, CoDevice, PdoPlan
from sim.bus.protocol import (EMCY_FOLLOWING, EMCY_NO_ERROR, EMCY_PDO_LENGTH, EMCY_PROTOCOL, EMCY_REG_COMM,
                              EMCY_REG_GENERIC, EMCY_REG_PROFILE, EMCY_RPDO_TIMEOUT, FC_HB, FC_RPDO1, FC_SDO_RX, FC_TPDO1,
                              HB_BOOTUP, NMT_PREOP, NMT_RESET_COMM, NMT_RESET_NODE, NMT_START, NMT_STOP,
                              NODE_FOOT_L, NODE_FOOT_R, NODE_IMU, SYNC_MAX, Decoded, FrameError, Joint, Protocol,
                              sync_delta)


CSP_MODE = 8   # CiA 402 modes of operation: cyclic synchronous position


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
        self.hb_ms = proto.cycle_ms(self._hb) or 1000   # CiA 301 0x1017 producer heartbeat time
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
    """One CiA 402 drive in cyclic synchronous position mode, a CANopen device: its object
    dictionary from the EDS (sim/bus/codrive.py: SDO server, PDO mapping objects) and the CiA 402
    power state machine (sim/bus/cia402.py). It moves only in OPERATION ENABLED with mode 8.

    preconfigured: the drive powers up already configured and enabled (mode 8, OPERATION
    ENABLED), as a drive left running by a controller that restarts (cpgwalk-fw
    --canopen-boot none). Otherwise it powers up as a real one: SWITCH ON DISABLED, mode 0, and
    a master must configure and enable it (cpgwalk-fw's default boot, canopen's BaseNode402)."""

    def __init__(self, proto: Protocol, joint: Joint, *, follow_err_rad: float = 0.35, follow_err_cycles: int = 25,
                 reached_rad: float = 0.01, limit_band_rad: float = 0.005, preconfigured: bool = True,
                 stored_csp: bool = False) -> None:
        super().__init__(proto, joint.node, joint.name)
        self.joint = joint
        self._state_msg = f"SERVO_STATE_{joint.name.upper()}"
        self.setpoint = 0.0
        self.preconfigured = preconfigured
        self.stored_csp = stored_csp or preconfigured   # mode 8 kept in its non-volatile memory
        self.cia = Drive402(enabled=preconfigured)
        self.mode = CSP_MODE if self.stored_csp else 0
        self.hold = False
        self._pending: tuple[int, float, int] | None = None   # (counter, target, control)
        self._timeout = False     # EMCY 0x8250 raised and not yet reset
        self._follow_cycles = 0
        self.follow_err_rad = follow_err_rad
        self.follow_err_cycles = follow_err_cycles
        self.reached_rad = reached_rad
        self.limit_band_rad = limit_band_rad
        self.q = self.dq = self.effort_nm = 0.0       # the joint as last seen (SDO reads)
        self.error_code = 0
        self.sdo_requests = 0
        sig = {s.name: s for s in proto.by_name[self._state_msg].signals}
        self._tx_scales = (sig["position"].scale, sig["velocity"].scale, sig["effort"].scale)
        self._tx_id = proto.by_name[self._state_msg].frame_id
        self.co = CoDevice(joint.node, self._od_read, self._od_write)
        if self.stored_csp:
            self.co.local.data_store.setdefault(0x6060, {})[0] = bytes([CSP_MODE])
        self._plans_changed()

    # ------------------------------------------------------------------ CiA 402 state
    @property
    def enabled(self) -> bool:
        """Power on and following targets: OPERATION ENABLED in mode 8 (CSP)."""
        return self.cia.enabled and self.mode == CSP_MODE

    @property
    def fault(self) -> bool:
        return self.cia.faulted

    def statusword(self) -> int:
        return self.cia.statusword(halt=self.hold, target_reached=abs(self.q - self.setpoint) < self.reached_rad,
                                   limit=self._at_limit(self.q))

    def _at_limit(self, q: float) -> bool:
        return q <= self.joint.lo + self.limit_band_rad or q >= self.joint.hi - self.limit_band_rad

    def _enable_changed(self, was: bool) -> None:
        if self.enabled and not was:
            self.setpoint = self.q          # enabled: start from where the joint is

    # ------------------------------------------------------------------ object dictionary
    def _od_read(self, index: int, sub: int) -> int | None:
        if index == 0x6041:
            return self.statusword()
        if index == 0x6061:
            return self.mode
        if index == 0x6064:
            return int(round(self.q * 1e4))
        if index == 0x606C:
            return int(round(self.dq * 1e3))
        if index == 0x6077:
            return max(-32767, min(32767, int(round(self.effort_nm * 1e3))))
        if index == 0x607D and sub in (1, 2):
            return int(round((self.joint.lo if sub == 1 else self.joint.hi) * 1e4))
        if index == 0x6040:
            return self.cia.cw
        if index == 0x603F:
            return self.error_code
        if index == 0x1001:
            return (EMCY_REG_GENERIC | EMCY_REG_PROFILE) if self.fault else 0
        if 0x2101 <= index <= 0x2105:
            return self._compact_tx()[index - 0x2101]
        return None

    def _od_write(self, index: int, sub: int, raw: int) -> None:
        if index == 0x6040:
            was = self.enabled
            self.cia.controlword(raw)
            self.hold = bool(raw & CW_HALT)
            self._enable_changed(was)
        elif index == 0x6060:
            if raw != CSP_MODE:
                raise SdoAbortedError(ABORT_VALUE_RANGE)   # only cyclic synchronous position
            was = self.enabled
            self.mode = raw
            self._enable_changed(was)
        elif index == 0x1017:
            self.hb_ms = raw
        elif index in (0x607A, 0x2001):
            self._pending = (0, raw * 1e-4, (self._pending[2] if self._pending else 1))

    def _plans_changed(self) -> None:
        self._rx_default = self.co.rpdo[0].entries == _DEFAULT_RX and self.co.rpdo[0].cob_id == FC_RPDO1 + self.node_id
        self._tx_default = self.co.tpdo[0].entries == _DEFAULT_TX and self.co.tpdo[0].cob_id == FC_TPDO1 + self.node_id

    def sdo(self, data: bytes) -> list[can.Message]:
        """An SDO request (0x600 + node): the library's server answers (pre-operational and
        operational; CiA 301: no SDO in stopped)."""
        if self.state == NmtState.STOPPED:
            return []
        self.sdo_requests += 1
        before = (self.co.rpdo, self.co.tpdo)
        out = [can.Message(arbitration_id=cob, data=d, is_extended_id=False) for cob, d in self.co.sdo_request(data)]
        if (self.co.rpdo, self.co.tpdo) != before:
            self._plans_changed()
        return out

    # ------------------------------------------------------------------ NMT
    def on_reset(self, command: int) -> None:
        if command == NMT_RESET_NODE:
            self.hold = False
            self._pending = None
            self._timeout = False
            self._follow_cycles = 0
            self.co.reset_application()
            if self.stored_csp:
                self.co.local.data_store.setdefault(0x6060, {})[0] = bytes([CSP_MODE])
            self.cia = Drive402(enabled=self.preconfigured)
            self.mode = CSP_MODE if self.stored_csp else 0
        else:
            self.co.reset_communication()
        self.hb_ms = self.co.stored(0x1017)
        self._plans_changed()

    # ------------------------------------------------------------------ PDOs
    def on_rpdo(self, d: Decoded, open_counter: int) -> None:
        """An RPDO for this drive (decoded and range-checked). open_counter: the counter of the
        cycle now open (the SYNC being answered), 0 when unknown."""
        if not self.operational or not self._rx_default:
            return  # CiA 301: no PDO processing outside operational
        v = d.values
        ctl = (int(v["enable"]) & 1) | (int(v["hold"]) & 1) << 1 | (int(v["fault_reset"]) & 1) << 2
        self._take(int(v["counter"]), float(v["target"]), ctl, open_counter)

    def on_rpdo_raw(self, cob: int, data: bytes, open_counter: int) -> bool:
        """A frame on one of this drive's RPDO COB-IDs under a mapping other than the DBC's:
        unpacked by the mapping objects. Returns False when it is none of ours."""
        for plan in self.co.rpdo:
            if not plan.valid or plan.cob_id != cob:
                continue
            if not self.operational:
                return True
            if len(data) < plan.length:
                self.stats.rx_malformed += 1
                return True
            counter, target, ctl = 0, None, None
            cw = None
            for index, sub, raw in plan.unpack(bytes(data)):
                if index in (0x607A, 0x2001):
                    target = raw * 1e-4
                elif index == 0x2002:
                    ctl = raw & 7
                elif index == 0x2003:
                    counter = raw
                elif index == 0x6040:
                    cw = raw
                elif index == 0x6060 and raw != self.mode:
                    self.mode = raw if raw == CSP_MODE else self.mode
            if cw is not None:
                was = self.enabled
                self.cia.controlword(cw)
                self.hold = bool(cw & CW_HALT)
                self._enable_changed(was)
            if ctl is None:   # a standard mapping: no compact control byte, the controlword rules
                ctl = (1 if self.enabled else 0) | (2 if self.hold else 0)
            self._take(counter, target if target is not None else self.setpoint, ctl, open_counter)
            return True
        return False

    def _take(self, c: int, target: float, ctl: int, open_counter: int) -> None:
        if self._pending is not None and self._pending[0] == c and c != 0:
            self.stats.rpdo_duplicate += 1
        elif c and open_counter and 0 < sync_delta(c, open_counter) < SYNC_MAX // 2:
            # behind the open cycle (lockstep expects the open counter, real time the next one)
            self.stats.rpdo_late += 1
            return
        self._pending = (c, target, ctl)

    def close_cycle(self, counter: int, q: float) -> list[can.Message]:
        """The cycle `counter` ends: latch its target (an RPDO with counter 0, from a master that
        does not echo SYNC counters, is taken at any SYNC). q: the joint angle now (rad)."""
        out: list[can.Message] = []
        self.last_counter = counter
        self.q = q
        if not self.operational:
            return out
        p = self._pending
        if p is not None and (p[0] == counter or p[0] == 0):
            _, target, ctl = p
            self.stats.rpdo_ok += 1
            if self._timeout:
                self._timeout = False
                out.append(self.emcy(EMCY_NO_ERROR, 0))
            was = self.enabled
            self.cia.enable_bit(bool(ctl & 1))
            self._enable_changed(was)
            self.hold = bool(ctl & 2)
            if (ctl & 4) and self.fault and abs(q - self.setpoint) < self.follow_err_rad:
                self.cia.fault_reset_bit(True)     # FAULT -> SWITCH ON DISABLED (CiA 402)
                self._follow_cycles = 0
                self.error_code = 0
                out.append(self.emcy(EMCY_NO_ERROR, 0))
            if self.enabled and not self.hold:
                self.setpoint = target
        elif self.enabled or self.preconfigured:
            # a drive that is not enabled expects no cyclic targets: nothing is lost then
            self.stats.rpdo_lost += 1
            if not self._timeout:
                self._timeout = True
                out.append(self.emcy(EMCY_RPDO_TIMEOUT, EMCY_REG_GENERIC | EMCY_REG_COMM, self.node_id))
        self._pending = None
        return out

    def check_following(self, q: float) -> list[can.Message]:
        """After the physics step: the following-error window. Tripped, the drive goes to FAULT
        and holds its setpoint: a real drive in FAULT disables its power stage; the simulated one
        acts as a holding brake, so a tripped robot is not dropped limp."""
        self.q = q
        if not self.operational or not self.enabled:
            self._follow_cycles = 0
            return []
        if abs(q - self.setpoint) > self.follow_err_rad:
            self._follow_cycles += 1
            if self._follow_cycles == self.follow_err_cycles and not self.fault:
                self.cia.fault()
                self.error_code = EMCY_FOLLOWING
                return [self.emcy(EMCY_FOLLOWING, EMCY_REG_GENERIC | EMCY_REG_PROFILE, self.node_id)]
        else:
            self._follow_cycles = 0
        return []

    def _compact_tx(self) -> tuple[int, int, int, int, int]:
        """TPDO1's compact objects 0x2101..0x2105 (raw, saturated into their DBC ranges)."""
        def sat(v: float) -> int:
            return max(-32767, min(32767, int(round(v))))
        bits = (int(self.enabled and self.operational) | int(self.fault) << 1
                | int(abs(self.q - self.setpoint) < self.reached_rad) << 2 | int(self._at_limit(self.q)) << 3)
        return sat(self.q * 1e4), sat(self.dq * 1e3), sat(self.effort_nm * 1e3), bits, self.last_counter

    def state_frame(self, counter: int, q: float, dq: float, effort: float) -> can.Message:
        """TPDO1. Under the DBC's mapping it is packed directly (the hot path: struct, not
        cantools), rounded and saturated as Protocol.encode(saturate=True) does, byte for byte."""
        self.q, self.dq, self.effort_nm = q, dq, effort
        if not self._tx_default:
            return self._state_frame_mapped(counter)
        sp, sv, se = self._tx_scales
        j = self.joint
        bits = ((1 if self.cia.state is _OP_ENABLED and self.mode == CSP_MODE and self.state == NmtState.OPERATIONAL else 0)
                | (2 if self.cia.state is _FAULT else 0)
                | (4 if abs(q - self.setpoint) < self.reached_rad else 0)
                | (8 if (q <= j.lo + self.limit_band_rad or q >= j.hi - self.limit_band_rad) else 0))
        return can.Message(arbitration_id=self._tx_id, is_extended_id=False, dlc=8,
                           data=_TX_STRUCT.pack(_sat16(q / sp), _sat16(dq / sv), _sat16(effort / se), bits, counter))

    def state_frames_extra(self) -> list[can.Message]:
        """TPDO2 (spare, disabled by default) when a master has mapped and enabled it."""
        plan = self.co.tpdo[1]
        return [self._pack(plan)] if plan.valid else []

    def _state_frame_mapped(self, counter: int) -> can.Message:
        plan = self.co.tpdo[0]
        return self._pack(plan)

    def _pack(self, plan: PdoPlan) -> can.Message:
        vals = []
        for index, sub, bits, signed in plan.entries:
            v = self._od_read(index, sub)
            vals.append(int(v if v is not None else self.co.stored(index, sub)))
        return can.Message(arbitration_id=plan.cob_id, data=plan.pack(vals), is_extended_id=False)

    def malformed(self, err: FrameError) -> list[can.Message]:
        self.stats.rx_malformed += 1
        if not self.operational:
            return []
        code = EMCY_PDO_LENGTH if err.reason == "length" else EMCY_PROTOCOL
        return [self.emcy(code, EMCY_REG_GENERIC | EMCY_REG_COMM, self.node_id)]


_TX_STRUCT = struct.Struct("<hhhBB")   # the DBC's SERVO_STATE: position, velocity, effort, bits, echo
_OP_ENABLED, _FAULT = State.OPERATION_ENABLED, State.FAULT


def _sat16(raw: float) -> int:
    """A raw DBC value rounded as cantools does, saturated into [-32767, 32767] (the DBC's range)."""
    r = round(raw)
    return -32767 if r < -32767 else 32767 if r > 32767 else r


# the DBC's layout of RPDO1/TPDO1 as mapping entries (sim/bus/eds.py numbers them)
_DEFAULT_RX = ((0x2001, 0, 16, True), (0x2002, 0, 8, False), (0x2003, 0, 8, False))
_DEFAULT_TX = ((0x2101, 0, 16, True), (0x2102, 0, 16, True), (0x2103, 0, 16, True), (0x2104, 0, 8, False),
               (0x2105, 0, 8, False))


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
        """servo_options go to every ServoNode (preconfigured=False: drives that a master must
        configure and enable, as real ones)."""
        self.proto = proto
        self.tick_s = tick_s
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
            s.setpoint = s.q = float(v)   # the joint stands there (an enable starts from it)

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
            if err.reason in ("id", "length"):
                # a PDO a master mapped anew (another COB-ID or length than the DBC's)
                for sv in self.servos:
                    if not sv._rx_default and sv.on_rpdo_raw(msg.arbitration_id, bytes(msg.data), self.open_counter):
                        return []
            self._count_malformed(err.reason)
            node = err.frame_id - FC_RPDO1
            if err.reason in ("length", "range") and 1 <= node <= len(self.servos):
                return self._track(self.servos[node - 1].malformed(err))
            return []
        if d.kind == "servo_cmd":
            sv = self.servos[d.node - 1]
            if sv._rx_default:
                sv.on_rpdo(d, self.open_counter)
            else:
                sv.on_rpdo_raw(msg.arbitration_id, bytes(msg.data), self.open_counter)
            return []
        if d.kind == "sdo_req":
            return self.servos[d.node - 1].sdo(bytes(msg.data))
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
                if sv.co.tpdo[1].valid:
                    out += sv.state_frames_extra()
        if self.imu.operational:
            out += self.imu.state_frames(counter, s)
        for f in self.feet:
            if f.operational:
                out += f.state_frames(counter, s)
        return out

    def heartbeats(self, cycle: int) -> list[can.Message]:
        """Heartbeats of every node when cycle (1, 2, ...) is a multiple of the heartbeat period."""
        out = []
        for n in self.nodes:
            every = self.hb_cycles if n.hb_ms == 1000 else max(1, round(n.hb_ms / 1000.0 / self.tick_s))
            if n.hb_ms > 0 and cycle % every == 0:
                out.append(n.heartbeat())
        return out

    def totals(self) -> NodeStats:
        t = NodeStats()
        for n in self.nodes:
            for k in vars(t):
                setattr(t, k, getattr(t, k) + getattr(n.stats, k))
        return t
