"""The seed corpora: small, meaningful inputs for every target, made from the project's own real
data, written as corpus/seed-*.bin (python -m tests.fuzz seeds; other corpus files are left alone).

    can_codec    one frame of every DBC message family (cantools encodes them from cpgwalk.dbc)
    udp_wire     python-can's own pack_message datagrams: SYNC, a servo command, extended, remote,
                 error, empty and CAN-FD frames
    ctrl_app     a lockstep stream: SYNC, the six CPG joints' servo states and the teacher banks
                 (DBC-encoded, teacher values of tests/firmware/walk_teacher.walk6), with learn
    cpg_import   blobs exported by the real core after learning, one per preset (cpg_presets.h):
                 walk6 on the two-layer CPG, sin 5t per joint (the paper's figure 2), six phase-
                 shifted sines per joint; each also with the "recompute the checksum" flag, and
                 with it and a (neutral) field patch
    param_file   the two-layer blob as a file, and the same file cut short
    sexp         the recorded rcssserver3d messages (tests/simspark/recordings.py), length-framed
    perception   the same recorded messages, one payload each
    teacher_file the example gait sim/examples/example_walk6.csv, and a short sin 5t teacher made by
                 teachers.make_sine (20 samples a period, 2.5 periods)
tests/fuzz/test_fuzz.py checks that the committed seeds are what this makes today, and that every
seed still is what it claims (decodes, imports, reads). A change to the core's learning changes the
blobs: then remake them (python -m tests.fuzz seeds cpg_import param_file) and commit them with it.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tests.fuzz.targets import TARGETS

CPG_PRESETS = ("two_layer", 6, None), ("per_joint", 1, 15.0), ("per_joint", 6, None)
CHECKSUM_FIXUP = 0x80


def _frame12(frame_id: int, data: bytes) -> bytes:
    return frame_id.to_bytes(2, "little") + bytes([len(data), 0]) + data.ljust(8, b"\0")


def can_codec() -> dict[str, bytes]:
    from tests.bus import dbc_map
    db = dbc_map.load_db()
    out: dict[str, bytes] = {}
    for m in db.messages:
        fam = dbc_map.family(m.name).lower()
        if fam in out:
            continue
        if m.is_multiplexed():
            vals = {"bank": 4, "counter": 7, "teach_rlj3": 1000, "teach_rlj4": -2000, "teach_rlj5": 3000}
        else:
            vals = {s.name: dbc_map.raw_range(s)[1] // 3 for s in m.signals}
        out[fam] = _frame12(m.frame_id, m.encode(vals, scaling=False, strict=False))
    return out


def udp_wire() -> dict[str, bytes]:
    import can
    from can.interfaces.udp_multicast.utils import pack_message
    msgs = {
        "sync": can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False),
        "servo_cmd": can.Message(arbitration_id=0x20D, data=b"\x10\x27\x03\x05", is_extended_id=False),
        "extended": can.Message(arbitration_id=0x18FF0001, data=bytes(range(8)), is_extended_id=True),
        "remote": can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False),
        "error": can.Message(arbitration_id=0x0, is_error_frame=True, is_extended_id=False),
        "empty": can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        "fd": can.Message(arbitration_id=0x123, data=bytes(range(12)), is_fd=True, is_extended_id=False),
    }
    return {k: pack_message(m) for k, m in msgs.items()}


def ctrl_app() -> dict[str, bytes]:
    from tests.bus import dbc_map
    from tests.firmware.walk_teacher import JOINTS, walk6
    db = dbc_map.load_db()
    slots = dbc_map.teach_slots(db)
    teach = db.get_message_by_name("CTRL_TEACH")
    sync = db.get_message_by_name("SYNC")
    q = walk6(np.arange(4) * 0.02, 1.6)
    stream = bytearray([2])  # lockstep (the simulator side sends SYNC), learn at once
    for k in range(1, 5):
        stream += _frame12(sync.frame_id, sync.encode({"counter": k}))
        for name in JOINTS:
            st = db.get_message_by_name(f"SERVO_STATE_{name.upper()}")
            pos = int(round(q[k - 1, JOINTS.index(name)] * 1e4))
            vals = {s.name: 0 for s in st.signals} | {"position": pos, "enabled": 1, "counter": k}
            stream += _frame12(st.frame_id, st.encode(vals, scaling=False, strict=False))
        for bank in sorted({slots[f"teach_{j}"][0] for j in JOINTS}):
            vals = {"bank": bank, "counter": k}
            for j in JOINTS:
                if slots[f"teach_{j}"][0] == bank:
                    vals[f"teach_{j}"] = int(round(q[k - 1, JOINTS.index(j)] * 1e4))
            stream += _frame12(teach.frame_id, teach.encode(vals, scaling=False, strict=False))
    return {"lockstep_learn": bytes(stream)}


@functools.lru_cache(maxsize=1)
def learned_blobs() -> tuple[bytes, ...]:
    """Blobs exported by the core after learning, one per preset of cpg_presets.h."""
    from teachers.firmware import default_config, load, run
    from tests.firmware.walk_teacher import walk6
    ffi, lib = load()
    out = []
    for layout, n, lim in CPG_PRESETS:
        cfg = default_config(ffi, lib, n, layout)
        if lim is not None:
            for j in range(n):
                cfg.lim_lo_q27[j], cfg.lim_hi_q27[j] = -int(lim * 2**27), int(lim * 2**27)
        c = ffi.new("cpg_t *")
        assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
        t = np.arange(int(400 / 0.02)) * 0.02
        teach = walk6(t, 1.6) if layout == "two_layer" else np.sin(5 * t[:, None] + np.arange(n)[None, :])
        _, mode = run(ffi, lib, c, teach)
        if mode[-1] != lib.CPG_MODE_FREE:
            raise RuntimeError(f"seeds: the {layout} CPG with {n} joints did not learn its teacher")
        p = ffi.new("cpg_params_t *")
        assert lib.cpg_export(c, p) == 0
        out.append(bytes(ffi.buffer(p)))
    return tuple(out)


def cpg_import() -> dict[str, bytes]:
    """Each learned blob as it is, with the checksum-repair flag, and with that flag and one patch
    (cpg_import/fuzz.c) that writes osc[0].ue back unchanged: the patch format for the mutator."""
    from teachers.firmware import load
    ffi, _ = load()
    word = ffi.offsetof("cpg_params_t", "osc") // 4  # osc[0].ue_q27
    out = {}
    for k, (blob, (layout, n, _)) in enumerate(zip(learned_blobs(), CPG_PRESETS)):
        out[f"{layout}{n}"] = bytes([k]) + blob
        out[f"{layout}{n}_fixup"] = bytes([k | CHECKSUM_FIXUP]) + blob
        out[f"{layout}{n}_fixup_patch"] = (bytes([k | CHECKSUM_FIXUP]) + blob + word.to_bytes(2, "little")
                                           + blob[4 * word:4 * word + 4])
    return out


def param_file() -> dict[str, bytes]:
    blob = learned_blobs()[0]
    return {"two_layer6": blob, "short": blob[:100]}


def _recorded() -> dict[str, bytes]:
    from tests.simspark.recordings import recorded_messages
    return {k.replace(":", "_"): v for k, v in sorted(recorded_messages().items())}


def sexp() -> dict[str, bytes]:
    from sim.simspark.sexp import encode_frame
    out = {k: bytes([63]) + encode_frame(v) for k, v in _recorded().items()}  # 64-byte chunks
    msgs = list(_recorded().values())
    out["two_frames"] = bytes([255]) + encode_frame(msgs[0]) + encode_frame(msgs[1])
    return out


def perception() -> dict[str, bytes]:
    return _recorded()


def teacher_file() -> dict[str, bytes]:
    from teachers.make_sine import make_sine
    from teachers.teacher_file import format_teacher
    root = Path(__file__).resolve().parents[2]
    return {"example_walk6": (root / "sim" / "examples" / "example_walk6.csv").read_bytes(),
            "sin5t_short": format_teacher(make_sine(periods=3, dt=2 * np.pi / 5 / 20)).encode()}


MAKERS: dict[str, Callable[[], dict[str, bytes]]] = {
    "can_codec": can_codec, "udp_wire": udp_wire, "ctrl_app": ctrl_app, "cpg_import": cpg_import,
    "param_file": param_file, "sexp": sexp, "perception": perception, "teacher_file": teacher_file,
}


def make(name: str) -> dict[str, bytes]:
    seeds = MAKERS[name]()
    limit = TARGETS[name].max_len
    for k, v in seeds.items():
        if len(v) > limit:
            raise RuntimeError(f"seeds: {name}/{k} has {len(v)} bytes, above the target's max_len {limit}")
    return seeds


def write(name: str) -> list[Path]:
    """Replaces the target's corpus/seed-* files by freshly made ones; returns their paths."""
    d = TARGETS[name].corpus
    d.mkdir(parents=True, exist_ok=True)
    for old in d.glob("seed-*"):
        old.unlink()
    paths = []
    for k, v in make(name).items():
        p = d / f"seed-{k}.bin"
        p.write_bytes(v)
        paths.append(p)
    return paths
