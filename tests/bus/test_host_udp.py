"""The firmware host program (build/firmware/host/cpgwalk-fw) over python-can's udp_multicast bus
on the loopback interface: a Python peer (tests/bus/peer.py) plays the simulator side."""
from __future__ import annotations

import random
import socket
import struct
import time
from typing import Any, Callable

import can
import cantools
import pytest

from tests.bus import dbc_map
from tests.bus.build_util import build_firmware, build_sanitized
from tests.bus.fwproc import firmware, fresh_port
from tests.bus.loopback import DEFAULT_GROUP, udp_bus
from tests.bus.peer import JOINTS, Peer, msg, sine_teacher, teach_frames

DB = dbc_map.load_db()
LIMITS = {n + 1: dbc_map.raw_range(DB.get_message_by_name(f"SERVO_CMD_{j.upper()}").get_signal_by_name("target"))
          for n, j in enumerate(JOINTS)}
# six pitch joints, legs half a period apart, offsets/amplitudes in 1e-4 rad, period 13 ticks
TEACHER = sine_teacher({"rlj3": (3000, 2000), "rlj4": (-6000, 3000), "rlj5": (2000, 1500),
                        "llj3": (3000, -2000), "llj4": (-6000, -3000), "llj5": (2000, -1500)}, 13.0)
PITCH_NODES = {"rlj3": 13, "rlj4": 14, "rlj5": 15, "llj3": 19, "llj4": 20, "llj5": 21}


@pytest.fixture(scope="module", autouse=True)
def built() -> None:
    build_firmware()


def fw_args(port: int, *extra: str) -> list[str]:
    return ["--bus", "udp", "--channel", DEFAULT_GROUP, "--port", str(port), *extra]


def run_scenario(n_ticks: int, *fw_extra: str, binary: Any = None,
                 **peer_kw: Any) -> tuple[Peer, dict[str, int], str, int]:
    port = fresh_port()
    bus = udp_bus(port=port)
    try:
        with firmware(*fw_args(port, "--lockstep", "--ticks", str(n_ticks), *fw_extra), binary=binary) as fw:
            peer = Peer(bus, port=port)
            peer.wait_boot(5.0)
            peer.run_lockstep(n_ticks, **peer_kw)
            rc = fw.wait(5.0)
            return peer, fw.summary(), fw.stderr, rc
    finally:
        bus.shutdown()


def diag(t: Any) -> dict[str, int]:
    d = t.diag
    return {"malformed": int.from_bytes(d[0:2], "little"), "lost": int.from_bytes(d[2:4], "little"),
            "duplicate": int.from_bytes(d[4:6], "little"), "counter": d[7]}


def assert_within_limits(peer: Peer) -> None:
    for t in peer.ticks:
        for node, v in t.targets.items():
            lo, hi = LIMITS[node]
            assert lo <= v <= hi, (t.counter, node, v)


def test_lockstep_frame_flow_and_learning() -> None:
    n = 120
    peer, summ, err, rc = run_scenario(n, "--learn", teacher=TEACHER)
    assert rc == 0, err
    assert summ["ticks"] == n and summ["malformed"] == 0 and summ["lost"] == 0 and summ["duplicate"] == 0
    counter = 0
    for k, t in enumerate(peer.ticks, start=1):
        counter = 1 if counter >= 240 else counter + 1
        assert t.counter == counter
        assert sorted(t.targets) == list(range(1, 23)) and t.target_counters == {counter}
        # order: [NMT start on the first tick], 22 targets by node, [heartbeat], DIAG, STATUS last
        servo = [i for i in t.order if 0x201 <= i <= 0x216]
        assert servo == list(range(0x201, 0x217))
        assert t.order[-2:] == [0x2A0, 0x1A0]
        assert (t.order[0] == 0x000) == (k == 1)
        assert (0x720 in t.order) == ((k - 1) % 50 == 0)
        assert t.status[7] == counter and (t.status[0] & 7) == 1  # learning
        d = diag(t)
        assert d["counter"] == counter and d["malformed"] == d["lost"] == d["duplicate"] == 0
        # in learning the output is the teacher sample latched before this SYNC
        want = TEACHER(k)
        for j, node in PITCH_NODES.items():
            assert t.targets[node] == want[j], (k, j)
        # joints the CPG does not drive stay at home (0)
        assert all(t.targets[nd] == 0 for nd in range(1, 23) if nd not in PITCH_NODES.values())
        assert all(c == 0x01 for c in t.control.values())  # enable, no hold
    assert_within_limits(peer)
    assert peer.heartbeats[0] == b"\x00"  # boot-up first


