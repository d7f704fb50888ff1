"""The rig's acknowledgements and the drive's agreement with the slave's commands (issue 10 items 3 and 5).

:class:`teleop.slave.drive_watch.DriveWatch` alone, and inside :class:`SlaveCore` against a kinematic
drive that speaks the protocol's acknowledgement (``AxisState.command_seq``) over a link with a
chosen delay each way.
"""

from __future__ import annotations

import math
from collections import deque

import pytest

from plant.interface import AxisCommand, AxisMode, AxisState, ForceSample, Received
from teleop.protocol.messages import Heartbeat, OperatorCommand, SafetyState
from teleop.slave import Fault, SlaveConfig, SlaveCore
from teleop.slave.drive_watch import DriveWatch, DriveWatchParams

T = 0.001


class ProtocolBench:
    """A drive that executes commands ``up_s`` after they are sent and answers ``down_s`` later.

    ``foreign_v`` (m/s), when set, makes the drive follow someone else: VELOCITY at that speed,
    whatever this slave commands.
    """

    def __init__(self, core: SlaveCore, up_s: float = 0.001, down_s: float = 0.001) -> None:
        self.core, self.up_s, self.down_s = core, up_s, down_s
        self.k = 0
        self.pos, self.vel, self.mode, self.acked = 0.0, 0.0, AxisMode.DISABLED, 0xFFFFFFFF
        self.to_drive: deque[tuple[float, AxisCommand]] = deque()
        self.to_slave: deque[tuple[float, AxisState | ForceSample]] = deque()
        self.fseq = 0
        self.foreign_v: float | None = None
        self.states: list[SafetyState] = []
        self.out = None

    def step(self, f_cmd: float = 0.0, deadman: bool = True, skip_slave: bool = False) -> None:
        self.k += 1
        t = self.k * T
        while self.to_drive and self.to_drive[0][0] <= t + 1e-12:
            cmd = self.to_drive.popleft()[1]
            self.mode, self.acked = cmd.mode, cmd.seq
            self.vel = cmd.setpoint if cmd.mode == AxisMode.VELOCITY else 0.0
        if self.foreign_v is not None:
            self.mode, self.vel = AxisMode.VELOCITY, self.foreign_v
        self.pos += self.vel * T
        self.to_slave.append((t + self.down_s, AxisState(t, self.pos, self.vel, 0.0, self.mode,
                                                         command_seq=self.acked)))
        if self.k % 10 == 0:
            self.fseq += 1
            self.to_slave.append((t + self.down_s, ForceSample(t, 4.8, self.fseq)))
        if skip_slave:  # the slave process is descheduled this millisecond
            return
        tel = []
        while self.to_slave and self.to_slave[0][0] <= t + 1e-12:
            tel.append(Received(t, self.to_slave.popleft()[1]))
        self.out = self.core.step(t, OperatorCommand(t, self.k, f_cmd, deadman, False), Heartbeat(t, self.k, "m"),
                                  tel)
        self.to_drive.append((t + self.up_s, self.out.command))
        self.states.append(self.core.state)

    def run(self, n: int, **kw: object) -> None:
        for _ in range(n):
            self.step(**kw)  # type: ignore[arg-type]


def _enabled(up_s: float = 0.001, down_s: float = 0.001) -> ProtocolBench:
    b = ProtocolBench(SlaveCore(SlaveConfig(), detector=None), up_s, down_s)
    b.run(50, deadman=False)
    b.run(50)
    assert b.core.state == SafetyState.FOLLOWING, b.core.active_faults
    return b


def test_a_healthy_link_is_never_delayed() -> None:
    b = _enabled()
    b.run(2000, f_cmd=10.0)
    assert b.core.state == SafetyState.FOLLOWING and b.pos > 1e-3
    assert Fault.RIG_LINK_DELAYED.value not in b.core.active_faults
    assert b.core.drive_watch.max_age_seen_s < 0.005


def test_a_delayed_link_from_the_start_never_enables_the_drive() -> None:
    b = ProtocolBench(SlaveCore(SlaveConfig(), detector=None), up_s=0.05, down_s=0.05)
    b.run(50, deadman=False)
    b.run(2000, f_cmd=10.0)
    assert set(b.states) == {SafetyState.DISABLED} and b.pos == 0.0
    assert Fault.RIG_LINK_DELAYED.value in b.core.active_faults


