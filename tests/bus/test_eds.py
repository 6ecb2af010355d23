"""The EDS files (firmware/proto/*.eds) against the DBC: current with their generator, imported by
the canopen library (an independent CiA 306 parser), and every PDO decodes the same through the
canopen library's PDO maps (built from the EDS's mapping objects) as through cantools (the DBC)."""
from __future__ import annotations

import random

import cantools
import canopen
import pytest

from sim.bus import eds
from sim.bus.protocol import DBC_PATH

DB = cantools.database.load_file(str(DBC_PATH), strict=True)


def test_committed_eds_are_current(capsys: pytest.CaptureFixture[str]) -> None:
    assert eds.main(["--check"]) == 0, capsys.readouterr().err


def test_check_names_a_stale_file(tmp_path, monkeypatch, capsys) -> None:
    stale = tmp_path / "cpgwalk_drive.eds"
    stale.write_text(eds.DRIVE_EDS.read_text().replace("ParameterName=Statusword", "ParameterName=Status"))
    monkeypatch.setattr(eds, "DRIVE_EDS", stale)
    monkeypatch.setattr(eds, "REPO_ROOT", tmp_path)
    assert eds.main(["--check"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cpgwalk_drive.eds is not current" in err[0]


def test_canopen_imports_both() -> None:
    drive = canopen.import_od(str(eds.DRIVE_EDS), 13)
    assert drive[0x1000].default == 0x00020192          # CiA 402 servo drive
    assert drive[0x6502].default & (1 << 7)              # CSP supported
    assert drive[0x1200][1].default == 0x600 + 13 and drive[0x1200][2].default == 0x580 + 13
    assert drive[0x1019].default == 240
    for idx in (0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x606C, 0x607A, 0x1017, 0x1018):
        assert idx in drive
    ctrl = canopen.import_od(str(eds.CTRL_EDS), 32)
    assert ctrl[0x1800][1].default == 0x1A0 and ctrl[0x1401][1].default == 0x320
    assert ctrl[0x1016][13].default >> 16 == 13


def _frame_pairs(node_id: int) -> list[tuple[str, int, str]]:
    """(DBC message, COB-ID, "rpdo"/"tpdo" with its number) of the PDOs of one node."""
    if node_id == 32:
        return [("CTRL_CMD", 0x220, "rpdo1"), ("CTRL_TEACH", 0x320, "rpdo2"), ("CTRL_STATUS", 0x1A0, "tpdo1"),
                ("CTRL_DIAG", 0x2A0, "tpdo2"), ("CTRL_DIAG_CMD", 0x3A0, "tpdo3")]
    name = DB.get_message_by_frame_id(0x200 + node_id).name[len("SERVO_CMD_"):]
    return [(f"SERVO_CMD_{name}", 0x200 + node_id, "rpdo1"), (f"SERVO_STATE_{name}", 0x180 + node_id, "tpdo1")]


@pytest.mark.parametrize("node_id", [1, 4, 14, 22, 32])
def test_pdos_decode_alike_in_canopen_and_cantools(node_id: int) -> None:
    net = canopen.Network()      # no bus: frames are fed with notify()
    path = eds.CTRL_EDS if node_id == 32 else eds.DRIVE_EDS
    node = canopen.RemoteNode(node_id, str(path))
    net.add_node(node)
    node.tpdo.read(from_od=True)
    node.rpdo.read(from_od=True)
    rng = random.Random(node_id)
    for msg_name, cob, which in _frame_pairs(node_id):
        msg = DB.get_message_by_name(msg_name)
        pdo = (node.rpdo if which.startswith("r") else node.tpdo)[int(which[-1])]
        assert pdo.cob_id == cob and pdo.enabled and pdo.trans_type == 1
        assert sum(v.length for v in pdo) == 8 * msg.length
        for _ in range(40):
            data = bytes(rng.randrange(256) for _ in range(msg.length))
            try:
                want = msg.decode(data, decode_choices=False, scaling=False, allow_truncated=False)
            except Exception:
                continue  # e.g. a multiplexer value the DBC does not define
            pdo.on_message(cob, data, 0.0)
            covered = set()
            for var in pdo:   # each mapped object holds the DBC signals inside its bits
                u = var.raw & ((1 << var.length) - 1)
                for s in msg.signals:
                    if s.name in want and var.offset <= s.start < var.offset + var.length:
                        assert s.start + s.length <= var.offset + var.length, (msg_name, s.name)
                        v = (u >> (s.start - var.offset)) & ((1 << s.length) - 1)
                        if s.is_signed and v >> (s.length - 1):
                            v -= 1 << s.length
                        assert v == want[s.name], (msg_name, var.name, s.name)
                        covered.add(s.name)
            assert covered == set(want), (msg_name, set(want) - covered)
