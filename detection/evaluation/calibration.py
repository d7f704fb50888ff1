"""Choosing each detector's threshold on the calibration split.

The rule, applied identically to every detector: among candidate thresholds,
keep those whose false-alarm rate on the calibration split is at most the
target (false alarms per hour of non-collision operation); of those, take the
one with the highest detection rate, then the shortest median delay, then
the lowest threshold. If none meets the target, take the one with the fewest
false alarms. The scored (test) split is never looked at.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from detection.metrics import AlarmPolicy, Summary, threshold_sweep

Recording = tuple[NDArray[np.float64], NDArray[np.float64], float | None]

#: evenly spaced quantile levels added to the exact candidates
N_QUANTILES = 60


@dataclass(frozen=True)
class ThresholdChoice:
    """The chosen threshold and how the calibration split did with it."""

    threshold: float
    calibration: Summary
    met_target: bool
    n_candidates: int


def _peaks(recs: Sequence[Recording], max_delay_s: float) -> tuple[list[float], list[float]]:
    """Per recording: highest finite score before contact, highest in the detection window."""
    pre: list[float] = []
    post: list[float] = []
    for t, s, tc in recs:
        if tc is None:
            part, win = s, s[:0]
        else:
            part = s[t < tc]
            win = s[(t >= tc) & (t <= tc + max_delay_s)]
        for values, out in ((part, pre), (win, post)):
            finite = values[np.isfinite(values)]
            if finite.size:
                out.append(float(finite.max()))
    return pre, post


def candidate_thresholds(recs: Sequence[Recording], policy: AlarmPolicy) -> NDArray[np.float64]:
    """Thresholds worth trying: just above each pre-contact peak, each detection-window
    peak, and quantiles of all peaks (where false-alarm counts change)."""
    pre, post = _peaks(recs, policy.max_delay_s)
    peaks = np.array(pre + post, dtype=float)
    if peaks.size == 0:
        return np.array([1.0])
    exact = np.concatenate((np.nextafter(np.array(pre), np.inf), np.array(post)))
    quant = np.quantile(peaks, np.linspace(0.0, 1.0, N_QUANTILES))
    return np.unique(np.concatenate((exact, quant)))


def choose_threshold(
    recs: Sequence[Recording], policy: AlarmPolicy, fa_target_per_h: float
) -> ThresholdChoice:
    """Apply the calibration rule (module docstring) to calibration recordings."""
    cand = candidate_thresholds(recs, policy)
    sweep = threshold_sweep(recs, cand, policy)
    fa = np.nan_to_num(sweep.false_alarms_per_h, nan=0.0)
    det = np.nan_to_num(sweep.detection_rate, nan=0.0)
    delay = np.nan_to_num(sweep.median_delay_ms, nan=math.inf)
    ok = fa <= fa_target_per_h + 1e-12
    if ok.any():
        idx = np.flatnonzero(ok)
        # lexicographic: max detection, min delay, min threshold
        order = np.lexsort((cand[idx], delay[idx], -det[idx]))
        best = int(idx[order[0]])
    else:
        order = np.lexsort((-cand, sweep.false_alarms))
        best = int(order[0])
    return ThresholdChoice(float(cand[best]), sweep.summaries[best], bool(ok.any()), int(cand.size))


def sweep_grid(recs: Sequence[Recording], policy: AlarmPolicy, log_scale: bool, n: int = 40) -> NDArray[np.float64]:
    """An even grid (log or linear) over the range of the recordings' peaks."""
    pre, post = _peaks(recs, policy.max_delay_s)
    peaks = np.array(pre + post, dtype=float)
    if peaks.size == 0:
        return np.array([1.0])
    hi = float(np.max(peaks))
    lo = float(np.quantile(peaks, 0.02))
    if log_scale:
        positive = peaks[peaks > 0]
        if positive.size == 0:
            return np.array([1.0])
        hi = float(positive.max())
        lo = max(float(positive.min()), hi * 1e-4)
        return np.geomspace(lo, hi, n) if hi > lo else np.array([hi])
    return np.linspace(lo, hi, n) if hi > lo else np.array([hi])
