"""The invariant monitor itself: it accepts correct traces and names each kind of violation.

Synthetic traces (hand-built records, no core): each test breaks exactly one
invariant, or none.
"""

from __future__ import annotations

import math

import pytest

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample
from teleop.core.errors import ConfigError
from teleop.protocol.messages import OperatorCommand, SafetyState
from teleop.slave.config import SlaveConfig
from teleop.slave.invariants import (
    InputWatch,
    InvariantMonitor,
    MonitorLimits,
    PeriodRecord,
    assert_invariants,
    check_trace,
    commanded_velocity,
    format_violations,
)

S = SafetyState
T = 0.001
LIM = MonitorLimits(max_decel_mps2=0.5)


def trace(*segments: tuple[int, SafetyState, float, bool | None], cause: str = "CAUSE", start: float = 0.0,
          pos: float = math.nan) -> list[PeriodRecord]:
    """Records from (periods, state, v_cmd, deadman) segments; FOLLOWING has no cause."""
    out: list[PeriodRecord] = []
    k = 0
    for n, state, v, dm in segments:
        for _ in range(n):
            k += 1
            out.append(PeriodRecord(start + k * T, state, "" if state == S.FOLLOWING else cause, v, dm,
                                    False, 0.0, pos))
    return out


def decel(v0: float, state: SafetyState = S.HOLD, n: int = 40, deadman: bool | None = True) -> list[tuple]:
    """A stop from v0 at exactly the deceleration limit, then zero."""
    segs = []
    v = v0
    for _ in range(n):
        v = max(0.0, v - LIM.max_decel_mps2 * T)
        segs.append((1, state, v, deadman))
    return segs


def names(violations) -> set[str]:
    return {v.invariant for v in violations}


def test_a_correct_stop_and_resume_passes() -> None:
    recs = trace((5, S.DISABLED, 0.0, False), (5, S.DISABLED, 0.0, True), (20, S.FOLLOWING, 0.009, True),
                 *decel(0.009), (10, S.HOLD, 0.0, None), (5, S.HOLD, 0.0, False), (1, S.FOLLOWING, 0.0, True))
    assert check_trace(recs, LIM) == []


def test_hold_following_the_operator_is_a_stop_bound_violation() -> None:
    # issue 10 item 1: HOLD keeps a non-zero setpoint toward the bone
    recs = trace((10, S.FOLLOWING, 0.003, True), *decel(0.003, n=10), (50, S.HOLD, 0.003, True))
    v = check_trace(recs, LIM)
    assert names(v) == {"stop_bound"} and len(v) == 50


def test_a_stop_slower_than_the_deceleration_limit_is_a_violation() -> None:
    recs = trace((10, S.FOLLOWING, 0.009, True), (30, S.HOLD, 0.009 - 0.2 * T, True))
    assert "stop_bound" in names(check_trace(recs, LIM))


def test_relief_toward_plus_x_is_allowed_only_in_tension_above_the_clear_level() -> None:
    tension = [PeriodRecord(k * T, S.HOLD, "FORCE_LIMIT", 0.002, True, False, 29.0) for k in range(1, 30)]
    assert check_trace(tension, LIM) == []
    compression = [PeriodRecord(k * T, S.HOLD, "FORCE_LIMIT", 0.002, True, False, -29.0) for k in range(1, 30)]
    assert names(check_trace(compression, LIM)) == {"stop_bound"}


def test_clamped_bound_is_the_clamp_speed() -> None:
    lim = MonitorLimits(clamp_speed_mps=0.0005)
    ok = trace((10, S.FOLLOWING, 0.004, True), *decel(0.004, S.COLLISION_CLAMPED), (20, S.COLLISION_CLAMPED, 0.0005, True))
    assert check_trace(ok, lim) == []
    bad = trace((10, S.FOLLOWING, 0.004, True), *decel(0.004, S.COLLISION_CLAMPED), (20, S.COLLISION_CLAMPED, 0.001, True))
    assert names(check_trace(bad, lim)) == {"stop_bound"}


def test_resume_without_a_release_is_a_violation() -> None:
    # issue 10 item 2: the master froze (no commands), came back with the deadman still held
    recs = trace((20, S.FOLLOWING, 0.0, True), (200, S.HOLD, 0.0, None), (5, S.HOLD, 0.0, True),
                 (5, S.FOLLOWING, 0.0, True))
    v = check_trace(recs, LIM)
    assert names(v) == {"resume_intent"} and "release and press" in v[0].message


