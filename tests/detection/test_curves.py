"""Offline slope-ratio curves (Eq. 10, 11) against the literal per-sample definition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from detection import InvalidSampleError, slope_ratio_curves
from teleop.core.errors import ConfigError

from .reference import assert_close_scaled, reference_curves, signal


def _compare(curves, ref, min_slope):
    assert_close_scaled(curves.k_anew, ref["k_anew"])
    assert_close_scaled(curves.k_ba, ref["k_ba"])
    # the ratio is only meaningful (and only used) where |K_ba| >= A
    usable = np.abs(np.nan_to_num(ref["k_ba"])) >= max(min_slope, 1e-12)
    assert_close_scaled(curves.kr[usable], ref["kr"][usable])
    np.testing.assert_array_equal(curves.blanked, ref["blanked"])
    assert_close_scaled(curves.kr_opt, ref["kr_opt"], scale=1.0)


@pytest.mark.parametrize("kind", ["random", "piecewise", "approach"])
@pytest.mark.parametrize("jitter", [0.0, 0.4])
@pytest.mark.parametrize("a, b", [(5, 40), (2, 2), (20, 5)])
def test_curves_match_brute_force_reference(kind, jitter, a, b):
    rng = np.random.default_rng(11)
    t, f = signal(kind, 300, rng, jitter=jitter)
    curves = slope_ratio_curves(t, f, a, b, 0.1)
    _compare(curves, reference_curves(t, f, a, b, 0.1), 0.1)


def test_curves_match_reference_at_unix_time_with_force_offset():
    rng = np.random.default_rng(3)
    t, f = signal("approach", 500, rng, t0=1.7e9, f0=-2.5e3, dt=0.001, jitter=0.3)
    curves = slope_ratio_curves(t, f, 5, 40, 0.1)
    _compare(curves, reference_curves(t, f, 5, 40, 0.1), 0.1)


def test_not_ready_samples():
    t = np.arange(60) * 0.01
    curves = slope_ratio_curves(t, -0.5 * t, 5, 40, 0.1)
    assert np.isnan(curves.k_anew[:5]).all() and not np.isnan(curves.k_anew[5:]).any()
    assert np.isnan(curves.k_ba[:45]).all() and not np.isnan(curves.k_ba[45:]).any()
    assert np.isnan(curves.kr[:45]).all()
    assert (curves.kr_opt[:45] == 0).all() and not curves.blanked[:45].any()
    np.testing.assert_allclose(curves.kr[45:], 1.0, rtol=1e-9)  # a straight line: ratio 1


def test_blanking_span_is_b_samples_and_restarts_while_flat():
    # flat (|K_ba| < A) for a long time, then a clean slope
    a, b = 3, 10
    t = np.arange(200) * 0.01
    f = np.where(t < 1.0, 1.0, 1.0 - 0.5 * (t - 1.0))
    curves = slope_ratio_curves(t, f, a, b, 0.1)
    ref = reference_curves(t, f, a, b, 0.1)
    np.testing.assert_array_equal(curves.blanked, ref["blanked"])
    # first ready sample is flat: spans start at a+b, a+2b, … while K_ba stays below A
    starts = [i for i in range(a + b, 200) if curves.blanked[i] and (i == a + b or not curves.blanked[i - 1]
                                                                       or (i - (a + b)) % b == 0)]
    assert starts[0] == a + b
    assert curves.blanked[a + b : a + 2 * b].all()
    assert (curves.kr_opt[curves.blanked] == 0).all()
    # long after the knee both windows see the same slope: ratio 1, not blanked
    assert not curves.blanked[-1] and curves.kr_opt[-1] == pytest.approx(1.0, rel=1e-9)


def test_a_blanking_span_hides_a_steep_rise_even_when_k_ba_recovers():
    # K_ba < A at one sample starts a span of b samples that hides what follows
    a, b = 2, 5
    t = np.arange(40) * 0.1
    f = -0.5 * t
    f[20:] = f[20] - 0.0 * (t[20:] - t[20])  # flat from sample 20
    f[26:] = f[26] - 5.0 * (t[26:] - t[26])  # then steep
    curves = slope_ratio_curves(t, f, a, b, 0.1)
    ref = reference_curves(t, f, a, b, 0.1)
    np.testing.assert_array_equal(curves.blanked, ref["blanked"])
    np.testing.assert_allclose(curves.kr_opt, ref["kr_opt"], rtol=1e-9, atol=1e-9)
    first = int(np.argmax(curves.blanked))
    assert curves.blanked[first : first + b].all()
    # the raw ratio explodes on the steep part over a flat older window; KR_opt stays 0
    steep = np.flatnonzero(np.abs(np.nan_to_num(curves.kr)) > 100)
    assert steep.size and (curves.kr_opt[steep] == 0).all() and curves.blanked[steep].all()


def test_sign_rule_zeroes_opposite_slopes_and_min_slope_zero_blanks_only_exact_zero():
    t = np.arange(100) * 0.01
    f = np.concatenate([-1.0 * t[:60], -1.0 * t[59] + 2.0 * (t[60:] - t[59])])  # falls, then rises
    curves = slope_ratio_curves(t, f, 5, 20, 0.1)
    opposite = (curves.k_anew * curves.k_ba < 0) & ~curves.blanked
    assert opposite.any()  # e.g. sample 64: older window falling, newest rising
    assert (curves.kr_opt[opposite] == 0).all() and (curves.kr[opposite] < 0).all()
    # A = 0: a perfectly flat older window (K_ba == 0) is still blanked, never divided by
    flat = slope_ratio_curves(t, np.ones_like(t), 5, 20, 0.0)
    assert flat.blanked[25:].all() and (flat.kr_opt == 0).all()
    assert np.isnan(flat.kr[25:]).all()  # 0 / 0


def test_detection_curve_unoptimized_is_kr_with_nan_as_zero():
    t = np.arange(80) * 0.01
    curves = slope_ratio_curves(t, -t, 5, 20, 0.1)
    raw = curves.detection_curve(optimized=False)
    assert (raw[:25] == 0).all()
    np.testing.assert_array_equal(raw[25:], curves.kr[25:])
    assert curves.detection_curve() is curves.kr_opt


@pytest.mark.parametrize(
    "t, f, match",
    [
        ([0.0, 0.1, 0.1, 0.3], [1, 2, 3, 4], "sample 2: time"),
        ([0.0, 0.2, 0.1, 0.3], [1, 2, 3, 4], "sample 2: time"),
        ([0.0, 0.1, 0.2, 0.3], [1, np.nan, 3, 4], "sample 1: force_n"),
        ([0.0, np.inf, 0.2, 0.3], [1, 2, 3, 4], "sample 1: t_s"),
        ([0.0, 0.1], [1.0], "equal length"),
    ],
)
def test_invalid_records_raise(t, f, match):
    with pytest.raises(InvalidSampleError, match=match):
        slope_ratio_curves(np.array(t), np.array(f), 2, 2, 0.1)


def test_bad_parameters_raise_config_error():
    t = np.arange(10.0)
    with pytest.raises(ConfigError, match="a = 1"):
        slope_ratio_curves(t, t, 1, 5)
    with pytest.raises(ConfigError, match="min_slope_n_s"):
        slope_ratio_curves(t, t, 5, 5, -0.1)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(["random", "piecewise", "approach"]),
    shift=st.floats(-1e9, 1e9),
    offset=st.floats(-1e4, 1e4),
    a=st.integers(2, 12),
    b=st.integers(2, 45),
    jitter=st.sampled_from([0.0, 0.3]),
)
def test_invariant_to_time_shift_and_force_offset(seed, kind, shift, offset, a, b, jitter):
    rng = np.random.default_rng(seed)
    t, f = signal(kind, 200, rng, jitter=jitter)
    base = slope_ratio_curves(t, f, a, b, 0.1)
    moved = slope_ratio_curves(t + shift, f + offset, a, b, 0.1)
    # a shift by ~1e9 s rounds each time to ~1e-7 s: compare with the shift's own rounding
    t_moved = (t + shift) - shift
    rounding = float(np.max(np.abs(t_moved - t))) / 0.01
    tol = max(1e-9, 50 * rounding)
    k_scale = float(np.nanmedian(np.abs(base.k_ba)))
    # decisions right at the edge of Eq. 11's cases could legitimately flip
    margin = np.abs(np.abs(np.nan_to_num(base.k_ba, nan=1.0)) - 0.1) > 1e3 * tol * k_scale
    sign_margin = np.abs(np.nan_to_num(base.k_anew, nan=1.0)) > 1e3 * tol * k_scale
    assume(margin.all() and sign_margin.all())
    assert_close_scaled(moved.k_anew, base.k_anew, rtol=tol)
    assert_close_scaled(moved.k_ba, base.k_ba, rtol=tol)
    np.testing.assert_array_equal(moved.blanked, base.blanked)
    assert_close_scaled(moved.kr_opt, base.kr_opt, rtol=tol * 1e3, scale=1.0)
