"""Baselines: streaming equals offline; each responds to a contact kink the right way."""

from __future__ import annotations

import math

import numpy as np
import pytest

from detection.baselines import HindsightBound
from detection.contract import SensorContext
from detection.keys import COMPARED
from detection.registry import get
from plant.interface import ForceSample
from detection.baselines.cusum import LineCusumDetector
from detection.baselines.glr import RampGlrDetector
from teleop.core.errors import ConfigError

CTX = SensorContext(sample_rate_hz=100.0, noise_sigma_n=0.01)
#: the detectors of force alone (the motion-aware ones: tests/detection/test_motion_aware.py, test_contract.py)
FORCE_ONLY = sorted(k for k in COMPARED if not get(k).needs_motion)


def kinked(seed: int, n: int = 400, jitter: float = 0.2, t0: float = 0.0):
    """Tissue ramp then a steep contact ramp at t = 3 s, white noise, jittered sampling."""
    rng = np.random.default_rng(seed)
    dt = 0.01 * (1.0 + jitter * rng.uniform(-1, 1, n))
    t = t0 + np.cumsum(dt)
    rel = t - t0
    f = 2.0 - 0.5 * rel - 30.0 * np.clip(rel - 3.0, 0.0, None) + rng.normal(0, 0.01, n)
    return t, f


@pytest.mark.parametrize("key", FORCE_ONLY)
def test_streaming_equals_offline(key):
    t, f = kinked(1)
    det = get(key).make(CTX)
    offline = det.score_curve(t, f)
    stream = np.array([det.step(ForceSample(ti, fi, i), None).score for i, (ti, fi) in enumerate(zip(t, f))])
    assert np.array_equal(np.isnan(offline), np.isnan(stream))
    ok = ~np.isnan(offline)
    np.testing.assert_allclose(stream[ok], offline[ok], rtol=1e-8, atol=1e-8)
    det.reset()
    assert det.step(ForceSample(t[0], f[0], 0), None).score == stream[0] or math.isnan(stream[0])


@pytest.mark.parametrize("key", FORCE_ONLY)
def test_offline_curves_do_not_depend_on_the_chunk_size(key, monkeypatch):
    """The windowed statistics are computed row by row: any chunking gives the same floats."""
    from detection.baselines import _lsq

    t, f = kinked(2, n=3000)
    ctx = SensorContext(sample_rate_hz=1000.0, noise_sigma_n=0.01)
    default = get(key).make(ctx).score_curve(t, f)
    monkeypatch.setattr(_lsq, "chunk_rows", lambda n: 3)
    assert np.array_equal(get(key).make(ctx).score_curve(t, f), default, equal_nan=True)


@pytest.mark.parametrize("key", FORCE_ONLY)
def test_large_timestamps_and_offsets_change_nothing(key):
    t, f = kinked(2)
    det = get(key).make(CTX)
    base = det.score_curve(t, f)
    shifted = det.score_curve(t + 1e6, f) if key != "force-level" else base
    ok = np.isfinite(base) & (np.abs(base) < 1e6)
    np.testing.assert_allclose(shifted[ok], base[ok], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("key", FORCE_ONLY)
def test_contact_raises_the_score(key):
    t, f = kinked(3, jitter=0.0)
    s = get(key).make(CTX).score_curve(t, f)
    before = np.nanmax(s[(t > 1.0) & (t < 2.9)])
    after = np.nanmax(s[(t > 3.0) & (t < 3.5)])
    assert after > before


def test_streaming_refuses_bad_samples():
    det = get("cusum").make(CTX)
    det.update(0.0, 1.0)
    with pytest.raises(ValueError, match="increase"):
        det.update(0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        det.update(1.0, math.nan)


def test_config_errors_name_field_and_unit():
    with pytest.raises(ConfigError, match="sigma_n.*N"):
        LineCusumDetector(10, 0.0)
    with pytest.raises(ConfigError, match="min_slope_change.*N/s"):
        RampGlrDetector(20, 0.01, -1.0)
    with pytest.raises(ConfigError, match="sample_rate_hz"):
        SensorContext(0.0, 0.01)


def test_hindsight_locates_the_kink_within_a_few_samples():
    t, f = kinked(4, jitter=0.0)
    i = HindsightBound().locate(t, f, contact_time_s=3.0)
    i_true = int(np.searchsorted(t, 3.0))
    assert abs(i - i_true) <= 2


def test_glr_equals_brute_force_constrained_fit():
    from detection.baselines.glr import _glr

    rng = np.random.default_rng(5)
    n, sigma = 30, 0.01
    t = np.sort(rng.uniform(0, 0.3, n))
    f = 2 - 3 * t + rng.normal(0, sigma, n)
    f[20:] -= 40 * (t[20:] - t[19])
    x0 = np.c_[np.ones(n), t - t.mean()]
    r0 = f - x0 @ np.linalg.lstsq(x0, f, rcond=None)[0]
    best = -np.inf
    for k in range(2, n - 3):
        x = np.c_[x0, np.maximum(t - t[k], 0)]
        c = np.linalg.lstsq(x, f, rcond=None)[0]
        r = f - x @ c
        if c[2] <= -3.0 and c[1] + c[2] <= -5.0:  # steeper by >= 3 N/s, then falling >= 5 N/s
            best = max(best, (r0 @ r0 - r @ r) / (2 * sigma**2))
    assert _glr(t[None], f[None], sigma, 3.0, 3, 5.0)[0] == pytest.approx(best, rel=1e-9)
