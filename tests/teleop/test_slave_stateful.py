"""Property-based: random interleavings of operator, link, telemetry and fault events drive SlaveCore.

A hypothesis ``RuleBasedStateMachine`` owns a small world around the core — a
master (deadman, stick force, acknowledge and reset buttons, heartbeats, its
node id), a kinematic axis that follows the velocity the core commands, a
force sensor on tissue with a bone ahead (samples every 10 ms, 2 ms latency)
and a link that can stall, delay, reorder and corrupt. Every rule runs a few
control periods; in *every* period the independent invariant monitor
(:mod:`teleop.slave.invariants`) judges what the core did from outside, and
the first violation fails the sequence (hypothesis then shrinks it).

Thousands of sequences per run: ``max_examples`` below (each one up to
``stateful_step_count`` rules of 1-40 periods). ``HYPOTHESIS_SLAVE_EXAMPLES``
overrides the count (e.g. a long soak).
"""

from __future__ import annotations

import math
import os
from collections import deque

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from detection.contract import Detection, detection_of
from plant.interface import AxisMode, AxisState, DriveFault, ForceSample, Received, SensorFlag
from teleop.protocol.messages import Heartbeat, OperatorCommand, SafetyState
from teleop.slave import SlaveConfig, SlaveCore
from teleop.slave.config import LimitParams
from teleop.slave.invariants import format_violations
from tests.teleop.monitor import MonitoredCore

T = 0.001
SENSOR_EVERY = 10  # periods (100 Hz)
SENSOR_LATENCY = 2  # periods
CONTACT_M = 0.004  # the bone, ahead of the start
TISSUE_N_PER_M = 800.0
BONE_N_PER_M = 20_000.0  # 20 N/mm: the force limit is reached 1.5 mm into the bone

EXAMPLES = int(os.environ.get("HYPOTHESIS_SLAVE_EXAMPLES", "1000"))


class RuleDetector:
    """A detector the machine fires at will (the slave's reaction is the subject, not the detector)."""

    def __init__(self) -> None:
        self.n = 0
        self.fire_next = False

    needs_motion = False
    threshold = 10.0

    def step(self, sample, axis) -> Detection:
        self.n += 1
        fire, self.fire_next = self.fire_next, False
        return detection_of(sample.t_s, 50.0 if fire else 1.0, self.n >= 5, self.threshold)

    def score_curve(self, *args, **kwargs):  # the contract's offline form: unused by the core
        raise NotImplementedError

    def reset(self) -> None:
        self.n = 0


