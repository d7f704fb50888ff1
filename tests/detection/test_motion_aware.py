"""The motion-aware detectors: physics claims and invariants, on generated and out-of-model curves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection import keys
from detection.contract import SensorContext
from detection.datasets.other_tissue import cases as other_tissue_cases
from detection.motion_aware import KalmanParams, StiffnessKalman, kalman_initial, kalman_step, stiffness_walk_for
from detection.registry import get, make
from plant.interface import AxisMode, AxisState, ForceSample

MOTION_KEYS = [k for k in keys.KEYS if k != "default" and get(k).needs_motion]
CTX = SensorContext(100.0, 0.005)


def _linear_tissue(speeds_mm_s, seconds_each=1.0, k_n_per_mm=0.8, rate=100.0, sigma=0.005, seed=0):
    """Force of a linear tissue (no bone) against travel at piecewise-constant speeds, white noise."""
    rng = np.random.default_rng(seed)
    v = np.repeat(np.asarray(speeds_mm_s, float) * 1e-3, int(seconds_each * rate))
    t = np.arange(v.size) / rate
    x = np.cumsum(v) / rate
    f = 5.0 - k_n_per_mm * 1e3 * x + rng.normal(0.0, sigma, v.size)
    return t, f, x, v


def test_the_production_detector_is_motion_aware():
    assert get("default").needs_motion and keys.PRODUCTION in MOTION_KEYS


@pytest.mark.parametrize("key", MOTION_KEYS)
def test_a_ninefold_speed_up_through_tissue_is_not_a_collision(key):
    # the force-vs-time slope jumps 9x (what fools the slope ratio); against travel nothing changes
    t, f, x, v = _linear_tissue([1, 9, 1, 3, 9, 1])
    det = make(key, CTX)
    s = det.score_curve(t, f, x, v)
    assert not np.any(s[np.isfinite(s)] >= det.threshold)
    paper = make("paper", CTX).score_curve(t, f)
    assert np.nanmax(paper) >= 7.0  # ... while the paper's ratio sees (most of) the speed ratio


@pytest.mark.parametrize("key", MOTION_KEYS)
def test_a_stiffness_step_to_bone_is_detected_within_two_samples(key):
    t, f, x, v = _linear_tissue([1.0] * 4)
    i0 = 250
    f = f - 9e3 * np.clip(x - x[i0 - 1], 0.0, None) * (np.arange(t.size) >= i0)  # 9 N/mm: the softest face
    det = make(key, CTX)
    s = det.score_curve(t, f, x, v)
    fired = np.flatnonzero(s >= det.threshold)
    assert fired.size and fired[0] >= i0
    if key != "stiffness-window":  # the window baseline needs its window to fill
        assert fired[0] - i0 <= 2


def test_the_filter_learns_the_tissue_stiffness_and_never_the_bone():
    t, f, x, v = _linear_tissue([2.0] * 3, k_n_per_mm=0.6)
    det = StiffnessKalman(KalmanParams(noise_sigma_n=0.005))
    for i in range(t.size):
        det.update(t[i], f[i], x[i], v[i], True)
    assert det.stiffness_n_per_m == pytest.approx(600.0, rel=0.15)
    for i in range(50):  # 50 samples pushing into 40 N/mm
        tt = t[-1] + (i + 1) * 0.01
        xx = x[-1] + (i + 1) * 2e-5
        det.update(tt, f[-1] - 4e4 * (i + 1) * 2e-5, xx, 0.002, True)
    assert det.stiffness_n_per_m <= det.params.max_tissue_stiffness_n_per_m


_step = st.tuples(
    st.floats(-5.0, 5.0),  # force change, N (anything the tissue, a spike or the bone could do)
    st.floats(-1e-4, 0.0),  # travel this sample, m: never toward the bone
    st.floats(-0.02, 1e-4),  # reported velocity, m/s: at most the standstill band toward the bone
    st.booleans(),  # drive servoing
)


@settings(max_examples=60, deadline=None)
@given(st.lists(_step, min_size=1, max_size=300), st.sampled_from(MOTION_KEYS))
def test_never_declares_while_the_axis_stands_still_or_moves_away(steps, key):
    det = make(key, CTX, threshold=1e-9)  # the most sensitive setting: any evidence would fire it
    t, f, x = 0.0, 3.0, 0.0
    for df, dx, vel, servo in steps:
        t += 0.01
        f += df
        x += dx
        out = det.step(ForceSample(t, f, 1), AxisState(t, x, vel, 0.0, AxisMode.VELOCITY if servo else AxisMode.DISABLED))
        assert not out.collision
        assert not out.score > 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-1e-4, 1e-4), st.floats(-0.02, 0.02)), min_size=1,
                max_size=200))
def test_the_kalman_core_is_pure_and_its_covariance_stays_valid(steps):
    p = KalmanParams(noise_sigma_n=0.005)
    state = kalman_initial()
    t, f, x = 0.0, 3.0, 0.0
    for df, dx, v in steps:
        t += 0.01
        f += df
        x += dx
        again = kalman_step(state, t, f, x, v, True, p)
        new, score = kalman_step(state, t, f, x, v, True, p)
        assert new == again[0] and (score == again[1] or (math.isnan(score) and math.isnan(again[1])))
        state = new
        pff, pkk, pcc = state[7], state[10], state[12]
        assert pff > 0.0 and pkk >= 0.0 and pcc >= 0.0
        assert 0.0 <= state[5] <= p.max_tissue_stiffness_n_per_m


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_out_of_model_tissue_every_contact_detected_and_no_false_alarm(rate):
    # Fung strips that go slack, drag of the surrounding tissue, Hertzian contact: not the rig's physics;
    # the production detector at its default threshold (nothing calibrated on these curves)
    for case in other_tissue_cases(rate_hz=rate):
        det = make("default", SensorContext(case.sample_rate_hz, case.noise_sigma_n))
        s = det.score_curve(case.t_s, case.force_n, case.pos_m, case.vel_mps)
        fired = case.t_s[s >= det.threshold]
        if case.contact_time_s is None:
            assert fired.size == 0, case.name
        else:
            assert fired.size and fired[0] >= case.contact_time_s, case.name
            assert fired[0] - case.contact_time_s <= 0.05, case.name


def _contact_at(i0, dip_mps, v_mm_s=1.0, k_bone_n_per_mm=40.0, spike=False):
    """Tissue at ``v_mm_s``; at sample i0 either bone (force falls with travel) or a one-sample -0.4 N spike,
    with the drive's measured velocity dipping by ``dip_mps`` in that sample."""
    t, f, x, v = _linear_tissue([v_mm_s] * 3)
    v = v.copy()
    if spike:
        f[i0] -= 0.4
    else:
        f = f - k_bone_n_per_mm * 1e3 * np.clip(x - x[i0 - 1], 0.0, None) * (np.arange(t.size) >= i0)
    v[i0] -= dip_mps
    return t, f, x, v


