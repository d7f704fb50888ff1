"""Choosing each detector's threshold on the calibration split.

The rule, applied identically to every detector: among candidate thresholds,
keep those whose false-alarm rate on the calibration split is at most the
target (false alarms per hour of non-collision operation); of those, take the
one with the highest detection rate, then the shortest median delay, then the
lowest threshold — and, when higher thresholds are as good on the detection
rate, the median and the 95th-percentile delay, the middle of that run
(geometric for positive scores). The lowest one sits just above the highest
non-contact score of the calibration recordings, an edge that new recordings
of the same length cross about as often as not. If none meets the target,
take the one with the fewest false alarms. The scored (test) split is never
looked at.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from detection.metrics import AlarmPolicy, Summary, SweepRecordings, threshold_sweep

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
    prepared = SweepRecordings(recs)  # once for the sweep and the margin's binary search
    sweep = threshold_sweep(prepared, cand, policy)
    fa = np.nan_to_num(sweep.false_alarms_per_h, nan=0.0)
    det = np.nan_to_num(sweep.detection_rate, nan=0.0)
    delay = np.nan_to_num(sweep.median_delay_ms, nan=math.inf)
    ok = fa <= fa_target_per_h + 1e-12
    if ok.any():
        idx = np.flatnonzero(ok)
        # lexicographic: max detection, min delay, min threshold
        order = np.lexsort((cand[idx], delay[idx], -det[idx]))
        best = int(idx[order[0]])
        margin = _with_margin(recs, prepared, policy, float(det[best]), float(delay[best]),
                              float(np.nan_to_num(sweep.p95_delay_ms, nan=math.inf)[best]), float(cand[best]),
                              fa_target_per_h)
        if margin is not None:
            return ThresholdChoice(margin[0], margin[1], True, int(cand.size))
    else:
        order = np.lexsort((-cand, sweep.false_alarms))
        best = int(order[0])
    return ThresholdChoice(float(cand[best]), sweep.summaries[best], bool(ok.any()), int(cand.size))


def _delay_steps(recs: Sequence[Recording], max_delay_s: float, above: float) -> NDArray[np.float64]:
    """Every threshold above ``above`` at which a contact's detection delay changes (sorted).

    A contact is first crossed at the first sample of its detection window
    whose score reaches the threshold, so its delay changes exactly at the
    running maxima of the window's scores.
    """
    steps = []
    for t, s, tc in recs:
        if tc is None:
            continue
        win = s[(t >= tc) & (t <= tc + max_delay_s)]
        win = np.where(np.isfinite(win), win, -np.inf)
        if win.size:
            run = np.maximum.accumulate(win)
            steps.append(run[run > above])
    return np.unique(np.concatenate(steps)) if steps else np.array([], dtype=float)


def _with_margin(recs: Sequence[Recording], prepared: SweepRecordings, policy: AlarmPolicy, det: float, delay: float, p95: float, lo: float,
                 fa_target_per_h: float) -> tuple[float, Summary] | None:
    """The middle of the range of thresholds as good as ``lo`` (same detection, same median and p95 delay).

    ``lo`` sits just above the highest score the calibration recordings reached
    without contact: on new recordings of the same length that maximum is
    exceeded about as often as not. Every threshold of the range is as good on
    the calibration split, so the middle (geometric for positive scores) keeps
    the most margin to both ends. Above ``lo`` there is no false alarm and the
    delays only grow with the threshold, so the range ends at the last delay
    step that keeps both (binary search). None when no step above ``lo`` keeps them.
    """

    def same(th: float) -> tuple[bool, Summary]:
        sweep = threshold_sweep(prepared, np.array([th]), policy)
        fa = float(np.nan_to_num(sweep.false_alarms_per_h, nan=0.0)[0])
        d = float(np.nan_to_num(sweep.detection_rate, nan=0.0)[0])
        m = float(np.nan_to_num(sweep.median_delay_ms, nan=math.inf)[0])
        q = float(np.nan_to_num(sweep.p95_delay_ms, nan=math.inf)[0])
        return fa <= fa_target_per_h + 1e-12 and d == det and m == delay and q == p95, sweep.summaries[0]

    steps = _delay_steps(recs, policy.max_delay_s, lo)
    a, b = 0, steps.size  # steps[:a] keep the tie (none known yet), steps[b:] break it
    while a < b:
        mid = (a + b) // 2
        if same(float(steps[mid]))[0]:
            a = mid + 1
        else:
            b = mid
    if a == 0:
        return None
    hi = float(steps[a - 1])
    th = math.sqrt(lo * hi) if lo > 0.0 else 0.5 * (lo + hi)
    ok, summary = same(th)
    return (th, summary) if ok else None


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
