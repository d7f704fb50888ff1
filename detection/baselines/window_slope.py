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
from numpy.typing import NDArray

from detection.baselines._lsq import fit_lines
from detection.baselines.base import SensorContext, WindowedStream

#: default window: 0.05 s, the paper's a = 5 samples at its 100 Hz
DEFAULT_WINDOW_S = 0.05


class WindowSlopeDetector(WindowedStream):
    """Score = ``-slope`` of the newest ``n`` samples (N/s)."""

    def __init__(self, n: int, threshold: float = math.inf) -> None:
        super().__init__(n, threshold)

    def _statistic(self, t: NDArray[np.float64], f: NDArray[np.float64]) -> NDArray[np.float64]:
        return -fit_lines(t, f).slope


def make(ctx: SensorContext, threshold: float = math.inf, window_s: float = DEFAULT_WINDOW_S) -> WindowSlopeDetector:
    return WindowSlopeDetector(ctx.samples(window_s, minimum=3), threshold)
