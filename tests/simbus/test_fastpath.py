"""The C fast path of the bus (sim/bus/fastpath.py) against what it replaces: python-can's
msgpack map (pack_message / unpack_message), python-can's candump -L writer (BusLog's Python
path), cantools' decode (Protocol.decode's shift-and-mask path), and python-can's UDP
send/recv (the C batch between two LoopbackUdpBus in this process)."""
from __future__ import annotations

import os
import random
import socket
import time
from pathlib import Path
from typing import Any

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from sim.bus import fastpath
from sim.bus.buslog import BusLog
from sim.bus.protocol import FrameError, Protocol

FAST = fastpath.load()
need_fast = pytest.mark.skipif(FAST is None, reason=f"C fast path unavailable: {fastpath.unavailable()}")


def _frames(rng: random.Random, n: int) -> list[can.Message]:
    out = []
    for _ in range(n):
        ext = rng.random() < 0.2
        k = rng.randrange(9)
        out.append(can.Message(arbitration_id=rng.randrange(1 << 29 if ext else 1 << 11), is_extended_id=ext,
                               is_remote_frame=(rng.random() < 0.05), dlc=k, data=bytes(rng.randrange(256) for _ in range(k)),
                               timestamp=rng.choice([0.0, 1e-9, 0.02 * rng.randrange(100000), rng.uniform(0, 1e6)])))
    return out


@need_fast
def test_pack_is_python_cans_map_and_unpacks_back() -> None:
    ffi, lib = FAST
    rng = random.Random(1)
    f = ffi.new("bf_frame_t *")
    g = ffi.new("bf_frame_t *")
    out = ffi.new("uint8_t[192]")
    for m in _frames(rng, 3000):
        f.id, f.dlc, f.len = m.arbitration_id, m.dlc, len(m.data)
        f.flags = (1 if m.is_extended_id else 0) | (2 if m.is_remote_frame else 0)
        ffi.memmove(f.data, bytes(m.data), len(m.data))
        n = lib.bf_pack(f, m.timestamp, out)
        want = pack_message(m)
        assert bytes(ffi.buffer(out, n)) == want
        # the C decoder takes exactly the data frames python-can's checked Message takes
        ok = lib.bf_unpack(out, n, g)
        if m.is_remote_frame:
            assert ok == 0
        else:
            assert ok == 1
            back = unpack_message(want, check=True)
            assert (g.id, bool(g.flags & 1), g.dlc, bytes(ffi.buffer(g.data, g.len))) == \
                (back.arbitration_id, back.is_extended_id, back.dlc, bytes(back.data))


@need_fast
def test_unpack_refuses_what_is_not_the_canonical_map() -> None:
    import msgpack
    ffi, lib = FAST
    g = ffi.new("bf_frame_t *")
    base = pack_message(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
    d = msgpack.unpackb(base)
    variants = [dict(d, channel="x"), dict(d, dlc=7), dict(d, arbitration_id=0x800), dict(d, is_fd=True),
                {**d, "extra": 1}, {k: v for k, v in d.items() if k != "dlc"}]
    for v in variants:
        b = msgpack.packb(v, use_bin_type=True)
        assert lib.bf_unpack(b, len(b), g) == 0, v
    for cut in range(len(base)):
        assert lib.bf_unpack(base[:cut], cut, g) == 0


@need_fast
def test_c_log_writes_python_cans_lines(tmp_path: Path) -> None:
    rng = random.Random(2)
    logs = [BusLog(tmp_path / "py.log", channel="udp0", fast=False), BusLog(tmp_path / "c.log", channel="udp0")]
    assert logs[0].c_log is None and logs[1].c_log is not None
    t = 0.0
    for k in range(400):
        if k == 5:
            for lg in logs:
                lg.boot_end()
        t += 0.02
        for lg in logs:
            lg.cycle(t)
        for m in _frames(rng, rng.randrange(0, 220)):   # some cycles overrun (> 20 ms of frames)
            rx = rng.random() < 0.5
            for lg in logs:
                lg.frame(m, rx)
    err = can.Message(arbitration_id=0, is_error_frame=True, dlc=2, data=b"\x01\x02")
    for lg in logs:
        lg.frame(err, True)
    assert [lg.overrun_cycles for lg in logs][0] == logs[1].overrun_cycles > 0
    assert logs[0].busy_bits == logs[1].busy_bits and logs[0].frames == logs[1].frames
    assert logs[0].boot_wire_s == logs[1].boot_wire_s
    for lg in logs:
        lg.commit()
    assert (tmp_path / "py.log").read_bytes() == (tmp_path / "c.log").read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


@need_fast
def test_c_log_abort_keeps_failed_never_the_good_name(tmp_path: Path) -> None:
    lg = BusLog(tmp_path / "bus.log", channel="udp0")
    lg.cycle(0.0)
    lg.frame(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False), False)
    assert lg.abort() == tmp_path / "bus.log.failed"
    assert not (tmp_path / "bus.log").exists()
    assert (tmp_path / "bus.log.failed").read_text().endswith("080# T\n")


def test_fast_decode_equals_cantools() -> None:
    p = Protocol()
    rng = random.Random(3)
    assert len(p._fast_dec) > 50   # the servo, sensor and controller PDOs take the fast path
    for fid, info in p.by_id.items():
        fast = p._fast_dec.pop(fid, None)
        try:
            for _ in range(300):
                data = bytes(rng.randrange(256) for _ in range(info.length))
                m = can.Message(arbitration_id=fid, data=data, is_extended_id=False)
                p._fast_dec.pop(fid, None)
                try:
                    want: Any = p.decode(m)
                except FrameError as exc:
                    want = (exc.reason, str(exc))
                if fast is not None:
                    p._fast_dec[fid] = fast
                try:
                    got: Any = p.decode(m)
                except FrameError as exc:
                    got = (exc.reason, str(exc))
                assert got == want, info.name
        finally:
            if fast is not None:
                p._fast_dec[fid] = fast


