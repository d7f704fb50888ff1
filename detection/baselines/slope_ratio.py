"""The paper's slope-ratio detector behind the common score interface.

Score: ``KR_opt`` (Eq. 11) or, unoptimised, ``KR`` (Eq. 10; NaN before the
windows fill is reported as 0 by the detector, as in the paper's curves).
The windows ``a`` and ``b`` are sample counts, exactly as published; the
sensor rate is ignored, which is part of what the evaluation measures. The
``time_scaled`` variant keeps the paper's window *durations* at 100 Hz
(a = 0.05 s, b = 0.4 s) at any rate: not in the paper, it separates the
method from its sample-count choice.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.baselines.base import SensorContext, as_float_arrays

#: the paper's reference rate, at which its sample counts were chosen
PAPER_RATE_HZ = 100.0


class SlopeRatioScore:
    """``detection.SlopeRatioDetector`` with its detection curve as the score."""

    def __init__(self, a: int, b: int, min_slope_n_s: float = 0.1, optimized: bool = True) -> None:
        from detection import SlopeRatioDetector, SlopeRatioParams

        # Validates a, b and A; the detector's own threshold is unused here.
        self._params = SlopeRatioParams(a=a, b=b, min_slope_n_s=min_slope_n_s, optimized=optimized)
        self._det = SlopeRatioDetector(a=a, b=b, min_slope=min_slope_n_s, optimized=optimized)

    def reset(self) -> None:
        self._det.reset()

    def update(self, t_s: float, force_n: float) -> float:
        r = self._det.update(t_s, force_n)
        value = r.kr_opt if self._params.optimized else r.kr
        return 0.0 if value != value else float(value)  # NaN (not ready) -> 0, like the curves

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike) -> NDArray[np.float64]:
        from detection import slope_ratio_curves

        t, f = as_float_arrays(t_s, force_n)
        p = self._params
        if t.size <= p.a + p.b:
            return np.zeros(t.size)
        curves = slope_ratio_curves(t, f, a=p.a, b=p.b, min_slope=p.min_slope_n_s)
        return np.asarray(curves.detection_curve(p.optimized), dtype=float)


def make_paper(a: int, b: int, optimized: bool = True) -> Callable[[SensorContext], SlopeRatioScore]:
    """Factory for the paper's detector with sample-count windows."""

    def factory(ctx: SensorContext) -> SlopeRatioScore:
        return SlopeRatioScore(a, b, 0.1, optimized)

    return factory


def make_time_scaled(ctx: SensorContext) -> SlopeRatioScore:
    """KR_opt with a = 0.05 s and b = 0.4 s of samples at the sensor's rate."""
    scale = ctx.sample_rate_hz / PAPER_RATE_HZ
    return SlopeRatioScore(max(2, round(5 * scale)), max(2, round(40 * scale)), 0.1, True)
