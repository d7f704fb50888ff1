"""The prepared sweep (``SweepRecordings``) gives the reference outcomes exactly.

Reference: ``score_case(t, alarm_indices(t, s, th, refractory), tc, policy)``
per recording and threshold, the definition in ``detection.metrics``. The
prepared form must equal it field by field (``==`` on floats, no tolerance)
for every threshold, including thresholds equal to a score, just above or
below one, NaN scores, ties, plateaus, infinities and recordings without
contact, and whichever of its two filtering branches (Python prefix, numpy
mask) a threshold takes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection.metrics import (
    AlarmPolicy,
    SweepRecordings,
    alarm_indices,
    score_case,
    summarize,
    threshold_sweep,
)

#: a small alphabet of scores makes ties, plateaus and equal thresholds common
_VALUES = [-math.inf, -2.0, 0.0, 0.5, 1.0, 1.0 + 1e-12, 3.0, 7.5, 10.0, 40.0, math.inf, math.nan]


def _reference(recs, th, policy):
    return [score_case(t, alarm_indices(t, s, th, policy.refractory_s), tc, policy) for t, s, tc in recs]


def _thresholds(recs):
    """Every score value, its neighbours, and a few values between and beyond."""
    vals = {v for _, s, _ in recs for v in np.asarray(s).tolist() if v == v}
    out = set()
    for v in vals:
        out.add(v)
        if math.isfinite(v):
            out.add(float(np.nextafter(v, math.inf)))
            out.add(float(np.nextafter(v, -math.inf)))
    return sorted(out | {-1e9, 0.25, 5.0, 1e9, math.inf, math.nan})


@st.composite
def recordings(draw):
    n_recs = draw(st.integers(1, 4))
    recs = []
    for _ in range(n_recs):
        n = draw(st.integers(1, 160))
        dt = draw(st.sampled_from([0.01, 0.001, 0.25]))
        t = np.arange(n) * dt + draw(st.sampled_from([0.0, 3.0]))
        if draw(st.booleans()):
            s = np.array(draw(st.lists(st.sampled_from(_VALUES), min_size=n, max_size=n)), float)
        else:  # noise with bursts: long candidate lists (the numpy branch)
            rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
            s = rng.normal(0.0, 1.0, n)
            s[rng.random(n) < 0.05] = np.nan
        tc = draw(st.one_of(st.none(), st.floats(t[0] - 1.0, t[-1] + 1.0, allow_nan=False)))
        recs.append((t, s, tc))
    return recs


@settings(max_examples=150, deadline=None)
@given(recs=recordings(), refractory=st.sampled_from([0.0, 0.02, 1.0]),
       max_delay=st.sampled_from([0.001, 0.05, 1.0]))
def test_prepared_outcomes_equal_the_reference(recs, refractory, max_delay):
    policy = AlarmPolicy(refractory_s=refractory, max_delay_s=max_delay)
    prepared = SweepRecordings(recs)
    for th in _thresholds(recs):
        assert prepared.outcomes(th, policy) == _reference(recs, th, policy), th


def test_both_filtering_branches_on_a_long_noisy_recording():
    rng = np.random.default_rng(7)
    t = np.arange(5000) * 0.001
    s = rng.normal(0.0, 1.0, t.size)
    s[3000:3040] = np.linspace(0.0, 60.0, 40)
    recs = [(t, s, 3.0), (t, -s, None)]
    policy = AlarmPolicy(refractory_s=0.05, max_delay_s=1.0)
    prepared = SweepRecordings(recs)
    # low thresholds leave thousands of candidates (numpy), high ones a few (Python)
    for th in np.concatenate((np.linspace(-3.0, 3.0, 25), np.linspace(3.0, 61.0, 25))):
        assert prepared.outcomes(float(th), policy) == _reference(recs, float(th), policy)


def test_sweep_summaries_equal_the_reference_loop():
    rng = np.random.default_rng(3)
    recs = []
    for k in range(6):
        t = np.arange(800) / 100.0
        s = np.abs(rng.normal(0.0, 2.0, t.size))
        tc = None if k % 3 == 0 else 5.0 + 0.1 * k
        if tc is not None:
            s[int(tc * 100) + 2:] += 30.0
        recs.append((t, s, tc))
    grid = np.linspace(0.0, 40.0, 33)
    policy = AlarmPolicy()
    sweep = threshold_sweep(recs, grid, policy)
    again = threshold_sweep(SweepRecordings(recs), grid, policy)
    for i, th in enumerate(grid):
        expected = summarize(_reference(recs, float(th), policy))
        assert sweep.summaries[i] == expected == again.summaries[i]


def test_bad_recordings_still_raise_as_the_reference():
    t = np.arange(5, dtype=float)
    with pytest.raises(ValueError, match="equal length"):
        SweepRecordings([(t, np.zeros(4), None)]).outcomes(1.0, AlarmPolicy())
    with pytest.raises(ValueError, match="empty recording"):
        SweepRecordings([(np.array([]), np.array([]), None)]).outcomes(1.0, AlarmPolicy())
