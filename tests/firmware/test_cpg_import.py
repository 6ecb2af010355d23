"""cpg_import checks every field of a stored blob (issue 11, item 3): each crafted bad blob, with a
*valid checksum* (recomputed here from cpg.h's definition of the Fletcher-32), is refused with its
own reason in words and leaves the controller untouched byte for byte; good exported blobs round-
trip bit-exactly and import. The blob layout is read from cpg.h through cffi (field offsets)."""
from __future__ import annotations

import numpy as np
import pytest

from teachers.firmware import default_config, run
from tests.firmware.walk_teacher import walk6

Q = 2**27
ONE = Q


def fletcher32(data: bytes) -> int:
    s1 = s2 = 0xFFFF
    for b in data:
        s1 = (s1 + b) % 65535
        s2 = (s2 + s1) % 65535
    return (s2 << 16) | s1


def learned(core, layout: str, n: int):
    """(cfg, blob bytes) of a CPG that learned its teacher (walk6 / sin 5t + j) and runs free."""
    ffi, lib = core
    cfg = default_config(ffi, lib, n, layout)
    if layout == "per_joint":
        for j in range(n):
            cfg.lim_lo_q27[j], cfg.lim_hi_q27[j] = -15 * Q, 15 * Q
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    t = np.arange(int(400 / 0.02)) * 0.02
    teach = walk6(t, 1.6) if layout == "two_layer" else np.sin(5 * t[:, None] + np.arange(n)[None, :])
    _, mode = run(ffi, lib, c, teach)
    assert mode[-1] == lib.CPG_MODE_FREE
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(c, p) == 0
    return cfg, bytes(ffi.buffer(p))


@pytest.fixture(scope="module")
def two_layer(core):
    return learned(core, "two_layer", 6)


@pytest.fixture(scope="module")
def per_joint(core):
    return learned(core, "per_joint", 1)


def edit(core, blob: bytes, change) -> bytes:
    """The blob after change(p) on a cffi copy, with its checksum made valid again."""
    ffi, lib = core
    p = ffi.new("cpg_params_t *")
    ffi.buffer(p)[:] = blob
    change(p)
    raw = bytes(ffi.buffer(p))
    p.check = fletcher32(raw[:ffi.offsetof("cpg_params_t", "check")])
    return bytes(ffi.buffer(p))


def try_import(core, cfg, blob: bytes) -> tuple[int, bool]:
    """(return code, controller untouched) for importing blob into a fresh controller."""
    ffi, lib = core
    c, p = ffi.new("cpg_t *"), ffi.new("cpg_params_t *")
    assert lib.cpg_init(c, cfg) == 0
    before = bytes(ffi.buffer(c))
    ffi.buffer(p)[:] = blob
    rc = lib.cpg_import(c, p)
    return rc, bytes(ffi.buffer(c)) == before


def test_checksum_is_the_documented_fletcher32(core, two_layer):
    ffi, _ = core
    _, blob = two_layer
    off = ffi.offsetof("cpg_params_t", "check")
    assert int.from_bytes(blob[off:off + 4], "little") == fletcher32(blob[:off])


def test_good_blobs_round_trip_bit_exactly(core, two_layer, per_joint):
    ffi, lib = core
    for cfg, blob in (two_layer, per_joint):
        c, p, q = ffi.new("cpg_t *"), ffi.new("cpg_params_t *"), ffi.new("cpg_params_t *")
        ffi.buffer(p)[:] = blob
        assert lib.cpg_init(c, cfg) == 0 and lib.cpg_import(c, p) == 0
        assert lib.cpg_export(c, q) == 0 and bytes(ffi.buffer(q)) == blob


def _phase(re: float, im: float):
    def f(p):
        p.phase.re_q27, p.phase.im_q27 = int(re * Q), int(im * Q)
    return f


def _set(path: str, value: int):
    def f(p):
        obj = p
        *head, last = path.split(".")
        for part in head:
            obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
        if last.isdigit():
            obj[int(last)] = value
        else:
            setattr(obj, last, value)
    return f


def _patterns_max(p):
    for j in range(6):
        for i in range(9):
            p.pattern[j].w_q27[i] = 2**31 - 1


def _steps_h(p):  # h three times too big for the measured period (tau1 still in range)
    p.osc[0].h_q27 = 3 * p.osc[0].h_q27


def _slow_generator(p):  # tau1 = 3.5 s (in range) and its own period: 31 000 steps, beyond Q15.16's 32 768 with margin
    h = int(0.001 / 3.5 * Q)
    p.osc[0].h_q27 = h
    p.period_q16 = int(8.92112 / (h / Q) * 65536)
    p.since_q16, p.cross_steps, p.cross_frac_q27 = 0, 0, ONE


