"""``fracture-teleop master`` as a process against a slave link in the test process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from teleop.link import SlaveLink, free_tcp_endpoint
from teleop.protocol.messages import Awaiting, CollisionEvent, Feedback, SafetyState, SafetyStatus
from teleop.transport_options import TransportOptions

pytestmark = pytest.mark.multiprocess


def _master(endpoint: str, rig_id: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "teleop", "master", "--connect", endpoint, "--rig-id", rig_id, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


_SHOWS = {SafetyState.DISABLED: Awaiting.PRESS, SafetyState.FOLLOWING: Awaiting.NOTHING,
          SafetyState.COLLISION_CLAMPED: Awaiting.CLAMP_RELEASE}


def _feed(slave: SlaveLink, state: SafetyState, seconds: float, force_n: float = 1.0) -> None:
    # as a real slave does: the state in the feedback and a status saying what it awaits (the
    # virtual operator presses its deadman only once the status shows the slave ready)
    slave.publish(SafetyStatus(0.0, 0, state, (), "", awaiting=_SHOWS[state]))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        slave.publish(Feedback(0.0, 0, force_n, 0.0, 0.0, 1.0, state))
        slave.send_heartbeat()
        time.sleep(0.004)


def test_master_claims_commands_cues_and_a_second_master_is_refused() -> None:
    endpoint, rig_id = free_tcp_endpoint(), f"m{os.getpid()}"
    slave = SlaveLink(TransportOptions(rig_id=rig_id, listen=(endpoint,)), "fake-slave")
    first = _master(endpoint, rig_id, "--operator", "steady", "--json", "--node-id", "master-one")
    second = None
    try:
        deadline = time.monotonic() + 15.0
        while slave.holder != "master-one" and time.monotonic() < deadline:
            _feed(slave, SafetyState.DISABLED, 0.05)
        assert slave.holder == "master-one"
        _feed(slave, SafetyState.DISABLED, 0.5)  # ready: the operator presses a reaction time later
        _feed(slave, SafetyState.FOLLOWING, 1.5)  # the virtual operator enables and pushes
        inputs = slave.inputs()
        assert inputs.command is not None and inputs.command.deadman and inputs.command.force_cmd_n > 0.0
        assert inputs.heartbeat.node_id == "master-one"

        second = _master(endpoint, rig_id, "--slave-wait", "5", "--node-id", "master-two")
        _feed(slave, SafetyState.FOLLOWING, 0.1)
        event = slave.publish(CollisionEvent(0.0, 0, 14.0, -2.5, 0.0))
        slave.publish(SafetyStatus(0.0, 0, SafetyState.COLLISION_CLAMPED, (), "collision"))
        _feed(slave, SafetyState.COLLISION_CLAMPED, 0.5, force_n=-2.5)
        _, err2 = second.communicate(timeout=15.0)
        first.send_signal(signal.SIGTERM)
        out, err = first.communicate(timeout=10.0)
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
        slave.close()
    assert second.returncode == 2
    assert err2.strip().count("\n") == 0 and "claimed by master 'master-one'" in err2
    assert first.returncode == 0, err
    rep = json.loads(out)
    assert "COLLISION" in [c for _, c in rep["cues"]]
    assert rep["cue_wall_s"] >= event.t_s and rep["event_to_cue_ms"] and rep["event_to_cue_ms"][0] < 100.0
    assert rep["streams"]["feedback"]["received"] > 100 and rep["streams"]["feedback"]["decode_errors"] == 0
    assert rep["loop"]["periods"] > 1000


def test_master_without_a_slave_fails_in_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "teleop", "master", "--connect", free_tcp_endpoint(), "--slave-wait", "0.3"],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("fracture-teleop master: error: no slave on rig rig0 within 0.3 s")
    assert proc.stderr.count("\n") == 1


def test_ctrl_c_while_waiting_for_a_slave_stops_at_once() -> None:
    proc = _master(free_tcp_endpoint(), "rig-nobody", "--slave-wait", "20")
    try:
        time.sleep(1.5)  # zenoh session open, waiting for a slave
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped before a slave appeared" in out and "Traceback" not in err
    assert waited < 5.0  # not the 20 s --slave-wait


def test_master_rejects_bad_transport_options() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "teleop", "master", "--connect", "127.0.0.1:7447"],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 2 and "PROTOCOL/ADDRESS" in proc.stderr and proc.stderr.count("\n") == 1
