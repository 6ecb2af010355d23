"""The CPG's API contract: configuration checks, commands and the state machine, limits, joint
counts, determinism, export/import, missing teacher samples."""
from __future__ import annotations

import numpy as np
import pytest

from teachers.firmware import default_config, from_q27, run, to_q27
from tests.firmware.walk_teacher import amplitude, rms_percent, walk6

Q = 2**27


def q(x: float) -> int:
    return int(to_q27(x))


def fresh(core, n=6, layout="two_layer"):
    ffi, lib = core
    return default_config(ffi, lib, n, layout)


BAD = [  # (field, value, error name)
    ("layout", 2, "CPG_E_LAYOUT"),
    ("n_joints", 0, "CPG_E_JOINTS"),
    ("n_joints", 23, "CPG_E_JOINTS"),
    ("rhythm_joint", 6, "CPG_E_JOINTS"),
    ("n_harmonics", 7, "CPG_E_HARMONICS"),
    ("n_harmonics", 0, "CPG_E_HARMONICS"),
    ("tick_us", 999, "CPG_E_TIMING"),
    ("tick_us", 100001, "CPG_E_TIMING"),
    ("substeps", 0, "CPG_E_TIMING"),
    ("substeps", 1001, "CPG_E_TIMING"),
    ("substeps", 7, "CPG_E_TIMING"),            # 20000 us / 7 is not whole
    ("substeps", 400, "CPG_E_TIMING"),          # 50 us steps
    ("tau1_q27", q(0.004), "CPG_E_PARAM"),
    ("tau1_q27", q(4.5), "CPG_E_PARAM"),
    ("tau1_q27", -q(0.3), "CPG_E_PARAM"),
    ("beta_q27", 0, "CPG_E_PARAM"),
    ("beta_q27", q(8.5), "CPG_E_PARAM"),
    ("w_q27", -1, "CPG_E_PARAM"),
    ("u0_q27", 0, "CPG_E_PARAM"),
    ("k0_q27", 0, "CPG_E_PARAM"),
    ("k0_q27", q(4.5), "CPG_E_PARAM"),
    ("k_min_q27", q(0.5), "CPG_E_PARAM"),       # above k0
    ("stationary_q27", 0, "CPG_E_PARAM"),
    ("mu_q27", q(1.5), "CPG_E_PARAM"),
    ("lock_err_q27", 0, "CPG_E_PARAM"),
    ("anneal_halvings", 17, "CPG_E_PARAM"),
    ("lock_cycles", 0, "CPG_E_PARAM"),
    ("measure_cycles", 1, "CPG_E_PARAM"),
]


@pytest.mark.parametrize("field,value,err", BAD, ids=[f"{f}={v}" for f, v, _ in BAD])
def test_init_rejects_out_of_range(core, field, value, err):
    ffi, lib = core
    cfg = fresh(core)
    setattr(cfg, field, value)
    c = ffi.new("cpg_t *")
    raw = ffi.buffer(c)
    raw[:] = b"\xa5" * len(raw)
    assert lib.cpg_init(c, cfg) == getattr(lib, err)
    assert bytes(raw) == b"\xa5" * len(raw)  # nothing written on error


def test_init_rejects_euler_unstable_step_and_bad_limits_and_null(core):
    ffi, lib = core
    c = ffi.new("cpg_t *")
    cfg = fresh(core)
    cfg.tick_us, cfg.substeps, cfg.tau1_q27 = 20000, 2, q(0.015)  # h = 10 ms / 15 ms > 0.5
    assert lib.cpg_init(c, cfg) == lib.CPG_E_TIMING
    cfg = fresh(core)
    cfg.lim_lo_q27[3], cfg.lim_hi_q27[3] = q(0.5), q(0.4)
    assert lib.cpg_init(c, cfg) == lib.CPG_E_LIMITS
    cfg.lim_lo_q27[3] = q(0.4)  # lo == hi is a valid (pinned) joint
    assert lib.cpg_init(c, cfg) == lib.CPG_OK
    assert lib.cpg_init(ffi.NULL, cfg) == lib.CPG_E_NULL
    assert lib.cpg_init(c, ffi.NULL) == lib.CPG_E_NULL
    assert lib.cpg_default_config(ffi.NULL, 0, 6) == lib.CPG_E_NULL
    assert lib.cpg_default_config(cfg, 0, 0) == lib.CPG_E_JOINTS
    assert lib.cpg_default_config(cfg, 5, 6) == lib.CPG_E_LAYOUT
    out = ffi.new("int32_t[6]")
    assert lib.cpg_tick(ffi.NULL, ffi.NULL, out) == lib.CPG_E_NULL
    assert lib.cpg_tick(c, ffi.NULL, ffi.NULL) == lib.CPG_E_NULL