def test_counter_wraps_at_240() -> None:
    peer, summ, err, rc = run_scenario(250)
    assert rc == 0, err
    assert [t.counter for t in peer.ticks[238:243]] == [239, 240, 1, 2, 3]
    assert summ["lost"] == 0 and summ["duplicate"] == 0


def test_peer_dies_lockstep_reports_and_exits() -> None:
    port = fresh_port()
    bus = udp_bus(port=port)
    try:
        with firmware(*fw_args(port, "--lockstep", "--peer-timeout-ms", "1000")) as fw:
            peer = Peer(bus)
            peer.wait_boot(5.0)
            peer.run_lockstep(30)
            t_dead = time.monotonic()
            rc = fw.wait(5.0)  # never a hang: a bounded wait, the fixture kills it otherwise
            took = time.monotonic() - t_dead
            err = fw.stderr
    finally:
        bus.shutdown()
    assert rc == 3, err
    lines = [ln for ln in err.splitlines() if ": error:" in ln]
    assert len(lines) == 1 and "peer lost: no SYNC for 1000 ms after tick 30" in lines[0]
    print(f"peer loss reported {took * 1000:.0f} ms after the last SYNC")


def test_no_peer_at_all() -> None:
    port = fresh_port()
    with firmware(*fw_args(port, "--lockstep", "--connect-timeout-ms", "300")) as fw:
        rc = fw.wait(5.0)
        err = fw.stderr
    assert rc == 3 and "no SYNC from the simulator side within 300 ms" in err


def test_watchdog_holds_posture_sends_emcy_and_resumes_on_command() -> None:
    # states stop before SYNC 40; back before SYNC 60 together with the resume command
    peer, summ, err, rc = run_scenario(
        80, "--learn", "--watchdog-ticks", "3", teacher=TEACHER,
        states=lambda k: not (40 <= k < 60), commands={60: [(6, 0)]})
    assert rc == 0, err
    t = {x.counter: x for x in peer.ticks}
    # ticks 40, 41 miss the states; the third miss (tick 42) trips it
    assert all(not x.emcy for c, x in t.items() if c != 42 and c != 60)
    (emcy,) = t[42].emcy
    assert int.from_bytes(emcy[0:2], "little") == 0x8250 and emcy[2] == 0x11
    assert emcy[3] == 1 and emcy[4] == 42  # first missing node, SYNC echo
    held = t[41].targets
    for c in range(42, 60):
        assert t[c].targets == held, c  # the last posture, frozen
        assert all(v == 0x03 for v in t[c].control.values())  # enable + hold
        assert t[c].status[0] & 0x80  # hold bit in CTRL_STATUS
    assert not (t[41].status[0] & 0x80)
    # resume: EMCY "error reset" (code 0), the gait goes on from where it stopped
    (reset,) = t[60].emcy
    assert int.from_bytes(reset[0:2], "little") == 0 and reset[4] == 60
    assert not (t[61].status[0] & 0x80) and t[61].targets != held
    assert all(v == 0x01 for v in t[61].control.values())
    assert summ["watchdog_trips"] == 1
    assert diag(t[59])["lost"] == 20 * 22  # every watched state of ticks 40..59 counted lost
    assert_within_limits(peer)


def test_watchdog_not_released_without_command() -> None:
    peer, summ, err, rc = run_scenario(50, "--learn", teacher=TEACHER, states=lambda k: not (20 <= k < 25))
    assert rc == 0, err
    t = {x.counter: x for x in peer.ticks}
    assert all(t[c].status[0] & 0x80 for c in range(22, 51))  # states are back, posture still held
    assert all(t[c].targets == t[21].targets for c in range(22, 51))


