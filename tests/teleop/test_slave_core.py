"""SlaveCore state machine and reactions, driven with synthetic telemetry (pure, no rig)."""

from __future__ import annotations

import math

import pytest

from plant.interface import AxisMode, AxisState, ForceSample, Received
from teleop.protocol.messages import Heartbeat, OperatorCommand, SafetyState
from teleop.slave import Fault, SlaveConfig, SlaveCore
from teleop.slave.config import LimitParams
from detection.contract import Detection, detection_of
from tests.teleop.monitor import MonitoredCore

T = 0.001
_BENCHES: list[Bench] = []


@pytest.fixture(autouse=True)
def _invariants_hold_in_every_period():
    """The invariant monitor watches every bench of every test here (the whole trace)."""
    _BENCHES.clear()
    yield
    for b in _BENCHES:
        b.mon.check()


class ScriptedDetector:
    """Ready after ``warmup`` samples; fires once at sample ``fire_at`` (score 50, threshold 10)."""

    needs_motion = False
    threshold = 10.0

    def __init__(self, warmup: int = 5, fire_at: int | None = None) -> None:
        self.warmup, self.fire_at, self.n, self.resets, self.total = warmup, fire_at, 0, 0, 0
        self.axes: list[AxisState | None] = []

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        self.n += 1
        self.total += 1
        self.axes.append(axis)
        fire = self.fire_at is not None and self.total == self.fire_at
        return detection_of(sample.t_s, 50.0 if fire else 1.0, self.n >= self.warmup, self.threshold)

    def reset(self) -> None:
        self.n = 0
        self.resets += 1

    def score_curve(self, *args, **kwargs):  # the contract's offline form: unused by the core
        raise NotImplementedError


class Bench:
    """A kinematic axis that follows the setpoint exactly, a constant-ish force, a master."""

    def __init__(self, core: SlaveCore, force_n: float = 4.8) -> None:
        self.core, self.k, self.pos, self.force = core, 0, 0.0, force_n
        self.fseq = 0
        self.out = None
        self.mon = MonitoredCore(core)
        _BENCHES.append(self)

    def step(self, f_cmd: float = 0.0, deadman: bool = True, ack: bool = False, hb: bool = True,
             force: float | None = None, pos: float | None = None, reset: bool = False, node: str = "m"):
        self.k += 1
        t = self.k * T
        cmd = self.out.command if self.out else None
        if cmd is not None and cmd.mode == AxisMode.VELOCITY:
            self.pos += cmd.setpoint * T
        if pos is not None:
            self.pos = pos
        tel = [Received(t, AxisState(t, self.pos, cmd.setpoint if cmd and cmd.mode == AxisMode.VELOCITY else 0.0,
                                     0.0, AxisMode.VELOCITY))]
        if self.k % 10 == 0:
            self.fseq += 1
            tel.append(Received(t, ForceSample(t - 0.002, self.force if force is None else force, self.fseq)))
        f = self.force if force is None else force
        self.out = self.mon.step(t, OperatorCommand(t, self.k, f_cmd, deadman, ack, reset=reset),
                                 Heartbeat(t, self.k, node) if hb else None, tel, pos_m=self.pos, force_n=f)
        return self.out

    def run(self, n: int, **kw):
        for _ in range(n):
            self.step(**kw)
        return self.out


def enabled_bench(detector=None, **cfg) -> Bench:
    core = SlaveCore(SlaveConfig(**cfg), detector=detector or ScriptedDetector())
    b = Bench(core)
    b.run(50, deadman=False)
    assert core.state == SafetyState.DISABLED
    b.run(60)  # deadman pressed: rising edge
    assert core.state == SafetyState.FOLLOWING
    return b


def test_enable_needs_a_fresh_deadman_press() -> None:
    core = SlaveCore(SlaveConfig(), detector=ScriptedDetector())
    b = Bench(core)
    b.run(100)  # deadman held from the start, but telemetry only now exists: no edge after it
    assert core.state == SafetyState.DISABLED
    assert b.out.command.mode == AxisMode.DISABLED
    b.run(5, deadman=False)
    b.run(5)
    assert core.state == SafetyState.FOLLOWING


def test_tissue_pretension_never_moves_the_axis_on_its_own() -> None:
    b = enabled_bench()
    start = b.pos
    # neutral stick with a large standing force: nothing moves, and the drive holds in position mode
    b.run(2000, force=6.0)
    assert b.pos == pytest.approx(start, abs=1e-12)
    assert b.out.command.mode == AxisMode.POSITION
    # a push moves it; back to neutral it stops and holds again
    b.run(500, f_cmd=10.0)
    assert b.pos > start + 3e-4  # (the approach envelope starts at 1 mm/s)
    b.run(200)
    held = b.pos
    b.run(1000, force=2.0)  # the tissue relaxes: still no motion
    assert b.pos == pytest.approx(held, abs=1e-12)


