"""A walking-like six-joint teacher made here with numpy (independent of teachers/): hip, knee,
ankle of the left leg, then of the right leg half a period behind; each an offset plus three
harmonics. Also the figures the acceptance criteria are stated in."""
from __future__ import annotations

import numpy as np

JOINTS = ("llj3", "llj4", "llj5", "rlj3", "rlj4", "rlj5")  # hip, knee, ankle pitch (SimSpark names)
# (offset, amplitudes of harmonics 1..3, phases) per joint of one leg, rad
SHAPE = (
    (-0.35, (0.35, 0.08, 0.03), (0.0, 0.5, 1.0)),   # hip pitch
    (0.60, (0.40, 0.15, 0.05), (1.2, 2.0, 0.3)),    # knee
    (-0.30, (0.20, 0.07, 0.03), (2.5, 0.7, 1.9)),   # ankle pitch
)


def walk6(t: np.ndarray, freq_hz: float) -> np.ndarray:
    """Teacher angles (len(t), 6) in rad at times t (s)."""
    ph = 2.0 * np.pi * freq_hz * np.asarray(t, dtype=np.float64)
    cols = []
    for leg in (0, 1):
        p = ph - np.pi * leg  # right leg half a period behind
        for off, amps, phases in SHAPE:
            cols.append(off + sum(a * np.cos((k + 1) * p + q) for k, (a, q) in enumerate(zip(amps, phases))))
    return np.stack(cols, axis=1)


def amplitude(teach: np.ndarray) -> np.ndarray:
    """Per-joint amplitude: half the peak-to-peak swing."""
    return (teach.max(axis=0) - teach.min(axis=0)) / 2.0


def rms_percent(out: np.ndarray, teach: np.ndarray, amp: np.ndarray) -> np.ndarray:
    return 100.0 * np.sqrt(np.mean((out - teach) ** 2, axis=0)) / amp


def fundamental_phase(y: np.ndarray, t: np.ndarray, freq_hz: float, n_harm: int = 6) -> np.ndarray:
    """Phase of each column's fundamental by least squares on offset + n_harm harmonics at freq_hz
    (robust to the window not holding whole cycles)."""
    w = 2.0 * np.pi * freq_hz * t
    basis = [np.ones_like(t)]
    for k in range(1, n_harm + 1):
        basis += [np.cos(k * w), np.sin(k * w)]
    B = np.stack(basis, axis=1)
    coef, *_ = np.linalg.lstsq(B, y, rcond=None)
    return np.arctan2(-coef[2], coef[1])  # y ~ A cos(w + phi)


def output_frequency(y: np.ndarray, dt: float) -> float:
    """Mean frequency (Hz) from interpolated upward crossings of y - mean(y)."""
    y = y - y.mean()
    i = np.where((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = (i + (-y[i]) / (y[i + 1] - y[i])) * dt
    return float((len(tc) - 1) / (tc[-1] - tc[0]))
