"""Master and slave as zenoh clients of a router (the hospital-network layout)."""

from __future__ import annotations

import time

import pytest

from teleop.link import MasterLink, SlaveLink, free_tcp_endpoint, open_session
from teleop.protocol.messages import Feedback, SafetyState
from teleop.transport_options import TransportOptions

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def test_claim_commands_and_feedback_through_a_router() -> None:
    ep, rig = free_tcp_endpoint(), "routed"
    router = open_session(TransportOptions(rig_id=rig, mode="router", listen=(ep,)))
    client = TransportOptions(rig_id=rig, mode="client", connect=(ep,))
    slave = SlaveLink(client, "s")
    master = MasterLink(client, "m")
    try:
        assert master.wait_for_slave(5.0)
        assert master.claim().granted and slave.holder == "m"
        master.send_command(3.0, deadman=True)
        slave.publish(Feedback(0.0, 0, 1.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
        deadline = time.monotonic() + 3.0
        while (slave.inputs().command is None or master.latest_feedback() is None) and time.monotonic() < deadline:
            time.sleep(0.005)
        assert slave.inputs().command.force_cmd_n == 3.0
        assert master.latest_feedback()[0].state is SafetyState.FOLLOWING
    finally:
        master.close()
        slave.close()
        router.close()
