"""Figures of merit against closed forms, and the plots against synthetic runs."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from teachers.make_synthetic import make_teacher
from teachers.metrics import amplitude, fundamental_phase, phase_drift, rms_percent
from teachers.playback import LoopedTeacher
from teachers.plots import normalised, plot_fig2, plot_fig3, running_rms
from teachers.trace import LearnTrace


def test_amplitude_and_rms_closed_form() -> None:
    t = np.linspace(0, 10, 5001)
    ref = np.stack([0.4 + 0.25 * np.sin(2 * np.pi * t), -0.8 + 0.1 * np.cos(2 * np.pi * t)], axis=1)
    np.testing.assert_allclose(amplitude(ref), [0.25, 0.1], rtol=1e-6)
    out = ref + np.array([0.005, 0.0])  # a constant 5 mrad error on joint 0
    out[:, 1] += 0.002 * np.sin(2 * np.pi * 3 * t)  # RMS of a sine = A / sqrt 2
    np.testing.assert_allclose(rms_percent(out, ref, amplitude(ref)), [2.0, 100 * 0.002 / np.sqrt(2) / 0.1], rtol=1e-3)


def test_fundamental_phase_of_a_known_shape() -> None:
    t = np.arange(0, 3.125, 0.02)  # 5 periods of 0.625 s, 31.25 samples each
    w = 2 * np.pi / 0.625
    x = 0.3 + 0.2 * np.cos(w * t + 0.7) + 0.05 * np.cos(2 * w * t - 1) + 0.01 * np.cos(3 * w * t)
    assert fundamental_phase(t, x, w)[0] == pytest.approx(0.7, abs=1e-9)


def test_phase_drift_closed_form() -> None:
    """Output at a frequency 0.1 % too high: the lag grows by w * 0.001 * T over T seconds; a joint
    whose phase is also pushed by 0.02 rad/s drifts apart from the others by that much."""
    p, dt = 0.625, 0.02
    t = 100 + np.arange(0, 60, dt)
    w = 2 * np.pi / p
    ref = np.stack([np.cos(w * t), 0.5 * np.cos(w * t + 2) + 0.1 * np.cos(2 * w * t)], axis=1)
    tf = t * 1.001
    out = np.stack([np.cos(w * tf), 0.5 * np.cos(w * tf + 2 + 0.02 * (t - t[0])) + 0.1 * np.cos(2 * w * tf)], axis=1)
    d = phase_drift(t, out, ref, p, window_periods=4)
    span = d.window_t[-1] - d.window_t[0]
    assert d.vs_teacher_rad == pytest.approx(w * 0.001 * span, rel=1e-3)
    assert d.between_joints_rad == pytest.approx(0.02 * span, rel=2e-2)
    same = phase_drift(t, np.stack([np.cos(w * tf), 0.5 * np.cos(w * tf + 2)], axis=1), ref, p)
    assert same.between_joints_rad < 1e-3


def test_looped_teacher_is_seamless() -> None:
    tch = make_teacher(duration=3.1, dt=0.005)  # 4.96 periods: the loop uses 4 whole ones
    loop = LoopedTeacher(tch)
    assert loop.n_loop_periods == 4 and loop.loop_s == pytest.approx(2.5)
    tt = np.arange(0, 12, 0.02)
    q = loop.at(tt)
    # the generator's formula evaluated directly (no looping) at the same instants
    direct = make_teacher(duration=12.02, dt=0.005).q[::4][: tt.size]
    np.testing.assert_allclose(q, direct, atol=2e-4)  # linear interpolation only at the seam
    steps = np.abs(np.diff(q, axis=0)).max(axis=0)
    assert np.all(steps < 0.12)  # no jump at the seams (max speed 5 rad/s * 0.02 s = 0.1)


def test_running_rms_and_normalised() -> None:
    e = np.array([3.0, 4.0, 0.0, 0.0])
    np.testing.assert_allclose(running_rms(e, 2), [3.0, np.sqrt(12.5), np.sqrt(8.0), 0.0])
    np.testing.assert_allclose(normalised(np.array([1.0, 3.0, 2.0])), [-1.0, 1.0, 0.0])


def fake_trace() -> LearnTrace:
    """A run as the controller would record it: frequency converging, error falling, F = 0 at 40 s."""
    tch = make_teacher(duration=10)
    dt = 0.02
    t = np.arange(0, 70, dt)
    teach = LoopedTeacher(tch).at(t)
    w = 2 * np.pi / tch.period
    omega = w * (1 + 0.3 * np.exp(-t / 8))
    phase = np.cumsum(omega) * dt
    err = 0.5 * np.exp(-t / 6) + 0.01
    out = teach + (err[:, None] * 0.2) * np.sin(3 * t)[:, None]
    mode = np.where(t < 30, 1, np.where(t < 40, 2, 3)).astype(np.int8)
    return LearnTrace(
        joints=tch.joints, period=tch.period, t=t, teach=teach, out=out, gen_y=np.maximum(np.sin(phase), -0.4) * 3,
        mode=mode, stage=mode.copy(), omega=np.where(t > 1, omega, np.nan), k=np.where(t < 30, 0.3, 0.3 * 0.5 ** ((t - 30) / 2)),
        err=err, rhythm_joint=0, t_locked=30.0, t_off=40.0,
    )


def test_plots_are_valid_png(tmp_path: Path) -> None:
    tr = fake_trace()
    f2, f3 = tmp_path / "fig2.png", tmp_path / "fig3.png"
    f2.write_bytes(b"old")  # replaced atomically
    plot_fig2(tr, f2)
    plot_fig3(tr, f3, rms_pct=np.arange(6.0))
    for f, min_size in ((f2, (900, 900)), (f3, (900, 600))):
        with Image.open(f) as im:
            im.verify()
        with Image.open(f) as im:
            assert im.format == "PNG" and im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
            # not blank: plenty of distinct colours (lines, shading, text)
            assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig2.png", "fig3.png"]


def test_fig3_needs_free_running(tmp_path: Path) -> None:
    tr = fake_trace()
    tr.t_off = None
    with pytest.raises(ValueError, match="no free-running part"):
        plot_fig3(tr, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_looped_teacher_replays_samples_exactly() -> None:
    tch = make_teacher(duration=20, dt=0.005)
    loop = LoopedTeacher(tch)
    k = np.arange(20000)
    q = loop.at(k * 0.02)  # 400 s: 20 loops; every tick falls on a row
    assert np.array_equal(q, tch.q[(4 * k) % 4000])
