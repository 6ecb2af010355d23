"""Our firmware (cpgwalk-fw, real time: it produces SYNC) as the CANopen master against drives made
of the canopen library's `LocalNode`s, each with its object dictionary from our EDS and the
library's own SDO server, NMT slave, heartbeat producer and PDO maps (rebuilt from the mapping
objects the firmware writes). The CiA 402 statusword comes from sim/bus/cia402.py's state machine
behind 0x6040/0x6041 (a LocalNode has none). On the host-local UDP bus.

Good path: the boot ends in NMT start, every drive ends OPERATION ENABLED in mode 8 with the
DBC's PDO mapping and the heartbeat time written, the targets arrive in the drives' RPDOs.
Faults, each a one-line error or a hold + EMCY within a bounded time: a drive that never boots,
one that aborts an SDO transfer, one that never answers SDO, one that goes to FAULT in operation,
one whose heartbeat stops."""
from __future__ import annotations

import re
import struct
import threading
import time
from typing import Callable, Iterator, Optional

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError

from sim.bus.cia402 import Drive402
from sim.bus.eds import DRIVE_EDS
from sim.bus.udp_loopback import LoopbackUdpBus
from tests.bus.build_util import build_firmware
from tests.bus.fwproc import FwProc, fresh_port
from tests.bus.loopback import DEFAULT_GROUP

SENSORS = (23, 24, 25)


class Drive:
    """One CiA 402 drive: a canopen LocalNode from our EDS, its statusword from Drive402."""

    def __init__(self, net: canopen.Network, node_id: int, od: canopen.ObjectDictionary,
                 abort_on: Optional[int] = None) -> None:
        self.id = node_id
        self.cia = Drive402()
        self.node = canopen.LocalNode(node_id, od)
        self.abort_on = abort_on
        self.targets: list[int] = []
        self.sync_seen = 0
        self.std = False
        self.on_sync: Optional[Callable[[int], None]] = None
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._write)
        net.add_node(self.node)
        net.subscribe(0x000, self._nmt)
        net.subscribe(0x080, self._sync)

    def _read(self, index: int, subindex: int, od) -> Optional[int]:
        if index == 0x6041:
            return self.cia.statusword()
        if index == 0x6061:
            return int(self.node.sdo[0x6060].raw)
        return None

    def _write(self, index: int, subindex: int, od, data: bytes) -> None:
        if index == self.abort_on:
            raise SdoAbortedError(0x06090030)
        if index == 0x6040:
            self.cia.controlword(struct.unpack("<H", data)[0])

    def _nmt(self, can_id: int, data: bytearray, ts: float) -> None:
        cmd, node = data[0], data[1]
        if node not in (0, self.id):
            return
        if cmd in (0x81, 0x82):      # reset: boot-up, then pre-operational (heartbeat starts)
            self.node.nmt.send_command(cmd)
            self.node.nmt.send_command(0x80)
        elif cmd == 0x01:            # started: the PDOs as the mapping objects now say
            self.node.tpdo.read()
            self.node.rpdo.read()
            self.std = [v.index for v in self.node.rpdo[1]] == [0x6040, 0x607A]
            name = "Target position" if self.std else "target"
            self.node.rpdo[1].add_callback(lambda m: self.targets.append(int(m[name].raw)))

    def _sync(self, can_id: int, data: bytearray, ts: float) -> None:
        self.sync_seen += 1
        if self.node.nmt.state != "OPERATIONAL" or not self.node.tpdo[1].enabled:
            return
        t = self.node.tpdo[1]
        if self.std:   # CiA 402's own objects: statusword, position actual (the drive's units)
            t["Statusword"].raw = self.cia.statusword()
            t["Position actual value"].raw = self.targets[-1] if self.targets else 0
        else:
            t["position"].raw = self.targets[-1] if self.targets else 0
            t["enabled_fault_target_reached_limit_active"].raw = int(self.cia.enabled) | int(self.cia.faulted) << 1
            t["counter"].raw = data[0] if data else 0
        t.transmit()
        if self.on_sync is not None:
            self.on_sync(data[0] if data else 0)


