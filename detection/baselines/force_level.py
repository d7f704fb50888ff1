"""Force-level threshold: alarm when the sensor reads compression.

The simplest detector an engineer would try first: bone contact pushes the
distal fragment back, so Fz falls below zero (``plant.interface`` sign
convention). Score: ``-force_n`` (N of compression). It needs no window and no
noise model, and it is blind to contact while tissue tension still exceeds
the contact force.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.contract import SensorContext, StreamingDetector, as_float_arrays


class ForceLevelDetector(StreamingDetector):
    """Score = compressive force, ``-force_n`` (N)."""

    def __init__(self, threshold: float = math.inf) -> None:
        super().__init__(threshold)
        self._last_t = -math.inf

    def reset(self) -> None:
        self._last_t = -math.inf

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        if not (math.isfinite(t_s) and math.isfinite(force_n)):
            raise ValueError(f"sample must be finite, got t_s={t_s!r}, force_n={force_n!r}")
        if t_s <= self._last_t:
            raise ValueError(f"t_s must increase: {t_s!r} after {self._last_t!r}")
        self._last_t = float(t_s)
        return -float(force_n)

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        _, f = as_float_arrays(t_s, force_n)
        return -f


def make(ctx: SensorContext, threshold: float = math.inf) -> ForceLevelDetector:
    return ForceLevelDetector(threshold)
