"""The scenario suite: deterministic, truthful ground truth, faults as specified."""

from __future__ import annotations

import numpy as np
import pytest

from detection.datasets import CALIBRATION, TEST, suite
from detection.datasets.faults import SensorFaults, apply_faults
from detection.datasets.generate import generate
from detection.datasets.motion import MM, MotionProfile
from detection.datasets.scenarios import (
    GAP_M,
    PAPER_IDS,
    POST_CONTACT_S,
    Scenario,
    _after_pause,
    _protocol,
    _tissue_session,
)
from teleop.core.errors import ConfigError, UserError

PROTOCOL = Scenario("paper/4.5", "paper 100 Hz", "4.5", _protocol)


def test_same_seed_same_case_other_seed_other_case():
    a = generate(PROTOCOL, TEST, 7)
    b = generate(PROTOCOL, TEST, 7)
    c = generate(PROTOCOL, TEST, 8)
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.force_n, b.force_n)
    assert a.contact_time_s == b.contact_time_s
    assert not np.array_equal(a.force_n[: c.force_n.size], c.force_n[: a.force_n.size])


def test_contact_where_the_motion_closes_the_gap():
    case = generate(PROTOCOL, CALIBRATION, 1)
    v = 9e-3  # experiment 4.5: 9 mm/s
    profile = _protocol(v, np.random.default_rng(0))
    # commanded travel reaches the contact at the end of the push segment
    expected = float(profile.segment_ends_s()[-1])
    assert case.contact_time_s == pytest.approx(expected, abs=0.05)
    assert case.t_s[-1] == pytest.approx(case.contact_time_s + POST_CONTACT_S, abs=0.02)
    # tissue pulls (+) before contact, the bone pushes (-) after it
    before = case.force_n[case.t_s < case.contact_time_s - 0.05]
    after = case.force_n[case.t_s > case.contact_time_s + 0.3]
    assert before.min() > 0 and after.max() < 0
    assert case.sample_rate_hz == 100.0 and case.noise_sigma_n > 0


def test_tissue_only_session_never_touches_and_lasts_its_duration():
    sc = Scenario("tissue-only/1.4", "tissue only", "1.4", _tissue_session(12.0), contact=False, duration_s=12.0)
    case = generate(sc, TEST, 3)
    assert case.contact_time_s is None and not case.has_contact
    assert case.duration_s == pytest.approx(12.0, abs=0.05)


def test_contact_after_a_pause_profile():
    prof = _after_pause(0.2, 1.0)(1e-3, np.random.default_rng(0))
    ends = prof.segment_ends_s()
    pos = prof.position(ends)
    assert pos[-1] == pytest.approx(0.0, abs=1e-12)  # contact at the end of the last segment
    assert prof.segments[-2].vel_mps == 0.0 and prof.segments[-2].duration_s == 1.0
    assert pos[-2] == pytest.approx(-0.2 * MM)


def test_motion_position_integrates_velocity():
    prof = MotionProfile.of([(0.2, 0.0), (1.0, -2e-3), (0.5, 1e-3)], tremor_amplitude_m=0.05 * MM, tremor_from_s=1.2)
    t = np.linspace(0, 3, 30001)
    v = prof.velocity(t)
    x_num = np.concatenate(([0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(t))))
    np.testing.assert_allclose(prof.position(t), x_num, atol=5e-7)
    with pytest.raises(ConfigError, match="duration_s"):
        MotionProfile.of([(0.0, 1.0)])


def test_faults_are_injected_before_contact_only():
    t = np.arange(0, 20, 0.01)
    f = np.ones_like(t)
    rng = np.random.default_rng(1)
    spikes = SensorFaults(spike_rate_hz=2.0, spike_amplitude_n=0.5)
    t2, f2 = apply_faults(t, f, spikes, rng, clean_until_s=10.0)
    changed = np.flatnonzero(f2 != 1.0)
    assert 10 <= changed.size <= 40 and t2[changed].max() < 10.0
    assert np.allclose(np.abs(f2[changed] - 1.0), 0.5)
    t3, _ = apply_faults(t, f, SensorFaults(dropout_rate_hz=1.0, dropout_max_samples=5), rng)
    assert t3.size < t.size and np.all(np.diff(t3) > 0)
    _, f4 = apply_faults(t, f, SensorFaults(bias_step_n=-0.3, bias_step_at=0.5), rng)
    assert f4[t < 9.99].max() == 1.0 and f4[-1] == pytest.approx(0.7)
    with pytest.raises(ConfigError, match="spike_rate_hz"):
        SensorFaults(spike_rate_hz=-1.0)


def test_suites_cover_the_required_conditions():
    full = suite("full")
    names = [sc.name for sc in full.scenarios]
    assert len(names) == len(set(names))
    assert {f"paper/{e}" for e in PAPER_IDS} <= set(names)
    groups = {sc.group for sc in full.scenarios}
    for needed in ("paper 100 Hz", "noise 0.005 N", "noise 0.1 N", "1 kHz", "irregular motion",
                   "contact after pause", "speed change", "reversal", "tremor", "tissue only",
                   "fault: spikes", "fault: dropouts", "fault: bias-step"):
        assert needed in groups
    assert set(full.calibration_seeds).isdisjoint(full.test_seeds)
    # the extra calibration recordings of the noisy sensors (tissue-only minutes and protocol runs) are
    # calibration only, never a test seed
    extra = [(sc, split, seed) for sc, split, seed in full.items() if seed not in full.calibration_seeds + full.test_seeds]
    assert extra and all(split == "calibration" and (sc.noise_sigma_n or 0.0) >= 0.05 for sc, split, seed in extra)
    assert {sc.contact for sc, _, _ in extra} == {True, False}
    assert [(sc.name, seed) for sc, split, seed in full.items() if split == "test"] == [
        (sc.name, seed) for sc in full.scenarios for seed in full.test_seeds]
    quick = suite("quick")
    assert set(quick.calibration_seeds).isdisjoint(quick.test_seeds)
    with pytest.raises(UserError, match="unknown suite"):
        suite("huge")
    assert GAP_M == pytest.approx(4 * MM)