def test_a_contact_that_slows_the_drive_is_declared_in_its_first_sample():
    """Motion-corroborated evidence: the force's fall *and* the drive's dip decide on one sample."""
    i0 = 150
    det = make("default", CTX)
    s = det.score_curve(*_contact_at(i0, dip_mps=1.2e-4))
    assert s[i0 - 1] < det.threshold <= s[i0]
    # the same fall without the drive noticing needs a second sample (one sample adds at most max_step_llr)
    s = det.score_curve(*_contact_at(i0, dip_mps=0.0))
    assert s[i0] <= KalmanParams(noise_sigma_n=0.005).max_step_llr < det.threshold <= s[i0 + 1]


@pytest.mark.parametrize("dip_mps", [0.0, 2e-5, 5e-3])
def test_a_spike_is_never_declared_whatever_the_drive_does(dip_mps):
    """A -0.4 N one-sample spike: no dip, a dip inside the velocity noise, or a dip far beyond what
    0.4 N could cause (a commanded stop): each adds at most max_step_llr, below the threshold."""
    det = make("default", CTX)
    s = det.score_curve(*_contact_at(150, dip_mps=dip_mps, spike=True))
    assert np.nanmax(s) < det.threshold


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.6, 0.6), st.floats(0.0, 2e-4)), min_size=1, max_size=20),
       st.floats(0.5, 9.0))