def test_release_during_the_cause_does_not_count() -> None:
    recs = trace((20, S.FOLLOWING, 0.0, True))
    k0 = len(recs)
    # released and pressed again while the cause is still present, then the cause clears
    for k in range(40):
        recs.append(PeriodRecord((k0 + k + 1) * T, S.HOLD, "HEARTBEAT_LOST", 0.0, k >= 20, True))
    recs.append(PeriodRecord((k0 + 41) * T, S.HOLD, "HEARTBEAT_LOST", 0.0, True, False))
    recs.append(PeriodRecord((k0 + 42) * T, S.FOLLOWING, "", 0.0, True, False))
    assert names(check_trace(recs, LIM)) == {"resume_intent"}
    # released and pressed after it cleared: fine
    recs[-1:] = [PeriodRecord((k0 + 42) * T, S.HOLD, "HEARTBEAT_LOST", 0.0, False, False),
                 PeriodRecord((k0 + 43) * T, S.FOLLOWING, "", 0.0, True, False)]
    assert check_trace(recs, LIM) == []


def test_fault_is_never_left_toward_motion_and_reset_goes_to_disabled() -> None:
    bad = trace((10, S.FAULT, 0.0, False), (5, S.FAULT, 0.0, True), (5, S.FOLLOWING, 0.0, True))
    assert names(check_trace(bad, LIM)) == {"resume_intent"}
    ok = trace((10, S.FAULT, 0.0, True), (5, S.DISABLED, 0.0, False), (5, S.DISABLED, 0.0, True),
               (5, S.FOLLOWING, 0.0, True))
    assert check_trace(ok, LIM) == []
    # a release seen in FAULT does not carry over the reset
    stale = trace((10, S.FAULT, 0.0, False), (5, S.DISABLED, 0.0, True), (5, S.FOLLOWING, 0.0, True))
    assert names(check_trace(stale, LIM)) == {"resume_intent"}


def test_enable_from_the_start_needs_release_and_press() -> None:
    held = trace((10, S.DISABLED, 0.0, True), (5, S.FOLLOWING, 0.0, True))
    assert names(check_trace(held, LIM)) == {"resume_intent"}


def test_force_beyond_limit_plus_margin() -> None:
    recs = [PeriodRecord(k * T, S.FOLLOWING, "", 0.0, True, False, f) for k, f in
            enumerate([-10.0, -34.9, -35.1, 20.0], start=1)]
    v = check_trace(recs, MonitorLimits(force_limit_n=30.0, force_margin_n=5.0))
    assert [x.t_s for x in v] == [pytest.approx(3 * T)] and names(v) == {"force_limit"}


def test_every_state_but_following_names_a_cause() -> None:
    recs = trace((5, S.DISABLED, 0.0, False), cause="") + trace((5, S.HOLD, 0.0, False), cause="X", start=0.005)
    v = check_trace(recs, LIM)
    assert names(v) == {"named_cause"} and len(v) == 5
    # a source that does not report causes is not judged on them
    unknown = [PeriodRecord(k * T, S.HOLD, None, 0.0) for k in range(1, 5)]
    assert check_trace(unknown, LIM) == []


def test_travel_in_hold_beyond_the_stopping_distance() -> None:
    v0 = 0.009
    stop = v0 * v0 / (2 * LIM.max_decel_mps2)
    recs = trace((10, S.FOLLOWING, v0, True), pos=0.0)
    k0 = len(recs)
    for k, p in enumerate([stop * 0.5, stop, stop + 0.9 * LIM.hold_travel_m, stop + 1e-3]):
        recs.append(PeriodRecord((k0 + k + 1) * T, S.HOLD, "X", 0.0, True, False, 0.0, p))
    v = check_trace(recs, LIM)
    assert names(v) == {"hold_travel"} and len(v) == 1


def test_rig_traces_without_deadman_skip_the_resume_check() -> None:
    recs = trace((10, S.HOLD, 0.0, None), (5, S.FOLLOWING, 0.0, None))
    assert names(check_trace(recs, LIM)) == {"resume_intent"}
    assert check_trace(recs, MonitorLimits(check_resume=False)) == []


