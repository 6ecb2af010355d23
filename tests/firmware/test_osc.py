"""The adaptive Matsuoka oscillator: its free frequency against the closed form, and the paper's
figure-2 experiment in the one-oscillator-per-joint layout, configured exactly as
`python -m teachers.learn FILE --layout per-joint` configures it (the command's defaults)."""
from __future__ import annotations

import numpy as np
import pytest

from teachers.firmware import default_config, run, to_q27
from teachers.learn import Controller, LearnOptions
from teachers.make_sine import make_sine
from tests.firmware.plots import plot_figure2
from tests.firmware.walk_teacher import output_frequency

OMEGA_TAU1 = 0.70431  # firmware/core/README.md: free oscillation omega = 0.70431 / tau1 (beta = w = 2.5, tau2 = 2 tau1)


def per_joint_cpg(core, tick_us: int, substeps: int, tau1: float):
    ffi, lib = core
    cfg = default_config(ffi, lib, 1, "per_joint")
    cfg.tick_us, cfg.substeps = tick_us, substeps
    cfg.tau1_q27 = int(to_q27(tau1))
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = int(to_q27(-8.0)), int(to_q27(8.0))  # y itself, unclipped
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == lib.CPG_OK
    assert lib.cpg_learn(c) == lib.CPG_OK
    return c


@pytest.mark.parametrize("tau1", [0.05, 0.1, 0.3, 1.0])
def test_free_frequency_matches_closed_form(core, tau1):
    """No teacher (F = 0): the oscillator runs at its natural frequency. 0.1 ms steps keep the
    Euler shift (O(h), h = dt/tau1 <= 0.002) under 0.2 %."""
    ffi, lib = core
    c = per_joint_cpg(core, 1000, 10, tau1)
    period = 2 * np.pi * tau1 / OMEGA_TAU1
    n = int(round((12 * period + 5 * tau1) / 1e-3))
    out, _ = run(ffi, lib, c, None, n_ticks=n)
    y = out[int(5 * tau1 / 1e-3):, 0]  # past the start-up transient
    omega = 2 * np.pi * output_frequency(y, 1e-3)
    assert omega * tau1 == pytest.approx(OMEGA_TAU1, rel=2e-3)
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.h_q27 == c.h0_q27  # no teacher: the frequency state did not move
    assert st.missed == n


CLI = LearnOptions(layout="per-joint", progress=False)  # the command's defaults: 20 ms tick, 1 ms steps, 120 s
OMEGA_PCT = 0.1  # issue 11: sin(omega t) learned and kept within 0.1 %, omega 2..15 rad/s


def learn_sine_as_the_command_does(core, omega: float, free_s: float = 60.0):
    """sin(omega t) through the per-joint controller the command builds (teachers.learn.Controller
    with its default options), the teacher withheld from the first FREE tick on."""
    ffi, lib = core
    ctl = Controller(ffi, lib, make_sine(omega), CLI, 0)
    dt = CLI.tick_ms / 1000.0
    t = np.arange(int(round((CLI.max_learn_s + free_s) / dt))) * dt
    teach = np.sin(omega * t)
    out, mode = run(ffi, lib, ctl.c, teach[:, None])
    assert (mode == 3).any(), f"sin {omega:g}t: not free within {CLI.max_learn_s:g} s"
    i_free = int(np.argmax(mode == 3))
    assert t[i_free] <= CLI.max_learn_s
    return ctl, t, teach, out[:, 0], mode, i_free


def test_figure2_learns_5_rad_s_and_keeps_it(core):
    """Paper figure 2 with the command's defaults: tau1(0) = 0.3, beta = w = 2.5, u0 = 5, the
    paper's K0 = 0.9, teacher sin 5t. Free within the command's 120 s, frequency kept within
    0.1 % in every 10 s window of the next 60 s (from the output's own crossings)."""
    ffi, lib = core
    ctl, t, teach, y, mode, i_free = learn_sine_as_the_command_does(core, 5.0)
    c = ctl.c
    assert c.cfg.tau1_q27 == int(to_q27(0.3)) and c.cfg.k0_q27 == int(to_q27(0.9))
    assert c.cfg.beta_q27 == c.cfg.w_q27 == int(to_q27(2.5)) and c.cfg.u0_q27 == int(to_q27(5.0))
    assert set(np.unique(mode)) == {1, 2, 3}
    assert np.all(np.diff(mode.astype(int)) >= 0)  # LEARNING -> LOCKED -> FREE, never back
    st = ffi.new("cpg_status_t *")
    lib.cpg_get_status(c, st)
    assert st.k_q27 == 0 and st.teacher_needed == 0
    learned = st.omega_q16 / 65536
    assert abs(learned / 5.0 - 1) < OMEGA_PCT / 100, f"learned {learned} rad/s (started at {OMEGA_TAU1 / 0.3:.3f})"
    tau1 = st.tau1_q27 / 2**27
    assert 0.13 < tau1 < 0.15  # 0.70431 / 5 = 0.141, shifted a little by the Euler step
    dt = t[1] - t[0]
    free = y[i_free:]
    assert len(free) * dt >= 60
    for w in range(6):
        seg = free[int(w * 10 / dt): int((w + 1) * 10 / dt)]
        omega = 2 * np.pi * output_frequency(seg, dt)
        assert abs(omega / 5.0 - 1) < OMEGA_PCT / 100, f"window {w}: {omega} rad/s"
    plot_figure2("figure2.png", t, teach, y, i_free)
    print(f"figure 2: teacher off at {t[i_free]:.1f} s, learned omega {learned:.5f} rad/s, "
          f"free-run omega {2 * np.pi * output_frequency(free[: int(60 / dt)], dt):.5f} rad/s")