@need_fast
def test_udp_batch_is_python_cans_datagrams() -> None:
    """Opens the UDP bus: run it in a private network namespace, as tests/hil."""
    from sim.bus.udp_loopback import LoopbackUdpBus, RxFrame
    port = 46000 + os.getpid() % 3000
    a, b = LoopbackUdpBus(port=port), LoopbackUdpBus(port=port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # a third member: what is on the wire
    try:
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        raw.bind((a.group, port))
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(a.group) + socket.inet_aton("127.0.0.1"))
        raw.settimeout(2.0)
        assert a.fast and b.fast
        msgs = [m for m in _frames(random.Random(4), 300) if not m.is_remote_frame][:200]
        for m in msgs:
            a.queue(m)
        assert a.queued() == len(msgs)
        assert a.flush_queue(12.34) == len(msgs) and a.queued() == 0
        for m in msgs:   # one datagram per frame, python-can's bytes, stamped as given
            m.timestamp = 12.34
            assert raw.recv(4096) == pack_message(m)
        got = []
        end = time.monotonic() + 5
        while len(got) < len(msgs) and time.monotonic() < end:
            r = b.recv_fast(0.5)
            if r is not None:
                got.append(r)
        assert all(isinstance(r, RxFrame) for r in got)
        assert [(r.arbitration_id, r.is_extended_id, r.dlc, r.data) for r in got] == \
            [(m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data)) for m in msgs]
        assert a.recv_fast(0.05) is None   # a's own datagrams are dropped
        # garbage and a non-canonical map: counted, or decoded by python-can, in wire order
        b.send_raw(b"\x00garbage")
        odd = pack_message(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False, channel="x"))
        b.send_raw(odd)
        m = a.recv_fast(1.0)
        assert isinstance(m, can.Message) and m.arbitration_id == 0x123 and a.wire_errors == 1
        # python-can's recv() sees what the C path took from the socket first
        b.send(can.Message(arbitration_id=0x124, data=b"\x02", is_extended_id=False))
        b.send(can.Message(arbitration_id=0x125, data=b"\x03", is_extended_id=False))
        first = a.recv_fast(1.0)
        second = a.recv(1.0)
        assert first is not None and second is not None
        assert (first.arbitration_id, second.arbitration_id) == (0x124, 0x125)
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()


def test_fast_saturating_encode_equals_cantools() -> None:
    """Protocol.encode(saturate=True) places the bits itself for plain messages: the same bytes as
    cantools, also for values far outside the range, and cantools' error for what it refuses."""
    p = Protocol()
    rng = random.Random(5)
    assert {"IMU_GYRO", "IMU_ACCEL", "FOOT_R", "FOOT_L"} <= set(p._fast_enc)
    for name, info in p.by_name.items():
        fast = p._fast_enc.get(name)
        if fast is None:
            continue
        for _ in range(200):
            vals: dict[str, Any] = {}
            for sg in info.signals:
                lo, hi = sg.raw_min * sg.scale + sg.offset, sg.raw_max * sg.scale + sg.offset
                vals[sg.name] = rng.choice([lo, hi, rng.uniform(lo, hi), rng.uniform(2 * lo - hi, 2 * hi - lo),
                                            int(round(rng.uniform(lo, hi))), float("nan"), float("inf")])
            if rng.random() < 0.05:
                vals.pop(info.signals[0].name)
            out = []
            for enc in (fast, None):
                if enc is None:
                    del p._fast_enc[name]
                try:
                    m = p.encode(name, vals, saturate=True)
                    out.append((bytes(m.data), m.dlc, m.arbitration_id))
                except ValueError as exc:
                    out.append(("error", str(exc)))
                finally:
                    p._fast_enc[name] = fast
            assert out[0] == out[1], (name, vals)


def test_log_read_back_as_python_can_reads_it(tmp_path: Path) -> None:
    """hil.bustrace.read_frames (its own line split) against python-can's CanutilsLogReader: a
    plain HIL log, one with extended/remote/error lines (python-can reads it), an id filter, and
    a corrupt line (python-can's error)."""
    from hil.bustrace import BusLogError, read_bus_log, read_frames
    rng = random.Random(6)
    plain = [m for m in _frames(rng, 3000) if not m.is_extended_id and not m.is_remote_frame]
    for name, msgs in (("plain", plain), ("mixed", _frames(rng, 3000))):
        lg = BusLog(tmp_path / f"{name}.log", channel="udp0")
        for k, m in enumerate(msgs):
            lg.cycle(0.02 * (k // 30))
            lg.frame(m, rx=bool(k % 2))
        lg.commit()
        want = list(can.CanutilsLogReader(str(tmp_path / f"{name}.log")))
        ids = {m.arbitration_id for m in want[::7]}
        for got, exp in ((read_frames(tmp_path / f"{name}.log"), want),
                         (read_frames(tmp_path / f"{name}.log", ids), [m for m in want if m.arbitration_id in ids])):
            assert [(f.timestamp, f.arbitration_id, bytes(f.data), f.is_extended_id, f.is_remote_frame) for f in got] == \
                [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame) for m in exp]
    bad = tmp_path / "bad.log"
    bad.write_text("(0.000100) udp0 080#01 T\n(0.000200) udp0 18G#00 R\n")
    with pytest.raises(BusLogError, match="bad.log: cannot read the bus log"):
        read_bus_log(bad)
