"""The slave's operator sources (no network) and the slave's transport flags."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus
from teleop.operator_source import LocalOperator
from haptics.scripted_operator import ScriptedParams, make_operator
from teleop.transport_options import TransportOptions, add_transport_arguments


class _Recorder:
    """A scripted operator that records what it was shown and always pushes."""

    name = "recorder"

    def __init__(self) -> None:
        self.seen: list[tuple[float, Feedback | None, SafetyStatus | None, tuple[CollisionEvent, ...]]] = []

    def observe(self, t_s, feedback, status, events) -> None:  # noqa: ANN001
        self.seen.append((t_s, feedback, status, events))

    def act(self, t_s: float, dt: float):  # noqa: ANN201
        from haptics.scripted_operator import OperatorAction

        return OperatorAction(5.0, True)


def test_local_operator_commands_every_period_and_beats_every_10_ms() -> None:
    src = LocalOperator(_Recorder(), 0.001)
    assert src.name == "local:recorder" and src.stats() == {}
    src.start(50.0)
    beats = 0
    for k in range(1, 31):
        cmd, beat = src.inputs(50.0 + k * 0.001)
        assert cmd is not None and cmd.seq == k and cmd.deadman and cmd.force_cmd_n == 5.0
        assert cmd.t_s == pytest.approx(50.0 + k * 0.001)
        beats += beat is not None
    assert beats == 3  # 100 Hz, as a master's heartbeat


def test_local_operator_sees_newest_feedback_and_one_periods_status_and_events() -> None:
    op = _Recorder()
    src = LocalOperator(op, 0.001)
    src.start(0.0)
    src.inputs(0.001)
    fb = Feedback(0.001, 1, 2.0, -0.001, 0.0, 1.0, SafetyState.FOLLOWING)
    st = SafetyStatus(0.001, 1, SafetyState.COLLISION_CLAMPED, (), "collision")
    ev = CollisionEvent(0.001, 1, 14.0, 2.0, -0.001)
    for msg in (fb, st, ev):
        assert src.publish(msg) > 1e9  # a wall-clock send stamp
    src.inputs(0.002)
    src.inputs(0.003)
    (_, f1, s1, e1), (t2, f2, s2, e2) = op.seen[1], op.seen[2]
    assert f1 == fb and s1 == st and e1 == (ev,)
    assert f2 == fb and s2 is None and e2 == ()  # feedback persists; status and events are per period
    assert t2 == pytest.approx(0.003)


def test_local_operator_drives_a_real_scripted_profile() -> None:
    src = LocalOperator(make_operator("steady", ScriptedParams(speed_mps=0.009, damping_n_s_per_m=2000.0)), 0.001)
    src.start(0.0)
    cmds = [src.inputs(k * 0.001)[0] for k in range(1, 201)]
    assert not cmds[0].deadman and cmds[-1].deadman  # the profile's time base starts with the loop: it enables


def test_slave_spells_the_zenoh_file_zenoh_config_and_keeps_config_for_itself(tmp_path: Path) -> None:
    zcfg = tmp_path / "z.json5"
    zcfg.write_text("{}\n")
    parser = argparse.ArgumentParser()
    parser.add_argument("--config")  # the slave's own configuration
    add_transport_arguments(parser, config_flags=("--zenoh-config",))
    args = parser.parse_args(["--config", "slave.toml", "--zenoh-config", str(zcfg), "--listen", "tcp/127.0.0.1:0"])
    opts = TransportOptions.from_args(args)
    assert args.config == "slave.toml" and opts.config_file == zcfg
    # a child process gets the spelling every node accepts
    assert TransportOptions.from_args(parser.parse_args(opts.to_argv())) == opts
    master = argparse.ArgumentParser()
    add_transport_arguments(master)
    assert TransportOptions.from_args(master.parse_args(["--config", str(zcfg)])).config_file == zcfg
    assert TransportOptions.from_args(master.parse_args(opts.to_argv())) == opts


def test_local_operator_sees_the_slaves_messages_on_its_own_time_base() -> None:
    """The slave's clock is monotonic (e.g. 4567 s); the operator's starts with the loop."""
    op = _Recorder()
    src = LocalOperator(op, 0.001)
    src.start(4567.0)
    src.publish(Feedback(4567.25, 1, 2.0, -0.001, 0.0, 1.0, SafetyState.FOLLOWING))
    src.publish(SafetyStatus(4567.25, 1, SafetyState.FOLLOWING, (), ""))
    src.publish(CollisionEvent(4567.25, 1, 14.0, 2.0, -0.001))
    src.inputs(4567.3)
    t, fb, st, evs = op.seen[-1]
    assert t == pytest.approx(0.3)
    assert fb.t_s == pytest.approx(0.25) and st.t_s == pytest.approx(0.25) and evs[0].t_s == pytest.approx(0.25)