def test_a_link_that_becomes_delayed_holds_within_the_bound_and_stays_held() -> None:
    b = _enabled()
    b.run(1500, f_cmd=10.0)
    b.up_s = b.down_s = 0.05  # from now on 50 ms each way
    k_bad = b.k
    b.run(200, f_cmd=10.0)
    held_at = next(i for i, s in enumerate(b.states[k_bad:]) if s == SafetyState.HOLD)
    # 40 ms ack limit + 20 ms sustained (+ the period it is evaluated in)
    assert held_at <= 62, held_at
    assert Fault.RIG_LINK_DELAYED.value in b.core.active_faults
    b.run(300, f_cmd=10.0)
    assert b.core.v_setpoint == 0.0
    b.up_s = b.down_s = 0.001  # healed: still HOLD until the operator releases and presses again
    b.run(300, f_cmd=10.0)
    assert b.core.state == SafetyState.HOLD and Fault.RIG_LINK_DELAYED.value not in b.core.active_faults
    b.run(20, deadman=False)
    b.run(20)
    assert b.core.state == SafetyState.FOLLOWING


def test_a_stall_of_the_slave_itself_is_not_a_delayed_link() -> None:
    b = _enabled()
    b.run(500, f_cmd=10.0)
    b.run(60, f_cmd=10.0, skip_slave=True)  # 60 ms without a control period; the rig answers on
    b.run(200, f_cmd=10.0)
    assert Fault.RIG_LINK_DELAYED.value not in b.core.active_faults and b.core.state == SafetyState.FOLLOWING


def test_a_drive_that_follows_someone_else_is_a_fault() -> None:
    b = _enabled()
    b.run(300)  # neutral: the slave holds the axis
    b.foreign_v = 0.005  # another commander drives the axis toward the bone
    k_foreign = b.k
    b.run(300)
    assert b.core.state == SafetyState.FAULT and Fault.DRIVE_MISMATCH.value in b.core.active_faults
    fault_at = next(i for i, s in enumerate(b.states[k_foreign:]) if s == SafetyState.FAULT)
    assert fault_at <= 105  # drive_mismatch_s = 0.1 s
    assert "drive in VELOCITY" in b.core.drive_watch.detail


def test_a_drive_enabled_while_the_slave_is_disabled_is_a_fault() -> None:
    b = ProtocolBench(SlaveCore(SlaveConfig(), detector=None))
    b.run(100, deadman=False)
    b.foreign_v = -0.002
    b.run(200, deadman=False)
    assert b.core.state == SafetyState.FAULT and Fault.DRIVE_MISMATCH.value in b.core.active_faults


def test_commander_lost_latched_from_outside_is_a_fault() -> None:
    b = _enabled()
    b.core.latch_fault(Fault.COMMANDER_LOST, "the rig reports another commander")
    b.run(5)
    assert b.core.state == SafetyState.FAULT and Fault.COMMANDER_LOST.value in b.core.active_faults


def test_drive_watch_tolerates_obstacles_but_not_speed_or_reversal() -> None:
    w = DriveWatch(DriveWatchParams(mismatch_s=0.01))
    for k in range(100):
        w.on_command(k * T, AxisCommand(k * T, AxisMode.VELOCITY, 0.005, 0.01, 80.0, k))
    t = 0.1
    w.on_state(t, AxisState(t, 0.0, 0.0, 0.0, AxisMode.VELOCITY, command_seq=99))  # blocked by bone: fine
    w.on_state(t + 0.02, AxisState(t + 0.02, 0.0, 0.001, 0.0, AxisMode.VELOCITY, command_seq=99))
    assert not w.mismatch(t + 0.02)
    w.on_state(t + 0.03, AxisState(t + 0.03, 0.0, -0.004, 0.0, AxisMode.VELOCITY, command_seq=99))  # reversed
    w.on_state(t + 0.05, AxisState(t + 0.05, 0.0, -0.004, 0.0, AxisMode.VELOCITY, command_seq=99))
    assert w.mismatch(t + 0.05)
    # a plant without acknowledgements is not judged at all
    quiet = DriveWatch()
    quiet.on_command(0.0, AxisCommand(0.0, AxisMode.DISABLED, 0.0, 0.01, 80.0, 1))
    quiet.on_state(1.0, AxisState(1.0, 0.0, 0.01, 0.0, AxisMode.VELOCITY))
    assert not quiet.mismatch(2.0) and not quiet.link_delayed(2.0) and math.isclose(quiet.ack_age_s(1.0), 1.0)


@pytest.mark.parametrize("delay_s", [0.0, 0.015])
def test_acknowledgement_age_is_one_round_trip(delay_s: float) -> None:
    b = _enabled(up_s=0.001 + delay_s, down_s=0.001 + delay_s)
    b.run(500, f_cmd=5.0)
    age = b.core.drive_watch.ack_age_s(b.k * T)
    assert age == pytest.approx(0.002 + 2 * delay_s, abs=0.0015)
    assert b.core.state == SafetyState.FOLLOWING  # 32 ms round trip: within the 40 ms limit