class Rig:
    def __init__(self, port: int, *, missing: tuple[int, ...] = (), abort: dict[int, int] | None = None,
                 mute_sdo: tuple[int, ...] = ()) -> None:
        self.bus = LoopbackUdpBus(DEFAULT_GROUP, port)
        self.net = canopen.Network(self.bus)
        self.frames: list[can.Message] = []
        self.net.listeners.append(self._seen)   # every frame, for the checks (before the notifier starts)
        self.net.connect()
        self.drives: dict[int, Drive] = {}
        for n in range(1, 23):
            if n in missing:
                continue
            d = Drive(self.net, n, canopen.import_od(str(DRIVE_EDS), n), (abort or {}).get(n))
            if n in mute_sdo:
                self.net.unsubscribe(0x600 + n)
            self.drives[n] = d
        self.net.subscribe(0x000, self._sensor_nmt)

    def _seen(self, m: can.Message) -> None:
        self.frames.append(m)

    def _sensor_nmt(self, can_id: int, data: bytearray, ts: float) -> None:
        if data[0] in (0x81, 0x82):
            for n in SENSORS:
                self.net.send_message(0x700 + n, b"\x00")

    def close(self) -> None:
        for d in self.drives.values():
            d.node.nmt.stop_heartbeat()
        self.net.disconnect()

    def ids(self, cob: int) -> list[can.Message]:
        return [m for m in list(self.frames) if m.arbitration_id == cob]


@pytest.fixture(scope="module")
def fw_bin():
    return build_firmware()


def run_fw(port: int, *args: str) -> FwProc:
    # real time against 22 Python drives on a shared machine: the PDO watchdog at 1 s (not 60 ms),
    # so a drive answering late under load is not what these tests see
    return FwProc(["--bus", "udp", "--channel", DEFAULT_GROUP, "--port", str(port), "--canopen-boot", "full",
                   "--watchdog-ticks", "50", *args])


def wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def rig_factory() -> Iterator[Callable[..., tuple[Rig, int]]]:
    made: list[Rig] = []

    def make(**kw) -> tuple[Rig, int]:
        port = fresh_port()
        r = Rig(port, **kw)
        made.append(r)
        return r, port

    yield make
    for r in made:
        r.close()


def test_boot_configures_and_enables_every_drive_then_syncs(fw_bin, rig_factory) -> None:
    rig, port = rig_factory()
    fw = run_fw(port, "--ticks", "25", "--drive-heartbeat-ms", "200")
    try:
        rc = fw.wait(30.0)
    finally:
        fw.stop()
    err = fw.stderr
    assert rc == 0, err
    assert re.search(r"canopen: boot done in \d+ us", err), err
    for n, d in rig.drives.items():
        node = d.node
        assert d.cia.enabled, (n, d.cia.state)
        assert node.sdo[0x6060].raw == 8 and node.sdo[0x1017].raw == 200
        assert node.nmt.state == "OPERATIONAL"
        od = node.object_dictionary
        # the mapping the firmware wrote is the EDS's (the DBC's layout), and enabled
        for m in (0x1600, 0x1A00):
            k = node.sdo[m][0].raw
            assert k == od[m][0].default and [node.sdo[m][i].raw for i in range(1, k + 1)] == \
                [od[m][i].default for i in range(1, k + 1)]
        assert node.sdo[0x1400][1].raw == 0x200 + n and node.sdo[0x1800][1].raw == 0x180 + n
        assert d.targets, n                          # the cyclic targets reached its RPDO map
    nmt = [bytes(m.data) for m in rig.ids(0x000)]
    assert nmt[0] == b"\x82\x00" and b"\x01\x00" in nmt    # reset communication first, start at the end
    assert wait_for(lambda: len(rig.ids(0x080)) == 25, 2.0)    # the notifier may still be reading
    syncs = rig.ids(0x080)
    assert syncs[0].data[0] == 1
    first_sync = rig.frames.index(syncs[0])
    # nothing cyclic before the boot ended: every SDO answer precedes the first SYNC
    assert all(rig.frames.index(m) < first_sync for m in rig.frames if 0x581 <= m.arbitration_id <= 0x596)


