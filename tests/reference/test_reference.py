"""The fixed-point core against the double-precision C++/Eigen reference model of the same CPG
(tests/reference/cpg_ref.cpp), both driven through one cffi module."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from teachers.firmware import default_config, run
from tests.firmware.walk_teacher import walk6
from tests.reference.ref_model import RefModel, load_ref


@pytest.fixture(scope="module")
def both() -> tuple[Any, Any]:
    return load_ref()


def learned(ffi, lib, cfg, teach):
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    out, mode = run(ffi, lib, c, teach)
    return c, out, mode


@pytest.mark.parametrize("freq,tick_us,substeps", [(1.6, 20000, 4), (1.6, 20000, 20), (4.5, 20000, 20)])
def test_free_run_within_1e3_rad_of_double_reference(both, freq, tick_us, substeps):
    """Same learned parameters (the fixed-point export, loaded into both), same step: 60 s of
    free running, every joint within 1e-3 rad of the double model."""
    ffi, lib = both
    cfg = default_config(ffi, lib, 6)
    cfg.tick_us, cfg.substeps = tick_us, substeps
    dt = tick_us * 1e-6
    t = np.arange(int(130 / dt)) * dt
    c, _, mode = learned(ffi, lib, cfg, walk6(t, freq))
    assert mode[-1] == 3
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(c, p) == 0
    fixed = ffi.new("cpg_t *")
    assert lib.cpg_init(fixed, cfg) == 0 and lib.cpg_import(fixed, p) == 0 and lib.cpg_free_run(fixed) == 0
    ref = RefModel(ffi, lib, cfg)
    assert ref.import_params(p) == 0 and ref.free_run() == 0
    n = int(round(60 / dt))
    of, _ = run(ffi, lib, fixed, None, n_ticks=n)
    od, _ = ref.run(None, n_ticks=n)
    err = np.abs(of - od).max()
    print(f"\n{freq} Hz, {tick_us} us tick / {substeps}: fixed vs double over 60 s free run: max {err:.2e} rad")
    assert err <= 1e-3
    assert np.ptp(od, axis=0).min() > 0.2  # both really oscillate


def test_learning_follows_the_reference(both):
    """From the same start the two models learn alike: the same stage at the same tick, the
    same teacher-off tick, and outputs within 1e-5 rad over the first 10 s."""
    ffi, lib = both
    cfg = default_config(ffi, lib, 6)
    dt = 0.02
    t = np.arange(int(120 / dt)) * dt
    teach = walk6(t, 1.6)
    _, of, mf = learned(ffi, lib, cfg, teach)
    ref = RefModel(ffi, lib, cfg)
    ref.learn()
    od, md = ref.run(teach)
    assert np.array_equal(mf, md)
    assert np.abs(of[: int(10 / dt)] - od[: int(10 / dt)]).max() < 1e-5


def test_per_joint_layout_free_run_matches_reference(both):
    ffi, lib = both
    cfg = default_config(ffi, lib, 2, "per_joint")
    cfg.tick_us, cfg.substeps = 10000, 10
    dt = 0.01
    t = np.arange(int(400 / dt)) * dt
    teach = np.stack([np.sin(5 * t), np.sin(3 * t + 1)], axis=1)
    c, _, mode = learned(ffi, lib, cfg, teach)
    assert mode[-1] == 3
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(c, p) == 0
    fixed = ffi.new("cpg_t *")
    assert lib.cpg_init(fixed, cfg) == 0 and lib.cpg_import(fixed, p) == 0 and lib.cpg_free_run(fixed) == 0
    ref = RefModel(ffi, lib, cfg)
    assert ref.import_params(p) == 0 and ref.free_run() == 0
    n = int(60 / dt)
    of, _ = run(ffi, lib, fixed, None, n_ticks=n)
    od, _ = ref.run(None, n_ticks=n)
    assert np.abs(of - od).max() <= 1e-3


@pytest.mark.parametrize("omega", [2.0, 5.0, 9.0, 15.0])
def test_per_joint_learning_follows_the_reference(both, omega):
    """The per-joint schedule (boost, snap, refusal, trim) in both models from tau1 = 0.3: they
    learn the same frequency (h within 1e-5) and, where the approach is not chaotic, pass the
    same stages at the same ticks. At 15 rad/s (6.4 times the start) the boosted coupling makes
    the approach chaotic: 1e-9 apart at first, the two paths part, and only the result is
    compared."""
    ffi, lib = both
    cfg = default_config(ffi, lib, 1, "per_joint")
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = -(15 << 27), 15 << 27
    dt = cfg.tick_us * 1e-6
    teach = np.sin(omega * np.arange(int(120 / dt)) * dt)[:, None]
    c, of, mf = learned(ffi, lib, cfg, teach)
    ref = RefModel(ffi, lib, cfg)
    ref.learn()
    od, md = ref.run(teach)
    assert mf[-1] == 3 and md[-1] == 3
    h_fixed, h_double = c.osc[0].h_q27 / 2**27, ref.status().h
    assert h_fixed == pytest.approx(h_double, rel=1e-5)
    if omega < 15:
        assert np.array_equal(mf, md)
        assert np.abs(of[: int(10 / dt)] - od[: int(10 / dt)]).max() < 2e-3
    print(f"\nsin {omega:g}t: free at tick {int(np.argmax(mf == 3))} (double {int(np.argmax(md == 3))}), "
          f"h {h_fixed:.8f} vs {h_double:.8f}", end="")
