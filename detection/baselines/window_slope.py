"""Newest-window slope threshold: alarm when the force falls fast.

Score: ``-K`` (N/s), the negative least-squares slope (Eq. 8) over the newest
``window_s`` of samples, i.e. the paper's ``K_a-new`` alone without the ratio
to the older window. Falling force (pushing into contact) gives a positive
score. It needs no noise model, but its threshold is an absolute rate of
force change, so it trades off tissue speed against contact stiffness.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.baselines._lsq import CHUNK_ROWS, fit_lines, windows
from detection.baselines.base import SensorContext, WindowedStream, as_float_arrays, relative_time

#: default window: 0.05 s, the paper's a = 5 samples at its 100 Hz
DEFAULT_WINDOW_S = 0.05


class WindowSlopeDetector(WindowedStream):
    """Score = ``-slope`` of the newest ``n`` samples (N/s)."""

    def __init__(self, n: int) -> None:
        super().__init__(n)

    def update(self, t_s: float, force_n: float) -> float:
        if not self._push(t_s, force_n):
            return math.nan
        t, f = self._window()
        return float(-fit_lines(t[None, :], f[None, :]).slope[0])

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike) -> NDArray[np.float64]:
        t, f = as_float_arrays(t_s, force_n)
        t = relative_time(t)
        out = np.full(t.size, math.nan)
        n = self._n
        if t.size < n:
            return out
        tw, fw = windows(t, n), windows(f, n)
        for lo in range(0, tw.shape[0], CHUNK_ROWS):
            hi = min(lo + CHUNK_ROWS, tw.shape[0])
            out[n - 1 + lo : n - 1 + hi] = -fit_lines(tw[lo:hi], fw[lo:hi]).slope
        return out


def make(ctx: SensorContext, window_s: float = DEFAULT_WINDOW_S) -> WindowSlopeDetector:
    return WindowSlopeDetector(ctx.samples(window_s, minimum=3))
