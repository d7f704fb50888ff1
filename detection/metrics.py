"""Detection metrics: detection rate, false alarms per hour, detection delay.

All functions are pure and work on numpy arrays of one recording at a time
(:func:`alarm_indices`, :func:`score_case`) or on a list of per-case outcomes
(:func:`summarize`, :func:`threshold_sweep`).

Conventions (the yardstick every detector is measured with)
-----------------------------------------------------------
- A detector produces a **score** per sample; higher means "more like a bone
  contact". It **alarms** at sample ``i`` when ``score[i] >= threshold`` and
  ``score[i-1] < threshold`` (a rising edge). After an alarm the detector is
  considered held for ``refractory_s`` (the clamp is engaged and the operator
  acknowledges); crossings inside that time belong to the same alarm.
  NaN scores count as "below threshold".
- A recording has a true contact time ``contact_time_s`` (or ``None`` for a
  tissue-only session). **Non-collision operation** is everything before the
  contact (the whole recording when there is none).
- An alarm at ``t < contact_time_s`` is a **false alarm**. The first alarm at
  ``contact_time_s <= t <= contact_time_s + max_delay_s`` is the
  **detection**; a case with no such alarm is **missed** (an alarm later than
  ``max_delay_s`` is useless for safety and also counts as missed).
- **Delay** is measured from the true contact: in milliseconds
  ``t_alarm - contact_time_s`` and in samples ``i_alarm - i_contact``, where
  ``i_contact`` is the first sample at or after the contact (the first sample
  that can carry any information about it), so a detector that fires on that
  very sample has a delay of 0 samples.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from teleop.core.validation import check_number

__all__ = [
    "AlarmPolicy",
    "CaseOutcome",
    "DelayStats",
    "Summary",
    "SweepRecordings",
    "SweepResult",
    "alarm_indices",
    "score_case",
    "summarize",
    "threshold_sweep",
]

SECONDS_PER_HOUR = 3600.0


@dataclass(frozen=True)
class AlarmPolicy:
    """How scores become alarms and alarms become detections.

    Attributes
    ----------
    refractory_s : float
        Seconds after an alarm during which further crossings are the same
        alarm (s, >= 0).
    max_delay_s : float
        Latest alarm after the true contact that still counts as a detection
        (s, > 0).
    """

    refractory_s: float = 1.0
    max_delay_s: float = 1.0

    def __post_init__(self) -> None:
        check_number(self, "refractory_s", "s", lo=0.0)
        check_number(self, "max_delay_s", "s", lo=0.0, lo_open=True)


@dataclass(frozen=True)
class CaseOutcome:
    """How one detector did on one recording at one threshold.

    Attributes
    ----------
    has_contact : bool
        The recording contains a true contact.
    detected : bool
        An alarm fell inside ``[contact, contact + max_delay]``.
    delay_samples : int | None
        Samples from the first sample at/after contact to the detecting alarm.
    delay_s : float | None
        Seconds from the true contact to the detecting alarm.
    false_alarms : int
        Alarms before the contact (all alarms if there is no contact).
    non_collision_s : float
        Seconds of non-collision operation in this recording.
    first_alarm_s : float | None
        Time of the first alarm anywhere in the recording.
    """

    has_contact: bool
    detected: bool
    delay_samples: int | None
    delay_s: float | None
    false_alarms: int
    non_collision_s: float
    first_alarm_s: float | None


@dataclass(frozen=True)
class DelayStats:
    """Median, 95th percentile and maximum of the detection delays."""

    n: int
    median_samples: float
    p95_samples: float
    max_samples: float
    median_ms: float
    p95_ms: float
    max_ms: float

    @staticmethod
    def of(delay_samples: ArrayLike, delay_s: ArrayLike) -> DelayStats:
        ds = np.asarray(delay_samples, dtype=float)
        dt = np.asarray(delay_s, dtype=float) * 1e3
        if ds.size == 0:
            nan = math.nan
            return DelayStats(0, nan, nan, nan, nan, nan, nan)
        return DelayStats(
            n=int(ds.size),
            median_samples=float(np.median(ds)),
            p95_samples=float(np.percentile(ds, 95)),
            max_samples=float(np.max(ds)),
            median_ms=float(np.median(dt)),
            p95_ms=float(np.percentile(dt, 95)),
            max_ms=float(np.max(dt)),
        )


@dataclass(frozen=True)
class Summary:
    """Aggregate over a set of recordings for one detector at one threshold.

    ``detection_rate`` is NaN when no recording has a contact;
    ``false_alarms_per_h`` is NaN when there is no non-collision time.
    ``clean_detection_rate`` counts only contacts detected without any false
    alarm earlier in the same recording (what the operator would experience).
    """

    n_cases: int
    n_contacts: int
    n_detected: int
    n_clean_detected: int
    detection_rate: float
    clean_detection_rate: float
    false_alarms: int
    non_collision_h: float
    false_alarms_per_h: float
    delay: DelayStats


def alarm_indices(
    t_s: ArrayLike, score: ArrayLike, threshold: float, refractory_s: float = 1.0
) -> NDArray[np.intp]:
    """Indices of the samples at which a detector alarms.

    Parameters
    ----------
    t_s : array_like
        Sample times (s), increasing.
    score : array_like
        Detector score per sample; NaN is treated as below threshold.
    threshold : float
        Alarm when ``score >= threshold``.
    refractory_s : float
        Crossings within this many seconds after an alarm are the same alarm.

    Returns
    -------
    numpy.ndarray
        Increasing sample indices of the alarms.
    """
    t = np.asarray(t_s, dtype=float)
    s = np.asarray(score, dtype=float)
    if t.shape != s.shape or t.ndim != 1:
        raise ValueError(f"t_s and score must be 1-D of equal length, got {t.shape} and {s.shape}")
    above = s >= threshold  # NaN compares False: below threshold
    if above.size == 0:
        return np.empty(0, dtype=np.intp)
    edges = np.flatnonzero(above & ~np.concatenate(([False], above[:-1])))
    if refractory_s <= 0.0 or edges.size <= 1:
        return edges.astype(np.intp)
    kept = [int(edges[0])]
    last_t = t[edges[0]]
    # Few edges per recording: a Python loop over edges (not samples) is cheap.
    for i in edges[1:]:
        if t[i] - last_t >= refractory_s:
            kept.append(int(i))
            last_t = t[i]
    return np.asarray(kept, dtype=np.intp)


def score_case(
    t_s: ArrayLike,
    alarms: ArrayLike,
    contact_time_s: float | None,
    policy: AlarmPolicy = AlarmPolicy(),
) -> CaseOutcome:
    """Outcome of one recording given the alarm indices of a detector.

    Parameters
    ----------
    t_s : array_like
        Sample times (s), increasing.
    alarms : array_like of int
        Alarm sample indices (from :func:`alarm_indices`).
    contact_time_s : float or None
        True contact time (s), or None for a recording without contact.
    policy : AlarmPolicy
        ``max_delay_s`` decides which alarm after contact is a detection.
    """
    t = np.asarray(t_s, dtype=float)
    idx = np.asarray(alarms, dtype=np.intp)
    if t.size == 0:
        raise ValueError("empty recording")
    first_alarm = float(t[idx[0]]) if idx.size else None
    if contact_time_s is None:
        return CaseOutcome(
            has_contact=False,
            detected=False,
            delay_samples=None,
            delay_s=None,
            false_alarms=int(idx.size),
            non_collision_s=float(t[-1] - t[0]),
            first_alarm_s=first_alarm,
        )
    tc = float(contact_time_s)
    t_alarm = t[idx]
    false_alarms = int(np.count_nonzero(t_alarm < tc))
    non_collision_s = float(np.clip(tc, t[0], t[-1]) - t[0])
    after = idx[(t_alarm >= tc) & (t_alarm <= tc + policy.max_delay_s)]
    if after.size == 0:
        return CaseOutcome(True, False, None, None, false_alarms, non_collision_s, first_alarm)
    i_alarm = int(after[0])
    i_contact = int(np.searchsorted(t, tc, side="left"))
    return CaseOutcome(
        has_contact=True,
        detected=True,
        delay_samples=i_alarm - i_contact,
        delay_s=float(t[i_alarm] - tc),
        false_alarms=false_alarms,
        non_collision_s=non_collision_s,
        first_alarm_s=first_alarm,
    )


def summarize(outcomes: Sequence[CaseOutcome]) -> Summary:
    """Aggregate per-recording outcomes into rates and delay statistics."""
    contacts = [o for o in outcomes if o.has_contact]
    detected = [o for o in contacts if o.detected]
    clean = [o for o in detected if o.false_alarms == 0]
    fa = sum(o.false_alarms for o in outcomes)
    nc_h = sum(o.non_collision_s for o in outcomes) / SECONDS_PER_HOUR
    return Summary(
        n_cases=len(outcomes),
        n_contacts=len(contacts),
        n_detected=len(detected),
        n_clean_detected=len(clean),
        detection_rate=len(detected) / len(contacts) if contacts else math.nan,
        clean_detection_rate=len(clean) / len(contacts) if contacts else math.nan,
        false_alarms=fa,
        non_collision_h=nc_h,
        false_alarms_per_h=fa / nc_h if nc_h > 0 else math.nan,
        delay=DelayStats.of(
            [o.delay_samples for o in detected if o.delay_samples is not None],
            [o.delay_s for o in detected if o.delay_s is not None],
        ),
    )


@dataclass(frozen=True)
class SweepResult:
    """Rates and delays of one detector over a grid of thresholds.

    Every array has one entry per threshold (the delay-vs-false-alarm curve).
    """

    thresholds: NDArray[np.float64]
    detection_rate: NDArray[np.float64]
    false_alarms_per_h: NDArray[np.float64]
    false_alarms: NDArray[np.int64]
    median_delay_ms: NDArray[np.float64]
    p95_delay_ms: NDArray[np.float64]
    summaries: tuple[Summary, ...]


class SweepRecordings:
    """Recordings prepared once for many thresholds (:func:`threshold_sweep`).

    Scoring a recording at one threshold from scratch costs a handful of numpy
    calls (``alarm_indices`` then ``score_case``); a sweep or a calibration
    asks that for every threshold of a grid, so most of the time went into
    call overhead. Prepared, a recording keeps its rising-edge *candidates*:
    sample ``i`` alarms at threshold ``th`` exactly when
    ``score[i-1] < th <= score[i]`` (a NaN score counts as -inf, and the
    first sample has -inf before it), so the edges at ``th`` are the
    candidates ``lo < th <= hi``. Sorted by ``hi``, the candidates that can fire at a
    high threshold are a short prefix, scored in plain Python; a long prefix
    (a low threshold in noise) takes one vectorised mask. The outcomes are
    those of ``score_case(t, alarm_indices(t, s, th, refractory), tc,
    policy)`` exactly (the same comparisons and float operations;
    ``tests/detection/test_sweep_fast.py`` compares them field by field over
    generated recordings).

    Parameters
    ----------
    recordings : sequence of (t_s, score, contact_time_s)
        As for :func:`threshold_sweep`.
    """

    __slots__ = ("_recs", "_prepared")

    #: up to this many candidates at or above a threshold are filtered in Python; more take numpy
    _PYTHON_PREFIX = 48

    def __init__(self, recordings: Sequence[tuple[ArrayLike, ArrayLike, float | None]]) -> None:
        self._recs = [(np.asarray(t, float), np.asarray(s, float), tc) for t, s, tc in recordings]
        self._prepared = [_prepare(t, s, tc) for t, s, tc in self._recs]

    def __len__(self) -> int:
        return len(self._recs)

    def outcomes(self, threshold: float, policy: AlarmPolicy) -> list[CaseOutcome]:
        """Every recording's outcome at ``threshold`` (in input order)."""
        th = float(threshold)
        out = []
        for (t, s, tc), prep in zip(self._recs, self._prepared):
            if prep is None or th == -math.inf:
                # what the fast form cannot express (bad shapes, an empty recording, th = -inf,
                # where NaN and -inf differ): the reference functions, errors included
                out.append(score_case(t, alarm_indices(t, s, th, policy.refractory_s), tc, policy))
            else:
                out.append(prep.outcome(th, policy))
        return out


