"""Peaks above 5, Table 5's NIP/MIP/VTP, DI (Eq. 12) and the collision-time estimate."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection.paper_metrics import (
    estimate_collision_time,
    find_peaks_above,
    find_troughs_above,
    fit_two_segments,
    instability_degree,
    interference_peaks,
    target_window,
)


def test_peaks_only_above_level_plateaus_once_edges_never():
    x = np.array([9.0, 0, 4.9, 0, 6, 6, 6, 0, 5.0, 0, 7, 3, 8, np.nan, 12])
    # 9 at the edge and 12 at the edge are not peaks; 5.0 is not > 5
    np.testing.assert_array_equal(find_peaks_above(x), [5, 10, 12])
    np.testing.assert_array_equal(find_peaks_above(x, level=0.0), [2, 5, 8, 10, 12])
    assert find_peaks_above(np.zeros(2)).size == 0


def test_troughs_above_level():
    x = np.array([0.0, 20, 8, 30, 4, 25, 0])
    np.testing.assert_array_equal(find_troughs_above(x), [2])  # 4 is not > 5


def test_di_single_peak_is_one_and_eq12_otherwise():
    single = np.array([0.0, 2, 8, 15, 8, 2, 0])
    assert instability_degree(single) == 1.0
    wavy = np.array([0.0, 20, 8, 30, 4, 25, 0])
    # peaks 20, 30, 25; troughs > 5: 8 (4 is ignored) -> (75 - 8) / 30
    assert instability_degree(wavy) == pytest.approx((20 + 30 + 25 - 8) / 30)
    assert instability_degree(np.array([0.0, 3, 0])) is None


def _curve_with(peaks: dict[int, float], n: int = 200) -> np.ndarray:
    x = np.zeros(n)
    for i, v in peaks.items():
        x[i - 1], x[i], x[i + 1] = v / 2, v, v / 2
    return x


def test_target_and_interference_peaks():
    t = np.arange(200) * 0.01
    a, b = 5, 40
    # collision at 1.0 s = sample 100: target window [95, 145]
    assert target_window(t, 1.0, a, b) == (95, 145)
    x = _curve_with({30: 60.0, 60: 6.1, 92: 5.5, 105: 40.0, 120: 80.0, 170: 90.0})
    s = interference_peaks(t, x, 1.0, a, b)
    assert s.target_index == 120 and s.vtp == 80.0  # highest peak inside the window
    # 105 is a separate excursion before the target's: interference too
    assert s.nip == 4 and s.mip == 60.0 and s.interference_indices == (30, 60, 92, 105)
    # a peak after the window (170) is neither target nor interference


def test_flank_peaks_of_the_target_excursion_are_not_interference():
    t = np.arange(200) * 0.01
    x = np.zeros(200)
    x[100:110] = [6, 12, 9, 20, 30, 45, 30, 12, 6, 2]  # one excursion above 5, ripple on its flank
    s = interference_peaks(t, x, 1.0, 5, 40)
    assert s.target_index == 105 and s.vtp == 45.0
    assert s.nip == 0 and s.mip == 0.0
    assert instability_degree(x) == pytest.approx((12 + 45 - 9) / 45)


def test_no_target_peak():
    t = np.arange(200) * 0.01
    x = _curve_with({30: 60.0})
    s = interference_peaks(t, x, 1.0, 5, 40)
    assert s.vtp is None and s.target_index is None and s.nip == 1 and s.mip == 60.0


def test_two_segment_fit_recovers_an_exact_knee():
    t = np.sort(np.random.default_rng(4).uniform(0.0, 5.0, 300))
    f = 3.0 - 0.2 * t - 6.0 * np.maximum(0.0, t - 3.217)
    fit = fit_two_segments(t, f)
    assert fit.t_break_s == pytest.approx(3.217, abs=1e-6)
    assert fit.slope_before_n_s == pytest.approx(-0.2, abs=1e-6)
    assert fit.slope_after_n_s == pytest.approx(-6.2, abs=1e-6)
    assert fit.rms_residual_n == pytest.approx(0.0, abs=1e-6)
    assert estimate_collision_time(t, f) == pytest.approx(3.217, abs=1e-6)


def test_two_segment_fit_is_shift_invariant_and_needs_six_samples():
    t = np.arange(100) * 0.01
    f = 1.0 - 0.1 * t - 5.0 * np.maximum(0.0, t - 0.613)
    assert estimate_collision_time(t + 1e9, f + 1e3) - 1e9 == pytest.approx(0.613, abs=1e-5)
    with pytest.raises(ValueError, match="at least 6"):
        fit_two_segments(t[:5], f[:5])


@pytest.mark.parametrize("knee_s", [0.0075, 50.0, 99.985])
def test_knee_near_either_end_of_a_long_record(knee_s):
    # 100 000 samples; a knee a few samples from an end must still be found
    t = np.arange(100_000) * 1e-3
    f = 2.0 - 0.2 * t - 8.0 * np.maximum(0.0, t - knee_s) + np.random.default_rng(2).normal(0.0, 0.002, t.size)
    assert estimate_collision_time(t, f) == pytest.approx(knee_s, abs=1.5e-3)


def test_estimate_on_the_noisy_example_is_within_two_samples():
    from detection.example import EXAMPLE_CONTACT_TIME_S, example_path
    from detection.io import load_force_curve

    curve = load_force_curve(example_path())
    estimate = estimate_collision_time(curve.t_s, curve.force_n)
    assert abs(estimate - EXAMPLE_CONTACT_TIME_S) <= 0.02


def _clamped_reduction(contact_s: float, approach_n_s: float, contact_n_s: float, stop_after_s: float,
                       sign: float, noise_n: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A demo-like recording at 100 Hz: rest, a push through tissue from 1 s, bone contact, a clamp that
    stops the push ``stop_after_s`` later, then the force relaxing back for several seconds."""
    t = np.arange(0.0, contact_s + 8.0, 0.01)
    stop = contact_s + stop_after_s
    push = approach_n_s * np.clip(t - 1.0, 0.0, stop - 1.0) + contact_n_s * np.clip(t - contact_s, 0.0, stop_after_s)
    peak = approach_n_s * (stop - 1.0) + contact_n_s * stop_after_s
    relax = np.where(t > stop, 0.6 * peak * (1.0 - np.exp(-(t - stop) / 0.8)), 0.0)
    f = 3.2 + sign * (push - relax) + np.random.default_rng(seed).normal(0.0, noise_n, t.size)
    return t, f