def test_clamp_engages_in_the_period_of_the_detection_and_blocks_only_plus_x() -> None:
    det = ScriptedDetector(warmup=5, fire_at=80)
    b = enabled_bench(detector=det)
    for _ in range(3000):
        out = b.step(f_cmd=20.0)
        if out.events:
            break
    assert out.events, "the scripted detection was not published"
    core = b.core
    assert core.state == SafetyState.COLLISION_CLAMPED
    assert core.clamp_times[0] == pytest.approx(b.k * T)  # same control period as the detection
    v0 = core.v_setpoint
    ev = out.events[0]
    assert ev.kr_opt == 50.0 and math.isfinite(ev.pos_m)
    # decelerates at the limit, then stays at zero although the operator keeps pushing
    vs = [b.step(f_cmd=20.0) and core.v_setpoint for _ in range(200)]
    lim = core.config.limits
    assert vs[0] == pytest.approx(v0 - lim.max_decel_mps2 * T) or vs[0] == 0.0
    assert max(vs[60:]) == 0.0
    # motion away stays allowed
    b.run(300, f_cmd=-10.0)
    assert core.v_setpoint < 0.0


def test_release_by_retract_rearms_the_detector_and_blocks_plus_x_until_ready() -> None:
    det = ScriptedDetector(warmup=60, fire_at=80)
    b = enabled_bench(detector=det)
    b.run(1500, f_cmd=20.0)
    core = b.core
    assert core.clamp.engaged
    latch = core.clamp.latch.pos_m
    while b.pos > latch - core.config.clamp.release_retract_m - 1e-5:
        b.step(f_cmd=-20.0)
    b.run(5, f_cmd=-20.0)
    assert not core.clamp.engaged and core.clamp.released_by == "retract"
    assert det.resets == 1 and not core.armed
    b.run(300)  # stop
    b.run(100, f_cmd=20.0)  # the detector is not ready yet: no +x motion
    assert core.v_setpoint <= 0.0
    b.run(300, f_cmd=20.0)  # 60 samples after the reset it is
    assert core.armed and core.v_setpoint > 0.0


def test_release_by_acknowledge_only_when_not_pushing() -> None:
    b = enabled_bench(detector=ScriptedDetector(warmup=5, fire_at=40))
    b.run(1000, f_cmd=20.0)
    core = b.core
    assert core.clamp.engaged
    b.run(3, f_cmd=20.0, ack=True)
    assert core.clamp.engaged  # acknowledge while pushing is ignored
    b.run(3, f_cmd=0.0)
    b.run(3, f_cmd=0.0, ack=True)
    assert not core.clamp.engaged and core.clamp.released_by == "acknowledge"


def test_force_limit_holds_and_allows_only_the_relieving_direction() -> None:
    b = enabled_bench(limits=LimitParams(force_limit_n=10.0))
    b.run(200, f_cmd=10.0, force=-12.0)  # compression beyond the limit
    core = b.core
    assert core.state == SafetyState.HOLD and Fault.FORCE_LIMIT.value in core.active_faults
    b.run(200, f_cmd=25.0, force=-12.0)  # pushing harder than the load: still no +x
    assert core.v_setpoint == 0.0
    b.run(200, f_cmd=-10.0, force=-12.0)
    assert core.v_setpoint < 0.0  # retract allowed
    b.run(100, f_cmd=-10.0, force=-5.0)  # cleared below limit − hysteresis, but HOLD stays ...
    assert core.state == SafetyState.HOLD
    b.run(5, deadman=False)
    b.run(5)  # ... until a fresh deadman press
    assert core.state == SafetyState.FOLLOWING


def test_position_limit_allows_only_the_way_back() -> None:
    b = enabled_bench(limits=LimitParams(pos_min_m=-0.01, pos_max_m=0.01, pos_limit_tolerance_m=0.0005))
    b.step(pos=0.0112)
    b.run(20, f_cmd=10.0)
    core = b.core
    assert core.state == SafetyState.HOLD and Fault.POSITION_LIMIT.value in core.active_faults
    assert core.v_setpoint <= 0.0
    b.run(200, f_cmd=-10.0)
    assert core.v_setpoint < 0.0


def test_clock_going_backwards_is_a_fault_and_reset_needs_conditions_gone() -> None:
    b = enabled_bench()
    core = b.core
    core.step(b.k * T - 0.5, None, None, [])
    assert core.state == SafetyState.FAULT and "CLOCK_ERROR" in core.active_faults
    b.run(400)
    assert b.out.command.mode == AxisMode.DISABLED  # held, then disabled
    assert core.reset(b.k * T)
    assert core.state == SafetyState.DISABLED
    b.run(5, deadman=False)
    b.run(5)
    assert core.state == SafetyState.FOLLOWING