def test_one_sample_adds_more_than_the_cap_only_when_the_drive_dips_with_the_force(events, v_mm_s):
    """Generated force jumps and velocity dips on a tissue approach: wherever a sample's score grew by more
    than max_step_llr, the drive's velocity fell below its recent mean by min_dip_mps .. max_dip_mps_per_n x the
    force's fall in that very sample."""
    p = KalmanParams(noise_sigma_n=0.005)
    t, f, x, v = _linear_tissue([v_mm_s] * 2)
    f, v = f.copy(), v.copy()
    idx = np.linspace(20, t.size - 5, len(events)).astype(int)
    for i, (df, dip) in zip(idx, events):
        f[i] += df
        v[i] -= dip
    state, prev = kalman_initial(), 0.0
    for i in range(t.size):
        v_ref = state[14] if i else v[0]  # the velocity's recent mean before this sample (KalmanState)
        state, score = kalman_step(state, float(t[i]), float(f[i]), float(x[i]), float(v[i]), True, p)
        if math.isfinite(score) and score - prev > p.max_step_llr + 1e-9:
            dip = v_ref - v[i]
            assert dip > p.min_dip_mps, (i, dip)
        prev = score if math.isfinite(score) else 0.0


def _tremor_into_bone(pause_s: float, k_bone_n_per_mm: float = 9.0):
    """Push into a 9 N/mm face at 1 mm/s in one-sample strokes (10 µm, less evidence than one declaration
    needs), each followed by a pause of ``pause_s`` (the axis standing still): a tremor on the bone."""
    rate, v = 100.0, 1e-3
    t, f, x, vel = [], [], [], []
    tt, xx, ff = 0.0, 0.0, 2.0
    for _ in range(60):  # tissue first: the filter learns it
        tt += 0.01; xx += v * 0.01; ff -= 0.8e3 * v * 0.01
        t.append(tt); f.append(ff); x.append(xx); vel.append(v)
    for _ in range(12):
        for _ in range(1):
            tt += 0.01; xx += v * 0.01; ff -= (0.8e3 + k_bone_n_per_mm * 1e3) * v * 0.01
            t.append(tt); f.append(ff); x.append(xx); vel.append(v)
        for _ in range(round(pause_s * rate)):
            tt += 0.01
            t.append(tt); f.append(ff); x.append(xx); vel.append(0.0)
    return (np.array(t), np.array(f) + np.random.default_rng(3).normal(0.0, 0.005, len(t)), np.array(x),
            np.array(vel))


def test_evidence_survives_the_short_pauses_of_a_tremor_and_not_a_long_stop():
    """Score 0 while the axis stands still (silent), but the evidence is kept for hold_evidence_s (0.1 s):
    short strokes into the softest face add up to a declaration; strokes 0.3 s apart never do."""
    p = KalmanParams(noise_sigma_n=0.005)
    det = make("default", CTX)
    assert det.params.hold_evidence_s == pytest.approx(0.1)
    t, f, x, v = _tremor_into_bone(0.05)
    s = det.score_curve(t, f, x, v)
    assert np.nanmax(s) >= det.threshold
    assert np.all(s[v <= 0.0] <= 0.0)  # silent while standing still
    det.reset()
    t, f, x, v = _tremor_into_bone(0.3)
    s = det.score_curve(t, f, x, v)
    assert np.nanmax(s) < det.threshold and np.nanmax(s) <= p.max_step_llr


def test_at_1_khz_no_single_sample_is_corroborated():
    """A 1 ms dip cannot tell a contact from a commanded stop: at 1 kHz every sample adds at most max_step_llr."""
    p = KalmanParams(noise_sigma_n=0.005)
    t, f, x, v = _linear_tissue([1.0] * 2, rate=1000.0)
    f, v = f.copy(), v.copy()
    f[1200] -= 0.4
    v[1200] -= 2e-4
    state, prev, steps = kalman_initial(), 0.0, []
    for i in range(t.size):
        state, score = kalman_step(state, float(t[i]), float(f[i]), float(x[i]), float(v[i]), True, p)
        if math.isfinite(score):
            steps.append(score - prev)
            prev = score
    assert max(steps) <= p.max_step_llr + 1e-9


