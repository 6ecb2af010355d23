"""The canopen library (2.4.1, an independent CANopen stack) as the master against our simulated
drives (sim/bus: BusNodes with drives that power up unconfigured), on python-can's in-process
virtual bus: the drives answer in the real-time driver (sim/bus/slaved.py) on the simulated NAO.

SDO uploads of 0x1000, 0x1018, 0x1008 (segmented), 0x6041, 0x6064; expedited and segmented
downloads; abort codes; BaseNode402 through the power state machine to OPERATION ENABLED in CSP;
PDO targets moving the joint at SYNCs without the counter byte; the state machine's fault and
quick stop; NMT reset and boot-up."""
from __future__ import annotations

import itertools
import threading
import time
from typing import Iterator

import can
import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from sim.bus.eds import DRIVE_EDS
from sim.bus.nodes import BusNodes
from sim.bus.protocol import Protocol
from sim.bus.slaved import SlavedDriver
from sim.world import World

_CH = itertools.count()
NODE = 1            # hj1, head yaw: it can turn on the standing robot


class Drives:
    """The simulated robot's nodes answering on a virtual bus, in a thread, until stop()."""

    def __init__(self, channel: str, n_ticks: int = 100000) -> None:
        self.proto = Protocol()
        self.world = World()
        self.world.reset(settle_s=0.3)
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.nodes = BusNodes(self.proto, preconfigured=False)
        self.drv = SlavedDriver(self.bus, self.proto, self.world, self.nodes, connect_timeout_s=30.0,
                                peer_timeout_s=30.0)
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self.drv.boot()
        self.thread = threading.Thread(target=self._run, args=(n_ticks,), daemon=True)
        self.thread.start()

    def _run(self, n: int) -> None:
        try:
            self.drv.run(n)
        except BaseException as exc:   # reported by the test, not lost in the thread
            if not self._stop.is_set():
                self.error = exc

    def stop(self) -> None:
        self._stop.set()
        self.drv.connect_timeout_s = self.drv.peer_timeout_s = 0.0   # its loop ends within one recv
        self.thread.join(timeout=5.0)
        self.bus.shutdown()
        assert not self.thread.is_alive()


@pytest.fixture
def rig() -> Iterator[tuple[Drives, canopen.Network, BaseNode402]]:
    ch = f"co-interop-{next(_CH)}"
    drives = Drives(ch)
    net = canopen.Network()
    net.connect(interface="virtual", channel=ch, receive_own_messages=False)
    node = BaseNode402(NODE, str(DRIVE_EDS))
    net.add_node(node)
    try:
        yield drives, net, node
    finally:
        net.disconnect()
        drives.stop()
    assert drives.error is None, drives.error


def sync_until(net: canopen.Network, cond, n: int = 50) -> int:
    """SYNC (no counter byte, as canopen sends it) every 20 ms until cond(); returns SYNCs sent."""
    for k in range(1, n + 1):
        net.sync.transmit()
        time.sleep(0.02)
        if cond():
            return k
    return n


def test_sdo_uploads_downloads_and_aborts(rig) -> None:
    drives, net, node = rig
    node.nmt.send_command(0x82)               # reset communication: the drive boots again
    node.nmt.wait_for_bootup(2.0)
    assert node.sdo.upload(0x1000, 0) == (0x00020192).to_bytes(4, "little")
    assert node.sdo[0x1018][1].raw == 0 and node.sdo[0x1018][2].raw == 0x43504744
    assert node.sdo[0x1008].raw == "cpgwalk simulated CiA 402 drive"        # segmented upload
    sw = node.sdo[0x6041].raw
    assert sw & 0x4F == 0x40                   # SWITCH ON DISABLED after power-up
    q = drives.world.sensors().q[NODE - 1]
    assert node.sdo[0x6064].raw == round(q * 1e4)
    assert node.sdo[0x607D][1].raw == -20943 and node.sdo[0x607D][2].raw == 20943   # the joint's limits
    node.sdo.download(0x1017, 0, (250).to_bytes(2, "little"), force_segment=True)  # segmented download
    assert node.sdo[0x1017].raw == 250 and drives.nodes.servos[NODE - 1].hb_ms == 250
    node.sdo[0x1017].raw = 1000                 # expedited
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo[0x6060].raw = 1              # profile position: not supported
    assert e.value.code == 0x06090030
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo.upload(0x5000, 0)
    assert e.value.code == 0x06020000
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo[0x6041].raw = 0
    assert e.value.code == 0x06010002           # read only
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo[0x1A00][1].raw = 0x60640020    # mapping a valid PDO
    assert e.value.code == 0x08000022


