"""The frame decoders and the controller application under libFuzzer (clang, address and
undefined-behaviour sanitizers) for a bounded time: no crash, no sanitizer report, no target
outside a joint's limits (tests/bus/fuzz_decoders.c)."""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import tempfile

import pytest

from tests.bus import dbc_map
from tests.bus.build_util import FW, ROOT, source_list

SECONDS = int(os.environ.get("CPGWALK_FUZZ_SECONDS", "20"))
OUT = ROOT / "build" / "fuzz"


def build() -> pathlib.Path:
    clang = shutil.which("clang")
    if clang is None:
        pytest.skip("clang is not installed (bash .ci/bootstrap.sh installs it)")
    srcs = (source_list("core", "CORE_SRCS") + source_list("proto", "PROTO_SRCS")
            + source_list("app", "APP_SRCS") + [FW / "port" / "host" / "udp_wire.c"])
    OUT.mkdir(parents=True, exist_ok=True)
    exe = OUT / "fuzz_decoders"
    with tempfile.TemporaryDirectory(dir=OUT) as tmp:
        tmp_exe = pathlib.Path(tmp) / "fuzz_decoders"
        cmd = [clang, "-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=undefined",
               "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Werror",
               *(f"-I{FW / d}" for d in ("core", "proto", "port", "app", "port/host")),
               str(pathlib.Path(__file__).with_name("fuzz_decoders.c")), *map(str, srcs), "-o", str(tmp_exe)]
        subprocess.run(cmd, check=True, timeout=300)
        os.replace(tmp_exe, exe)
    return exe


def seed_corpus(path: pathlib.Path) -> None:
    """One valid frame of every DBC message for the codec, a python-can datagram for the wire
    decoder, and a short lockstep stream for the application."""
    import can
    from can.interfaces.udp_multicast.utils import pack_message

    db = dbc_map.load_db()
    path.mkdir(parents=True, exist_ok=True)
    stream = bytearray([2, 2])  # selector 2, flags: lockstep, learn
    for i, m in enumerate(db.messages):
        vals = m.decode(bytes(m.length), decode_choices=False, scaling=False)
        vals = {k: dbc_map.raw_range(m.get_signal_by_name(k))[0] if k != "bank" else 4 for k in vals}
        if m.is_multiplexed():
            vals = {"bank": 4, "counter": 0, "teach_rlj3": 100, "teach_rlj4": -200, "teach_rlj5": 300}
        data = m.encode(vals, scaling=False, strict=False).ljust(8, b"\0")
        frame = m.frame_id.to_bytes(2, "little") + bytes([m.length, 0]) + data
        (path / f"codec_{i:03d}").write_bytes(b"\0" + frame)
        if m.name.startswith(("SERVO_STATE", "CTRL_TEACH", "SYNC")):
            stream += frame
    (path / "app_000").write_bytes(bytes(stream))
    dgram = pack_message(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
    (path / "wire_000").write_bytes(b"\x01" + dgram)


def test_fuzz_decoders_bounded_time() -> None:
    exe = build()
    corpus = OUT / "corpus"
    seed_corpus(corpus)
    with tempfile.TemporaryDirectory(dir=OUT) as artifacts:
        proc = subprocess.run(
            [str(exe), f"-max_total_time={SECONDS}", "-rss_limit_mb=1024", "-timeout=10",
             f"-artifact_prefix={artifacts}/", "-print_final_stats=1", str(corpus)],
            capture_output=True, text=True, timeout=SECONDS + 120)
        crashes = sorted(os.listdir(artifacts))
    tail = "\n".join(proc.stderr.splitlines()[-25:])
    assert proc.returncode == 0, f"fuzzer failed (status {proc.returncode}), artifacts {crashes}:\n{tail}"
    assert not crashes
    assert "Done" in proc.stderr and "stat::number_of_executed_units" in proc.stderr
