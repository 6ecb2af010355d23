"""Acceptance of the two-layer walking CPG (fixed point): a six-joint walking-like teacher is
learned, the teacher is switched off, and the CPG keeps the gait on its own.

  - 1.6 Hz teacher, 20 ms tick, 5 ms oscillator steps (issue 2, item 4);
  - 4.5 Hz teacher, 20 ms tick (11 samples a period), 1 ms steps: the fast gaits of the
    SimSpark NAO (0.21-0.26 s periods, tuned on the real server).
Criteria: teacher off within 120 s simulated; over the next 60 s the RMS error <= 3 % of each
joint's amplitude and the phase between joints drifts <= 0.01 rad; the output has no jump at the
switch."""
from __future__ import annotations

import numpy as np
import pytest

from teachers.firmware import default_config, run
from tests.firmware.plots import plot_walk
from tests.firmware.walk_teacher import JOINTS, amplitude, fundamental_phase, output_frequency, rms_percent, walk6


def learn_walk(core, freq: float, tick_us: int, substeps: int, seconds: float = 200.0):
    ffi, lib = core
    cfg = default_config(ffi, lib, 6)
    cfg.tick_us, cfg.substeps = tick_us, substeps
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == lib.CPG_OK
    assert lib.cpg_learn(c) == lib.CPG_OK
    dt = tick_us * 1e-6
    t = np.arange(int(seconds / dt)) * dt
    teach = walk6(t, freq)
    out, mode = run(ffi, lib, c, teach, teacher_off_when_free=True)
    return c, t, teach, out, mode, dt


@pytest.mark.parametrize("freq,tick_us,substeps", [(1.6, 20000, 4), (4.5, 20000, 20)],
                         ids=["1.6Hz-20ms-tick-5ms-step", "4.5Hz-20ms-tick-1ms-step"])
def test_walk_acceptance(core, freq, tick_us, substeps):
    ffi, lib = core
    c, t, teach, out, mode, dt = learn_walk(core, freq, tick_us, substeps)
    assert (mode == 3).any(), "never went free-running"
    i_off = int(np.argmax(mode == 3))
    t_off = t[i_off]
    assert t_off <= 120.0
    w = slice(i_off, i_off + int(round(60 / dt)))
    amp = amplitude(teach)
    rms = rms_percent(out[w], teach[w], amp)
    assert np.all(rms <= 3.0), rms
    # inter-joint phase: fundamental of every joint (least squares at the gait's frequency) in
    # the first and the last 10 s of the free run, relative to joint 0
    f_out = output_frequency(out[w, 0], dt)
    nwin = int(round(10 / dt))
    tw = t[w]
    p_a = fundamental_phase(out[w][:nwin], tw[:nwin], f_out)
    p_b = fundamental_phase(out[w][-nwin:], tw[-nwin:], f_out)
    drift = np.angle(np.exp(1j * ((p_b - p_b[0]) - (p_a - p_a[0]))))
    assert np.max(np.abs(drift)) <= 0.01, drift
    # hand-over: the output's step across the switch equals the teacher's step there
    jerk = np.abs((out[i_off] - out[i_off - 1]) - (teach[i_off] - teach[i_off - 1])) / amp
    assert np.all(jerk <= 0.02), jerk
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.overflow == 0
    png = plot_walk(f"walk6_{freq:g}Hz.png", t[: w.stop], teach[: w.stop], out[: w.stop], i_off, amp, JOINTS, freq)
    print(f"\nplot: {png}", end="")
    print(f"\n{freq} Hz, tick {tick_us} us, {substeps} sub-steps: teacher off at {t_off:.2f} s; "
          f"free-run 60 s RMS % of amplitude {np.array2string(rms, precision=3)}; "
          f"max inter-joint phase drift {np.max(np.abs(drift)):.2e} rad; "
          f"frequency error {f_out / freq - 1:+.2e}; max hand-over jerk {np.max(jerk) * 100:.3f} % of amplitude")


@pytest.mark.parametrize("freq,sigma", [(1.6, 0.005), (4.5, 0.01)])
def test_noisy_teacher(core, freq, sigma):
    """Gaussian noise on every teacher sample (sigma in rad; the joints swing 0.2-0.5 rad): the
    error floor does not block the lock, the K schedule quiets the adaptation, and the free run
    stays within 3 % of the clean gait."""
    ffi, lib = core
    cfg = default_config(ffi, lib, 6)
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = 0.02
    t = np.arange(int(180 / dt)) * dt
    clean = walk6(t, freq)
    noisy = clean + np.random.default_rng(3).normal(0.0, sigma, clean.shape)
    out, mode = run(ffi, lib, c, noisy)
    assert (mode == 3).any()
    i_off = int(np.argmax(mode == 3))
    assert t[i_off] <= 120.0
    w = slice(i_off, i_off + int(60 / dt))
    rms = rms_percent(out[w], clean[w], amplitude(clean))
    assert np.all(rms <= 3.0), rms
    print(f"\nnoisy {freq} Hz teacher (sigma {sigma} rad): off at {t[i_off]:.1f} s, free RMS % vs clean "
          f"{np.array2string(rms, precision=2)}")
