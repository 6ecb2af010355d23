"""The pattern layer's pieces (firmware/core/cpg_pattern.c): the trig-free rotor, the complex
powers, the Fourier readout, its phase slope and the LMS rule, against numpy."""
from __future__ import annotations

import numpy as np
import pytest

Q = float(2**27)


def cplx(z) -> complex:
    return complex(z.re_q27 / Q, z.im_q27 / Q)


@pytest.fixture
def fx(core):
    ffi, lib = core
    c = ffi.new("fix_ctx_t *")
    lib.fix_ctx_init(c)
    return c


def test_expi_over_its_range(core, fx):
    _, lib = core
    for a in np.linspace(-8.0, 8.0, 1601):
        z = cplx(lib.cpg_cplx_expi(fx, int(round(a * Q))))
        assert abs(z - np.exp(1j * round(a * Q) / Q)) < 1e-7
    assert fx.overflow == 0


def test_renorm_and_mul(core, fx):
    ffi, lib = core
    z = ffi.new("cpg_cplx_t *", {"re_q27": int(0.6 * 1.01 * Q), "im_q27": int(0.8 * 1.01 * Q)})[0]
    for _ in range(3):
        z = lib.cpg_cplx_renorm(fx, z)
    assert abs(abs(cplx(z)) - 1.0) < 3e-8
    a = ffi.new("cpg_cplx_t *", {"re_q27": int(0.3 * Q), "im_q27": int(-0.7 * Q)})[0]
    b = ffi.new("cpg_cplx_t *", {"re_q27": int(-1.2 * Q), "im_q27": int(0.4 * Q)})[0]
    assert abs(cplx(lib.cpg_cplx_mul(fx, a, b)) - cplx(a) * cplx(b)) < 2e-8


def test_phase_rotor_follows_the_period(core, fx):
    ffi, lib = core
    p = ffi.new("cpg_phase_t *")
    lib.cpg_phase_init(p)
    period, substeps = 222.2222, 20
    lib.cpg_phase_set_period(p, fx, int(round(period * 65536)), substeps)
    assert p.dphi_step_q27 / Q == pytest.approx(2 * np.pi / period, rel=1e-7)
    dphi = p.dphi_step_q27 / Q  # the rotor's own (quantised) step
    lib.cpg_phase_sync(p, fx, int(3.5 * 65536))
    for k in range(0, 200):
        want = np.exp(1j * dphi * (3.5 + substeps * k))
        assert abs(cplx(p.z) - want) < 1e-6  # 200 rotations, each off by < 5e-9
        lib.cpg_phase_advance(p, fx)
    assert fx.overflow == 0


def test_readout_eval_slope_and_lms(core, fx):
    ffi, lib = core
    nh = 4
    rng = np.random.default_rng(5)
    w_true = rng.normal(0, 0.2, 1 + 2 * nh)
    pat = ffi.new("cpg_pattern_t *")
    lib.cpg_pattern_init(pat, 0)
    for i, w in enumerate(w_true):
        pat.w_q27[i] = int(round(w * Q))
    zk = ffi.new(f"cpg_cplx_t[{nh}]")

    def basis(phi):
        z = lib.cpg_cplx_expi(fx, int(round(phi * Q)))
        lib.cpg_pattern_basis(fx, z, nh, zk)
        return np.array([1.0] + [v for k in range(nh) for v in (zk[k].re_q27 / Q, zk[k].im_q27 / Q)])

    for phi in np.linspace(-3, 3, 25):
        b = basis(phi)
        ks = np.arange(1, nh + 1)
        assert np.allclose(b[1::2], np.cos(ks * phi), atol=1e-7) and np.allclose(b[2::2], np.sin(ks * phi), atol=1e-7)
        assert lib.cpg_pattern_eval(fx, pat, nh, zk) / Q == pytest.approx(float(w_true @ b), abs=1e-7)
        dy = sum(k * (w_true[2 * k] * np.cos(k * phi) - w_true[2 * k - 1] * np.sin(k * phi)) for k in ks)
        assert lib.cpg_pattern_slope(fx, pat, nh, zk) / Q == pytest.approx(dy, abs=1e-6)
    # LMS from zero on samples at random phases converges to the true weights
    lib.cpg_pattern_init(pat, 0)
    g = 0.2 / (1 + nh)
    for phi in rng.uniform(-np.pi, np.pi, 4000):
        b = basis(phi)
        e = float(w_true @ b) - lib.cpg_pattern_eval(fx, pat, nh, zk) / Q
        lib.cpg_pattern_learn(fx, pat, nh, zk, int(round(g * e * Q)))
    got = np.array([pat.w_q27[i] for i in range(1 + 2 * nh)]) / Q
    assert np.max(np.abs(got - w_true)) < 1e-5
    assert fx.overflow == 0
