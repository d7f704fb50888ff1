"""The paper's slope-ratio detector on the detector contract.

Score: ``KR_opt`` (Eq. 11) or, unoptimised, ``KR`` (Eq. 10; NaN before the
windows fill is reported as 0, as in the paper's curves). The windows ``a``
and ``b`` are sample counts, exactly as published; the sensor rate is
ignored, which is part of what the evaluation measures. The ``time_scaled``
variant keeps the paper's window *durations* at 100 Hz (a = 0.05 s,
b = 0.4 s) at any rate: not in the paper, it separates the method from its
sample-count choice.

:class:`GuardedSlopeRatio` is the paper's detector with the two guards the
slave used to add around it (the flat-window guard and the direction gate,
see its docstring): registry key ``paper-guarded``. ``paper`` stays Eq. 11
exactly, for parity with the publication (``detect``, ``sweep``,
``experiments``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.contract import Detection, SensorContext, StreamingDetector, as_float_arrays
from plant.interface import AxisState, ForceSample

#: the paper's reference rate, at which its sample counts were chosen
PAPER_RATE_HZ = 100.0
#: the paper's detection threshold on KR_opt
PAPER_THRESHOLD = 10.0


class SlopeRatioScore(StreamingDetector):
    """``detection.SlopeRatioDetector`` with its detection curve as the score."""

    def __init__(self, a: int, b: int, min_slope_n_s: float = 0.1, optimized: bool = True,
                 threshold: float = PAPER_THRESHOLD) -> None:
        from detection import SlopeRatioDetector, SlopeRatioParams

        super().__init__(threshold)
        # Validates a, b and A; the decision uses the contract's rule on the same curve.
        self._params = SlopeRatioParams(a=a, b=b, min_slope_n_s=min_slope_n_s, optimized=optimized)
        self._det = SlopeRatioDetector(a=a, b=b, min_slope=min_slope_n_s, optimized=optimized)

    @property
    def params(self) -> object:
        return self._params

    def reset(self) -> None:
        self._det.reset()

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        r = self._det.update(t_s, force_n)
        value = r.kr_opt if self._params.optimized else r.kr
        return 0.0 if value != value else float(value)  # NaN (not ready) -> 0, like the curves

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        r = self._det.update(sample.t_s, sample.force_n)
        value = r.kr_opt if self._params.optimized else r.kr
        score = 0.0 if value != value else float(value)
        return Detection(sample.t_s, score, r.ready, r.ready and score >= self._threshold)

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        from detection import slope_ratio_curves

        t, f = as_float_arrays(t_s, force_n)
        p = self._params
        if t.size <= p.a + p.b:
            return np.zeros(t.size)
        curves = slope_ratio_curves(t, f, a=p.a, b=p.b, min_slope=p.min_slope_n_s)
        return np.asarray(curves.detection_curve(p.optimized), dtype=float)


class GuardedSlopeRatio(StreamingDetector):
    """KR_opt (a=5, b=40) with the slave's two guards folded into the score.

    - **Flat-window guard** (the intent of Eq. 11, made sample-exact): the
      older window is "horizontal" not only when ``|K_ba| < A`` but also when
      ``K_ba`` changes sign between two samples (it crossed zero, skipping the
      ±A band at speed). Either way the next b ratios compare against a
      meaningless denominator, and every such sample restarts the span.
    - **Direction gate**: bone contact on +x pushes Fz down (paper Eq. 5-7:
      both slopes negative); a ratio peak on a *rising* force is tissue being
      stretched at the start of a pull, never a collision.

    Score: KR_opt where neither guard holds, else 0.
    """

    def __init__(self, a: int = 5, b: int = 40, min_slope_n_s: float = 0.1,
                 threshold: float = PAPER_THRESHOLD) -> None:
        from detection import SlopeRatioDetector

        super().__init__(threshold)
        self._det = SlopeRatioDetector(a=a, b=b, min_slope=min_slope_n_s)
        self._min_slope = float(min_slope_n_s)
        self._blank_len = int(b)
        self.reset()

    def reset(self) -> None:
        self._det.reset()
        self._blank_left = 0
        self._prev_kb = 0.0

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        r = self._det.update(t_s, force_n)
        if not r.ready:
            return 0.0
        kb = r.k_ba
        if abs(kb) < self._min_slope or kb * self._prev_kb < 0.0:
            self._blank_left = self._blank_len
        elif self._blank_left > 0:
            self._blank_left -= 1
        self._prev_kb = kb
        if self._blank_left > 0 or not r.k_anew < 0.0:
            return 0.0
        return float(r.kr_opt)

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        score = self.update(sample.t_s, sample.force_n)
        ready = self._det.samples_seen > self._det.params.a + self._det.params.b
        return Detection(sample.t_s, score, ready, ready and score >= self._threshold)


def make_paper(a: int, b: int, optimized: bool = True) -> Callable[[SensorContext, float], SlopeRatioScore]:
    """Factory for the paper's detector with sample-count windows."""

    def factory(ctx: SensorContext, threshold: float = PAPER_THRESHOLD) -> SlopeRatioScore:
        return SlopeRatioScore(a, b, 0.1, optimized, threshold)

    return factory


def make_time_scaled(ctx: SensorContext, threshold: float = PAPER_THRESHOLD) -> SlopeRatioScore:
    """KR_opt with a = 0.05 s and b = 0.4 s of samples at the sensor's rate."""
    scale = ctx.sample_rate_hz / PAPER_RATE_HZ
    return SlopeRatioScore(max(2, round(5 * scale)), max(2, round(40 * scale)), 0.1, True, threshold)


def make_guarded(ctx: SensorContext, threshold: float = PAPER_THRESHOLD) -> GuardedSlopeRatio:
    """The slave's guarded paper detector (a=5, b=40, A=0.1 N/s)."""
    return GuardedSlopeRatio(5, 40, 0.1, threshold)
