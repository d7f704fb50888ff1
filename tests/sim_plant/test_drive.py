"""The simulated drive behaves like a servo drive: modes, limits, refusals, timeout."""

from __future__ import annotations

import math

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault
from sim_plant.params import AxisParams, ContactParams, RigParams
from sim_plant.rig import SimRig
from tests.sim_plant.conftest import pos_cmd, vel_cmd


def _rig(**axis) -> SimRig:
    params = RigParams(contact=ContactParams(contact_pos_m=0.002), axis=AxisParams(**axis))
    return SimRig(params, seed=0, start_pos_m=0.0)


def _states(out) -> list[AxisState]:
    return [o for o in out if isinstance(o, AxisState)]


def test_disabled_drive_holds_on_its_brake_and_reports_at_the_state_rate():
    rig = _rig()
    out = rig.advance(1.0)
    states = _states(out)
    assert len(states) == 1001  # 1 kHz including t = 0
    assert all(s.mode == AxisMode.DISABLED and s.drive_force_n == 0.0 for s in states)
    assert abs(rig.truth.pos_m) < 1e-9  # the tissue's ~0.8 N cannot beat the brake


def test_velocity_mode_tracks_the_setpoint_and_ramps_at_the_accel_limit():
    rig = _rig()
    v = 0.003
    for k in range(1, 51):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, -v))
    assert abs(rig.truth.vel_mps + v) < 0.05 * v
    # the ramp: 3 mm/s at 0.5 m/s² takes 6 ms
    rig2 = _rig()
    rig2.advance(0.002, vel_cmd(0.0, -v))
    assert abs(rig2.state.v_ref) < v


def test_position_mode_reaches_the_setpoint_within_the_velocity_limit():
    rig = _rig()
    vmax = 0.002
    states = []
    for k in range(1, 301):
        states += _states(rig.advance(k * 0.01, pos_cmd(k * 0.01, -0.004, vel_limit=vmax)))
    assert abs(rig.truth.pos_m + 0.004) < 2e-6
    # the break-away from static friction overshoots briefly; the cruise respects the limit
    assert max(abs(s.vel_mps) for s in states) < 1.5 * vmax
    assert max(abs(s.vel_mps) for s in states if s.t_s > 0.06) < 1.05 * vmax


def test_out_of_limit_commands_are_refused_and_not_executed():
    rig = _rig()
    for k in range(1, 21):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, -0.002))
    bad = [
        AxisCommand(0.2, AxisMode.VELOCITY, -0.5, 0.6, 50.0, 1000),  # beyond the drive's max velocity
        AxisCommand(0.2, AxisMode.POSITION, 0.5, 0.01, 50.0, 1001),  # outside the travel
        AxisCommand(0.2, AxisMode.VELOCITY, 0.001, 0.01, 1e4, 1002),  # force limit above the motor's
        AxisCommand(0.2, AxisMode.VELOCITY, math.nan, 0.01, 50.0, 1003),
    ]
    for cmd in bad:
        v_before = rig.truth.vel_mps
        out = rig.advance(rig.t_s + 0.01, cmd)
        assert _states(out)[-1].faults & DriveFault.COMMAND_REFUSED
        assert abs(rig.truth.vel_mps - v_before) < 2e-4  # still executing the previous command
        assert rig.state.setpoint == -0.002
    out = rig.advance(rig.t_s + 0.01, vel_cmd(rig.t_s, 0.0))
    assert not _states(out)[-1].faults & DriveFault.COMMAND_REFUSED


def test_command_timeout_decelerates_within_the_limit_and_holds():
    ap = AxisParams()
    rig = _rig()
    for k in range(1, 31):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, -0.02))
    t_last = rig.state.last_command_s  # applied at the start of the last advance (0.29 s)
    out = rig.advance(0.8)  # no more commands
    states = _states(out)
    before = [s for s in states if s.t_s <= t_last + ap.command_timeout_s]
    after = [s for s in states if s.t_s > t_last + ap.command_timeout_s + 0.001]
    assert not any(s.faults & DriveFault.COMMAND_TIMEOUT for s in before)
    assert all(s.faults & DriveFault.COMMAND_TIMEOUT for s in after)
    # deceleration bounded by the drive's decel limit (+ servo overshoot margin)
    dv = [abs(b.vel_mps - a.vel_mps) / (b.t_s - a.t_s) for a, b in zip(after, after[1:])]
    assert max(dv) < 1.5 * ap.decel_limit_mps2
    # then it holds: 0.02 m/s needs 20 ms to stop
    hold = [s for s in states if s.t_s > t_last + ap.command_timeout_s + 0.1]
    assert max(s.pos_m for s in hold) - min(s.pos_m for s in hold) < 1e-5  # stiction hunting only
    # a new valid command clears the fault
    out = rig.advance(rig.t_s + 0.01, vel_cmd(rig.t_s, 0.0))
    assert not _states(out)[-1].faults & DriveFault.COMMAND_TIMEOUT


def test_pushing_into_bone_with_a_low_force_limit_saturates_then_following_error_latches():
    rig = _rig()
    faults = DriveFault.NONE
    for k in range(1, 301):
        out = rig.advance(k * 0.01, vel_cmd(k * 0.01, 0.005, force_limit=15.0))
        for s in _states(out):
            faults |= s.faults
            assert abs(s.drive_force_n) <= 15.0 + 1e-9
    assert faults & DriveFault.FORCE_LIMIT
    assert faults & DriveFault.FOLLOWING_ERROR
    # latched: motion commands are refused until the drive is disabled (fault reset)
    out = rig.advance(rig.t_s + 0.01, vel_cmd(rig.t_s, -0.001))
    assert _states(out)[-1].faults & DriveFault.COMMAND_REFUSED
    rig.advance(rig.t_s + 0.01, AxisCommand(rig.t_s, AxisMode.DISABLED, 0.0, 0.0, 0.0, 5000))
    out = rig.advance(rig.t_s + 0.01, vel_cmd(rig.t_s, -0.001))
    assert not _states(out)[-1].faults & (DriveFault.FOLLOWING_ERROR | DriveFault.COMMAND_REFUSED)


def test_soft_travel_limit_stops_the_axis():
    rig = _rig(travel_min_m=-0.003)
    faults = DriveFault.NONE
    for k in range(1, 201):
        out = rig.advance(k * 0.01, vel_cmd(k * 0.01, -0.01))
        for s in _states(out):
            faults |= s.faults
    assert faults & DriveFault.POSITION_LIMIT
    assert rig.truth.pos_m > -0.003 - 2e-5
    assert abs(rig.truth.vel_mps) < 1e-4
