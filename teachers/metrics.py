"""Figures of merit of a reproduced trajectory: RMS error in % of amplitude, and phase drift.

Amplitude of a joint: half its peak-to-peak range in the teacher. Phase: a least-squares fit of
offset + 3 harmonics of the teacher's frequency over consecutive windows of whole periods; the
phase of the fitted fundamental, output minus teacher, is the joint's lag in that window. A fit
rather than a DFT so windows need not hold a whole number of samples (a 20 ms tick samples a
0.625 s period 31.25 times).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


# A joint whose teacher moves less than this (half peak-to-peak, rad) is held, not moving: its error
# is reported in rad, and it has no phase.
MIN_AMPLITUDE_RAD = 1e-3


def amplitude(q_teacher: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Half the peak-to-peak range of each column (rad)."""
    q = np.asarray(q_teacher, dtype=np.float64)
    return (q.max(axis=0) - q.min(axis=0)) / 2.0


def rms_percent(out: npt.ArrayLike, ref: npt.ArrayLike, amp: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Per-column RMS of (out - ref) as a percentage of amp."""
    e = np.asarray(out, dtype=np.float64) - np.asarray(ref, dtype=np.float64)
    return 100.0 * np.sqrt(np.mean(e * e, axis=0)) / np.asarray(amp, dtype=np.float64)


def fundamental_phase(t: npt.ArrayLike, x: npt.ArrayLike, omega: float, n_harmonics: int = 3) -> npt.NDArray[np.float64]:
    """Phase phi (rad) of the fundamental of each column of x, x ~ c + A cos(omega t + phi) + ..."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    cols = [np.ones_like(t)]
    for h in range(1, n_harmonics + 1):
        cols += [np.cos(h * omega * t), np.sin(h * omega * t)]
    basis = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    a, b = coef[1], coef[2]  # a cos + b sin = A cos(wt + phi) with phi = atan2(-b, a)
    return np.arctan2(-b, a)


@dataclass(frozen=True)
class PhaseDrift:
    window_t: npt.NDArray[np.float64]  # window start times, s
    lag: npt.NDArray[np.float64]  # (windows x joints) output phase minus teacher phase, unwrapped, rad
    between_joints_rad: float  # max change of any joint's lag relative to the reference joint
    vs_teacher_rad: float  # change of the reference joint's lag, last window minus first


def phase_drift(t: npt.ArrayLike, out: npt.ArrayLike, ref: npt.ArrayLike, period: float,
                window_periods: int = 4, ref_joint: int = 0) -> PhaseDrift:
    """Lag of every joint behind its teacher over consecutive windows of `window_periods` periods."""
    t = np.asarray(t, dtype=np.float64)
    out = np.asarray(out, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    omega = 2.0 * np.pi / period
    win = window_periods * period
    starts = np.arange(t[0], t[-1] - win + 1e-9, win)
    if starts.size < 2:
        raise ValueError(f"phase_drift: {t[-1] - t[0]:.3g} s holds fewer than two windows of {win:.3g} s")
    lags = []
    for s in starts:
        sel = (t >= s) & (t < s + win)
        lags.append(fundamental_phase(t[sel], out[sel], omega) - fundamental_phase(t[sel], ref[sel], omega))
    lag = np.unwrap(np.asarray(lags), axis=0)
    rel = lag - lag[:, [ref_joint]]
    between = float(np.max(np.abs(rel - rel[0]))) if lag.shape[1] > 1 else 0.0
    vs_teacher = float(lag[-1, ref_joint] - lag[0, ref_joint])
    return PhaseDrift(window_t=starts, lag=lag, between_joints_rad=between, vs_teacher_rad=vs_teacher)


def upward_crossings(t: npt.ArrayLike, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Instants (s) where x - mean(x) crosses zero upwards, linearly interpolated between samples."""
    ta = np.asarray(t, dtype=np.float64)
    xa = np.asarray(x, dtype=np.float64)
    xa = xa - xa.mean()
    i = np.flatnonzero((xa[:-1] < 0.0) & (xa[1:] >= 0.0))
    return ta[i] + (-xa[i]) / (xa[i + 1] - xa[i]) * (ta[i + 1] - ta[i])


def window_omegas(t: npt.ArrayLike, x: npt.ArrayLike, period: float, window_periods: int = 4) -> npt.NDArray[np.float64]:
    """Angular frequency (rad/s) of x in consecutive windows of `window_periods` nominal periods:
    whole cycles between the window's first and last upward crossing over the time they span."""
    t = np.asarray(t, dtype=np.float64)
    tc = upward_crossings(t, x)
    win = window_periods * period
    out = []
    for s in np.arange(t[0], t[-1] - win + 1e-9, win):
        c = tc[(tc >= s) & (tc < s + win)]
        if c.size >= 2:
            out.append(2.0 * np.pi * (c.size - 1) / (c[-1] - c[0]))
    return np.asarray(out)