def test_a_drive_that_never_boots_is_one_line_within_the_boot_timeout(fw_bin, rig_factory) -> None:
    rig, port = rig_factory(missing=(5,))
    t0 = time.monotonic()
    fw = run_fw(port, "--ticks", "5", "--bootup-timeout-ms", "200")
    try:
        rc = fw.wait(10.0)
    finally:
        fw.stop()
    took = time.monotonic() - t0
    errors = [ln for ln in fw.stderr.splitlines() if ": error: " in ln]
    assert rc == 3 and len(errors) == 2, fw.stderr      # the master's event line and the one-line reason
    assert "node 5 (raj3): no boot-up after NMT reset communication within 800 ms" in errors[-1]
    assert took < 5.0
    assert len([m for m in rig.ids(0x000) if bytes(m.data) == b"\x82\x00"]) == 4   # the reset and 3 retries
    assert not rig.ids(0x080)                             # no SYNC: nothing moved


def test_an_sdo_abort_ends_the_boot_with_the_abort_code(fw_bin, rig_factory) -> None:
    rig, port = rig_factory(abort={3: 0x6060})
    fw = run_fw(port, "--ticks", "5")
    try:
        rc = fw.wait(10.0)
    finally:
        fw.stop()
    assert rc == 3, fw.stderr
    assert "node 3 (raj1): SDO abort 0x06090030 at object 0x6060:00" in fw.stderr, fw.stderr
    assert not rig.ids(0x080)


def test_a_drive_that_never_answers_sdo_times_out(fw_bin, rig_factory) -> None:
    rig, port = rig_factory(mute_sdo=(7,))
    t0 = time.monotonic()
    fw = run_fw(port, "--ticks", "5", "--sdo-timeout-ms", "50")
    try:
        rc = fw.wait(10.0)
    finally:
        fw.stop()
    assert rc == 3, fw.stderr
    assert "node 7 (laj1): no SDO answer within 150 ms at object 0x1000:00" in fw.stderr, fw.stderr
    assert time.monotonic() - t0 < 5.0

    def aborts() -> list[can.Message]:
        return [m for m in rig.ids(0x607) if m.data[0] == 0x80]
    assert wait_for(lambda: len(aborts()) == 1, 2.0)                 # the notifier may still be reading
    assert struct.unpack("<I", bytes(aborts()[0].data[4:]))[0] == 0x05040000  # the client's abort: SDO timeout


def _ctrl_emcy(rig: Rig) -> list[tuple[int, int]]:
    return [(struct.unpack("<H", bytes(m.data[:2]))[0], m.data[3]) for m in rig.ids(0x0A0)]


def _held(rig: Rig) -> bool:
    st = rig.ids(0x1A0)
    return bool(st) and bool(st[-1].data[0] & 0x80)


def test_a_drive_in_fault_holds_the_posture_with_emcy(fw_bin, rig_factory) -> None:
    rig, port = rig_factory()
    fw = run_fw(port, "--ticks", "150")
    try:
        assert wait_for(lambda: len(rig.ids(0x080)) >= 20, 30.0), fw.stderr
        assert not _held(rig)
        rig.drives[14].cia.fault()                       # rlj4 reports FAULT in its TPDO
        t0 = time.monotonic()
        assert wait_for(lambda: (0xFF20, 14) in _ctrl_emcy(rig), 2.0), fw.stderr
        assert time.monotonic() - t0 < 0.5                # within a few 20 ms ticks
        assert wait_for(lambda: _held(rig), 1.0)
        # fault reset only on command: resume is refused (stale) and starts the recovery over SDO
        echo = lambda: rig.ids(0x080)[-1].data[0]
        rig.net.send_message(0x220, bytes([6, 0, echo()]))
        assert wait_for(lambda: (0xFF03, 6) in _ctrl_emcy(rig), 2.0), fw.stderr
        assert wait_for(lambda: rig.drives[14].cia.enabled, 2.0)       # fault reset + enable sequence
        cws = [struct.unpack("<H", bytes(m.data[4:6]))[0] for m in rig.ids(0x60E)
               if bytes(m.data[1:3]) == b"\x40\x60" and m.data[0] & 0xE0 == 0x20]
        assert cws[-4:] == [0x80, 0x06, 0x07, 0x0F]
        assert _held(rig)                                              # still held until resume
        assert wait_for(lambda: "drive recovered" in fw.stderr, 2.0)   # the master saw OPERATION ENABLED
        rig.net.send_message(0x220, bytes([6, 0, echo()]))
        assert wait_for(lambda: not _held(rig), 2.0), (_ctrl_emcy(rig), fw.stderr)
        assert (0x0000, 0) in _ctrl_emcy(rig)                          # error reset
    finally:
        fw.stop()
    assert "drive in fault" in fw.stderr


