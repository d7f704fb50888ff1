"""The rig counts commands lost by sequence number (RIG_STATUS.commands_lost)."""

from __future__ import annotations

import time

import pytest

from plant.dialect import RIG_COMPONENT_ID, RIG_SYSTEM_ID, load
from plant.dialect.convert import axis_command_msg, rig_status_msg, to_rig_status
from plant.endpoint import MavEndpoint
from plant.interface import AxisCommand, AxisMode
from plant.transport import UdpClient, UdpListener
from sim_plant.params import RigParams
from sim_plant.rig import SimRig
from sim_plant.server import SimPlantServer

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def test_gaps_in_each_senders_command_sequence_are_counted_and_reported() -> None:
    listener = UdpListener("127.0.0.1", 0)
    server = SimPlantServer(SimRig(RigParams()), MavEndpoint(listener, source_system=RIG_SYSTEM_ID,
                                                             source_component=RIG_COMPONENT_ID))
    host, port = listener.local_address
    sender = MavEndpoint(UdpClient(host, port), source_system=255, source_component=190)
    other = MavEndpoint(UdpClient(host, port), source_system=254, source_component=190)
    try:
        t = time.monotonic()
        # 0..9, then 20..29 (10 lost), then a restart from 0 (a new base, not a loss)
        for seq in [*range(10), *range(20, 30), *range(5)]:
            sender.send(axis_command_msg(AxisCommand(0.0, AxisMode.VELOCITY, 0.0, 0.01, 40.0, seq),
                                         RIG_SYSTEM_ID, RIG_COMPONENT_ID))
            other.send(axis_command_msg(AxisCommand(0.0, AxisMode.VELOCITY, 0.0, 0.01, 40.0, 2 * seq),
                                        RIG_SYSTEM_ID, RIG_COMPONENT_ID))
            time.sleep(0.0005)
            server.step(t := t + 0.001)
        for _ in range(20):
            server.step(t := t + 0.001)
            time.sleep(0.001)
        # the other sender sends 0, 2, …, 18, 40, …, 58, 0, …, 8: 9 + 21 + 9 + 4 lost
        assert server.commands_lost == 10 + (9 + 21 + 9 + 4)
        mav = load()
        frame = rig_status_msg(server.rig_status()).pack(mav.MAVLink(None, srcSystem=1, srcComponent=1))
        back = to_rig_status(mav.MAVLink(None).parse_buffer(bytes(frame))[0])
        assert back.commands_lost == server.commands_lost
    finally:
        sender.close()
        other.close()
        server.close()