def test_commands_and_idle_hold(core):
    ffi, lib = core
    cfg = fresh(core, 2)
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = q(0.1), q(0.5)  # 0 is outside: held output is 0.1
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.mode == lib.CPG_MODE_IDLE and st.teacher_needed == 1
    assert lib.cpg_free_run(c) == lib.CPG_E_STATE  # nothing learned or imported
    out, mode = run(ffi, lib, c, np.full((10, 2), 0.3))
    assert np.all(mode == lib.CPG_MODE_IDLE)
    assert np.allclose(out[:, 0], 0.1) and np.allclose(out[:, 1], 0.0)


def test_outputs_respect_joint_limits_in_every_mode(core):
    ffi, lib = core
    cfg = fresh(core)
    lo, hi = q(-0.5), q(0.2)
    cfg.lim_lo_q27[1], cfg.lim_hi_q27[1] = q(0.5), q(0.7)   # knee: inside its swing 0.2..1.0
    cfg.lim_lo_q27[4], cfg.lim_hi_q27[4] = lo, hi          # far from the knee's range: pinned
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    t = np.arange(int(150 / dt)) * dt
    out, mode = run(ffi, lib, c, walk6(t, 1.6))
    assert (mode == 3).any()
    for m in (1, 2, 3):
        o = out[mode == m]
        assert np.all(o[:, 1] >= 0.5 - 1e-8) and np.all(o[:, 1] <= 0.7 + 1e-8)
        assert np.allclose(o[:, 4], hi / Q)
    assert np.isclose(out[:, 1].min(), 0.5) and np.isclose(out[:, 1].max(), 0.7)


