"""Offline slope-ratio curves of a whole force record (paper Eq. 10, 11).

Window convention (fixed; the streaming detector uses the same)
---------------------------------------------------------------
At sample ``i`` (0-based):

- ``K_anew(i)``: LS slope of samples ``i−a … i`` (a+1 points), NaN for ``i < a``;
- ``K_ba(i)``: LS slope of samples ``i−a−b … i−a`` (b+1 points; the two windows
  share the sample ``P_a = i−a``), NaN for ``i < a+b``;
- ``KR(i) = K_anew(i) / K_ba(i)`` (Eq. 10), NaN for ``i < a+b``;
- ``KR_opt(i)`` (Eq. 11), 0 for ``i < a+b``; for ``i >= a+b``, in this order:
  0 while ``i`` is inside a blanking span; else if ``|K_ba(i)| < A`` (or
  ``K_ba(i) == 0``) it is 0 and samples ``i … i+b−1`` form a blanking span;
  else if ``K_ba(i)·K_anew(i) < 0`` it is 0; else ``KR(i)``.

A collision is declared where the detection curve (``KR_opt``, or ``KR`` when
unoptimised) is at or above the threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.errors import InvalidSampleError
from detection.slope import FloatArray, windowed_slopes


@dataclass(frozen=True, slots=True)
class SlopeRatioCurves:
    """Per-sample arrays of the slope-ratio detector, all of the input's length.

    Attributes
    ----------
    k_anew, k_ba : ndarray
        Window slopes in N/s (NaN where the window is not full).
    kr : ndarray
        Raw ratio, Eq. 10 (NaN for ``i < a+b``; ±inf where ``K_ba == 0``).
    kr_opt : ndarray
        Optimised ratio, Eq. 11 (0 for ``i < a+b``).
    blanked : ndarray of bool
        True where ``KR_opt`` is 0 because of a blanking span (Eq. 11, third
        case), including the sample that started the span.
    """

    k_anew: FloatArray
    k_ba: FloatArray
    kr: FloatArray
    kr_opt: FloatArray
    blanked: NDArray[np.bool_]

    def detection_curve(self, optimized: bool = True) -> FloatArray:
        """The curve a detector thresholds: ``kr_opt``, or ``kr`` with NaN as 0."""
        if optimized:
            return self.kr_opt
        return np.nan_to_num(self.kr, nan=0.0, posinf=np.inf, neginf=-np.inf)


def check_curve(t_s: ArrayLike, force_n: ArrayLike, min_samples: int = 0) -> tuple[FloatArray, FloatArray]:
    """Validate a force record: 1-D, equal lengths, finite, time strictly increasing.

    Returns
    -------
    (t, f) : float64 arrays

    Raises
    ------
    InvalidSampleError
        Naming the first offending sample index.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    if t.ndim != 1 or f.ndim != 1 or t.size != f.size:
        raise InvalidSampleError(
            f"t_s and force_n must be 1-D arrays of equal length, got shapes {t.shape} and {f.shape}"
        )
    for name, values in (("t_s", t), ("force_n", f)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise InvalidSampleError(f"sample {bad[0]}: {name} = {float(values[bad[0]])!r} is not finite")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        i = int(step[0]) + 1
        raise InvalidSampleError(
            f"sample {i}: time {float(t[i])!r} s is not after the previous sample's {float(t[i - 1])!r} s"
        )
    if t.size < min_samples:
        raise InvalidSampleError(f"{t.size} samples, at least {min_samples} needed")
    return t, f


def slope_ratio_curves(
    t_s: ArrayLike,
    force_n: ArrayLike,
    a: int = 5,
    b: int = 40,
    min_slope: float = 0.1,
) -> SlopeRatioCurves:
    """All per-sample arrays of the detector for a whole record, vectorised.

    Parameters
    ----------
    t_s : array_like
        Sample times in seconds, strictly increasing, any spacing.
    force_n : array_like
        Force in newtons (the paper's Fz).
    a, b : int
        Window lengths in samples (see the module docstring), each >= 2.
    min_slope : float
        The paper's A in N/s (>= 0).

    Returns
    -------
    SlopeRatioCurves
        Equal (to ~1e-12 relative) to what :class:`detection.SlopeRatioDetector`
        returns sample by sample.

    Raises
    ------
    InvalidSampleError
        Non-finite values or non-increasing time.
    teleop.core.errors.ConfigError
        Bad ``a``, ``b`` or ``min_slope``.
    """
    from detection.params import SlopeRatioParams

    params = SlopeRatioParams(a=a, b=b, min_slope_n_s=min_slope)
    a, b = params.a, params.b
    t, f = check_curve(t_s, force_n)
    size = t.size
    k_anew, k_long = windowed_slopes(t, f, [a + 1, b + 1])
    k_ba = np.full(size, np.nan)
    if size > a + b:
        # K_ba(i) is the (b+1)-point slope ending at i-a
        k_ba[a + b :] = k_long[b : size - a]
    with np.errstate(divide="ignore", invalid="ignore"):
        kr = k_anew / k_ba
    kr_opt, blanked = optimise_ratio(k_anew, k_ba, kr, b, params.min_slope_n_s)
    return SlopeRatioCurves(k_anew=k_anew, k_ba=k_ba, kr=kr, kr_opt=kr_opt, blanked=blanked)


def optimise_ratio(
    k_anew: FloatArray,
    k_ba: FloatArray,
    kr: FloatArray,
    b: int,
    min_slope: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Eq. 11 over a whole record: ``(kr_opt, blanked)``.

    Samples where ``k_ba`` is NaN (not yet ready) get 0 and never start a
    blanking span.
    """
    size = kr.size
    with np.errstate(invalid="ignore"):
        # NaN (not ready) compares False: never starts a span
        flat = np.abs(k_ba) < min_slope
        if min_slope <= 0.0:
            flat |= k_ba == 0.0
        keep = ~(k_ba * k_anew < 0.0)
    blanked = _blanking_spans(np.flatnonzero(flat).astype(np.intp), b, size)
    keep &= ~blanked
    keep &= ~np.isnan(kr)  # also not ready (K_ba NaN)
    kr_opt = np.where(keep, kr, 0.0)
    return kr_opt, blanked


def _blanking_spans(starts_candidates: NDArray[np.intp], b: int, size: int) -> NDArray[np.bool_]:
    """Mark ``c … c+b−1`` for each candidate ``c`` not inside an earlier span.

    Greedy and sequential by definition (a span started at ``c`` decides
    whether ``c+1 … c+b−1`` can start one), so it walks span starts only: the
    next start after ``c`` is the first candidate >= ``c+b``, found for all
    candidates at once with ``searchsorted``. The Python loop runs once per
    span, at most ``size / b`` times.
    """
    blanked = np.zeros(size, dtype=bool)
    if starts_candidates.size == 0:
        return blanked
    # memoryviews index to Python ints without converting every candidate
    # numpy stub gap: ndarray supports the buffer protocol but is not typed as Buffer
    following = memoryview(np.searchsorted(starts_candidates, starts_candidates + b))  # type: ignore[arg-type]
    candidates = memoryview(starts_candidates)  # type: ignore[arg-type]
    chosen = []
    k = 0
    count = len(candidates)
    while k < count:
        chosen.append(candidates[k])
        k = following[k]
    edges = np.zeros(size + b + 1, dtype=np.int8)
    starts = np.asarray(chosen, dtype=np.intp)
    edges[starts] = 1
    edges[starts + b] -= 1
    blanked[:] = np.cumsum(edges[:size]) > 0
    return blanked
