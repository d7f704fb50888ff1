"""Windowed generalised likelihood ratio (GLR) test for a ramp change.

Within the newest ``window_s`` of samples the force is either one line
(H0), or a continuous line with an extra ramp starting at an unknown sample
``k`` (H1: ``F = alpha + beta t + gamma (t - t_k)_+``), with white Gaussian
noise of known ``sigma``. Bone contact is a steeper fall, so only
``gamma <= -min_slope_change`` counts, and only where the force then falls at
least ``min_post_slope`` N/s (``beta + gamma <= -min_post_slope``): stopping
after a pull is also a downward slope change, but the force does not then
fall steeply. The score is the largest log-likelihood ratio over the
admissible change points,

    max_k  max_{gamma <= -g_min}  (2 gamma u_k - gamma^2 v_k) / (2 sigma^2),

with ``u_k = h_k . r`` (hinge regressor against the H0 residual) and
``v_k = |h_k projected off [1, t]|^2``. For a linear-Gaussian change model this
is the near-optimal sequential detector (Lorden; Basseville & Nikiforov,
*Detection of Abrupt Changes*, 1993, ch. 2); it needs the noise sigma and a
minimum slope change, which the slope-ratio method does not.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from detection.baselines.base import SensorContext, WindowedStream
from teleop.core.errors import ConfigError

#: default window: 0.3 s
DEFAULT_WINDOW_S = 0.3
#: default smallest slope change that counts as contact, N/s (more negative)
DEFAULT_MIN_SLOPE_CHANGE = 3.0
#: default smallest falling rate after the change, N/s. The paper's bench
#: shows contact slopes of about 10-75 N/s (Fig. 10, 20-point fits) and tissue
#: slopes up to about 9 N/s at 9 mm/s.
DEFAULT_MIN_POST_SLOPE = 5.0
#: samples required on each side of a candidate change point
DEFAULT_MIN_SEGMENT = 3


def _glr(
    t: NDArray[np.float64],
    f: NDArray[np.float64],
    sigma: float,
    g_min: float,
    m: int,
    post_min: float = DEFAULT_MIN_POST_SLOPE,
) -> NDArray[np.float64]:
    """GLR statistic of each row of windows ``t``, ``f`` (shape ``(R, N)``)."""
    n = t.shape[-1]
    tc = t - t.mean(axis=-1, keepdims=True)
    fc = f - f.mean(axis=-1, keepdims=True)
    stt_all = np.einsum("ij,ij->i", tc, tc)[:, None]
    slope = np.einsum("ij,ij->i", tc, fc)[:, None] / stt_all
    r = fc - slope * tc

    def suffix(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.cumsum(x[:, ::-1], axis=-1)[:, ::-1]

    s1 = np.arange(n, 0, -1, dtype=float)[None, :]
    st, stt, sr, str_ = suffix(tc), suffix(tc * tc), suffix(r), suffix(tc * r)
    # Candidate hinge at column k: samples k+1 .. n-1 carry the ramp.
    ks = slice(m - 1, n - 1 - m + 1)
    tk = tc[:, ks]
    s1, st, stt, sr, str_ = s1[:, ks], st[:, ks], stt[:, ks], sr[:, ks], str_[:, ks]
    u = str_ - tk * sr
    h1 = st - tk * s1
    ht = stt - tk * st
    hh = stt - 2.0 * tk * st + tk * tk * s1
    v = hh - h1 * h1 / n - ht * ht / stt_all
    with np.errstate(divide="ignore", invalid="ignore"):
        gamma = u / v
        free = u * u / v
    bound = -2.0 * g_min * u - g_min * g_min * v
    free_ok = gamma <= -g_min
    llr = np.where(free_ok, free, bound) / (2.0 * sigma * sigma)
    # slope after the change under H1 (partitioned regression: the line's
    # slope absorbs -gamma * ht/stt of the hinge)
    g_used = np.where(free_ok, gamma, -g_min)
    post = slope - g_used * ht / stt_all + g_used
    llr = np.where((v > 0) & (post <= -post_min), llr, -np.inf)
    return llr.max(axis=-1)


class RampGlrDetector(WindowedStream):
    """GLR for a downward ramp change within the newest window; score = log-LR."""

    _row_weight = 8  # _glr holds about eight (R, n) temporaries

    def __init__(
        self,
        n: int,
        sigma_n: float,
        min_slope_change: float = DEFAULT_MIN_SLOPE_CHANGE,
        min_segment: int = DEFAULT_MIN_SEGMENT,
        min_post_slope: float = DEFAULT_MIN_POST_SLOPE,
        threshold: float = math.inf,
    ) -> None:
        super().__init__(n, threshold)
        if not (math.isfinite(min_post_slope) and min_post_slope >= 0):
            raise ConfigError(f"min_post_slope must be >= 0 N/s, got {min_post_slope!r}")
        self._post = float(min_post_slope)
        if not (math.isfinite(sigma_n) and sigma_n > 0):
            raise ConfigError(f"sigma_n must be > 0 N, got {sigma_n!r}")
        if not (math.isfinite(min_slope_change) and min_slope_change >= 0):
            raise ConfigError(f"min_slope_change must be >= 0 N/s, got {min_slope_change!r}")
        if min_segment < 2 or 2 * min_segment > n:
            raise ConfigError(f"min_segment must be in 2..{n // 2} samples, got {min_segment}")
        self._sigma = float(sigma_n)
        self._g_min = float(min_slope_change)
        self._m = int(min_segment)

    def _statistic(self, t: NDArray[np.float64], f: NDArray[np.float64]) -> NDArray[np.float64]:
        return _glr(t, f, self._sigma, self._g_min, self._m, self._post)


def make(
    ctx: SensorContext,
    threshold: float = math.inf,
    window_s: float = DEFAULT_WINDOW_S,
    min_slope_change: float = DEFAULT_MIN_SLOPE_CHANGE,
) -> RampGlrDetector:
    m = max(DEFAULT_MIN_SEGMENT, ctx.samples(0.02, minimum=DEFAULT_MIN_SEGMENT))
    n = max(ctx.samples(window_s, minimum=2 * m + 2), 2 * m + 2)
    return RampGlrDetector(n, ctx.noise_sigma_n, min_slope_change, m, threshold=threshold)
