"""The controller's CANopen boot in the HIL (lockstep, our simulated drives powering up
unconfigured): the bus log, decoded frame by frame by cantools, holds the whole sequence in order,
before SYNC 1, and the drives end OPERATION ENABLED in mode 8."""
from __future__ import annotations

import itertools
from pathlib import Path

import can
import cantools
import pytest

from hil.run import RunConfig, run_hil
from sim.bus.protocol import DBC_PATH

_ports = itertools.count(45310)


def test_boot_log_decodes_whole_and_in_order(tmp_path: Path) -> None:
    res = run_hil(RunConfig(bus="udp", port=next(_ports), out=tmp_path / "b", pictures=False, progress=False,
                            scenario="stand", seconds=0.4))
    assert res.ok, res.error
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    frames = list(can.LogReader(str(res.log_path)))
    decoded = [(m.arbitration_id, db.decode_message(m.arbitration_id, m.data, decode_choices=False)) for m in frames]
    assert len(decoded) == len(frames) == res.summary["frames_on_bus"]        # every frame
    first_sync = next(i for i, (fid, _) in enumerate(decoded) if fid == 0x080)
    boot = decoded[:first_sync]
    assert boot[0] == (0x720, {"state": 0}) and boot[1] == (0x000, {"command": 130, "node": 0})
    nmt_start = boot.index((0x000, {"command": 1, "node": 0}))
    assert nmt_start > 2 and all(fid != 0x000 for fid, _ in boot[2:nmt_start])
    assert res.summary["boot_frames"] == nmt_start + 1     # the boot: boot-up heartbeat .. NMT start
    # between NMT start and SYNC 1: the drives' first states (echo 0), nothing else
    assert all(v.get("counter") == 0 for _, v in boot[nmt_start + 1:])
    bootups = {fid - 0x700 for fid, v in boot if 0x701 <= fid <= 0x719 and v["state"] == 0}
    assert bootups == set(range(1, 26))
    for node in (1, 13, 22):
        req = [v for fid, v in boot if fid == 0x600 + node]
        resp = [v for fid, v in boot if fid == 0x580 + node]
        assert len(req) == len(resp) > 30 and not any(v["command"] == 0x80 for v in resp)   # no abort
        writes = {(v["index"], v["subindex"]): v["data"] for v in req if v["command"] & 0xE0 == 0x20}
        assert writes[(0x6060, 0)] == 8 and writes[(0x1017, 0)] == 1000
        assert writes[(0x1600, 1)] == 0x20010010 and writes[(0x1A00, 5)] == 0x21050008
        cws = [v["data"] & 0xFFFF for v in req if v["index"] == 0x6040]
        assert cws == [0x06, 0x07, 0x0F]                    # shutdown, switch on, enable operation
        last_sw = [v["data"] & 0x6F for v in resp if v["index"] == 0x6041][-1]
        assert last_sw == 0x27                             # OPERATION ENABLED
    states = [v for fid, v in decoded[first_sync:] if fid == 0x18D]
    assert states and all(v["enabled"] == 1 for v in states)
