"""The autocorrelation period estimator against signals of known period."""
from __future__ import annotations

import numpy as np
import pytest

from teachers.period import estimate_period, window_correlation


def walkish(period: float, dt: float, n_periods: float, phase: float = 0.3) -> np.ndarray:
    t = np.arange(int(round(n_periods * period / dt))) * dt
    w = 2 * np.pi / period
    return np.stack([0.4 + 0.25 * np.cos(w * t + phase) + 0.04 * np.cos(2 * w * t),
                     -0.8 + 0.3 * np.cos(w * t - 2.0) + 0.1 * np.cos(2 * w * t + 0.5) + 0.02 * np.cos(3 * w * t)], axis=1)


@pytest.mark.parametrize("period,dt,n_periods,rel", [
    (0.625, 0.005, 32, 1e-5),   # the synthetic teacher
    (0.7231, 0.005, 10, 1e-4),  # not a whole number of samples per period
    (0.7231, 0.02, 2.0, 2e-3),  # the shortest file allowed, 36 samples per period
    (0.222, 0.002, 6.5, 1e-4),  # a fast 4.5 Hz gait, fractional number of periods
    (2.0, 0.01, 3, 1e-3),
])
def test_known_periods(period: float, dt: float, n_periods: float, rel: float) -> None:
    est = estimate_period(walkish(period, dt, n_periods), dt)
    assert est is not None
    assert est.period == pytest.approx(period, rel=rel)
    assert est.strength > 0.99


def test_strong_second_harmonic_is_not_taken_for_the_period() -> None:
    dt, p = 0.005, 0.8
    t = np.arange(2000) * dt
    w = 2 * np.pi / p
    x = 0.3 * np.cos(w * t) + 1.0 * np.cos(2 * w * t + 1.0)  # r(P/2) is about 0.83 here
    est = estimate_period(x, dt)
    assert est is not None and est.period == pytest.approx(p, rel=1e-4)


def test_noise_tolerated_and_noise_alone_rejected() -> None:
    rng = np.random.default_rng(11)
    x = walkish(0.625, 0.005, 20)
    est = estimate_period(x + rng.normal(0, 0.03, x.shape), 0.005)
    assert est is not None and est.period == pytest.approx(0.625, rel=1e-3)
    assert estimate_period(rng.normal(0, 1, (3000, 6)), 0.005) is None


def test_trend_without_repetition_rejected() -> None:
    t = np.arange(1000) * 0.01
    assert estimate_period(np.stack([0.1 * t, 0.01 * t ** 2], axis=1), 0.01) is None


def test_constant_and_tiny_inputs() -> None:
    assert estimate_period(np.full((500, 2), 0.3), 0.01) is None
    assert estimate_period(np.zeros((5, 1)), 0.01) is None
    assert np.all(window_correlation(np.full((50, 1), 2.0), 20) == 0)


def test_correlation_of_a_pure_sine_is_its_cosine() -> None:
    """For a sine over whole periods the normalised window correlation is cos(w k dt)."""
    dt, p = 0.01, 0.5
    t = np.arange(400) * dt
    r = window_correlation(np.sin(2 * np.pi * t / p), 150)  # window 250 samples = 5 periods
    k = np.arange(151)
    np.testing.assert_allclose(r, np.cos(2 * np.pi * k * dt / p), atol=2e-2)
    assert r[50] == pytest.approx(1.0, abs=1e-9)