class SlaveWorld(RuleBasedStateMachine):
    """The core in a world that misbehaves at random (see the module docstring)."""

    @initialize(force_limit=st.sampled_from([30.0, 12.0]), tension=st.floats(-0.2, 0.9))
    def setup(self, force_limit: float, tension: float) -> None:
        cfg = SlaveConfig(limits=LimitParams(force_limit_n=force_limit, force_limit_hysteresis_n=2.0))
        self.det = RuleDetector()
        self.core = SlaveCore(cfg, detector=self.det)
        self.mon = MonitoredCore(self.core)
        self.k = 0
        self.pos = 0.0
        self.force_limit = force_limit
        # tissue pretension at pos 0, N (as a fraction of the limit: the world itself never jumps past it)
        self.tension = tension * force_limit
        # operator / master
        self.node = "master-1"
        self.deadman = False
        self.f_cmd = 0.0
        self.ack = self.reset_btn = False
        self.cmd_seq = self.hb_seq = 0
        # link and telemetry conditions, in periods left
        self.stall = self.hb_gap = self.cmd_gap = self.force_gap = self.axis_gap = 0
        self.delay = 0  # extra telemetry delay, periods
        self.drive_bits = DriveFault.NONE
        self.drive_left = 0
        self.bad_next = ""
        self.reorder_next = False
        self.cmd_queue: deque[tuple[int, OperatorCommand]] = deque()
        self.tel_queue: deque[tuple[int, Received]] = deque()
        self.fseq = 0
        self.periods = 0

    # ------------------------------------------------------------------ world
    def force_at(self, pos: float) -> float:
        return self.tension - TISSUE_N_PER_M * pos - BONE_N_PER_M * max(0.0, pos - CONTACT_M)

    def run(self, n: int) -> None:
        for _ in range(n):
            self.period()

    def period(self) -> None:
        self.k += 1
        k, t = self.k, self.k * T
        cmd_prev = self._last_cmd
        # the axis follows the last command exactly
        if cmd_prev is not None and cmd_prev.mode == AxisMode.VELOCITY:
            self.pos += cmd_prev.setpoint * T
        vel = cmd_prev.setpoint if cmd_prev is not None and cmd_prev.mode == AxisMode.VELOCITY else 0.0
        true_f = self.force_at(self.pos)
        # telemetry: produced now, delivered after latency + delay (possibly reordered, corrupted, lost)
        if self.axis_gap == 0:
            bits = self.drive_bits if self.drive_left > 0 else DriveFault.NONE
            self.tel_queue.append((k + self.delay, Received(0.0, AxisState(t, self.pos, vel, 0.0,
                                                                            AxisMode.VELOCITY, bits))))
        if k % SENSOR_EVERY == 0 and self.force_gap == 0:
            self.fseq += 1
            f, flags = true_f, SensorFlag.NONE
            if self.bad_next == "nan":
                f = math.nan
            elif self.bad_next == "invalid":
                flags = SensorFlag.INVALID
            elif self.bad_next == "saturated":
                f, flags = math.copysign(35.0, f), SensorFlag.SATURATED
            self.bad_next = ""
            sample = ForceSample(t, f, self.fseq, flags)
            item = (k + SENSOR_LATENCY + self.delay, Received(0.0, sample))
            if self.reorder_next and self.tel_queue:
                self.tel_queue.insert(len(self.tel_queue) - 1, item)  # overtakes the one before it
                self.reorder_next = False
            else:
                self.tel_queue.append(item)
        telemetry = []
        while self.tel_queue and self.tel_queue[0][0] <= k:
            telemetry.append(Received(t, self.tel_queue.popleft()[1].value))
        # the master: a command every period, a heartbeat every 10, unless stalled/gapped
        cmd = hb = None
        if self.stall == 0:
            if self.cmd_gap == 0:
                self.cmd_seq += 1
                self.cmd_queue.append((k, OperatorCommand(t, self.cmd_seq, self.f_cmd if self.deadman else 0.0,
                                                          self.deadman, self.ack, reset=self.reset_btn)))
            if k % 10 == 0 and self.hb_gap == 0:
                self.hb_seq += 1
                hb = Heartbeat(t, self.hb_seq, self.node)
        while self.cmd_queue and self.cmd_queue[0][0] <= k:
            cmd = self.cmd_queue.popleft()[1]
        out = self.mon.step(t, cmd, hb, telemetry, pos_m=self.pos, force_n=true_f)
        self._last_cmd = out.command
        for name in ("stall", "hb_gap", "cmd_gap", "force_gap", "axis_gap", "drive_left"):
            left = getattr(self, name)
            if left:
                setattr(self, name, left - 1)
        self.periods += 1
        if self.mon.monitor.violations:
            raise AssertionError(format_violations(self.mon.monitor.violations))

    _last_cmd = None

    # ------------------------------------------------------------------ rules
    @rule(n=st.integers(1, 20))
    def advance(self, n: int) -> None:
        self.run(n)

    @rule(n=st.integers(1, 20))
    def press_deadman(self, n: int) -> None:
        self.deadman = True
        self.run(n)

    @rule(n=st.integers(1, 20))
    def release_deadman(self, n: int) -> None:
        self.deadman = False
        self.run(n)

    @rule(f=st.sampled_from([0.0, 2.0, 10.0, 25.0, -10.0, -25.0]) | st.floats(-25.0, 25.0), n=st.integers(1, 50))
    def stick(self, f: float, n: int) -> None:
        self.f_cmd = f
        self.run(n)

    @rule(n=st.integers(1, 5))
    def acknowledge(self, n: int) -> None:
        self.ack = True
        self.run(n)
        self.ack = False

    @rule(n=st.integers(1, 5))
    def reset_button(self, n: int) -> None:
        self.reset_btn = True
        self.run(n)
        self.reset_btn = False

    @rule(n=st.integers(20, 120), held=st.booleans())
    def master_stalls(self, n: int, held: bool) -> None:
        """The master freezes (no commands, no heartbeats); its operator may let go meanwhile."""
        self.stall = n
        self.deadman = self.deadman and held
        self.run(n + 1)

    @rule(n=st.integers(5, 60))
    def heartbeat_gap(self, n: int) -> None:
        self.hb_gap = n
        self.run(n)

    @rule(n=st.integers(5, 60))
    def command_gap(self, n: int) -> None:
        self.cmd_gap = n
        self.run(n)

    @rule(n=st.integers(5, 60))
    def force_gap(self, n: int) -> None:
        self.force_gap = n
        self.run(n)

    @rule(n=st.integers(5, 70))
    def axis_gap(self, n: int) -> None:
        self.axis_gap = n
        self.run(n)

    @rule(d=st.integers(0, 40), n=st.integers(1, 60))
    def telemetry_delay(self, d: int, n: int) -> None:
        self.delay = d
        self.run(n)

    @rule(n=st.integers(1, 20))
    def reorder_samples(self, n: int) -> None:
        self.reorder_next = True
        self.run(max(n, SENSOR_EVERY + SENSOR_LATENCY))

    @rule(kind=st.sampled_from(["nan", "invalid", "saturated"]), n=st.integers(10, 30))
    def bad_sample(self, kind: str, n: int) -> None:
        self.bad_next = kind
        self.run(n)

    @rule(bits=st.sampled_from([DriveFault.FORCE_LIMIT, DriveFault.POSITION_LIMIT, DriveFault.COMMAND_TIMEOUT,
                                DriveFault.ESTOP, DriveFault.FOLLOWING_ERROR]), n=st.integers(1, 50))
    def drive_fault(self, bits: DriveFault, n: int) -> None:
        self.drive_bits, self.drive_left = bits, n
        self.run(n)

    @rule(n=st.integers(1, 40))
    def detection(self, n: int) -> None:
        self.det.fire_next = True
        self.run(n)

    @rule(n=st.integers(1, 60))
    def new_master(self, n: int) -> None:
        """Another master takes over (a new claim): new node id, sequences from the start."""
        self.node = f"master-{self.hb_seq + 2}"
        self.cmd_seq = self.hb_seq = 0
        self.run(n)

    @rule(tension=st.floats(-0.2, 0.9), n=st.integers(1, 60))
    def tissue_changes(self, tension: float, n: int) -> None:
        self.tension = tension * self.force_limit
        self.run(n)

    @precondition(lambda self: self.core.state == SafetyState.FAULT)
    @rule()
    def service_reset(self) -> None:
        self.core.reset(self.k * T)
        self.run(1)

    @invariant()
    def monitor_clean(self) -> None:
        if hasattr(self, "mon"):
            assert not self.mon.monitor.violations


SlaveWorld.TestCase.settings = settings(
    max_examples=EXAMPLES, stateful_step_count=15, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
TestSlaveWorld = SlaveWorld.TestCase


def test_a_bad_sample_in_the_period_of_the_press_blocks_the_resume() -> None:
    """Found by the state machine above: a NaN sample arriving in the very period the deadman press
    arrived let the core leave HOLD for FOLLOWING (resume_intent: 'HOLD -> FOLLOWING while a cause is
    present'). The bad sample is a momentary cause; the release and press must both come after it."""
    w = SlaveWorld()
    w.setup(force_limit=30.0, tension=0.0)
    steps = [("axis_gap", {"n": 5}), *[("advance", {"n": 1})] * 4, ("acknowledge", {"n": 2}), ("advance", {"n": 1}),
             ("press_deadman", {"n": 12}), ("acknowledge", {"n": 2}), ("release_deadman", {"n": 5}),
             ("bad_sample", {"kind": "nan", "n": 10}), ("press_deadman", {"n": 2}), ("press_deadman", {"n": 20})]
    for name, kwargs in steps:
        getattr(SlaveWorld, name)(w, **kwargs)  # a rule raises on any invariant violation of any period
        w.monitor_clean()
    w.teardown()