def invalid_frames(rng: random.Random, n: int) -> list[can.Message]:
    """n random frames that the DBC says are malformed: unknown id, wrong length, a signal
    outside its range, or an extended/remote frame. Classified with cantools, not the C code."""
    by_id = {m.frame_id: m for m in DB.messages}
    out: list[can.Message] = []
    while len(out) < n:
        kind = rng.randrange(4)
        fid = rng.choice(list(by_id)) if kind < 3 else rng.randrange(0x800)
        ln = rng.randrange(9)
        data = bytes(rng.randrange(256) for _ in range(ln))
        if kind == 3:
            out.append(can.Message(arbitration_id=fid, data=data, is_extended_id=True))
            continue
        m = by_id.get(fid)
        if m is None or ln != m.length:
            out.append(msg(fid, data))
            continue
        try:
            raw = m.decode(data, decode_choices=False, scaling=False)
        except Exception:
            out.append(msg(fid, data))  # undefined multiplexer value: out of range too
            continue
        bad = any(not (dbc_map.raw_range(m.get_signal_by_name(k))[0] <= v <= dbc_map.raw_range(m.get_signal_by_name(k))[1])
                  for k, v in raw.items())
        if bad:
            out.append(msg(fid, data))
    return out


def garbage_injector(seed: int) -> tuple[Callable[[Peer, int], None], list[int]]:
    rng = random.Random(seed)
    sent = [0]

    def inject(peer: Peer, k: int) -> None:
        if not 10 <= k < 40:
            return
        frames = invalid_frames(rng, 60)
        # a teacher bank with rlj4 far beyond its limit (0.0174 rad), sent after the good one
        frames.append(teach_frames(peer.ticks[-1].counter if peer.ticks else 0, {"rlj3": 0, "rlj4": 30000, "rlj5": 0})[0])
        for f in frames:
            peer.send(f)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:  # host-local: lo, TTL 0
            raw.bind(("127.0.0.1", 0))
            raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
            raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
            for _ in range(5):  # datagrams that are not python-can frame maps at all
                blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
                raw.sendto(blob, (DEFAULT_GROUP, peer.port))
                peer.log.append(("raw", 0, blob))
        sent[0] += len(frames) + 5

    return inject, sent


def test_malformed_frames_are_counted_and_change_nothing() -> None:
    n = 60
    clean, _, err0, rc0 = run_scenario(n, "--learn", teacher=TEACHER)
    inject, sent = garbage_injector(1234)
    dirty, summ, err, rc = run_scenario(n, "--learn", teacher=TEACHER, extra=inject)
    assert rc0 == 0 and rc == 0, err
    assert sent[0] == 30 * 66
    assert summ["malformed"] == sent[0] and diag(dirty.ticks[-1])["malformed"] == sent[0]
    assert summ["lost"] == 0 and summ["duplicate"] == 0 and summ["ticks"] == n
    # the garbage moved nothing: every target of every tick is the clean run's
    assert [t.targets for t in dirty.ticks] == [t.targets for t in clean.ticks]
    assert_within_limits(dirty)


def test_lockstep_determinism_two_runs_identical_logs() -> None:
    def once() -> tuple[list[tuple[str, int, bytes]], dict[str, int]]:
        inject, _ = garbage_injector(99)
        peer, summ, err, rc = run_scenario(
            150, teacher=TEACHER, extra=inject, commands={5: [(1, 0)], 120: [(3, 0)]},
            states=lambda k: k != 70)
        assert rc == 0, err
        return peer.log, summ
    (log1, s1), (log2, s2) = once(), once()
    assert len(log1) > 150 * 46
    assert log1 == log2
    for k in ("ticks", "malformed", "lost", "duplicate", "watchdog_trips", "commands"):
        assert s1[k] == s2[k]


def test_load_of_a_missing_slot_fails_is_counted_and_the_controller_goes_on(tmp_path: Any) -> None:
    # (store after learning and load back: tests/bus/test_commands.py, which learns to the end)
    peer, summ, err, rc = run_scenario(5, "--nv-dir", str(tmp_path), commands={2: [(5, 2)]})
    assert rc == 0 and summ["commands_failed"] == 1 and "cannot open" in err
    assert all((t.status[0] & 7) == 0 for t in peer.ticks) and not list(tmp_path.iterdir())


