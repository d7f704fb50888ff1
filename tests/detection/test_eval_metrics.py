"""Metrics on hand-made cases: detectors that fire at known samples, or never."""

from __future__ import annotations

import math

import numpy as np
import pytest

from detection.metrics import (
    AlarmPolicy,
    alarm_indices,
    score_case,
    summarize,
    threshold_sweep,
)
from teleop.core.errors import ConfigError

RATE_HZ = 100.0
T = np.arange(1000) / RATE_HZ  # 10 s at 100 Hz
CONTACT_S = 6.005  # between samples 600 and 601: sample 601 is the first after contact


def fires_at(*indices: int, n: int = T.size) -> np.ndarray:
    s = np.zeros(n)
    for i in indices:
        s[i : i + 3] = 20.0  # a short burst, one rising edge
    return s


def test_alarm_is_a_rising_edge_and_nan_is_below():
    s = np.array([0, 11, 12, 0, np.nan, 15, 15, 9, 10], float)
    t = np.arange(s.size, dtype=float)
    assert alarm_indices(t, s, 10.0, refractory_s=0.0).tolist() == [1, 5, 8]


def test_refractory_merges_crossings():
    s = np.array([0, 11, 0, 11, 0, 0, 11], float)
    t = np.arange(s.size, dtype=float)
    assert alarm_indices(t, s, 10.0, refractory_s=3.0).tolist() == [1, 6]


def test_detector_firing_at_known_index():
    alarms = alarm_indices(T, fires_at(611), 10.0)
    out = score_case(T, alarms, CONTACT_S)
    assert out.detected and out.false_alarms == 0
    assert out.delay_samples == 10
    assert out.delay_s == pytest.approx(6.11 - CONTACT_S)
    assert out.non_collision_s == pytest.approx(CONTACT_S)


def test_firing_on_first_sample_after_contact_is_zero_samples():
    out = score_case(T, alarm_indices(T, fires_at(601), 10.0), CONTACT_S)
    assert out.delay_samples == 0
    assert out.delay_s == pytest.approx(0.005)


def test_early_alarm_is_false_and_late_alarm_is_missed():
    policy = AlarmPolicy(refractory_s=0.5, max_delay_s=0.5)
    early = score_case(T, alarm_indices(T, fires_at(300), 10.0, 0.5), CONTACT_S, policy)
    assert early.false_alarms == 1 and not early.detected
    late = score_case(T, alarm_indices(T, fires_at(700), 10.0, 0.5), CONTACT_S, policy)
    assert late.false_alarms == 0 and not late.detected


def test_never_firing_detector():
    never = np.zeros(T.size)
    hit = score_case(T, alarm_indices(T, never, 10.0), CONTACT_S)
    quiet = score_case(T, alarm_indices(T, never, 10.0), None)
    s = summarize([hit, quiet])
    assert s.n_contacts == 1 and s.n_detected == 0
    assert s.detection_rate == 0.0
    assert s.false_alarms == 0 and s.false_alarms_per_h == 0.0
    assert s.non_collision_h == pytest.approx((CONTACT_S + T[-1]) / 3600)
    assert s.delay.n == 0 and math.isnan(s.delay.median_ms)


def test_summary_counts_false_alarms_per_hour_and_delays():
    # tissue-only session 10 s long, two alarms 2 s apart
    quiet = score_case(T, alarm_indices(T, fires_at(100, 300), 10.0), None)
    assert quiet.false_alarms == 2
    hits = [score_case(T, alarm_indices(T, fires_at(601 + d), 10.0), CONTACT_S) for d in range(0, 21)]
    s = summarize([quiet, *hits])
    assert s.detection_rate == 1.0 and s.clean_detection_rate == 1.0
    assert s.false_alarms_per_h == pytest.approx(2 / ((T[-1] + 21 * CONTACT_S) / 3600))
    assert s.delay.median_samples == 10 and s.delay.max_samples == 20
    assert s.delay.p95_samples == pytest.approx(19.0)
    assert s.delay.max_ms == pytest.approx((6.21 - CONTACT_S) * 1e3)


def test_clean_detection_excludes_cases_with_an_earlier_false_alarm():
    both = score_case(T, alarm_indices(T, fires_at(200, 605), 10.0), CONTACT_S)
    assert both.detected and both.false_alarms == 1
    s = summarize([both])
    assert s.detection_rate == 1.0 and s.clean_detection_rate == 0.0


def test_sweep_is_monotone_on_a_ramp_score():
    # score rises linearly after contact: a higher threshold fires later
    score = np.clip((T - CONTACT_S) * 100.0, 0.0, None)
    score[200:205] = 3.0  # a disturbance below most thresholds
    sweep = threshold_sweep([(T, score, CONTACT_S)], [2.0, 5.0, 10.0, 50.0])
    assert sweep.false_alarms.tolist() == [1, 0, 0, 0]
    delays = sweep.median_delay_ms
    assert np.all(np.diff(delays) > 0)
    assert delays[2] == pytest.approx(100.0, abs=10.0)


@pytest.mark.parametrize("field,value", [("refractory_s", -1.0), ("max_delay_s", 0.0)])
def test_policy_validation_names_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        AlarmPolicy(**{field: value})
