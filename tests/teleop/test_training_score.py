"""The pure scorer: components from arrays, bars, weights, feedback; invariants over generated traces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop.core.errors import ConfigError
from teleop.training.score import (
    COMPONENTS,
    AttemptTrace,
    Bar,
    ScoringConfig,
    contact_episodes,
    forward_travel_m,
    jerk_rms,
    score_attempt,
)

T0 = 1000.0


def trace(*, peak_n: float = 0.4, contact_s: float = 0.3, touch_at: float | None = 3.0, push_after_mm: float = 0.0,
          deadman: tuple[tuple[float, bool], ...] = ((0.2, True),), force_wobble: float = 0.0,
          states: tuple[tuple[float, str], ...] = (), faults: tuple[tuple[float, str], ...] = (),
          system: tuple[tuple[float, str], ...] = (), gap_mm: float = 4.0, duration: float = 8.0,
          touches: int = 1) -> AttemptTrace:
    """A synthetic attempt: approach at constant speed, ``touches`` contacts of ``contact_s`` each."""
    t = T0 + np.arange(0.0, duration + 2.0, 0.001)
    pos = np.minimum((t - T0) / (touch_at or 1e9) * gap_mm * 1e-3, gap_mm * 1e-3) - gap_mm * 1e-3
    force = np.zeros_like(t)
    contact = np.zeros(t.size, dtype=bool)
    if touch_at is not None:
        for k in range(touches):
            start = T0 + touch_at + k * (contact_s + 0.5)
            on = (t >= start) & (t < start + contact_s)
            contact |= on
            force[on] = peak_n * np.sin(np.pi * (t[on] - start) / contact_s) + 1e-6
        after = t >= T0 + touch_at
        pos[after] = np.linspace(0.0, push_after_mm * 1e-3, int(after.sum()))
    tc = T0 + np.arange(0.0, duration, 0.002)
    dm = np.zeros(tc.size, dtype=bool)
    for at, value in deadman:
        dm[tc >= T0 + at] = value
    fc = np.where(dm, np.minimum(1.0, (tc - T0) / 1.0) * 5.0, 0.0) + force_wobble * np.sin(2 * np.pi * 10 * tc)
    return AttemptTrace(
        start_wall_s=T0, stop_wall_s=T0 + duration, truth_wall_s=t, truth_pos_m=pos, truth_contact_force_n=force,
        truth_in_contact=contact, truth_gap0_m=gap_mm * 1e-3, command_wall_s=tc, command_force_n=fc,
        command_deadman=dm, slave_states=((T0 + 0.21, "FOLLOWING"), *states), slave_faults=faults,
        system_events=system)


def test_a_gentle_single_touch_scores_full_marks() -> None:
    s = score_attempt(trace(peak_n=0.4, states=((T0 + 3.02, "COLLISION_CLAMPED"),)))
    assert s.score == 100.0 and s.reduced and not s.disturbed
    assert s.value("collisions") == 1 and s.value("clamps") == 1
    assert s.value("time_to_reduce_s") == pytest.approx(2.8, abs=0.01)
    assert "clean reduction" in s.feedback


def test_pressing_hard_costs_points_and_is_named_the_weakest() -> None:
    s = score_attempt(trace(peak_n=3.0))
    assert s.value("peak_contact_force_n") == pytest.approx(3.0, rel=1e-3)
    assert s.weakest == "peak_contact_force_n" and "3.00 N" in s.feedback
    assert s.score < 90.0


def test_an_attempt_that_never_touches_is_capped() -> None:
    s = score_attempt(trace(touch_at=None))
    assert not s.reduced and s.score <= ScoringConfig().unreduced_cap
    assert s.weakest == "time_to_reduce_s" and "never met" in s.feedback
    assert math.isinf(s.value("time_to_reduce_s"))
    assert s.to_json_dict()["time_to_reduce_s"] is None  # JSON has no inf


def test_releasing_the_deadman_to_resume_a_hold_is_no_mistake() -> None:
    dm = ((0.2, True), (4.0, False), (4.3, True), (6.0, False), (6.2, True))
    # 4.0 s: let go while following (a mistake, it causes the HOLD); 6.0 s: let go in a HOLD to resume
    states = ((T0 + 4.01, "HOLD"), (T0 + 4.31, "FOLLOWING"), (T0 + 5.5, "HOLD"), (T0 + 6.21, "FOLLOWING"))
    assert score_attempt(trace(deadman=dm, states=states)).value("deadman_releases") == 1


def test_a_clamp_resumed_after_a_hold_is_the_same_clamp() -> None:
    states = ((T0 + 3.02, "COLLISION_CLAMPED"), (T0 + 4.0, "HOLD"), (T0 + 4.5, "COLLISION_CLAMPED"),
              (T0 + 5.0, "FOLLOWING"), (T0 + 6.0, "COLLISION_CLAMPED"))
    assert score_attempt(trace(states=states)).value("clamps") == 2


def test_repeated_collisions_and_deadman_releases_are_counted() -> None:
    s = score_attempt(trace(touches=3, deadman=((0.2, True), (5.0, False), (5.5, True), (6.0, False), (6.2, True))))
    assert s.value("collisions") == 3
    assert s.value("deadman_releases") == 2


def test_host_faults_mark_the_attempt_but_do_not_cost_points() -> None:
    clean = score_attempt(trace())
    stalled = score_attempt(trace(faults=((T0 + 4.0, "HEARTBEAT_LOST"), (T0 + 4.0, "DEADMAN_RELEASED")),
                                  system=((math.nan, "COMMAND_TIMEOUT"),)))
    assert stalled.score == clean.score and stalled.disturbed
    assert stalled.system_faults == ("HEARTBEAT_LOST", "COMMAND_TIMEOUT")  # timed first, then untimed
    assert stalled.system_fault_times_s[0] == pytest.approx(4.0) and math.isnan(stalled.system_fault_times_s[1])
    own = score_attempt(trace(faults=((T0 + 4.0, "FORCE_LIMIT"),)))
    assert own.value("faults") == 1 and own.score < clean.score and not own.disturbed


def test_a_host_fault_that_stopped_the_attempt_asks_for_a_repeat() -> None:
    s = score_attempt(trace(touch_at=None, faults=((T0 + 2.0, "PLANT_LINK_LOST"),)))
    assert s.disturbed and not s.reduced and "repeat" in s.feedback and "PLANT_LINK_LOST" in s.feedback


def test_drive_limit_from_a_command_timeout_is_the_hosts() -> None:
    s = score_attempt(trace(faults=((T0 + 4.0, "DRIVE_LIMIT"),), system=((math.nan, "COMMAND_TIMEOUT"),)))
    assert s.value("faults") == 0 and "DRIVE_LIMIT" in s.system_faults


def test_faults_before_enable_and_after_the_stop_are_not_the_attempts() -> None:
    s = score_attempt(trace(faults=((T0 + 0.05, "FORCE_LIMIT"), (T0 + 8.5, "FORCE_LIMIT"))))
    assert s.value("faults") == 0


def test_jerky_command_lowers_smoothness() -> None:
    smooth, jerky = score_attempt(trace()), score_attempt(trace(force_wobble=2.0))
    assert jerky.value("jerk_rms_n_per_s2") > 5 * smooth.value("jerk_rms_n_per_s2")
    assert jerky.score < smooth.score


def test_time_bar_grows_with_the_approach() -> None:
    cfg = ScoringConfig()
    assert cfg.time_bar(8.0).good > cfg.time_bar(2.0).good
    slow_near = score_attempt(trace(touch_at=6.0, gap_mm=1.0))
    slow_far = score_attempt(trace(touch_at=6.0, gap_mm=8.0))
    assert slow_near.value("time_to_reduce_s") == slow_far.value("time_to_reduce_s")
    assert slow_near.score < slow_far.score


def test_component_helpers() -> None:
    t = np.arange(0.0, 1.0, 0.001)
    touching = (t > 0.1) & (t < 0.2) | (t > 0.25) & (t < 0.3) | (t > 0.6) & (t < 0.7)
    assert contact_episodes(t, touching, 0.1) == 2  # the 50 ms break is one contact
    assert contact_episodes(t, touching, 0.0) == 3
    assert contact_episodes(t, np.zeros_like(touching), 0.1) == 0
    assert forward_travel_m(np.array([0.0, 1.0, 0.5, 2.0])) == 2.5
    assert jerk_rms(t, 3.0 * t + 1.0, 100.0) == pytest.approx(0.0, abs=1e-6)  # a ramp has no jerk


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="sum to"):
        ScoringConfig(weights={**ScoringConfig().weights, "faults": 20.0})
    with pytest.raises(ConfigError, match="missing"):
        ScoringConfig(weights={k: v for k, v in ScoringConfig().weights.items() if k != "faults"})
    with pytest.raises(ConfigError, match="Bar.bad"):
        Bar(2.0, 1.0)
    with pytest.raises(ConfigError, match="good_speed_mm_s"):
        ScoringConfig(good_speed_mm_s=0.0)
    with pytest.raises(ConfigError, match="AttemptTrace.truth_wall_s"):
        AttemptTrace(T0, T0 + 1, [2.0, 1.0], [0, 0], [0, 0], [False, False], 0.0, [], [], [])


@settings(max_examples=60, deadline=None)
@given(peak=st.floats(0.0, 20.0), push=st.floats(0.0, 3.0), touches=st.integers(1, 5),
       wobble=st.floats(0.0, 5.0), touch_at=st.floats(0.5, 7.0), gap=st.floats(0.5, 12.0),
       releases=st.integers(0, 4))
def test_score_invariants(peak: float, push: float, touches: int, wobble: float, touch_at: float, gap: float,
                          releases: int) -> None:
    dm = ((0.2, True), *[(x, v) for i in range(releases) for x, v in ((1.0 + i, False), (1.3 + i, True))])
    tr = trace(peak_n=peak, push_after_mm=push, touches=touches, force_wobble=wobble, touch_at=touch_at,
               gap_mm=gap, deadman=dm)
    s = score_attempt(tr)
    # bounded, and the score is the sum of its parts
    assert 0.0 <= s.score <= 100.0
    assert all(0.0 <= c.subscore <= 100.0 and 0.0 <= c.points <= c.weight for c in s.components)
    assert s.score == pytest.approx(sum(c.points for c in s.components), abs=0.051)
    assert [c.name for c in s.components] == list(COMPONENTS)
    assert s.value("deadman_releases") == releases
    # pressing harder never scores better
    harder = score_attempt(trace(peak_n=peak * 1.5 + 0.5, push_after_mm=push, touches=touches,
                                 force_wobble=wobble, touch_at=touch_at, gap_mm=gap, deadman=dm))
    assert harder.score <= s.score