def test_estimate_finds_the_contact_not_the_clamp_that_stops_the_push():
    # demo --record on the simulated rig (experiment 4.5): Fz falls ~4 N/s through tissue, ~65 N/s on bone,
    # the clamp stops the push ~25 ms after contact and the force relaxes for 10 s. The whole record's
    # strongest knee is the stop (or the start of motion); the estimate must be the contact.
    t, f = _clamped_reduction(2.4165, 4.0, 65.0, 0.025, -1.0, 0.003, 0)
    assert estimate_collision_time(t, f) == pytest.approx(2.4165, abs=0.006)


@settings(max_examples=40, deadline=None)
@given(contact_s=st.floats(1.6, 6.0), approach_n_s=st.floats(0.5, 6.0), ratio=st.floats(8.0, 40.0),
       stop_ms=st.integers(25, 60), sign=st.sampled_from([-1.0, 1.0]), seed=st.integers(0, 2**16))
def test_estimate_on_clamped_reductions_is_within_a_sample(contact_s: float, approach_n_s: float, ratio: float,
                                                           stop_ms: int, sign: float, seed: int) -> None:
    t, f = _clamped_reduction(contact_s, approach_n_s, approach_n_s * ratio, stop_ms * 1e-3, sign, 0.002, seed)
    assert estimate_collision_time(t, f) == pytest.approx(contact_s, abs=0.011)


def test_a_record_that_keeps_pushing_is_fitted_as_before():
    # no stop: the record's end is its extreme, nothing is cut (the paper's Fig. 9 records)
    t = np.arange(0.0, 6.0, 0.01)
    f = 0.5 * t + 9.0 * np.maximum(0.0, t - 3.0)
    assert estimate_collision_time(t, f) == pytest.approx(3.0, abs=1e-3)