def test_limits_from_config_and_validation() -> None:
    cfg = SlaveConfig()
    lim = MonitorLimits.from_config(cfg, force_margin_n=2.0)
    assert lim.max_decel_mps2 == cfg.limits.max_decel_mps2
    assert lim.relief_force_n == cfg.limits.force_limit_n - cfg.limits.force_limit_hysteresis_n
    assert lim.force_margin_n == 2.0
    with pytest.raises(ConfigError, match="MonitorLimits.max_decel_mps2"):
        MonitorLimits(max_decel_mps2=0.0)
    with pytest.raises(ConfigError, match="MonitorLimits.ramp_delay_s"):
        MonitorLimits(ramp_delay_s=math.nan)


def test_commanded_velocity_reads_only_velocity_mode() -> None:
    assert commanded_velocity(AxisCommand(0.0, AxisMode.VELOCITY, 0.002, 0.05, 50.0, 1)) == 0.002
    assert commanded_velocity(AxisCommand(0.0, AxisMode.POSITION, 0.010, 0.05, 50.0, 1)) == 0.0
    assert commanded_velocity(AxisCommand(0.0, AxisMode.DISABLED, 0.010, 0.05, 50.0, 1)) == 0.0
    assert commanded_velocity(None) == 0.0


def test_streaming_monitor_counts_and_formats() -> None:
    mon = InvariantMonitor(LIM)
    recs = trace((10, S.FOLLOWING, 0.003, True), (10, S.HOLD, 0.003, True))
    new = mon.extend(recs)
    assert mon.periods == 20 and mon.counts["stop_bound"] == len(new) > 0
    text = format_violations(mon.violations, first=2)
    assert "stop_bound" in text and text.count("\n") == 2
    with pytest.raises(AssertionError, match="stop_bound"):
        assert_invariants(recs, LIM)
    assert_invariants(trace((5, S.FOLLOWING, 0.0, True)), LIM)


def test_input_watch_follows_the_documented_watchdogs() -> None:
    cfg = SlaveConfig()
    w = InputWatch.from_config(cfg)
    assert w.cause_present(0.0)  # nothing received yet
    t = 0.0
    seq = 0
    for k in range(1, 40):
        t = k * T
        w.axis(t, AxisState(t, 0.0, 0.0, 0.0, AxisMode.VELOCITY))
        w.command(t, OperatorCommand(t, k, 0.0, True))
        if k % 10 == 0:
            w.heartbeat(t, "m", k, t)
            seq += 1
            w.force(t, ForceSample(t - 0.002, 1.0, seq))
    assert not w.cause_present(t)
    # heartbeat older than timeout − T: a cause
    t_hb = t - cfg.watchdog.heartbeat_timeout_s + T + 1e-9
    w2 = InputWatch.from_config(cfg)
    w2.heartbeat(t_hb, "m", 1, t_hb)
    w2.command(t, OperatorCommand(t, 1, 0.0, True))
    w2.force(t, ForceSample(t, 1.0, 1))
    w2.axis(t, AxisState(t, 0.0, 0.0, 0.0, AxisMode.VELOCITY))
    assert not w2.cause_present(t)
    assert w2.cause_present(t + 2 * T)
    # a repeated sample is a momentary cause; the force limit holds until below the clear level
    w.force(t, ForceSample(t - 0.002, 1.0, seq))
    assert w.cause_present(t) and not w.cause_present(t)
    w.force(t, ForceSample(t, -31.0, seq + 1))
    assert w.cause_present(t)
    w.force(t, ForceSample(t + 0.001, -29.0, seq + 2))
    assert w.cause_present(t)
    w.force(t, ForceSample(t + 0.002, -27.0, seq + 3))
    assert not w.cause_present(t)
    # a drive fault bit (other than the command timeout of a disabled drive) is a cause
    w.axis(t, AxisState(t + 1.0, 0.0, 0.0, 0.0, AxisMode.VELOCITY, DriveFault.ESTOP))
    assert w.cause_present(t)
    w.axis(t, AxisState(t + 2.0, 0.0, 0.0, 0.0, AxisMode.VELOCITY, DriveFault.COMMAND_TIMEOUT))
    assert not w.cause_present(t)
    # a deadman value is returned only for a command that counts as new
    assert w.command(t, OperatorCommand(t, 10_000, 0.0, False)) is False
    assert w.command(t, OperatorCommand(t - 1.0, 9_000, 0.0, True)) is None


