"""sim/bus: the protocol reader, the CANopen node logic and lockstep, on python-can's virtual bus
(no firmware needed). Expectations come from CiA 301/402 behaviour, the simulator's model file,
the firmware's own bus-load module and a hand-written fake controller (tests/simbus/fakectrl.py)."""
from __future__ import annotations

import itertools
import json
import math
import threading
from types import SimpleNamespace

import can
import numpy as np
import pytest

from sim.bus import buslog
from sim.bus.buslog import BusLog
from sim.bus.lockstep import LockstepDriver, PeerLost
from sim.bus.nodes import BusNodes, NmtState
from sim.base.paths import REPO_ROOT
from sim.bus.protocol import FrameError, Protocol, ProtocolError, sync_delta, sync_next
from tests.simbus.fakectrl import FakeController, target_of

_chan = itertools.count()


@pytest.fixture(scope="module")
def proto() -> Protocol:
    return Protocol()


def msg(fid: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def rpdo(node: int, target_raw: int, counter: int, control: int = 1) -> can.Message:
    return msg(0x200 + node, target_raw.to_bytes(2, "little", signed=True) + bytes([control, counter]))


def sensors(q: np.ndarray | None = None) -> SimpleNamespace:
    return SimpleNamespace(q=np.zeros(22) if q is None else q, dq=np.zeros(22), effort=np.zeros(22),
                           gyro=np.array([0.01, -0.02, 0.03]), acc=np.array([0.0, 0.1, 9.81]),
                           foot_force=np.array([[0, 0, 22.5], [0, 0, 0]]),
                           foot_cop=np.array([[0.01, -0.02, -0.01], [0, 0, 0]]), foot_contacts=np.array([4, 0]))


# ---------------------------------------------------------------------------------- protocol
def test_joint_table_matches_the_simulator_model(proto: Protocol) -> None:
    model = json.loads((REPO_ROOT / "sim" / "nao_type0.json").read_text())
    order = model["joint_order"]
    assert list(proto.joint_names) == order
    lim = {j["name"]: (math.radians(j["lower_deg"]), math.radians(j["upper_deg"])) for j in model["joints"]}
    for j in proto.joints:
        lo, hi = lim[j.name]
        # the DBC's target range is the joint's range rounded inwards to 1e-4 rad
        assert lo <= j.lo + 1e-12 and j.lo - lo < 1e-4 + 1e-12, j
        assert hi >= j.hi - 1e-12 and hi - j.hi < 1e-4 + 1e-12, j
        assert j.node == j.index + 1


def test_frame_bits_agree_with_the_firmware_bus_load_module() -> None:
    from sim.bus import busload
    for n in range(9):
        assert buslog.frame_bits(n) == busload.frame_bits(n)
        assert buslog.frame_bits(n, stuffing=False) == busload.frame_bits(n, stuffing=False) == 47 + 8 * n
    assert [buslog.frame_bits(n) for n in (1, 4, 7, 8)] == [65, 95, 125, 135]  # firmware/proto/README.md


def test_sync_counter_cycle() -> None:
    assert [sync_next(c) for c in (0, 1, 239, 240)] == [1, 2, 240, 1]
    assert sync_delta(240, 1) == 1 and sync_delta(0, 1) == 1 and sync_delta(5, 5) == 0 and sync_delta(6, 5) == 239


def test_decode_refuses_bad_frames(proto: Protocol) -> None:
    with pytest.raises(FrameError) as e:
        proto.decode(msg(0x7FF, b""))
    assert e.value.reason == "id"
    with pytest.raises(FrameError) as e:
        proto.decode(msg(0x20D, b"\x00\x00\x01"))
    assert e.value.reason == "length"
    with pytest.raises(FrameError) as e:   # rlj3 target 1.8 rad > 100 deg
        proto.decode(rpdo(13, 18000, 1))
    assert e.value.reason == "range"
    with pytest.raises(FrameError) as e:
        proto.decode(can.Message(arbitration_id=0x20D, data=bytes(4), is_extended_id=True))
    assert e.value.reason == "type"
    d = proto.decode(rpdo(13, -4363, 7, 0b011))
    assert d.kind == "servo_cmd" and d.node == 13
    assert d.values == {"target": pytest.approx(-0.4363), "enable": 1, "hold": 1, "fault_reset": 0, "counter": 7}


def test_a_wrong_dbc_is_one_line_error(tmp_path) -> None:
    bad = tmp_path / "bad.dbc"
    text = (REPO_ROOT / "firmware/proto/cpgwalk.dbc").read_text().replace("BO_ 128 SYNC: 1 CTRL", "BO_ 129 SYNC: 1 CTRL")
    bad.write_text(text)
    with pytest.raises(ProtocolError) as e:
        Protocol(bad)
    assert "\n" not in str(e.value) and str(bad) in str(e.value)
    with pytest.raises(ProtocolError, match="not found"):
        Protocol(tmp_path / "missing.dbc")


def test_teacher_frames_put_joints_in_their_banks(proto: Protocol) -> None:
    frames = proto.teach_frames(9, {"rlj3": 0.25, "llj5": -0.5, "rlj4": -1.0})
    # canonical indices: rlj3 12, rlj4 13 -> bank 4 (slots 0, 1); llj5 20 -> bank 6 (slot 2)
    assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [
        (0x320, bytes([4, 9]) + (2500).to_bytes(2, "little", signed=True) + (-10000).to_bytes(2, "little", signed=True) + bytes(2)),
        (0x320, bytes([6, 9]) + bytes(4) + (-5000).to_bytes(2, "little", signed=True))]


# ---------------------------------------------------------------------------------- NMT
def test_boot_nmt_and_heartbeats(proto: Protocol) -> None:
    n = BusNodes(proto)
    boot = n.boot()
    assert [(m.arbitration_id, bytes(m.data)) for m in boot] == [(0x700 + i, b"\x00") for i in range(1, 26)]
    assert n.state_frames(0, sensors()) == []          # pre-operational: no PDOs
    assert n.heartbeats(1) == [] and len(n.heartbeats(n.hb_cycles)) == 25
    assert {bytes(m.data) for m in n.heartbeats(n.hb_cycles)} == {bytes([127])}
    n.on_frame(msg(0x000, bytes([1, 0])))               # start all
    assert all(x.state == NmtState.OPERATIONAL for x in n.nodes)
    frames = n.state_frames(3, sensors())
    assert [m.arbitration_id for m in frames] == [0x180 + i for i in range(1, 23)] + [0x197, 0x297, 0x198, 0x199]
    assert all(m.data[-1] == 3 for m in frames if m.arbitration_id != 0x297 and m.arbitration_id != 0x197)
    n.on_frame(msg(0x000, bytes([2, 13])))              # stop node 13 only
    assert n.servos[12].state == NmtState.STOPPED and n.servos[11].state == NmtState.OPERATIONAL
    assert 0x18D not in [m.arbitration_id for m in n.state_frames(4, sensors())]
    hb = {m.arbitration_id: m.data[0] for m in n.heartbeats(n.hb_cycles)}
    assert hb[0x70D] == 4 and hb[0x70C] == 5
    out = n.on_frame(msg(0x000, bytes([129, 13])))      # reset node 13: boot-up again, pre-operational
    assert [(m.arbitration_id, bytes(m.data)) for m in out] == [(0x70D, b"\x00")]
    assert n.servos[12].state == NmtState.PREOP


def test_sensor_tpdos_decode_to_the_sensor_values(proto: Protocol) -> None:
    n = BusNodes(proto, autostart=True)
    n.boot()
    q = np.linspace(-0.3, 0.3, 22)
    s = sensors(q)
    s.dq[3] = 50.0   # beyond the DBC's +-32.767 rad/s: saturates
    frames = {m.arbitration_id: proto.decode(m).values for m in n.state_frames(17, s)}
    for j in range(22):
        assert frames[0x181 + j]["position"] == pytest.approx(round(q[j] * 1e4) / 1e4, abs=1e-12)
        assert frames[0x181 + j]["counter"] == 17
    assert frames[0x184]["velocity"] == pytest.approx(32.767)
    assert frames[0x197] == {"x": 0.01, "y": -0.02, "z": 0.03, "counter": 17}
    assert frames[0x297]["z"] == pytest.approx(9.81)
    assert frames[0x198] == {"force_z": 22.5, "cop_x": 0.01, "cop_y": -0.02, "contact": 1, "counter": 17}
    assert frames[0x199]["contact"] == 0


# ---------------------------------------------------------------------------------- CSP
def test_targets_are_latched_at_the_close_of_their_cycle(proto: Protocol) -> None:
    n = BusNodes(proto, autostart=True)
    n.boot()
    n.open_counter = 5
    n.on_frame(rpdo(13, 1234, 5))
    assert n.servos[12].setpoint == 0.0                # not before the cycle closes
    assert n.close_cycle(5, np.zeros(22))[0].arbitration_id == 0x81  # node 1 etc. had no RPDO: EMCY
    assert n.servos[12].setpoint == pytest.approx(0.1234)
    assert n.servos[12].stats.rpdo_ok == 1 and n.servos[0].stats.rpdo_lost == 1


def test_missing_rpdo_holds_and_raises_emcy_once_then_resets(proto: Protocol) -> None:
    n = BusNodes(proto, autostart=True)
    n.boot()
    sv = n.servos[12]
    for c in (1, 2, 3):
        n.open_counter = c
        for node in range(1, 23):
            if not (node == 13 and c in (2, 3)):
                n.on_frame(rpdo(node, 1000 * c if node == 13 else 0, c))
        emcy = n.close_cycle(c, np.zeros(22))
        if c == 2:
            assert [(m.arbitration_id, bytes(m.data[:4])) for m in emcy] == [(0x8D, bytes([0x50, 0x82, 0x11, 13]))]
            assert emcy[0].data[4] == 2                 # SYNC echo
        else:
            assert emcy == []
    assert sv.setpoint == pytest.approx(0.1)           # held since tick 1
    assert sv.stats.rpdo_lost == 2
    n.open_counter = 4
    n.on_frame(rpdo(13, 4000, 4))
    emcy = n.close_cycle(4, np.zeros(22))
    reset = [m for m in emcy if m.arbitration_id == 0x8D]
    assert len(reset) == 1 and bytes(reset[0].data[:3]) == bytes(3)   # EMCY error reset (code 0)
    assert sv.setpoint == pytest.approx(0.4)


def test_duplicate_late_hold_and_bad_rpdos(proto: Protocol) -> None:
    n = BusNodes(proto, autostart=True)
    n.boot()
    sv = n.servos[12]
    n.open_counter = 10
    n.on_frame(rpdo(13, 500, 10))
    n.on_frame(rpdo(13, 600, 10))                      # duplicate: counted, the later one wins
    n.on_frame(rpdo(13, 9999, 9))                      # late (older counter): counted, not used
    n.close_cycle(10, np.zeros(22))
    assert (sv.stats.rpdo_duplicate, sv.stats.rpdo_late, sv.setpoint) == (1, 1, pytest.approx(0.06))
    n.open_counter = 11
    n.on_frame(rpdo(13, 3000, 11, control=0b011))      # hold: the setpoint stays
    n.close_cycle(11, np.zeros(22))
    assert sv.setpoint == pytest.approx(0.06) and sv.hold
    out = n.on_frame(msg(0x20D, bytes(3)))            # wrong length: EMCY 0x8210
    assert [(m.arbitration_id, bytes(m.data[:2])) for m in out] == [(0x8D, bytes([0x10, 0x82]))]
    out = n.on_frame(rpdo(13, 20000, 12))             # out of range: EMCY 0x8200, dropped
    assert [(m.arbitration_id, bytes(m.data[:2])) for m in out] == [(0x8D, bytes([0x00, 0x82]))]
    assert n.on_frame(msg(0x555, b"\x01")) == []       # unknown id: counted only
    assert sv.stats.rx_malformed == 2 and n.stats.rx_malformed == 3


def test_following_error_fault_and_reset(proto: Protocol) -> None:
    n = BusNodes(proto, autostart=True, follow_err_rad=0.2, follow_err_cycles=3)
    n.boot()
    sv = n.servos[12]
    far = np.zeros(22)
    far[12] = -0.5                                     # the joint is blocked half a radian away
    for c in range(1, 6):
        n.open_counter = c
        n.on_frame(rpdo(13, 0, c))
        n.close_cycle(c, far)
        out = [m for m in n.state_frames(c, sensors(far)) if m.arbitration_id in (0x8D, 0x18D)]
        emcy = [m for m in out if m.arbitration_id == 0x8D]
        state = proto.decode([m for m in out if m.arbitration_id == 0x18D][0]).values
        assert (len(emcy) == 1) == (c == 3), c
        assert state["fault"] == (1 if c >= 3 else 0)
        if emcy:
            assert bytes(emcy[0].data[:2]) == bytes([0x11, 0x86])
    n.open_counter = 6
    n.on_frame(rpdo(13, 0, 6, control=0b101))           # fault reset while still far: stays faulted
    n.close_cycle(6, far)
    assert sv.fault
    n.open_counter = 7
    n.on_frame(rpdo(13, 0, 7, control=0b101))
    assert [bytes(m.data[:2]) for m in n.close_cycle(7, np.zeros(22))] == [bytes(2)]
    assert not sv.fault


# ---------------------------------------------------------------------------------- lockstep
class FakePlant:
    """A plant whose joints reach their setpoint in one step; it records every setpoint row."""

    def __init__(self) -> None:
        self.q = np.zeros(22)
        self.t = 0.0
        self.rows: list[np.ndarray] = []

    def set_targets(self, targets: np.ndarray) -> None:
        self._next = np.array(targets, dtype=float)

    def step(self, n: int = 1) -> int:
        self.rows.append(self._next.copy())
        self.q = self._next.copy()
        self.t = round(self.t + 0.02, 9)
        return n

    def sensors(self) -> SimpleNamespace:
        s = sensors(self.q.copy())
        return s

    @property
    def time(self) -> float:
        return self.t


def run_lockstep(proto: Protocol, tmp_path, n_ticks: int, name: str = "bus.log", **fake_kw):
    chan = f"cpgwalk-test-{next(_chan)}"
    bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    fake = FakeController(chan, **fake_kw)
    plant = FakePlant()
    log = BusLog(tmp_path / name)
    drv = LockstepDriver(bus, proto, plant, BusNodes(proto), log=log, retry_s=0.5, peer_timeout_s=2.0,
                         connect_timeout_s=3.0)
    fake.start()
    err = None
    try:
        drv.connect()
        drv.run(n_ticks)
        drv.flush()
        log.commit()
    except PeerLost as e:
        err = e
        log.abort()
    finally:
        fake.stop()
        bus.shutdown()
    assert fake.error is None
    return drv, plant, fake, err


def test_lockstep_targets_reach_the_plant_and_states_come_back(proto: Protocol, tmp_path) -> None:
    drv, plant, fake, err = run_lockstep(proto, tmp_path, 30)
    assert err is None
    assert drv.stats.ticks == 30 and len(plant.rows) == 30
    for k, row in enumerate(plant.rows, start=1):       # step k runs with tick k's targets
        assert row[12] == pytest.approx(target_of(k, 13) * 1e-4, abs=1e-12)
    # the controller saw the state after step k echoing k (first states after NMT start: echo 1)
    echoes = fake.states[13]
    assert [e for e, _ in echoes] == list(range(1, 31))
    assert [p for _, p in echoes] == [target_of(k, 13) for k in range(1, 31)]
    assert (drv.stats.lost, drv.stats.duplicate, drv.stats.late, drv.stats.sync_retries) == (0, 0, 0, 0)
    lines = (tmp_path / "bus.log").read_text().splitlines()
    # log: controller boot-up, 25 boot-ups, SYNC(1), the controller's tick 1 (NMT first) ...
    assert lines[0].endswith("vcan0 720#00 R")
    assert [l.split()[2] for l in lines[1:26]] == [f"{0x700 + i:03X}#00" for i in range(1, 26)]
    assert lines[26].split()[2] == "080#01" and lines[27].split()[2] == "000#0100"
    stamps = [float(l.split()[0].strip("()")) for l in lines]
    assert stamps == sorted(stamps) and stamps[-1] < 30 * 0.02 + 0.02
    assert drv.log.frames == len(lines)


def test_lockstep_log_is_identical_across_runs(proto: Protocol, tmp_path) -> None:
    run_lockstep(proto, tmp_path, 60, "a.log")
    run_lockstep(proto, tmp_path, 60, "b.log")
    a, b = (tmp_path / "a.log").read_bytes(), (tmp_path / "b.log").read_bytes()
    assert len(a.splitlines()) > 60 * 25 and a == b


def test_lost_duplicate_and_late_frames_are_counted(proto: Protocol, tmp_path) -> None:
    drv, plant, fake, err = run_lockstep(proto, tmp_path, 12, drop_once=(4, 13), duplicate_at=6, late_at=8)
    assert err is None
    assert drv.stats.sync_retries == 1                 # tick 4 asked again for its missing target
    assert plant.rows[3][12] == pytest.approx(target_of(4, 13) * 1e-4)   # and got it
    assert drv.stats.late == 1                          # tick 8's stale status, seen during tick 9
    # duplicates: the re-sent tick 4 (22 targets + diag, the status is the awaited one) and tick 6's extra frame
    assert drv.stats.duplicate == 21 + 1 + 1
    assert drv.stats.lost == 0


def test_silent_controller_is_a_one_line_error_not_a_hang(proto: Protocol, tmp_path) -> None:
    box: dict = {}

    def go() -> None:
        box["r"] = run_lockstep(proto, tmp_path, 50, silent_from=7)

    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(20.0)                                       # a hang guard, not a timing assertion
    assert not th.is_alive(), "lockstep driver hung on a silent controller"
    drv, plant, fake, err = box["r"]
    assert isinstance(err, PeerLost)
    assert "\n" not in str(err) and "tick 7" in str(err) and "SYNC 7" in str(err)
    assert drv.stats.ticks == 6 and drv.stats.sync_retries >= 1
    assert (tmp_path / "bus.log.failed").exists() and not (tmp_path / "bus.log").exists()


def test_no_controller_at_all_is_a_one_line_error(proto: Protocol, tmp_path) -> None:
    drv, plant, fake, err = run_lockstep(proto, tmp_path, 5, boot=False)
    assert isinstance(err, PeerLost) and "no controller on the bus" in str(err) and "\n" not in str(err)
    assert plant.rows == []                            # simulated time never ran


def test_lockstep_sync_counter_wraps_after_240(proto: Protocol, tmp_path) -> None:
    drv, plant, fake, err = run_lockstep(proto, tmp_path, 245)
    assert err is None and drv.stats.ticks == 245
    assert [e for e, _ in fake.states[1]] == list(range(1, 241)) + list(range(1, 6))
    assert (drv.stats.lost, drv.stats.duplicate, drv.stats.late, drv.stats.sync_retries) == (0, 0, 0, 0)
    for k, row in enumerate(plant.rows, start=1):   # tick k still gets tick k's targets after the wrap
        assert row[12] == pytest.approx(target_of(k, 13) * 1e-4, abs=1e-12)