@pytest.mark.parametrize("omega", [2.0, 3.0, 4.5, 7.0, 9.0, 12.0, 15.0])
def test_per_joint_learns_2_to_15_rad_s_from_tau1_0_3(core, omega):
    """The paper's layout from the same start (tau1 = 0.3, omega0 ~ 2.35 rad/s) learns sin(omega t)
    within the command's defaults and keeps it within 0.1 % over 30 s of free running. (15 rad/s
    is 6.4 times omega0: with K = 0.3 it stays caught in a 17:3 resonance; firmware/core/README.md.
    The whole range, over teacher phases: `python -m tests.bench bench_figure2`.)"""
    _, t, _, y, _, i_free = learn_sine_as_the_command_does(core, omega, free_s=30.0)
    dt = t[1] - t[0]
    kept = 2 * np.pi * output_frequency(y[i_free + int(2 / dt):], dt)
    assert abs(kept / omega - 1) < OMEGA_PCT / 100, f"sin {omega:g}t: kept {kept:.5f} rad/s"
    print(f"\nsin {omega:g}t: free at {t[i_free]:.1f} s, kept {kept:.5f} rad/s ({100 * (kept / omega - 1):+.4f} %)", end="")


def test_a_coupling_too_weak_to_entrain_claims_no_frequency(core):
    """K0 = 0.001 cannot pull the oscillator (2.35 rad/s) to sin 5t, yet its tau1 is stationary:
    the snap must see that the teacher crossed twice per cycle (no 1:1 lock) and refuse, double K
    and adapt again, never freezing the oscillator's own frequency as the learned one."""
    ffi, lib = core
    cfg = default_config(ffi, lib, 1, "per_joint")
    cfg.k0_q27 = cfg.k_min_q27 = int(to_q27(0.001))
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = cfg.tick_us * 1e-6
    t = np.arange(int(120 / dt)) * dt
    stages, ks = [], []
    for a in range(0, t.size, 25):
        _, mode = run(ffi, lib, c, np.sin(5 * t[a:a + 25])[:, None])
        stages.append(int(c.jstage[0]))
        ks.append(int(c.k_q27[0]))
        assert mode[-1] != 3 and c.teacher_needed == 1
    assert lib.CPG_STAGE_SNAP in stages and lib.CPG_STAGE_TRIM not in stages  # measured, refused
    assert max(ks) == 2 * cfg.k0_q27  # the refusal doubled K


def test_per_joint_layout_learns_each_joints_own_frequency(core):
    """The paper's layout with two joints at different frequencies: each oscillator learns its
    own (status per joint), and both keep it after F = 0."""
    ffi, lib = core
    cfg = default_config(ffi, lib, 2, "per_joint")
    cfg.tick_us, cfg.substeps = 10000, 10
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = 0.01
    t = np.arange(int(120 / dt)) * dt
    _, mode = run(ffi, lib, c, np.stack([np.sin(5 * t), 0.8 * np.sin(3 * t + 1)], axis=1))
    assert mode[-1] == 3
    st = ffi.new("cpg_status_t *")
    for j, want in ((0, 5.0), (1, 3.0)):
        assert lib.cpg_get_joint_status(c, j, st) == 0
        assert abs(st.omega_q16 / 65536 / want - 1) < OMEGA_PCT / 100
        assert st.k_q27 == 0
    assert lib.cpg_get_joint_status(c, 2, st) == lib.CPG_E_JOINTS
    # cpg.h: the per-joint blob uses osc[] only, every pattern entry stays zero
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(c, p) == 0
    assert not any(ffi.buffer(ffi.addressof(p, "pattern"))[:])


def test_crossing_detector_measures_period_and_cycle_mean(core):
    """cpg_osc_cross_update on a sampled sine of a known, non-integer period: the interpolated
    period (in steps) and the cycle mean of the h fed alongside."""
    ffi, lib = core
    fx = ffi.new("fix_ctx_t *")
    x = ffi.new("cpg_osc_cross_t *")
    period = 137.37
    lib.cpg_osc_cross_init(x, int(to_q27(np.sin(-0.3))))
    periods, means = [], []
    for n in range(1, 3000):
        y = np.sin(2 * np.pi * n / period - 0.3)
        h = 0.01 + 0.001 * np.sin(2 * np.pi * n / period)  # cycle mean 0.01
        if lib.cpg_osc_cross_update(x, fx, int(to_q27(y)), int(to_q27(h))) and x.period_q16 > 0:
            periods.append(x.period_q16 / 65536)
            means.append(x.h_mean_q27 / 2**27)
    assert len(periods) >= 19
    assert np.max(np.abs(np.array(periods) - period)) < 0.01  # linear interpolation of a sine
    assert np.max(np.abs(np.array(means) - 0.01)) < 1e-5