def test_after_a_relief_toward_plus_x_the_stop_ramps_down_from_the_relief_speed() -> None:
    # found by the stateful test: tension relief (+x) while saturated, then the relief ends
    recs = [PeriodRecord(k * T, S.HOLD, "FORCE_SATURATED", 0.001, True, False, 15.0, math.nan, 35.0)
            for k in range(1, 11)]
    v = 0.001
    for k in range(11, 20):
        v = max(0.0, v - LIM.max_decel_mps2 * T)
        recs.append(PeriodRecord(k * T, S.HOLD, "FORCE_SATURATED", v, True, False, 15.0, math.nan, 15.0))
    assert check_trace(recs, LIM) == []
    recs[12] = PeriodRecord(13 * T, S.HOLD, "FORCE_SATURATED", 0.001, True, False, 15.0, math.nan, 15.0)
    assert names(check_trace(recs, LIM)) == {"stop_bound"}


def _rig_link_watch(t_end: float, *, ack_delay_s: float = 0.002, drive_mode: AxisMode = AxisMode.VELOCITY,
                    drive_vel_mps: float = 0.001, other: bool = False) -> tuple[InputWatch, list[bool]]:
    """A healthy slave (fresh heartbeat, commands, force) in front of a rig that answers ``ack_delay_s`` late."""
    w = InputWatch.from_config(SlaveConfig())
    present, sent = [], []
    fseq = 0
    for k in range(1, round(t_end / T) + 1):
        t = k * T
        w.heartbeat(t, "m", k, t)
        w.command(t, OperatorCommand(t, k, 1.0, True))
        if k % 10 == 0:
            fseq += 1
            w.force(t, ForceSample(t - 0.002, 1.0, fseq))
        acked = [s for ts, s in sent if ts <= t - ack_delay_s]
        # before its first command the rig answers with a seq that was never sent (as the protocol bench does)
        w.axis(t, AxisState(t, 0.0, drive_vel_mps, 0.0, drive_mode, command_seq=acked[-1] if acked else 0xFFFFFFFF))
        w.commander(other)
        present.append(w.cause_present(t))
        cmd = AxisCommand(t, AxisMode.VELOCITY, 0.001, 0.01, 80.0, k)
        w.sent(t, cmd)
        sent.append((t, k))
    return w, present


def test_input_watch_models_the_rig_link_faults() -> None:
    cfg = SlaveConfig().watchdog
    # healthy: acknowledged within a round trip, the drive does what was commanded, the rig names us
    _, present = _rig_link_watch(0.5)
    assert not any(present[20:])
    # RIG_LINK_DELAYED: acknowledgements 100 ms old -> a cause once 40 ms + 20 ms have passed
    _, present = _rig_link_watch(0.5, ack_delay_s=0.1)
    first = present.index(True, 20)  # (before the first force sample, at 10 ms, there is a cause anyway)
    # no acknowledgement yet: the age counts from the first command
    assert (cfg.rig_ack_timeout_s + cfg.rig_ack_sustain_s) / T <= first + 1 <= (cfg.rig_ack_timeout_s
                                                                                + cfg.rig_ack_sustain_s) / T + 3
    assert all(present[first:])
    # DRIVE_MISMATCH: the drive in POSITION while every command was VELOCITY, or twice too fast
    for mode, vel in ((AxisMode.POSITION, 0.0), (AxisMode.VELOCITY, 0.005)):
        _, present = _rig_link_watch(0.5, drive_mode=mode, drive_vel_mps=vel)
        assert not any(present[20:100]) and all(present[150:]), (mode, vel)
    # an obstacle slowing the axis down is no mismatch
    _, present = _rig_link_watch(0.5, drive_vel_mps=0.0)
    assert not any(present[20:])
    # COMMANDER_LOST: the rig names another commander
    _, present = _rig_link_watch(0.2, other=True)
    assert all(present[20:])


def test_resuming_while_the_rig_link_is_delayed_is_a_violation() -> None:
    _, present = _rig_link_watch(0.4, ack_delay_s=0.1)
    recs = [PeriodRecord(k * T, S.HOLD, "RIG_LINK_DELAYED", 0.0, k % 50 > 25, p) for k, p in enumerate(present)]
    recs.append(PeriodRecord(len(recs) * T, S.FOLLOWING, "", 0.001, True, True))
    assert [v.invariant for v in check_trace(recs, LIM)] == ["resume_intent"]
