"""cpgwalk-fw --load refuses a bad parameter file with one line that names the file and says why
(issue 11, item 3), before it opens the bus: a directory, a FIFO (which used to hang start-up in
a blocking open: the test bounds the wait), a missing or short file, a bad checksum, and blobs with
a valid checksum whose fields break the core's invariants. The good file passes the load and the
program goes on to the bus (here an address that is refused at once, so no network is used)."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests.bus.build_util import build_firmware
from tests.firmware.learned_blob import firmware_blob
from tests.firmware.test_cpg_import import _patterns_max, _phase, edit

SIZE = 1628


@pytest.fixture(scope="module")
def fw() -> Path:
    return build_firmware()


@pytest.fixture(scope="module")
def good_blob(core) -> bytes:
    blob = firmware_blob(core)
    assert len(blob) == SIZE
    return blob


def load(fw: Path, nv: Path, slot: int = 0) -> tuple[int, list[str]]:
    """Runs cpgwalk-fw --load SLOT --nv-dir NV on a bus address that is refused at once; the
    timeout bounds a start-up that would hang."""
    p = subprocess.run([str(fw), "--load", str(slot), "--nv-dir", str(nv), "--bus", "udp", "--channel", "127.0.0.1"],
                       capture_output=True, text=True, timeout=20)
    return p.returncode, p.stderr.strip().splitlines()


def refused(fw: Path, nv: Path, needle: str, slot: int = 0) -> str:
    rc, lines = load(fw, nv, slot)
    assert rc == 2 and len(lines) == 1, (rc, lines)
    assert f"cpg_params_{slot}.bin" in lines[0] and needle in lines[0], lines[0]
    return lines[0]


def test_good_file_loads_then_the_bus_is_opened(fw, good_blob, tmp_path):
    (tmp_path / "cpg_params_0.bin").write_bytes(good_blob)
    rc, lines = load(fw, tmp_path)
    assert rc == 4 and "not a multicast address" in lines[-1], lines  # past the load: the bus
    assert any("learned parameters loaded" in ln for ln in lines[:-1]), lines   # the load was accepted
    assert not any("refused" in ln or "cannot" in ln for ln in lines), lines


def test_directory(fw, tmp_path):
    (tmp_path / "cpg_params_0.bin").mkdir()
    refused(fw, tmp_path, "is a directory, not a regular file")


def test_fifo_is_refused_at_once(fw, tmp_path):
    os.mkfifo(tmp_path / "cpg_params_1.bin")
    refused(fw, tmp_path, "is a FIFO, not a regular file", slot=1)


def test_missing_file(fw, tmp_path):
    refused(fw, tmp_path, "cannot open: No such file or directory", slot=2)


def test_short_file(fw, good_blob, tmp_path):
    (tmp_path / "cpg_params_0.bin").write_bytes(good_blob[:100])
    refused(fw, tmp_path, f"has 100 bytes, expected {SIZE}")


def test_bad_checksum(fw, good_blob, tmp_path):
    bad = bytearray(good_blob)
    bad[200] ^= 0x01
    (tmp_path / "cpg_params_0.bin").write_bytes(bytes(bad))
    refused(fw, tmp_path, "refused: parameter blob checksum mismatch (corrupt)")


@pytest.mark.parametrize("change,needle", [
    (_phase(2.5, 0.0), "refused: the readout phase is off the unit circle"),
    (_patterns_max, "refused: readout weights beyond the bound that keeps the readout in Q4.27 range (joint rlj3)"),
    (lambda p: setattr(p, "n_joints", 5), "refused: parameters learned for another number of joints"),
    (lambda p: setattr(p.osc[0], "ve_q27", -5), "refused: an oscillator state is outside the bounds that keep its arithmetic in range (oscillator 0)"),
], ids=["phase-2.5", "patterns-int32-max", "five-joints", "negative-ve"])
def test_valid_checksum_bad_field(core, fw, good_blob, tmp_path, change, needle):
    (tmp_path / "cpg_params_0.bin").write_bytes(edit(core, good_blob, change))
    refused(fw, tmp_path, needle)
