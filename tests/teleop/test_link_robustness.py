"""Bad payloads on every key are counted and dropped; the link keeps working."""

from __future__ import annotations

import time

import pytest

from teleop.link import MasterLink, SlaveLink, free_tcp_endpoint, open_session
from teleop.protocol.messages import SCHEMA_VERSION, Feedback, Heartbeat, SafetyState, SafetyStatus, encode
from teleop.transport_options import TransportOptions

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def _until(cond, timeout_s: float = 3.0) -> bool:  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_garbage_and_wrong_versions_are_counted_not_fatal() -> None:
    ep, rig = free_tcp_endpoint(), "robust"
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,)), "s")
    master = MasterLink(TransportOptions(rig_id=rig, connect=(ep,)), "m")
    rogue = open_session(TransportOptions(rig_id=rig, connect=(ep,)))
    try:
        assert master.wait_for_slave(5.0)
        master.claim()
        # The rogue reaches the master only once zenoh's gossip has joined the two peers
        # directly (peers do not forward): probe that path with a valid status first.
        probe = encode(SafetyStatus(1.0, 0, SafetyState.HOLD))
        assert _until(lambda: rogue.put(f"fracture/{rig}/status", probe) or master.latest_status() is not None,
                      timeout_s=10.0)
        old = bytearray(encode(Heartbeat(1.0, 1, "m")))
        old[0] = SCHEMA_VERSION + 1
        for key in ("command", "heartbeat/master", "feedback", "events", "status", "heartbeat/slave"):
            for payload in (b"", b"\x01", b"\xff" * 40, bytes(old)):
                rogue.put(f"fracture/{rig}/{key}", payload)
        wrong_type = encode(Feedback(1.0, 1, 0.0, 0.0, 0.0, 0.0, SafetyState.HOLD))
        rogue.put(f"fracture/{rig}/command", wrong_type)  # a valid message on the wrong key
        assert _until(lambda: slave.stats()["command"].decode_errors == 5)
        assert _until(lambda: master.stats()["feedback"].decode_errors == 4)
        assert _until(lambda: slave.stats()["heartbeat_master"].decode_errors == 4)
        assert _until(lambda: master.stats()["status"].decode_errors == 4)
        # still working both ways
        master.send_command(2.0, deadman=True)
        slave.publish(Feedback(0.0, 0, 1.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
        assert _until(lambda: slave.inputs().command is not None and master.latest_feedback() is not None)
        assert slave.callback_errors == 0 and master.callback_errors == 0
    finally:
        rogue.close()
        master.close()
        slave.close()


def test_a_garbage_claim_query_gets_an_error_reply() -> None:
    ep, rig = free_tcp_endpoint(), "robust2"
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,)), "s")
    rogue = open_session(TransportOptions(rig_id=rig, connect=(ep,)))
    try:
        time.sleep(0.2)
        replies = list(rogue.get(f"fracture/{rig}/claim", payload=b"\x00garbage", timeout=3.0))
        assert len(replies) == 1 and replies[0].ok is None
        assert "bad claim request" in replies[0].err.payload.to_bytes().decode()
        assert slave.holder == ""
        assert slave.stats()["claim"].rejected == 1
    finally:
        rogue.close()
        slave.close()


def test_the_master_claims_a_restarted_slave_again() -> None:
    ep, rig = free_tcp_endpoint(), "restart"
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,)), "slave-1")
    master = MasterLink(TransportOptions(rig_id=rig, connect=(ep,)), "m")
    try:
        assert master.wait_for_slave(5.0)
        first_token = master.claim().token
        slave.close()
        assert _until(lambda: not master.slave_present)
        slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,)), "slave-2")
        assert _until(lambda: slave.holder == "m", timeout_s=5.0)
        # the master's reclaim thread counts the reclaim after the slave has granted it
        assert _until(lambda: master.reclaims == 1 and master.token not in (0, first_token))
        master.send_command(1.0, deadman=True)
        assert _until(lambda: slave.inputs().command is not None)  # the new token is accepted
    finally:
        master.close()
        slave.close()


def test_a_new_claim_restarts_the_command_sequence() -> None:
    # issue 10 item 4: a restarted master counts from 0 again; the slave must not drop its commands
    # as "reordered" behind the dead master's higher sequence numbers
    ep, rig = free_tcp_endpoint(), "reclaim-seq"
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,)), "s")
    old = MasterLink(TransportOptions(rig_id=rig, connect=(ep,)), "master-old")
    new = None
    try:
        assert old.wait_for_slave(5.0)
        old.claim()
        for i in range(300):
            old.send_command(1.0, deadman=True)
            if i % 10 == 0:
                old.send_heartbeat()
                time.sleep(0.002)
        assert _until(lambda: slave.inputs().command is not None and slave.inputs().command.seq >= 250)
        old.close()  # the master process dies; its liveliness goes, the rig is free
        assert _until(lambda: slave.holder == "", timeout_s=5.0)
        new = MasterLink(TransportOptions(rig_id=rig, connect=(ep,)), "master-new")
        assert new.wait_for_slave(5.0)
        new.claim()
        reordered_before = slave.stats()["command"].reordered
        for _ in range(20):
            new.send_command(7.0, deadman=False)
            new.send_heartbeat()
            time.sleep(0.002)
        assert _until(lambda: (c := slave.inputs().command) is not None and c.force_cmd_n == 7.0 and c.seq < 20)
        assert slave.inputs().last_heartbeat is not None and slave.inputs().last_heartbeat.node_id == "master-new"
        assert slave.stats()["command"].reordered == reordered_before
    finally:
        if new is not None:
            new.close()
        old.close()
        slave.close()