def test_load_refuses_an_unfinished_learning_and_free_runs_a_learned_blob(tmp_path: Any) -> None:
    # the firmware no longer stores mid-learning (firmware/app/README.md), so the unfinished blob is
    # the core's own export after 30 ticks of learning, made offline with the firmware's configuration
    from teachers.firmware import load
    from tests.firmware.learned_blob import firmware_blob
    core = load()
    (tmp_path / "cpg_params_1.bin").write_bytes(firmware_blob(core, learn_ticks=30))
    with firmware(*fw_args(fresh_port(), "--lockstep", "--load", "1", "--nv-dir", str(tmp_path))) as fw:
        assert fw.wait(10.0) == 2
        assert "cpg_params_1.bin: refused: the oscillator period is missing" in fw.stderr
    # a learned blob loads and free-runs
    (tmp_path / "cpg_params_1.bin").write_bytes(firmware_blob(core))
    peer, summ, err, rc = run_scenario(5, "--load", "1", "--nv-dir", str(tmp_path))
    assert rc == 0, err
    assert all((t.status[0] & 7) == 3 for t in peer.ticks)  # free-running the loaded pattern


def test_realtime_sync_producer_watchdog_and_sigterm() -> None:
    port = fresh_port()
    bus = udp_bus(port=port)
    try:
        with firmware(*fw_args(port, "--tick-ms", "20", "--learn")) as fw:
            peer = Peer(bus)
            peer.wait_boot(5.0)
            syncs: list[int] = []
            status: dict[int, bytes] = {}
            emcy_at: float | None = None
            t_mute: float | None = None
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                m = bus.recv(0.1)
                if m is None or m.is_extended_id:
                    continue
                fid, d = m.arbitration_id, bytes(m.data)
                if fid == 0x080 and m.dlc == 1:
                    syncs.append(d[0])
                    if len(syncs) < 60:  # drives answer with their state, echoing the SYNC
                        for j in range(22):
                            bus.send(msg(0x181 + j, b"\0\0\0\0\0\0\x01" + bytes([d[0]])))
                    elif t_mute is None:
                        t_mute = time.monotonic()
                elif fid == 0x1A0:
                    status[d[7]] = d
                elif fid == 0x0A0 and emcy_at is None:
                    emcy_at = time.monotonic()
                    emcy = d
            rc = fw.stop()
            err = fw.stderr
    finally:
        bus.shutdown()
    assert rc == 0, err
    assert "stopped by SIGTERM" in err and "summary:" in err
    assert len(syncs) > 100
    assert all(b == (1 if a == 240 else a + 1) for a, b in zip(syncs, syncs[1:]))  # no gap
    assert all(c in status for c in syncs[:-1])  # STATUS of tick k precedes SYNC k
    assert emcy_at is not None and int.from_bytes(emcy[0:2], "little") == 0x8250
    assert t_mute is not None
    print(f"real time: watchdog EMCY {1000 * (emcy_at - t_mute):.0f} ms after the drives went quiet")


@pytest.mark.parametrize("args,needle", [
    (["--joints", "rlj3,knee"], "unknown joint 'knee'"),
    (["--joints", "rlj3,rlj3"], "given twice"),
    (["--bus", "can"], "not socketcan or udp"),
    (["--tick-ms", "0"], "--tick-ms"),
    (["--tick-ms", "abc"], "not an integer"),
    (["--load", "1"], "--load needs --nv-dir"),
    (["--rhythm", "hj1"], "not one of the --joints"),
    (["--frobnicate"], "unknown option"),
])
def test_bad_options_one_line_error(args: list[str], needle: str) -> None:
    with firmware(*args) as fw:
        rc = fw.wait(5.0)
        err = fw.stderr
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("args,needle", [
    (["--bus", "udp", "--channel", "ff15::1"], "not an IPv4 address"),
    (["--bus", "udp", "--channel", "127.0.0.1"], "not a multicast address"),
    (["--bus", "socketcan", "--channel", "nosuchcan9"], "nosuchcan9"),  # no PF_CAN, or no such interface
])
def test_bad_bus_one_line_error(args: list[str], needle: str) -> None:
    with firmware(*args) as fw:
        rc = fw.wait(5.0)
        err = fw.stderr
    assert rc == 4 and needle in err and len(err.strip().splitlines()) == 1, err


