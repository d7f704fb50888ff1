"""Eq. 8 / Eq. 9 least-squares slopes against numpy.polyfit, any spacing and offset."""

from __future__ import annotations

import numpy as np
import pytest

from detection.slope import ls_slope, ls_slope_std, windowed_slopes

from .reference import assert_close_scaled, polyfit_slope, signal


@pytest.mark.parametrize("t0, f0", [(0.0, 0.0), (1e9, 0.0), (1e9, 5e3), (-3e5, -2e4)])
def test_single_window_slope_and_std_match_polyfit(t0, f0):
    rng = np.random.default_rng(1)
    t = t0 + np.sort(rng.uniform(0.0, 0.5, 41))
    f = f0 + 2.5 * (t - t0) + rng.normal(0.0, 0.01, 41)
    coef, residuals, *_ = np.polyfit(t - t.mean(), f - f.mean(), 1, full=True)
    assert ls_slope(t, f) == pytest.approx(coef[0], rel=1e-10)
    dt = t - t.mean()
    expected_std = np.sqrt(residuals[0] / (41 - 2) / np.dot(dt, dt))
    assert ls_slope_std(t, f) == pytest.approx(expected_std, rel=1e-7)


def test_slope_of_exact_line_and_units():
    t = np.array([0.0, 0.01, 0.03, 0.07])  # non-uniform
    f = 1.0 - 0.15 * t  # -0.15 N/s
    assert ls_slope(t, f) == pytest.approx(-0.15, rel=1e-12)
    assert ls_slope_std(t, f) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("kind", ["random", "piecewise"])
@pytest.mark.parametrize("jitter", [0.0, 0.4])
@pytest.mark.parametrize("t0, f0", [(0.0, 0.0), (1e9, 1e4)])
def test_windowed_slopes_match_polyfit_per_window(kind, jitter, t0, f0):
    rng = np.random.default_rng(7)
    n = 400  # > several offline blocks of 128
    t, f = signal(kind, n, rng, t0=t0, f0=f0, dt=0.001, jitter=jitter)
    lengths = [3, 6, 41]
    got = windowed_slopes(t, f, lengths, with_std=True)
    for length, (slope, std) in zip(lengths, got):
        expected = np.full(n, np.nan)
        expected_std = np.full(n, np.nan)
        for i in range(length - 1, n):
            window = slice(i - length + 1, i + 1)
            expected[i] = polyfit_slope(t[window], f[window])
            expected_std[i] = ls_slope_std(t[window], f[window])
        assert_close_scaled(slope, expected, rtol=1e-9)
        assert_close_scaled(std, expected_std, rtol=1e-6)


def test_windowed_slopes_short_inputs_and_errors():
    t = np.arange(4.0)
    (k,) = windowed_slopes(t, 2 * t, [5])
    assert np.isnan(k).all()
    (k,) = windowed_slopes(t, 2 * t, [2])
    assert np.isnan(k[0]) and np.allclose(k[1:], 2.0)
    (k,) = windowed_slopes(np.empty(0), np.empty(0), [3])
    assert k.size == 0
    with pytest.raises(ValueError, match="window lengths"):
        windowed_slopes(t, t, [1])
    with pytest.raises(ValueError, match="equal length"):
        windowed_slopes(t, t[:3], [2])
