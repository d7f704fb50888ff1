"""A slave clock that repeats or stalls (CLOCK_ERROR): the stop that follows, over the whole trace.

The core cannot know how much time a period whose clock did not advance stands for; it
takes it as one period (the lockstep injection's glitch: the slave's clock stuck while
the rig's time goes on) and stops at ``max_decel``. The bug this guards: the first period
after the glitch measured its elapsed time from the last *advancing* tick and decelerated
again by the periods the glitch had already spent — two repeated ticks gave five periods'
worth of deceleration in three, more abrupt than the drive is specified to follow.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from plant.interface import AxisMode, AxisState, ForceSample, Received
from teleop.protocol.messages import Heartbeat, OperatorCommand, SafetyState
from teleop.slave import SlaveConfig, SlaveCore
from teleop.slave.invariants import SlaveObserver, assert_invariants
from tests.teleop.test_slave_core import ScriptedDetector

T = 0.001


def _run(ticks: list[tuple[int, bool]], fire_at: int | None = None) -> tuple[list[tuple[float, float]], SlaveCore]:
    """Enable, push at full speed, then ``ticks``: (periods of real time that pass, whether the clock sticks).

    Returns (real time, commanded +x velocity) of every period, the monitor checked over the whole trace.
    """
    core = SlaveCore(SlaveConfig(), detector=ScriptedDetector(fire_at=fire_at))
    obs = SlaveObserver(core.config, None)
    pos, fseq, k = 0.0, 0, 0
    t_real = t_core = 0.0
    out = None
    trace: list[tuple[float, float]] = []
    plan = [(1, False)] * 700 + ticks + [(1, False)] * 40
    for i, (periods, stuck) in enumerate(plan):
        k += 1
        cmd = out.command if out is not None else None
        v_cmd = cmd.setpoint if cmd is not None and cmd.mode == AxisMode.VELOCITY else 0.0
        t_real += periods * T
        pos += v_cmd * periods * T
        tel = [Received(t_real, AxisState(t_real, pos, v_cmd, 0.0, AxisMode.VELOCITY))]
        if k % 10 == 0:
            fseq += 1
            tel.append(Received(t_real, ForceSample(t_real - 0.002, 4.8, fseq)))
        if not stuck:
            t_core = t_real
        deadman = not 50 <= i < 60  # a release and press: enable
        op = OperatorCommand(t_real, k, 10.0 if i >= 110 else 0.0, deadman, False)
        hb = Heartbeat(t_real, k, "m")
        out = core.step(t_core, op, hb, tel)
        obs.observe(t_real, op, hb, tel, core.state, core.cause, out.command, pos_m=pos, force_n=4.8)
        v = out.command.setpoint if out.command.mode == AxisMode.VELOCITY else 0.0
        trace.append((t_real, v))
    assert_invariants(obs.monitor.violations)  # the stop comes at least at max_decel (real time)
    return trace, core


def _never_more_abrupt_than_the_drive(trace: list[tuple[float, float]], cfg: SlaveConfig) -> None:
    lim = cfg.limits
    for (t0, v0), (t1, v1) in zip(trace, trace[1:]):
        dt = t1 - t0
        assert abs(v1) - abs(v0) <= lim.max_accel_mps2 * T + 1e-12, (t1, v0, v1)
        assert abs(v0) - abs(v1) <= lim.max_decel_mps2 * dt + 1e-12, \
            f"t={t1:.4f} s: |v| fell {abs(v0) - abs(v1):.6f} m/s in {dt * 1e3:.1f} ms (limit {lim.max_decel_mps2} m/s²)"


def test_two_repeated_ticks_stop_at_max_decel_not_faster() -> None:
    trace, core = _run([(1, True), (1, True)])
    assert core.state == SafetyState.FAULT and "CLOCK_ERROR" in core.active_faults
    _never_more_abrupt_than_the_drive(trace, core.config)
    # the stop ran at max_decel from full speed: 3 mm/s -> 0 in 6 periods
    v = [v for _, v in trace[699:712]]
    assert v[0] > 0.0029 and v[-1] == 0.0
    assert sum(1 for x in v if x > 0.0) == 6


@settings(max_examples=25, deadline=None)
@given(
    # a stuck tick stands for one period (what the core assumes: it cannot know more); late ticks advance
    ticks=st.lists(st.one_of(st.tuples(st.integers(1, 3), st.just(False)), st.just((1, True))),
                   min_size=1, max_size=12),
    fire=st.one_of(st.none(), st.integers(60, 72)),
)
def test_any_mix_of_stuck_late_and_on_time_ticks_stops_within_the_drive_limits(
        ticks: list[tuple[int, bool]], fire: int | None) -> None:
    """Generated ticks (on time, late by 1–3 periods, clock stuck), with or without a clamp near them."""
    trace, core = _run(ticks, fire)
    _never_more_abrupt_than_the_drive(trace, core.config)
    if any(stuck for _, stuck in ticks):
        assert core.state == SafetyState.FAULT
    assert all(math.isfinite(v) for _, v in trace)
