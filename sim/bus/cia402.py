"""The CiA 402 power drive state machine (CiA 402-2 / IEC 61800-7-201, figure "state machine"):

    NOT READY TO SWITCH ON -> SWITCH ON DISABLED  (automatic, after power-up)
    SWITCH ON DISABLED  --shutdown (cw xxxx x110)-->          READY TO SWITCH ON
    READY TO SWITCH ON  --switch on (cw xxxx 0111)-->         SWITCHED ON
    SWITCHED ON         --enable operation (cw xxxx 1111)-->  OPERATION ENABLED
    OPERATION ENABLED   --disable operation (cw xxxx 0111)--> SWITCHED ON
    READY/SWITCHED ON/OPERATION ENABLED --shutdown--> READY TO SWITCH ON
    any powered state   --disable voltage (cw xxxx xx0x)-->   SWITCH ON DISABLED
    OPERATION ENABLED   --quick stop (cw xxxx x01x)-->        QUICK STOP ACTIVE -> SWITCH ON DISABLED
                                                              (quick stop option code 2)
    any                 --fault-->                            FAULT REACTION ACTIVE -> FAULT
    FAULT               --fault reset (cw bit 7, rising edge)--> SWITCH ON DISABLED

Statusword bits (low byte, mask 0x6F): 0 ready to switch on, 1 switched on, 2 operation
enabled, 3 fault, 4 voltage enabled, 5 quick stop (active low), 6 switch on disabled; bit 8 halt
(here: the compact hold), 9 remote, 10 target reached, 11 internal limit active.
A simulated drive passes FAULT REACTION ACTIVE and QUICK STOP ACTIVE within one request (its
"ramp" takes no time), so a master never sees them.
"""
from __future__ import annotations

import enum


class State(enum.Enum):
    NOT_READY = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


# statusword low bits (mask 0x6F) of each state
_SW = {State.NOT_READY: 0x00, State.SWITCH_ON_DISABLED: 0x40, State.READY_TO_SWITCH_ON: 0x21,
       State.SWITCHED_ON: 0x23, State.OPERATION_ENABLED: 0x27, State.QUICK_STOP_ACTIVE: 0x07,
       State.FAULT_REACTION_ACTIVE: 0x0F, State.FAULT: 0x08}
SW_VOLTAGE = 0x10
SW_HALT = 0x100      # bit 8: halt (the drive holds its setpoint)
SW_REMOTE = 0x200
SW_TARGET_REACHED = 0x400
SW_LIMIT = 0x800

CW_FAULT_RESET = 0x80
CW_HALT = 0x100


class Drive402:
    """The state machine of one drive. `controlword(cw)` applies a controlword; `fault()` is the
    drive's own fault; `statusword(...)` the word it reports."""

    def __init__(self, enabled: bool = False) -> None:
        self.state = State.OPERATION_ENABLED if enabled else State.SWITCH_ON_DISABLED
        self.cw = 0x000F if enabled else 0
        self.transitions = 0

    def controlword(self, cw: int) -> None:
        s, prev = self.state, self.cw
        self.cw = cw & 0xFFFF
        new = s
        if s == State.FAULT:
            if cw & CW_FAULT_RESET and not prev & CW_FAULT_RESET:
                new = State.SWITCH_ON_DISABLED          # transition 15
        elif not cw & 0x02:                             # disable voltage (7, 9, 10, 12)
            new = State.SWITCH_ON_DISABLED
        elif not cw & 0x04:                             # quick stop (7, 10, 11 then 12)
            new = State.SWITCH_ON_DISABLED
        elif (cw & 0x0F) == 0x06:                       # shutdown (2, 6, 8)
            if s in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                     State.OPERATION_ENABLED):
                new = State.READY_TO_SWITCH_ON
        elif (cw & 0x0F) == 0x07:                       # switch on (3) / disable operation (5)
            if s in (State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED):
                new = State.SWITCHED_ON
        elif (cw & 0x0F) == 0x0F:                       # enable operation (4; 3+4 in one step)
            if s in (State.SWITCHED_ON, State.READY_TO_SWITCH_ON):
                new = State.OPERATION_ENABLED
        if new != s:
            self.transitions += 1
        self.state = new

    def enable_bit(self, on: bool) -> None:
        """The compact RPDO's enable bit: enable operation (from switched on) or disable operation."""
        if on and self.state == State.SWITCHED_ON:
            self.controlword(0x000F | (self.cw & CW_HALT))
        elif not on and self.state == State.OPERATION_ENABLED:
            self.controlword(0x0007 | (self.cw & CW_HALT))

    def fault_reset_bit(self, on: bool) -> None:
        """The compact RPDO's fault reset bit: a rising edge resets a fault (to switch on disabled)."""
        if on and self.state == State.FAULT:
            self.controlword(self.cw & ~CW_FAULT_RESET)
            self.controlword(self.cw | CW_FAULT_RESET)

    def fault(self) -> None:
        self.state = State.FAULT                        # through FAULT REACTION ACTIVE at once
        self.transitions += 1

    @property
    def enabled(self) -> bool:
        return self.state == State.OPERATION_ENABLED

    @property
    def faulted(self) -> bool:
        return self.state == State.FAULT

    def statusword(self, *, halt: bool = False, target_reached: bool = False, limit: bool = False) -> int:
        sw = _SW[self.state] | SW_REMOTE
        if self.state not in (State.NOT_READY, State.SWITCH_ON_DISABLED):
            sw |= SW_VOLTAGE
        if self.state == State.SWITCH_ON_DISABLED:
            sw |= 0x20 if self.cw & 0x04 else 0    # quick stop bit follows the controlword there
        return sw | (SW_HALT if halt else 0) | (SW_TARGET_REACHED if target_reached else 0) | (SW_LIMIT if limit else 0)