def test_a_drive_whose_heartbeat_stops_is_lost_hold_and_emcy(fw_bin, rig_factory) -> None:
    rig, port = rig_factory()
    fw = run_fw(port, "--ticks", "300", "--drive-heartbeat-ms", "100", "--heartbeat-consumer-ms", "400")
    try:
        assert wait_for(lambda: len(rig.ids(0x080)) >= 20, 30.0), fw.stderr
        assert not _held(rig) and not _ctrl_emcy(rig)
        rig.drives[9].node.nmt.stop_heartbeat()          # laj3 falls silent on 0x709 (its PDOs go on)
        t0 = time.monotonic()
        assert wait_for(lambda: (0x8130, 9) in _ctrl_emcy(rig), 2.0), fw.stderr
        assert 0.3 < time.monotonic() - t0 < 1.5          # the consumer time, 400 ms, plus a few ticks
        assert wait_for(lambda: _held(rig), 1.0)
    finally:
        fw.stop()
    assert "drive lost (heartbeat)" in fw.stderr


def test_standard_profile_drives_take_controlword_and_target_in_their_units(fw_bin, rig_factory) -> None:
    """--standard-pdo all: the master maps CiA 402's own objects (what a commercial drive offers),
    the canopen library's PDO maps decode the controller's RPDO as controlword + target position in
    the drive's units, and the drives' statusword + position actual keep the watchdog quiet."""
    rig, port = rig_factory()
    teach = {"rlj3": 5000, "rlj4": -1000}             # 1e-4 rad: the learning CPG passes it through

    def teacher(counter: int) -> None:
        # CTRL_TEACH banks 4 (rlj3 rlj4 rlj5) and 6 (llj3 llj4 llj5), echoing the SYNC they answer
        rig.net.send_message(0x320, bytes([4, counter]) + struct.pack("<hhh", teach["rlj3"], teach["rlj4"], 0))
        rig.net.send_message(0x320, bytes([6, counter]) + struct.pack("<hhh", 0, 0, 0))

    rig.drives[1].on_sync = teacher
    fw = run_fw(port, "--ticks", "40", "--standard-pdo", "all", "--position-units-per-rad", "2608", "--learn")
    try:
        rc = fw.wait(30.0)
    finally:
        fw.stop()
    assert rc == 0, fw.stderr
    for n, d in rig.drives.items():
        node = d.node
        assert d.std and [node.sdo[0x1A00][i].raw for i in (1, 2)] == [0x60410010, 0x60640020], n
        assert node.rpdo[1]["Controlword"].raw == 0x000F        # enable operation, every cycle
    # 0.5 rad at 2608 units/rad = 1304 units; -0.1 rad = -261 (to nearest)
    assert rig.drives[13].targets[-1] == 1304 and rig.drives[14].targets[-1] == -261
    summ = fw.summary()
    assert summ["watchdog_trips"] == 0 and summ["malformed"] == 0, fw.stderr
    assert not _ctrl_emcy(rig)                        # no watchdog, no drive fault, no refusal
