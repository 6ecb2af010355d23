"""Estimate the period of a multi-joint trajectory from its autocorrelation.

All joints vote together: the de-meaned joint signals' correlations are summed, so a joint moves
the estimate in proportion to its variance and a constant joint does not move it at all. The
correlation at lag k compares a fixed window, the first W = n - kmax samples, with the same window
shifted by k, normalised by both windows' energies (as in pitch detectors such as YIN: a fixed
window keeps the peak symmetric, so a parabola finds it to a small fraction of a sample). A
perfectly periodic signal scores 1.0 at a lag of one period.

Search: a zero-mean periodic signal's correlation averages to about zero over one period, so it
falls below zero before the first period; the first local maximum after that point that reaches
90 % of the highest one is the period (the highest alone would often be 2 or 3 periods). The peak
is refined by a least-squares parabola over +-1/32 of a period around it, then re-measured at the
largest multiple of the period inside the searched lags, which divides the remaining error by
that multiple.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

# A lag must correlate at least this well (1 = perfectly periodic) to count as a period.
MIN_PEAK = 0.5
# Largest lag searched, as a fraction of the record: with exactly 2 periods of data the window is
# then 0.8 periods long and a lag of one period is still an interior point.
MAX_LAG_FRACTION = 0.6


@dataclass(frozen=True)
class PeriodEstimate:
    period: float  # s
    strength: float  # normalised correlation at the period, <= 1


def window_correlation(q: npt.ArrayLike, kmax: int) -> npt.NDArray[np.float64]:
    """rho[k], k = 0..kmax: normalised correlation of the first n - kmax samples of the de-meaned
    columns of q (n x m) with the same window shifted by k. All zeros if every column is constant."""
    x = np.asarray(q, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    n = x.shape[0]
    w = n - kmax
    if kmax < 1 or w < 1:
        return np.zeros(max(kmax + 1, 0))
    x = x - x.mean(axis=0)
    size = 1 << int(np.ceil(np.log2(n + w)))
    # sum_i x[i] x[i + k] over i < w, for every column, by FFT; summed over the columns one column
    # at a time (all columns at once held two complex (size, m) arrays: 0.2 GB for 22 joints x 2e5)
    spec = np.zeros(size // 2 + 1, dtype=np.complex128)
    for j in range(x.shape[1]):
        spec += np.conj(np.fft.rfft(x[:w, j], n=size)) * np.fft.rfft(x[:, j], n=size)
    cross = np.fft.irfft(spec, n=size)[: kmax + 1]
    sq = np.sum(x * x, axis=1)
    csum = np.concatenate(([0.0], np.cumsum(sq)))
    e0 = csum[w]
    ek = csum[w : w + kmax + 1] - csum[: kmax + 1]
    denom = np.sqrt(e0 * ek)
    total = float(csum[-1])
    if total <= 1e-24 * n:
        return np.zeros(kmax + 1)
    tiny = 1e-12 * total
    return np.where(denom > tiny, cross / np.maximum(denom, tiny), 0.0)


def _fit_peak(r: npt.NDArray[np.float64], k: int, half: int) -> tuple[float, float]:
    """Sub-sample position and height of the peak at sample k: least-squares parabola through
    r[k-half..k+half] (a wide fit averages the estimate noise of single lags; near its top a
    correlation peak is close to a parabola). Falls back to k if the fit is not a maximum there."""
    lo, hi = max(0, k - half), min(len(r) - 1, k + half)
    if hi - lo < 2:
        return float(k), float(r[k])
    x = np.arange(lo, hi + 1, dtype=np.float64) - k
    a, b, c = np.polyfit(x, r[lo : hi + 1], 2)
    if a >= 0.0:
        return float(k), float(r[k])
    shift = -b / (2.0 * a)
    if abs(shift) > max(1.0, 0.5 * half):
        return float(k), float(r[k])
    return k + shift, float(c - b * b / (4.0 * a))


def _local_max_near(r: npt.NDArray[np.float64], centre: float, half_width: int) -> int | None:
    lo = max(1, int(np.floor(centre)) - half_width)
    hi = min(len(r) - 2, int(np.ceil(centre)) + half_width)
    if hi < lo:
        return None
    k = lo + int(np.argmax(r[lo : hi + 1]))
    if k in (lo, hi) and not (r[k] >= r[k - 1] and r[k] >= r[k + 1]):
        return None
    return k


def estimate_period(q: npt.ArrayLike, dt: float) -> PeriodEstimate | None:
    """The period (s) of uniformly sampled q (n x m, step dt), or None when none is detectable."""
    n = np.asarray(q).shape[0]
    kmax = int(MAX_LAG_FRACTION * n)
    if kmax < 4:
        return None
    r = window_correlation(q, kmax)
    if r[0] == 0.0:
        return None
    below = np.nonzero(r[1:] < 0.0)[0]
    if below.size == 0:
        return None
    k0 = int(below[0]) + 1
    inner = np.arange(k0, kmax)  # interior points: k - 1 and k + 1 exist
    if inner.size == 0:
        return None
    is_peak = (r[inner] >= r[inner - 1]) & (r[inner] > r[inner + 1])
    peaks = inner[is_peak]
    if peaks.size == 0:
        return None
    best = float(np.max(r[k0:]))
    good = peaks[r[peaks] >= max(MIN_PEAK, 0.9 * best)]
    if good.size == 0:
        return None
    k1 = int(good[0])
    lag, height = _fit_peak(r, k1, half=max(1, k1 // 32))
    mult = int((kmax - 1) // lag)
    if mult >= 2:
        km = _local_max_near(r, mult * lag, half_width=max(2, int(0.1 * lag)))
        if km is not None and r[km] >= MIN_PEAK:
            lag = _fit_peak(r, km, half=max(1, int(lag) // 32))[0] / mult
    return PeriodEstimate(period=lag * dt, strength=height)