TWO_LAYER_BAD = [  # (what, change, reason)
    ("phase |z| = 2.5 (the issue's case)", _phase(2.5, 0.0), "CPG_E_BLOB_PHASE"),
    ("phase |z|^2 = 1.04", _phase(1.0198, 0.0), "CPG_E_BLOB_PHASE"),
    ("phase |z| = 0.9", _phase(0.0, 0.9), "CPG_E_BLOB_PHASE"),
    ("patterns at INT32_MAX (the issue's case)", _patterns_max, "CPG_E_BLOB_PATTERN"),
    ("offset 9 rad: beyond the Q-range bound", _set("pattern.1.w_q27.0", 9 * Q), "CPG_E_BLOB_PATTERN"),
    ("swing 6 rad: beyond the limits +-pi/2 widened by their span", _set("pattern.0.w_q27.1", 6 * Q), "CPG_E_BLOB_RANGE"),
    ("h = 0", _set("osc.0.h_q27", 0), "CPG_E_BLOB_TAU"),
    ("h = 0.6 (Euler limit 1/2)", _set("osc.0.h_q27", int(0.6 * Q)), "CPG_E_BLOB_TAU"),
    ("tau1 = 5 s", _set("osc.2.h_q27", int(0.001 / 5 * Q)), "CPG_E_BLOB_TAU"),
    ("ve < 0", _set("osc.0.ve_q27", -1), "CPG_E_BLOB_STATE"),
    ("ue = 6 > u0", _set("osc.0.ue_q27", 6 * Q), "CPG_E_BLOB_STATE"),
    ("ue = uf = ve = vf = u0: sub-step sums out of range", lambda p: [
        setattr(p.osc[0], f, 5 * Q) for f in ("ue_q27", "uf_q27", "ve_q27", "vf_q27")], "CPG_E_BLOB_STATE"),
    ("period never measured", _set("period_q16", 0), "CPG_E_BLOB_PERIOD"),
    ("period one tick", _set("period_q16", 20 << 16), "CPG_E_BLOB_PERIOD"),
    ("period not the one of h", _steps_h, "CPG_E_BLOB_PERIOD"),
    ("period too long for the Q15.16 time since the crossing", _slow_generator, "CPG_E_BLOB_PERIOD"),
    ("since disagrees with the crossing", lambda p: setattr(p, "since_q16", p.since_q16 + (1 << 16)), "CPG_E_BLOB_CROSSING"),
    ("crossing position > 1", _set("cross_frac_q27", ONE + 1), "CPG_E_BLOB_CROSSING"),
    ("reserved byte", _set("reserved.1", 1), "CPG_E_BLOB_UNUSED"),
    ("an oscillator beyond n_joints", _set("osc.6.ue_q27", 1), "CPG_E_BLOB_UNUSED"),
    ("a readout weight beyond n_harmonics", _set("pattern.2.w_q27.9", 1), "CPG_E_BLOB_UNUSED"),
    ("layout", _set("layout", 1), "CPG_E_BLOB_LAYOUT"),
    ("joints", _set("n_joints", 5), "CPG_E_BLOB_JOINTS"),
    ("harmonics", _set("n_harmonics", 3), "CPG_E_BLOB_HARMONICS"),
    ("sub-step", _set("step_us", 500), "CPG_E_BLOB_STEP"),
    ("version", _set("version", 2), "CPG_E_BLOB_VERSION"),
    ("magic", _set("magic", 0x32475043), "CPG_E_BLOB"),
]


@pytest.mark.parametrize("what,change,reason", TWO_LAYER_BAD, ids=[w for w, _, _ in TWO_LAYER_BAD])
def test_crafted_two_layer_blob_refused_with_its_reason(core, two_layer, what, change, reason):
    ffi, lib = core
    cfg, blob = two_layer
    bad = edit(core, blob, change)
    assert bad != blob
    rc, untouched = try_import(core, cfg, bad)
    assert rc == getattr(lib, reason), f"{what}: {rc} {ffi.string(lib.cpg_strerror(rc)).decode()}"
    assert untouched


PER_JOINT_BAD = [
    ("a readout weight (per-joint has none)", _set("pattern.0.w_q27.0", 1), "CPG_E_BLOB_UNUSED"),
    ("a phase (per-joint has none)", _phase(0.0, 1.0), "CPG_E_BLOB_UNUSED"),
    ("since (per-joint keeps none)", _set("since_q16", 5), "CPG_E_BLOB_UNUSED"),
    ("ue at INT32_MAX", _set("osc.0.ue_q27", 2**31 - 1), "CPG_E_BLOB_STATE"),
    ("crossing steps beyond a period", lambda p: setattr(p, "cross_steps", 2 * (p.period_q16 >> 16) + 100), "CPG_E_BLOB_CROSSING"),
]


@pytest.mark.parametrize("what,change,reason", PER_JOINT_BAD, ids=[w for w, _, _ in PER_JOINT_BAD])
def test_crafted_per_joint_blob_refused_with_its_reason(core, per_joint, what, change, reason):
    ffi, lib = core
    cfg, blob = per_joint
    rc, untouched = try_import(core, cfg, edit(core, blob, change))
    assert rc == getattr(lib, reason), f"{what}: {rc} {ffi.string(lib.cpg_strerror(rc)).decode()}"
    assert untouched


def test_small_phase_error_is_accepted_and_renormalised(core, two_layer):
    """|z|^2 = 1 + 1/128 is inside the tolerance: accepted, and the rotor pulls it back to 1."""
    ffi, lib = core
    cfg, blob = two_layer
    p0 = ffi.new("cpg_params_t *")
    ffi.buffer(p0)[:] = blob
    z = complex(p0.phase.re_q27, p0.phase.im_q27) / Q * np.sqrt(1 + 1 / 128)
    bad = edit(core, blob, _phase(z.real, z.imag))
    c, p = ffi.new("cpg_t *"), ffi.new("cpg_params_t *")
    ffi.buffer(p)[:] = bad
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_import(c, p) == 0 and lib.cpg_free_run(c) == 0
    run(ffi, lib, c, None, n_ticks=10)
    assert abs(abs(complex(c.phase.z.re_q27, c.phase.z.im_q27)) / Q - 1) < 1e-6
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.overflow == 0


def test_every_code_has_its_own_words(core):
    ffi, lib = core
    codes = sorted({int(getattr(lib, n)) for n in dir(lib) if n.startswith("CPG_E_")})
    words = [ffi.string(lib.cpg_strerror(rc)).decode() for rc in codes]
    assert len(set(words)) == len(codes) and all(w and "\n" not in w and w != "unknown error code" for w in words)
    assert ffi.string(lib.cpg_strerror(-99)).decode() == "unknown error code"
    assert ffi.string(lib.cpg_strerror(0)).decode() == "ok"