def test_status_published_on_change_and_periodically() -> None:
    b = enabled_bench()
    statuses = [b.step().status for _ in range(250)]
    published = [s for s in statuses if s is not None]
    assert 2 <= len(published) <= 4  # 10 Hz over 0.25 s
    out = b.step(deadman=False)
    assert out.status is not None and out.status.state == SafetyState.HOLD
    assert "DEADMAN_RELEASED" in out.status.faults


def test_a_repeated_heartbeat_does_not_feed_the_watchdog() -> None:
    b = enabled_bench()
    core = b.core
    hb = Heartbeat(b.k * T, 10**6, "m")
    for _ in range(100):  # the same heartbeat passed again every period
        b.k += 1
        t = b.k * T
        core.step(t, OperatorCommand(t, 10**6 + b.k, 0.0, True), hb,
                  [Received(t, AxisState(t, b.pos, 0.0, 0.0, AxisMode.VELOCITY))]
                  + ([Received(t, ForceSample(t - 0.002, 4.8, 10**6 + b.k))] if b.k % 10 == 0 else []))
    assert core.state == SafetyState.HOLD and "HEARTBEAT_LOST" in core.active_faults


def test_hold_with_the_cause_gone_does_not_follow_the_operator_toward_the_bone() -> None:
    # issue 10 item 1: after the heartbeat returns, HOLD is "waiting for a fresh press": no +x at all
    b = enabled_bench()
    core = b.core
    b.run(300, f_cmd=10.0)
    assert core.v_setpoint > 0.0
    b.run(60, f_cmd=10.0, hb=False)  # heartbeat lost → HOLD
    assert core.state == SafetyState.HOLD and "HEARTBEAT_LOST" in core.cause
    stop_at = b.pos
    vs = [b.step(f_cmd=10.0) and core.v_setpoint for _ in range(1000)]  # heartbeat back, still pushing
    assert core.state == SafetyState.HOLD and "HEARTBEAT_LOST" not in core.active_faults
    assert max(vs) <= 0.0 and b.pos <= stop_at + 1e-12
    b.run(200, f_cmd=-10.0)  # the documented relief: away from the bone
    assert core.v_setpoint < 0.0


def test_a_deadman_held_through_a_stall_is_not_a_new_press() -> None:
    # issue 10 item 2: no commands and no heartbeats for 0.2 s (a frozen master), deadman held all along
    b = enabled_bench()
    core = b.core
    b.run(300, f_cmd=10.0)
    for _ in range(200):  # the stall: nothing arrives, the axis is still there
        b.k += 1
        t = b.k * T
        b.mon.step(t, None, None, [Received(t, AxisState(t, b.pos, 0.0, 0.0, AxisMode.VELOCITY))], pos_m=b.pos)
    assert core.state == SafetyState.HOLD
    b.run(500, f_cmd=10.0)  # it comes back, deadman still held
    assert core.state == SafetyState.HOLD and core.v_setpoint <= 0.0
    assert core.awaiting.name == "REPRESS" and core.clears == "release and press the deadman to resume"
    # a release during a cause does not count: release and press while the heartbeat is lost
    b.run(60, hb=False, deadman=False)
    b.run(10, hb=False)
    b.run(50)
    assert core.state == SafetyState.HOLD
    b.run(5, deadman=False)  # released after the cause cleared ...
    assert core.clears == "press the deadman to resume"
    b.run(5)  # ... and pressed: resumes
    assert core.state == SafetyState.FOLLOWING and core.cause == ""


def test_a_new_master_must_release_and_press_before_the_axis_moves() -> None:
    # issue 10 item 4 (per-master state): the first command of a new master, deadman held, is no press
    b = enabled_bench()
    core = b.core
    b.run(100, hb=False)  # the old master is gone
    assert core.state == SafetyState.HOLD
    b.run(300, node="master-2")  # a new master, its operator holding the deadman from the start
    assert core.state == SafetyState.HOLD and core.awaiting.name == "REPRESS"
    b.run(5, deadman=False, node="master-2")
    b.run(5, node="master-2")
    assert core.state == SafetyState.FOLLOWING


