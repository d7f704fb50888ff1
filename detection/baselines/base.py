"""The one small interface every compared detector implements.

A detector turns a force stream into a **score** per sample (higher means
"more like bone contact"); it decides "collision" when the score reaches a
threshold. Keeping the threshold outside the detector lets one detector run
serve a whole threshold sweep, and lets the evaluation choose each
detector's threshold on a calibration split.

Two ways to run a detector, which must agree sample for sample (tests check):

- streaming: ``update(t_s, force_n) -> score`` once per sample, ``reset()``;
- offline: ``score_curve(t_s, force_n) -> scores`` for a whole recording,
  vectorised, leaving the streaming state untouched.

A score is NaN while the detector is not ready (too few samples); NaN never
reaches a threshold.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from teleop.core.errors import ConfigError
from teleop.core.validation import check_number


@runtime_checkable
class ScoreDetector(Protocol):
    """A causal detector: one score per force sample."""

    def update(self, t_s: float, force_n: float) -> float:
        """Feed one sample; return its score (NaN while not ready)."""
        ...

    def reset(self) -> None:
        """Forget every sample seen so far."""
        ...

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike) -> NDArray[np.float64]:
        """Scores of a whole recording, as ``update`` would give them from a reset state."""
        ...


@dataclass(frozen=True)
class SensorContext:
    """What an engineer knows about the installed force sensor.

    Attributes
    ----------
    sample_rate_hz : float
        Nominal sample rate (Hz). Baselines with windows defined in seconds
        convert them to samples with it; the paper's detector uses sample
        counts as published and ignores it.
    noise_sigma_n : float
        Standard deviation of the sensor noise including quantisation (N),
        from the datasheet or a bias check at start-up. Only the model-based
        baselines (CUSUM, GLR) use it.
    """

    sample_rate_hz: float
    noise_sigma_n: float

    def __post_init__(self) -> None:
        check_number(self, "sample_rate_hz", "Hz", lo=0.0, lo_open=True)
        check_number(self, "noise_sigma_n", "N", lo=0.0, lo_open=True)

    def samples(self, seconds: float, minimum: int = 2) -> int:
        """A duration in seconds as a whole number of samples (at least ``minimum``)."""
        return max(minimum, int(round(seconds * self.sample_rate_hz)))


@dataclass(frozen=True)
class DetectorSpec:
    """A named detector configuration in the comparison.

    Attributes
    ----------
    key : str
        Short name used on the command line (``--detectors``).
    label : str
        Human-readable name for tables and plots.
    description : str
        One sentence: what it computes.
    score_unit : str
        Unit of the score (for axis labels).
    factory : callable
        ``factory(SensorContext) -> ScoreDetector``.
    published_threshold : float or None
        A fixed threshold from the literature (the paper's 10), also reported
        uncalibrated.
    log_scale : bool
        Sweep thresholds on a logarithmic grid (scores spanning decades).
    """

    key: str
    label: str
    description: str
    score_unit: str
    factory: Callable[[SensorContext], ScoreDetector]
    published_threshold: float | None = None
    log_scale: bool = True


def as_float_arrays(t_s: ArrayLike, force_n: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate a recording: 1-D, equal length, finite, strictly increasing time."""
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(force_n, dtype=float)
    if t.ndim != 1 or t.shape != f.shape:
        raise ValueError(f"t_s and force_n must be 1-D of equal length, got {t.shape} and {f.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
        raise ValueError("t_s and force_n must be finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t_s must be strictly increasing")
    return t, f


def relative_time(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Times relative to the first sample, as the streaming detectors keep them."""
    return t - t[0] if t.size else t


class WindowedStream:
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

    def __init__(self, n: int) -> None:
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

    def update(self, t_s: float, force_n: float) -> float:
        return self._newest(t_s, force_n)

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike) -> NDArray[np.float64]:
        return self.window_statistics(t_s, force_n)
