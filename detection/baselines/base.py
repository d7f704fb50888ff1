"""Shared machinery of the windowed baselines (the contract is :mod:`detection.contract`).

A baseline turns a force stream into a **score** per sample (higher means
"more like bone contact"); it declares "collision" when the score reaches its
threshold. The evaluation runs one detector per case over the whole score
trace and chooses the threshold on a calibration split, so the threshold is
a constructor argument, never baked into the score.

Two ways to run a detector, which must agree sample for sample (tests check):
streaming (``step`` / the float-level ``update``), and offline
(``score_curve``, vectorised here, leaving the streaming state untouched).
The baselines ignore the drive's state (``needs_motion = False``).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.contract import SensorContext, StreamingDetector, as_float_arrays
from teleop.core.errors import ConfigError

__all__ = ["SensorContext", "WindowedStream", "as_float_arrays", "relative_time"]


def relative_time(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Times relative to the first sample, as the streaming detectors keep them."""
    return t - t[0] if t.size else t


class WindowedStream(StreamingDetector):
    """A statistic of the last ``n`` samples, streaming and offline from one function.

    Subclasses implement ``_statistic(t, f)``: rows of windows (shape
    ``(R, n)``, oldest sample first, times relative to the recording's first
    sample) to one value per row. This class runs it both ways -- on the
    newest window in :meth:`update`, and chunked over every window of a
    recording in :meth:`score_curve` -- so the two agree by construction. A
    detector that accumulates over windows (CUSUM) overrides both around
    :meth:`_newest` and :meth:`window_statistics`. A NaN/inf force or a
    non-increasing time raises ``ValueError``: the caller decides the safe
    reaction, the detector never guesses.
    """

    #: memory weight of one window row in ``_statistic`` (rows per chunk scale with 1/weight)
    _row_weight = 1

    def __init__(self, n: int, threshold: float = math.inf) -> None:
        super().__init__(threshold)
        if n < 2:
            raise ConfigError(f"window must hold >= 2 samples, got {n}")
        self._n = n
        self._t: deque[float] = deque(maxlen=n)
        self._f: deque[float] = deque(maxlen=n)
        self._origin = math.nan
        self._last_t = -math.inf

    def reset(self) -> None:
        self._t.clear()
        self._f.clear()
        self._origin = math.nan
        self._last_t = -math.inf

    def _push(self, t_s: float, force_n: float) -> bool:
        if not (math.isfinite(t_s) and math.isfinite(force_n)):
            raise ValueError(f"sample must be finite, got t_s={t_s!r}, force_n={force_n!r}")
        if t_s <= self._last_t:
            raise ValueError(f"t_s must increase: {t_s!r} after {self._last_t!r}")
        if not self._t:
            # Times are kept relative to the first sample (as the offline
            # curves are): absolute clocks of 1e9 s lose nothing.
            self._origin = float(t_s)
        self._last_t = float(t_s)
        self._t.append(float(t_s) - self._origin)
        self._f.append(float(force_n))
        return len(self._t) == self._n

    def _window(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return np.fromiter(self._t, float, self._n), np.fromiter(self._f, float, self._n)

    def _statistic(self, t: NDArray[np.float64], f: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _newest(self, t_s: float, force_n: float) -> float:
        """Take one sample; the statistic of the newest window, NaN until ``n`` samples."""
        if not self._push(t_s, force_n):
            return math.nan
        t, f = self._window()
        return float(self._statistic(t[None, :], f[None, :])[0])

    def window_statistics(self, t_s: ArrayLike, force_n: ArrayLike) -> NDArray[np.float64]:
        """The statistic of the window ending at each sample of a recording (NaN before ``n``)."""
        from detection.baselines._lsq import chunk_rows, windows

        t, f = as_float_arrays(t_s, force_n)
        t = relative_time(t)
        n = self._n
        out = np.full(t.size, math.nan)
        if t.size < n:
            return out
        tw, fw = windows(t, n), windows(f, n)
        step = chunk_rows(n * self._row_weight)
        for lo in range(0, tw.shape[0], step):
            hi = min(lo + step, tw.shape[0])
            out[n - 1 + lo : n - 1 + hi] = self._statistic(tw[lo:hi], fw[lo:hi])
        return out

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        return self._newest(t_s, force_n)

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        return self.window_statistics(t_s, force_n)