def test_all_22_joints_learn() -> None:
    """Every joint driven by the CPG: eight teacher banks a tick, all followed while learning."""
    joints = {}
    for node, (lo, hi) in LIMITS.items():
        joints[JOINTS[node - 1]] = ((lo + hi) // 2, (hi - lo) * 3 // 10)
    teacher = sine_teacher(joints, 17.0)
    peer, summ, err, rc = run_scenario(40, "--learn", "--joints", ",".join(JOINTS), teacher=teacher)
    assert rc == 0, err
    assert summ["lost"] == 0 and summ["malformed"] == 0
    for k, t in enumerate(peer.ticks, start=1):
        want = teacher(k)
        assert {JOINTS[n - 1]: v for n, v in t.targets.items()} == want, k
    assert_within_limits(peer)


def test_per_joint_layout_runs() -> None:
    """The paper's layout (one oscillator per joint): ticks, learns, stays inside the limits."""
    peer, summ, err, rc = run_scenario(60, "--learn", "--layout", "per-joint", "--joints", "rlj3,llj3",
                                       teacher=TEACHER)
    assert rc == 0, err
    assert all((t.status[0] & 7) in (1, 2) for t in peer.ticks)
    assert len({t.targets[13] for t in peer.ticks}) > 10  # the hip moves
    assert_within_limits(peer)


def test_repeated_sync_same_answer_and_skipped_sync_counted() -> None:
    """A repeated SYNC gets the same frames again without a new tick (counted duplicate); a SYNC
    counter that jumps counts the ticks in between as lost."""
    port = fresh_port()
    bus = udp_bus(port=port)
    try:
        with firmware(*fw_args(port, "--lockstep", "--learn")) as fw:
            peer = Peer(bus, port=port)
            peer.wait_boot(5.0)
            peer.run_lockstep(10, teacher=TEACHER)
            first = peer.ticks[-1]
            peer.send(msg(0x080, bytes([10])))           # SYNC 10 again
            again = peer.collect(10, timeout=2.0, retry=0)
            assert again.targets == first.targets and again.status == first.status
            assert again.diag == first.diag and again.order == first.order
            peer.send_states(10)
            for m in teach_frames(10, TEACHER(11)):
                peer.send(m)
            peer.send(msg(0x080, bytes([11])))
            t11 = peer.collect(11, timeout=2.0, retry=0)
            assert diag(t11)["duplicate"] == 1 and diag(t11)["lost"] == 0
            assert t11.targets[13] == TEACHER(11)["rlj3"]   # one new tick, not two
            peer.send_states(11)
            peer.send(msg(0x080, bytes([14])))           # 12 and 13 never came
            t14 = peer.collect(14, timeout=2.0, retry=0)
            assert diag(t14)["lost"] == 2 + 2  # two SYNCs, and the two teacher banks this tick lacks
            rc = fw.stop()
            summ = fw.summary()
    finally:
        bus.shutdown()
    assert rc == 0 and summ["ticks"] == 12  # 10 + tick 11 + tick 14 (the repeat was no tick)


def test_sanitized_binary_garbage_watchdog_and_commands(tmp_path: Any) -> None:
    """The whole host program built with ASan+UBSan: garbage, a watchdog trip, an unknown slot,
    a refused store, a resume; no sanitizer report, same answers as the normal build."""
    exe = build_sanitized()
    inject, sent = garbage_injector(7)
    kw: dict[str, Any] = dict(teacher=TEACHER, extra=inject, states=lambda k: not (45 <= k < 50),
                              commands={3: [(5, 3)], 5: [(1, 0)], 30: [(4, 0)], 55: [(6, 0)]})
    peer, summ, err, rc = run_scenario(70, "--nv-dir", str(tmp_path), binary=exe, **kw)
    assert rc == 0, err
    assert "runtime error" not in err and "Sanitizer" not in err
    assert summ["malformed"] == sent[0] and summ["watchdog_trips"] == 1 and summ["commands_failed"] == 1
    assert summ["refused_unlearned"] == 1 and summ["commands"] == 4  # store while learning: refused
    assert not (peer.ticks[55 - 1].status[0] & 0x80)                  # the states were back: resumed
    inject2, _ = garbage_injector(7)
    kw["extra"] = inject2
    ref, _, err2, rc2 = run_scenario(70, "--nv-dir", str(tmp_path), **kw)
    assert rc2 == 0, err2
    assert [t.targets for t in peer.ticks] == [t.targets for t in ref.ticks]