def test_every_state_names_its_cause_and_what_clears_it() -> None:
    b = enabled_bench()
    core = b.core
    out = b.step(deadman=False)
    assert out.status is not None and out.status.state == SafetyState.HOLD
    # the release that caused HOLD came before the stop began: it does not count
    assert out.status.cause == "DEADMAN_RELEASED" and out.status.awaiting.name == "REPRESS"
    assert out.status.clears == "release and press the deadman to resume"
    out = b.step(deadman=False)  # still released, now inside HOLD: half of the release-and-press
    assert out.status is not None and out.status.awaiting.name == "PRESS"
    assert out.status.clears == "press the deadman to resume" and core.cause == "DEADMAN_RELEASED"
    b.run(5)
    assert core.state == SafetyState.FOLLOWING and core.cause == "" and core.clears == ""
    fresh = SlaveCore(SlaveConfig(), detector=ScriptedDetector())
    assert fresh.state == SafetyState.DISABLED and fresh.cause == "NOT_ENABLED"


def test_fault_is_cleared_by_an_operator_reset_request_once_the_condition_is_gone() -> None:
    # issue 10 item 6: FAULT names its cause and what clears it; the master's reset request clears it
    b = enabled_bench()
    core = b.core
    core.step(b.k * T - 0.5, None, None, [])  # the clock goes backwards: CLOCK_ERROR (a FAULT event)
    b.run(50)
    assert core.state == SafetyState.FAULT and core.cause == "CLOCK_ERROR"
    assert core.awaiting.name == "RESET" and "operator reset" in core.clears and "restart" in core.clears
    statuses = [b.step().status for _ in range(300)]
    st = next(s for s in reversed(statuses) if s is not None)
    assert st.state == SafetyState.FAULT and st.cause == "CLOCK_ERROR" and "reset" in st.clears
    b.run(5, reset=True)  # a reset while the deadman is held is ignored
    assert core.state == SafetyState.FAULT
    b.run(5, deadman=False)
    b.run(5, deadman=False, reset=True)  # deadman released, reset pressed
    assert core.state == SafetyState.DISABLED and core.active_faults == ("DEADMAN_RELEASED",)
    assert core.cause == "DEADMAN_RELEASED" and "enable" in core.clears
    b.run(5, deadman=False)
    b.run(5)  # then a fresh press enables
    assert core.state == SafetyState.FOLLOWING


def test_reset_is_refused_while_a_fault_condition_persists() -> None:
    b = enabled_bench()
    core = b.core
    b.run(100, hb=True, pos=None)
    # the plant link goes silent: PLANT_LINK_LOST is a live FAULT condition
    for _ in range(100):
        b.k += 1
        t = b.k * T
        b.mon.step(t, OperatorCommand(t, b.k, 0.0, False, reset=(b.k % 20 == 0)), Heartbeat(t, b.k, "m"), [],
                   pos_m=b.pos)
    assert core.state == SafetyState.FAULT and "PLANT_LINK_LOST" in core.cause
    assert core.awaiting.name == "CLEARING" and core.clears.startswith("wait for PLANT_LINK_LOST")
    assert "reset refused" in core.detail


class _MotionDetector(ScriptedDetector):
    """A scripted detector that says it reads the drive's motion (as the production default does)."""

    needs_motion = True


@pytest.mark.parametrize("needs_motion,envelope,onset", [
    (False, "by-detector", 0.001), (True, "by-detector", 0.005), (True, "slope-ratio", 0.001),
    (False, "motion-aware", 0.005)])
def test_approach_envelope_onset_follows_the_detector_over_the_whole_approach(needs_motion, envelope, onset) -> None:
    """From rest the +x setpoint never exceeds max(onset, 3 × its own minimum over the last 45 sensor
    periods) in any period, and reaches the onset: 5 mm/s for a motion-aware detector, 1 mm/s otherwise."""
    from teleop.slave.config import ClampParams

    det = _MotionDetector() if needs_motion else ScriptedDetector()
    b = enabled_bench(detector=det, clamp=ClampParams(approach_envelope=envelope))
    span_s = 45 * b.core.config.sensor_period_s
    hist: list[tuple[float, float]] = []
    for _ in range(1500):
        out = b.step(f_cmd=25.0)
        t, v = out.command.t_s, b.core.v_setpoint
        window = [u for (s, u) in hist if s >= t - span_s]
        bound = max(onset, 3.0 * min(window + [v]))
        assert v <= bound + 1e-12, (t, v, bound)
        hist.append((t, v))
    first = [v for _, v in hist[:int(span_s / T)]]  # the first span: the onset alone bounds it
    assert max(first) == pytest.approx(onset, rel=1e-9)
    assert hist[-1][1] > onset  # then it grows (×3 per span)


def test_approach_envelope_choice_is_validated_with_the_field_name() -> None:
    from teleop.core.errors import ConfigError
    from teleop.slave.config import ClampParams

    with pytest.raises(ConfigError, match="approach_envelope"):
        ClampParams(approach_envelope="fast")
    with pytest.raises(ConfigError, match="motion_onset_speed_mps"):
        ClampParams(motion_onset_speed_mps=0.02)