def test_the_stiffness_walk_grows_only_for_noisy_sensors():
    # the rig's sensor (and every sensor up to 0.01 N) keeps the walk the detector was tuned with; a noisy one
    # learns the tissue's stiffness faster after an onset, up to 5x (reached at 0.05 N)
    base = KalmanParams(noise_sigma_n=0.005).stiffness_walk_n2_per_m3
    assert [stiffness_walk_for(s) for s in (0.0035, 0.005, 0.01)] == [base] * 3
    assert stiffness_walk_for(0.02) == pytest.approx(2 * base)
    assert stiffness_walk_for(0.05) == stiffness_walk_for(0.1) == pytest.approx(5 * base)
    assert make("default", SensorContext(100.0, 0.1)).params.stiffness_walk_n2_per_m3 == pytest.approx(5 * base)


# ----------------------------------------------------------------- the offline stiffness-lsq


def _streamed(det, t, f, x, v):
    """The streaming loop of the contract (StreamingDetector.score_curve): the reference."""
    from detection.contract import StreamingDetector

    return StreamingDetector.score_curve(det, t, f, x, v)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 400), n_ref=st.sampled_from([4, 5, 30, 61]),
       quantised=st.booleans())
def test_offline_stiffness_lsq_and_window_equal_their_update_bit_for_bit(seed, n, n_ref, quantised):
    """The vectorised score_curves give update's floats exactly: pushes, stops, reversals, standstill, steps."""
    from detection.motion_aware import StiffnessLsq, StiffnessWindow

    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    v = rng.choice([0.0, 5e-5, 2e-3, -2e-3, 9e-3], size=n)
    v = np.repeat(v[: max(1, n // 20 + 1)], 20)[:n]
    x = np.cumsum(v) * 0.01 + rng.normal(0.0, 1e-7, n) * rng.integers(0, 2, n)
    f = -np.cumsum(v) * 300.0 - 40_000.0 * np.maximum(0.0, x - x[n // 2]) + rng.normal(0.0, 0.01, n)
    if quantised:  # whole units of the Nano-17 and a 1 µm encoder: ties, zeros, flat windows
        f = np.round(f * 160.0) / 160.0
        x = np.round(x * 1e6) / 1e6
    for det in (StiffnessLsq(n_ref, 0.01), StiffnessWindow(n_ref, min_travel_m=2e-6)):
        assert np.array_equal(det.score_curve(t, f, x, v), _streamed(det, t, f, x, v), equal_nan=True), det


def test_offline_stiffness_lsq_on_every_cut_of_a_1_khz_push():
    """Blocks of the vectorised fits: windows of 300 and 50 samples over 12,000, against update."""
    from detection import motion_aware
    from detection.motion_aware import StiffnessLsq, StiffnessWindow

    rng = np.random.default_rng(5)
    n = 12_000
    t = np.arange(n) * 0.001
    v = np.where(t < 6.0, 4e-3, np.where(t < 8.0, 0.0, 4e-3))
    x = np.cumsum(v) * 0.001
    f = -x * 500.0 - 50_000.0 * np.maximum(0.0, x - 0.03) + rng.normal(0.0, 0.003, n)
    det = StiffnessLsq(300, 0.003)
    win = StiffnessWindow(50)
    expected = _streamed(det, t, f, x, v)
    expected_win = _streamed(win, t, f, x, v)
    assert np.array_equal(det.score_curve(t, f, x, v), expected, equal_nan=True)
    assert np.array_equal(win.score_curve(t, f, x, v), expected_win, equal_nan=True)
    old = motion_aware._LSQ_BLOCK_ELEMENTS
    try:
        motion_aware._LSQ_BLOCK_ELEMENTS = 299 * 7  # 7 rows a block (of the 300-sample window): more boundaries
        assert np.array_equal(det.score_curve(t, f, x, v), expected, equal_nan=True)
        assert np.array_equal(win.score_curve(t, f, x, v), expected_win, equal_nan=True)
    finally:
        motion_aware._LSQ_BLOCK_ELEMENTS = old
    assert np.nanmax(expected) > 10.0 and np.nanmax(expected_win) > 10.0  # the contact is in the recording