class _Prepared:
    """One recording's rising-edge candidates, sorted by the score they reach (see SweepRecordings)."""

    __slots__ = ("t", "tc", "non_collision_s", "i_contact", "hi_asc", "lo_desc", "idx_desc",
                 "lo", "hi", "idx")

    def __init__(self, t: NDArray[np.float64], s: NDArray[np.float64], tc: float | None) -> None:
        c = np.where(np.isnan(s), -np.inf, s)
        prev = np.concatenate(([-np.inf], c[:-1]))
        cand = np.flatnonzero(c > prev)
        self.idx = cand
        self.lo = prev[cand]
        self.hi = c[cand]
        order = np.argsort(-self.hi, kind="stable")
        self.hi_asc: list[float] = self.hi[order[::-1]].tolist()  # ascending (bisect)
        self.lo_desc: list[float] = self.lo[order].tolist()
        self.idx_desc: list[int] = cand[order].tolist()
        self.t: list[float] = t.tolist()
        if tc is None:
            self.tc = None
            self.non_collision_s = float(t[-1] - t[0])
            self.i_contact = 0
        else:
            self.tc = float(tc)
            self.non_collision_s = float(np.clip(self.tc, t[0], t[-1]) - t[0])
            self.i_contact = int(np.searchsorted(t, self.tc, side="left"))

    def edges(self, th: float) -> list[int]:
        if th != th:  # NaN: no score reaches it
            return []
        # candidates whose score reaches th: the first k of the descending order
        k = len(self.idx_desc) - bisect_left(self.hi_asc, th)
        if k == 0:
            return []
        if k <= SweepRecordings._PYTHON_PREFIX:
            lo = self.lo_desc
            idx = self.idx_desc
            return sorted(idx[j] for j in range(k) if lo[j] < th)
        sel = self.idx[(self.lo < th) & (self.hi >= th)]
        return sel.tolist()

    def outcome(self, th: float, policy: AlarmPolicy) -> CaseOutcome:
        t = self.t
        alarms = self.edges(th)
        refractory = policy.refractory_s
        if refractory > 0.0 and len(alarms) > 1:
            kept = [alarms[0]]
            last_t = t[alarms[0]]
            for i in alarms[1:]:
                if t[i] - last_t >= refractory:
                    kept.append(i)
                    last_t = t[i]
            alarms = kept
        first_alarm = t[alarms[0]] if alarms else None
        tc = self.tc
        if tc is None:
            return CaseOutcome(False, False, None, None, len(alarms), self.non_collision_s, first_alarm)
        false_alarms = 0
        i_alarm = -1
        end = tc + policy.max_delay_s
        for i in alarms:
            ti = t[i]
            if ti < tc:
                false_alarms += 1
            elif i_alarm < 0 and ti <= end:
                i_alarm = i
        if i_alarm < 0:
            return CaseOutcome(True, False, None, None, false_alarms, self.non_collision_s, first_alarm)
        return CaseOutcome(True, True, i_alarm - self.i_contact, t[i_alarm] - tc, false_alarms,
                           self.non_collision_s, first_alarm)


