"""Streaming detector: equal to the offline curves to 1e-9, stable at 1e9 s, invalid samples refused."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from detection import InvalidSampleError, SlopeRatioDetector, SlopeRatioParams, SlopeRatioResult, slope_ratio_curves
from teleop.core.errors import ConfigError

from .reference import assert_close_scaled, reference_curves, signal


def _stream(det: SlopeRatioDetector, t, f) -> dict[str, np.ndarray]:
    results = [det.update(ti, fi) for ti, fi in zip(t.tolist(), f.tolist())]
    fields = ("t_s", "k_anew", "k_ba", "kr", "kr_opt", "collision", "ready", "blanked", "index")
    return {name: np.array([getattr(r, name) for r in results]) for name in fields}


def _assert_matches_offline(s, curves, min_slope, threshold=10.0):
    assert_close_scaled(s["k_anew"], curves.k_anew)
    assert_close_scaled(s["k_ba"], curves.k_ba)
    usable = np.abs(np.nan_to_num(curves.k_ba)) >= max(min_slope, 1e-12)
    assert_close_scaled(s["kr"][usable], curves.kr[usable])
    np.testing.assert_array_equal(s["blanked"], curves.blanked)
    assert_close_scaled(s["kr_opt"], curves.kr_opt, scale=1.0)
    np.testing.assert_array_equal(s["collision"], curves.kr_opt >= threshold)


@pytest.mark.parametrize("kind", ["random", "piecewise", "approach"])
@pytest.mark.parametrize("jitter", [0.0, 0.4])
@pytest.mark.parametrize("t0, f0", [(0.0, 0.0), (1e9, 3e3)])
def test_streaming_equals_offline_and_reference(kind, jitter, t0, f0):
    rng = np.random.default_rng(5)
    t, f = signal(kind, 400, rng, t0=t0, f0=f0, dt=0.001, jitter=jitter)
    s = _stream(SlopeRatioDetector(5, 40, 0.1, 10.0), t, f)
    curves = slope_ratio_curves(t, f, 5, 40, 0.1)
    _assert_matches_offline(s, curves, 0.1)
    ref = reference_curves(t, f, 5, 40, 0.1)
    assert_close_scaled(s["k_anew"], ref["k_anew"])
    assert_close_scaled(s["k_ba"], ref["k_ba"])
    np.testing.assert_array_equal(s["blanked"], ref["blanked"])


def test_long_stream_at_unix_time_with_large_offset_stays_exact():
    # 120 s of 1 kHz data starting at t = 1e9 s with a 5 kN offset: thousands of
    # rebases; the last windows must still equal a fresh computation
    rng = np.random.default_rng(9)
    n = 120_000
    t = 1e9 + np.arange(n) * 1e-3 + rng.uniform(-2e-4, 2e-4, n)
    u = t - 1e9
    f = 5e3 + 2.0 * np.sin(u / 7.0) - 0.2 * u + rng.normal(0.0, 0.005, n)
    det = SlopeRatioDetector()
    s = _stream(det, t, f)
    curves = slope_ratio_curves(t, f, 5, 40, 0.1)
    _assert_matches_offline(s, curves, 0.1)
    tail = slice(n - 46, n)
    ref = reference_curves(t[tail], f[tail], 5, 40, 0.1)
    assert s["k_anew"][-1] == pytest.approx(ref["k_anew"][-1], rel=1e-9)
    assert s["k_ba"][-1] == pytest.approx(ref["k_ba"][-1], rel=1e-9)
    assert len(det._cum) == 5 + 40 + 2  # fixed ring, no growth


def test_ready_and_not_ready_values():
    det = SlopeRatioDetector(a=3, b=4)
    t = np.arange(12) * 0.01
    s = _stream(det, t, -2.0 * t)
    assert not s["ready"][:7].any() and s["ready"][7:].all()
    assert np.isnan(s["k_anew"][:3]).all() and np.allclose(s["k_anew"][3:], -2.0)
    assert np.isnan(s["k_ba"][:7]).all() and np.isnan(s["kr"][:7]).all()
    assert (s["kr_opt"][:7] == 0).all() and not s["collision"][:7].any()
    np.testing.assert_allclose(s["kr_opt"][7:], 1.0)
    np.testing.assert_array_equal(s["index"], np.arange(12))
    assert det.samples_seen == 12


def test_collision_on_a_steep_slope_change():
    t = np.arange(100) * 0.01
    f = 3.0 - 0.2 * t - 8.0 * np.maximum(0.0, t - 0.7)
    s = _stream(SlopeRatioDetector(), t, f)
    first = int(np.argmax(s["collision"]))
    assert s["collision"].any() and 70 < first <= 76
    assert s["kr_opt"].max() == pytest.approx(41.0, rel=1e-6)  # (0.2 + 8) / 0.2


def test_invalid_samples_raise_and_leave_state_unchanged():
    rng = np.random.default_rng(1)
    t, f = signal("approach", 120, rng)
    det = SlopeRatioDetector()
    clean = SlopeRatioDetector()
    for ti, fi in zip(t[:60].tolist(), f[:60].tolist()):
        det.update(ti, fi)
        clean.update(ti, fi)
    last = float(t[59])
    bad = [(last + 0.01, math.nan), (last + 0.01, math.inf), (last + 0.01, -math.inf), (math.nan, 1.0),
           (last, 1.0), (last - 0.5, 1.0), (math.inf, 1.0)]
    for bt, bf in bad:
        with pytest.raises(InvalidSampleError):
            det.update(bt, bf)
    assert issubclass(InvalidSampleError, ValueError)
    for ti, fi in zip(t[60:].tolist(), f[60:].tolist()):
        assert det.update(ti, fi) == clean.update(ti, fi)


def test_reset_forgets_everything():
    rng = np.random.default_rng(2)
    t, f = signal("random", 150, rng)
    det = SlopeRatioDetector(5, 20)
    first = [det.update(a, b) for a, b in zip(t.tolist(), f.tolist())]
    det.reset()
    assert det.samples_seen == 0
    again = [det.update(a, b) for a, b in zip(t.tolist(), f.tolist())]  # same (earlier) times accepted
    assert again == first


def test_copy_is_independent():
    rng = np.random.default_rng(4)
    t, f = signal("approach", 120, rng)
    det = SlopeRatioDetector(5, 20)
    for ti, fi in zip(t[:70].tolist(), f[:70].tolist()):
        det.update(ti, fi)
    twin = det.copy()
    rest = list(zip(t[70:].tolist(), f[70:].tolist()))
    assert [det.update(*s) for s in rest] == [twin.update(*s) for s in rest]
    twin.reset()
    assert det.samples_seen == 120 and twin.samples_seen == 0


def test_unoptimized_detector_thresholds_kr():
    t = np.arange(120) * 0.01
    f = np.where(t < 0.8, 1.0, 1.0 - 0.3 * (t - 0.8))  # flat, then a slope: KR explodes, KR_opt blanked
    raw = _stream(SlopeRatioDetector(5, 40, optimized=False), t, f)
    opt = _stream(SlopeRatioDetector(5, 40, optimized=True), t, f)
    kr = np.nan_to_num(raw["kr"])
    np.testing.assert_array_equal(raw["collision"], kr >= 10.0)
    assert raw["collision"].any() and not opt["collision"].any()


def test_result_is_immutable_and_equals_keyword_construction():
    det = SlopeRatioDetector(a=2, b=2)
    for i in range(5):
        r = det.update(i * 0.1, -float(i))
    assert isinstance(r, SlopeRatioResult)
    with pytest.raises(AttributeError):
        r.kr_opt = 99.0  # type: ignore[misc]
    assert r == SlopeRatioResult(**r._asdict())
    assert not hasattr(r, "__dict__")
    assert set(SlopeRatioResult._fields) >= {"t_s", "k_anew", "k_ba", "kr", "kr_opt", "collision", "ready"}
    assert type(r.collision) is bool and type(r.ready) is bool and type(r.index) is int


def test_params_and_construction():
    p = SlopeRatioParams(a=7, b=30, min_slope_n_s=0.2, threshold=12.0, optimized=False)
    det = SlopeRatioDetector.from_params(p)
    assert det.params == p
    assert SlopeRatioDetector().params == SlopeRatioParams()
    assert SlopeRatioParams(a=np.int64(5)).a == 5
    for kwargs, field in [({"a": 1}, "a"), ({"b": 0}, "b"), ({"min_slope": -0.1}, "min_slope_n_s"),
                          ({"threshold": 0.0}, "threshold"), ({"threshold": -1.0}, "threshold"),
                          ({"a": 5.0}, "a"), ({"min_slope": math.nan}, "min_slope_n_s")]:
        with pytest.raises(ConfigError, match=field):
            SlopeRatioDetector(**kwargs)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.a = 3  # type: ignore[misc]


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(["random", "piecewise", "approach"]),
    t0=st.sampled_from([0.0, -50.0, 1.7e9]),
    f0=st.floats(-5e3, 5e3),
    a=st.integers(2, 15),
    b=st.integers(2, 60),
    min_slope=st.sampled_from([0.05, 0.1, 1.0]),  # A = 0: ratios of ~0 slopes are ill-conditioned
)
def test_streaming_equals_offline_for_any_windows(seed, kind, t0, f0, a, b, min_slope):
    rng = np.random.default_rng(seed)
    t, f = signal(kind, 250, rng, t0=t0, f0=f0, dt=0.004, jitter=0.3)
    curves = slope_ratio_curves(t, f, a, b, min_slope)
    k_scale = float(np.nanmedian(np.abs(curves.k_ba))) if np.isfinite(curves.k_ba).any() else 1.0
    # a decision right at |K_ba| = A could legitimately differ by rounding
    assume(np.all(np.abs(np.abs(np.nan_to_num(curves.k_ba, nan=1e9)) - min_slope) > 1e-8 * (k_scale + 1.0)))
    s = _stream(SlopeRatioDetector(a, b, min_slope), t, f)
    _assert_matches_offline(s, curves, min_slope)