@pytest.mark.parametrize("n", [1, 22])
def test_joint_counts(core, n):
    """1 joint (the rhythm joint alone) and the full pool of 22 (the six-joint walk plus 16
    joints with their own offsets and shapes, all at the gait's frequency)."""
    ffi, lib = core
    cfg = fresh(core, n)
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    t = np.arange(int(200 / dt)) * dt
    base = walk6(t, 1.6)
    cols = [base[:, j % 6] * (1.0 - 0.03 * (j // 6)) + 0.05 * (j // 6) for j in range(n)]
    teach = np.stack(cols, axis=1)
    out, mode = run(ffi, lib, c, teach)
    i_off = int(np.argmax(mode == 3))
    assert mode[i_off] == 3 and t[i_off] <= 120
    w = slice(i_off, i_off + int(60 / dt))
    assert np.all(rms_percent(out[w], teach[w], amplitude(teach)) <= 3.0)


def test_determinism_bit_identical(core):
    ffi, lib = core
    dt = 0.02
    t = np.arange(int(100 / dt)) * dt
    teach = walk6(t, 2.0)
    outs, stats = [], []
    for chunks in (1, 7):
        c = ffi.new("cpg_t *")
        assert lib.cpg_init(c, fresh(core)) == 0 and lib.cpg_learn(c) == 0
        parts = [run(ffi, lib, c, part)[0] for part in np.array_split(teach, chunks)]
        outs.append(to_q27(np.concatenate(parts)))
        outs.append(np.frombuffer(ffi.buffer(c), dtype=np.uint8).copy())  # the whole state
    assert np.array_equal(outs[0], outs[2])
    assert np.array_equal(outs[1], outs[3])


def test_export_import_round_trip(core):
    ffi, lib = core
    cfg = fresh(core)
    dt = 0.02
    t = np.arange(int(100 / dt)) * dt
    a = ffi.new("cpg_t *")
    assert lib.cpg_init(a, cfg) == 0 and lib.cpg_learn(a) == 0
    _, mode = run(ffi, lib, a, walk6(t, 1.6))
    assert mode[-1] == 3
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(a, p) == 0
    b = ffi.new("cpg_t *")
    assert lib.cpg_init(b, cfg) == 0
    assert lib.cpg_import(b, p) == 0
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(b, st)
    assert st.mode == lib.CPG_MODE_IDLE and st.teacher_needed == 0
    assert lib.cpg_free_run(b) == 0
    oa, _ = run(ffi, lib, a, None, n_ticks=3000)
    ob, _ = run(ffi, lib, b, None, n_ticks=3000)
    assert np.array_equal(to_q27(oa), to_q27(ob))  # the imported controller plays on exactly
    # corrupted or mismatched blobs are refused and leave the target alone
    raw = ffi.buffer(p)
    good = bytes(raw)
    for i, err in ((0, lib.CPG_E_BLOB), (20, lib.CPG_E_BLOB_CHECKSUM), (100, lib.CPG_E_BLOB_CHECKSUM),
                   (len(raw) - 5, lib.CPG_E_BLOB_CHECKSUM)):
        raw[:] = good
        raw[i] = bytes([good[i] ^ 0x10])
        assert lib.cpg_import(b, p) == err
    raw[:] = good
    cfg5 = fresh(core, 5)
    d = ffi.new("cpg_t *")
    assert lib.cpg_init(d, cfg5) == 0
    assert lib.cpg_import(d, p) == lib.CPG_E_BLOB_JOINTS
    assert lib.cpg_import(ffi.NULL, p) == lib.CPG_E_NULL


def test_missing_teacher_samples_are_counted_and_tolerated(core):
    ffi, lib = core
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, fresh(core)) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    t = np.arange(int(200 / dt)) * dt
    teach = walk6(t, 1.6)
    rng = np.random.default_rng(7)
    valid = (rng.random(len(t)) > 0.05).astype(np.uint8)  # 5 % of the samples lost
    out, mode = run(ffi, lib, c, teach, valid=valid)
    i_off = int(np.argmax(mode == 3))
    assert mode[i_off] == 3 and t[i_off] <= 120
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.missed == int(np.sum(valid[:i_off] == 0))
    w = slice(i_off, i_off + int(60 / dt))
    assert np.all(rms_percent(out[w], teach[w], amplitude(teach)) <= 3.0)


def test_status_through_the_stages(core):
    ffi, lib = core
    c = ffi.new("cpg_t *")
    cfg = fresh(core)
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    st = ffi.new("cpg_status_t *")
    seen = []
    t = np.arange(int(100 / dt)) * dt
    teach = walk6(t, 1.6)
    for k in range(0, len(t), 25):
        run(ffi, lib, c, teach[k:k + 25])
        lib.cpg_get_status(c, st)
        seen.append((st.mode, st.stage, st.k_q27, st.err_q27, st.omega_q16))
    stages = [s[1] for s in seen]
    order = [1, 2, 3, 4, 5, 4, 6]  # adapt, snap, anneal, released, trim, released, done
    compressed = [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert compressed == order
    k_anneal = [s[2] for s in seen if s[1] == 3]
    assert k_anneal == sorted(k_anneal, reverse=True) and min(k_anneal) <= cfg.k0_q27 >> 5
    assert all(s[2] == 0 for s in seen if s[1] >= 4)
    assert seen[-1][0] == 3
    assert abs(seen[-1][4] / 65536 / (2 * np.pi * 1.6) - 1) < 1e-3
    assert seen[-1][3] < q(0.05)
    assert lib.cpg_stop(c) == 0
    o1, m1 = run(ffi, lib, c, None, n_ticks=5)
    assert np.all(m1 == 0) and np.all(o1 == o1[0])  # IDLE holds the last output
    assert lib.cpg_free_run(c) == 0  # learned parameters are kept over a stop
    _, m2 = run(ffi, lib, c, None, n_ticks=5)
    assert np.all(m2 == 3)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 22), layout=st.sampled_from(["two_layer", "per_joint"]),
       drop=st.floats(0.0, 0.5))
def test_any_teacher_stream_keeps_outputs_in_limits_and_is_deterministic(core, seed, n, layout, drop):
    """Arbitrary int32 teacher samples (including the extremes), lost samples and commands at
    random ticks: no error, every output inside its joint's limits, and a second run with the
    same inputs is bit-identical."""
    ffi, lib = core
    rng = np.random.default_rng(seed)
    cfg = default_config(ffi, lib, n, layout)
    lo = rng.integers(-(2**31), 2**30, n)
    hi = lo + rng.integers(0, 2**31 - 1, n) // 2 + 2**29
    for j in range(n):
        cfg.lim_lo_q27[j], cfg.lim_hi_q27[j] = int(lo[j]), int(min(hi[j], 2**31 - 1))
    ticks = 600
    teach = rng.integers(-(2**31), 2**31, (ticks, n), dtype=np.int64).astype(np.int32)
    valid = (rng.random(ticks) >= drop).astype(np.uint8)
    cmd_at = sorted(rng.integers(0, ticks, 3))
    outs = []
    for _ in range(2):
        c = ffi.new("cpg_t *")
        assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
        out = ffi.new(f"int32_t[{n}]")
        rows = []
        for k in range(ticks):
            if k == cmd_at[0]:
                lib.cpg_free_run(c)
            elif k == cmd_at[1]:
                lib.cpg_stop(c)
            elif k == cmd_at[2]:
                lib.cpg_learn(c)
            tp = ffi.cast("int32_t *", ffi.from_buffer(teach[k])) if valid[k] else ffi.NULL
            assert lib.cpg_tick(c, tp, out) >= 0
            rows.append(list(out))
        o = np.array(rows, dtype=np.int64)
        assert np.all(o >= np.array([cfg.lim_lo_q27[j] for j in range(n)]))
        assert np.all(o <= np.array([cfg.lim_hi_q27[j] for j in range(n)]))
        outs.append(o)
    assert np.array_equal(outs[0], outs[1])


def test_teacher_off_early_by_command(core):
    """cpg_free_run while still learning: the CPG plays what it has, no jump beyond the blend."""
    ffi, lib = core
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, fresh(core)) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    t = np.arange(int(30 / dt)) * dt
    run(ffi, lib, c, walk6(t, 1.6))
    assert c.mode in (lib.CPG_MODE_LEARNING, lib.CPG_MODE_LOCKED)
    assert lib.cpg_free_run(c) == 0
    out, mode = run(ffi, lib, c, None, n_ticks=500)
    assert np.all(mode == 3) and np.ptp(out, axis=0).min() > 0.05  # still oscillating