def _prepare(t: NDArray[np.float64], s: NDArray[np.float64], tc: float | None) -> _Prepared | None:
    if t.ndim != 1 or t.shape != s.shape or t.size == 0:
        return None
    return _Prepared(t, s, tc)


def threshold_sweep(
    recordings: Sequence[tuple[ArrayLike, ArrayLike, float | None]] | SweepRecordings,
    thresholds: ArrayLike,
    policy: AlarmPolicy = AlarmPolicy(),
) -> SweepResult:
    """Evaluate a detector's score traces at every threshold of a grid.

    Parameters
    ----------
    recordings : sequence of (t_s, score, contact_time_s), or SweepRecordings
        One score trace per recording; the scores do not depend on the
        threshold, so one detector run per recording serves the whole sweep.
        Pass :class:`SweepRecordings` to prepare them once for several sweeps.
    thresholds : array_like
        Thresholds to evaluate.
    policy : AlarmPolicy
        Refractory time and maximum delay.
    """
    thr = np.asarray(thresholds, dtype=float).ravel()
    recs = recordings if isinstance(recordings, SweepRecordings) else SweepRecordings(recordings)
    summaries = [summarize(recs.outcomes(float(th), policy)) for th in thr]
    return SweepResult(
        thresholds=thr,
        detection_rate=np.array([s.detection_rate for s in summaries]),
        false_alarms_per_h=np.array([s.false_alarms_per_h for s in summaries]),
        false_alarms=np.array([s.false_alarms for s in summaries], dtype=np.int64),
        median_delay_ms=np.array([s.delay.median_ms for s in summaries]),
        p95_delay_ms=np.array([s.delay.p95_ms for s in summaries]),
        summaries=tuple(summaries),
    )