def test_basenode402_to_operation_enabled_and_pdo_targets_move_the_joint(rig) -> None:
    drives, net, node = rig
    node.nmt.send_command(0x82)
    node.nmt.wait_for_bootup(2.0)
    node.setup_402_state_machine()               # reads every PDO's configuration over SDO
    assert node.tpdo[1].cob_id == 0x180 + NODE and [v.index for v in node.tpdo[1]] == [0x2101, 0x2102, 0x2103, 0x2104, 0x2105]
    node.op_mode = "CYCLIC SYNCHRONOUS POSITION"
    assert node.op_mode == "CYCLIC SYNCHRONOUS POSITION"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    node.nmt.state = "OPERATIONAL"
    q0 = node.sdo[0x6064].raw
    target = q0 + 3000                           # +0.3 rad of head yaw
    node.rpdo[1]["target"].raw = target
    node.rpdo[1]["enable_hold_fault_reset"].raw = 1
    node.rpdo[1]["counter"].raw = 0              # not tied to a SYNC counter: taken at the next SYNC
    node.rpdo[1].transmit()
    n = sync_until(net, lambda: abs(node.tpdo[1]["position"].raw - target) < 50)
    assert abs(node.tpdo[1]["position"].raw - target) < 50, n
    assert node.tpdo[1]["enabled_fault_target_reached_limit_active"].raw & 1
    assert abs(drives.world.sensors().q[NODE - 1] - target * 1e-4) < 0.006
    assert drives.drv.stats.malformed == 0 and drives.drv.stats.ticks == n   # no-counter SYNC counted as SYNC
    # quick stop: the drive leaves OPERATION ENABLED and stops following
    node.controlword = 0x0002
    assert node.sdo[0x6041].raw & 0x4F == 0x40
    node.rpdo[1]["target"].raw = q0
    node.rpdo[1].transmit()
    sync_until(net, lambda: False, 5)
    assert abs(node.tpdo[1]["position"].raw - target) < 60    # did not move back
    # heartbeat and EMCY as canopen's consumers see them
    node.sdo[0x1017].raw = 100                  # 100 ms: every 5th SYNC of simulated 20 ms ticks
    node.nmt.timestamp = None
    sync_until(net, lambda: node.nmt.timestamp is not None, 20)
    assert node.nmt.timestamp is not None and node.nmt.state == "OPERATIONAL"
    net.send_message(0x200 + NODE, b"\x01")     # an RPDO of the wrong length
    err = node.emcy.wait(0x8210, timeout=2.0)   # "PDO not processed due to length error"
    assert err is not None and err.register & 0x11 == 0x11


def test_fault_is_reported_and_reset(rig) -> None:
    drives, net, node = rig
    node.nmt.send_command(0x82)
    node.nmt.wait_for_bootup(2.0)
    node.setup_402_state_machine()
    node.op_mode = "CYCLIC SYNCHRONOUS POSITION"
    node.state = "OPERATION ENABLED"
    node.nmt.state = "OPERATIONAL"
    sv = drives.nodes.servos[NODE - 1]
    sv.cia.fault()                               # the drive's own fault (as a following error)
    assert node.is_faulted() and node.state == "FAULT"
    assert node.sdo[0x1001].raw != 0                 # the error register says so
    node.reset_from_fault()                           # fault reset (0x80), then the enable sequence again
    assert node.state == "OPERATION ENABLED" and not sv.fault
    assert sv.cia.transitions >= 4                    # FAULT -> SWITCH ON DISABLED -> ... -> OPERATION ENABLED


def test_the_drive_pdos_follow_their_mapping_objects(rig) -> None:
    """A master maps the standard objects (statusword, position actual) into the spare TPDO2 and
    moves RPDO1 to controlword + target position (CiA 402's own objects, 32-bit), as it would
    for any CiA 402 drive: the drive then sends and takes exactly those."""
    drives, net, node = rig
    node.nmt.send_command(0x82)
    node.nmt.wait_for_bootup(2.0)
    node.sdo[0x6060].raw = 8
    node.tpdo.read()
    node.rpdo.read()
    t2 = node.tpdo[2]
    t2.clear()
    t2.add_variable(0x6041)
    t2.add_variable(0x6064)
    t2.cob_id = 0x280 + NODE
    t2.trans_type = 1
    t2.enabled = True
    t2.save()
    r1 = node.rpdo[1]
    r1.clear()
    r1.add_variable(0x6040)
    r1.add_variable(0x607A)
    r1.cob_id = 0x200 + NODE
    r1.trans_type = 1
    r1.enabled = True
    r1.save()
    node.nmt.state = "OPERATIONAL"
    sv = drives.nodes.servos[NODE - 1]
    for cw in (0x06, 0x07, 0x0F):            # the enable sequence through the RPDO's controlword
        r1["Controlword"].raw = cw
        r1["Target position"].raw = node.sdo[0x6064].raw
        r1.transmit()
        sync_until(net, lambda: False, 2)
    assert sv.enabled, sv.cia.state
    target = node.sdo[0x6064].raw - 2500
    r1["Target position"].raw = target
    r1.transmit()
    sync_until(net, lambda: abs(t2["Position actual value"].raw - target) < 50)
    assert abs(t2["Position actual value"].raw - target) < 50
    assert t2["Statusword"].raw & 0x6F == 0x27
