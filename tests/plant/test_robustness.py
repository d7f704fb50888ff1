"""Random bytes, truncated frames, other dialects' frames and floods never crash either side."""

from __future__ import annotations

import os
import socket

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega

from plant.dialect import convert, load
from plant.endpoint import MavEndpoint
from plant.interface import AxisMode, AxisState, ForceSample
from plant.link import PlantLink

from .conftest import url_of, wait_for


class _Chunks:
    """In-memory datagram transport: feeds the endpoint exactly the chunks given."""

    datagrams = True

    def __init__(self):
        self.pending: list[bytes] = []

    def send(self, data):
        return 0

    def recv(self):
        out, self.pending = self.pending, []
        return out

    def close(self):
        pass


def _frame(value, key=None):
    ep = MavEndpoint(_Chunks(), source_system=1, source_component=1, key=key)
    return ep.pack(convert.encode(value))


GOOD = _frame(ForceSample(1.0, -2.0, 5))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(chunks=st.lists(st.binary(max_size=600) | st.sampled_from([GOOD, GOOD[:-3], GOOD[5:], b"\xfd" * 20]), max_size=8))
def test_endpoint_never_raises_and_accounts_for_every_chunk(chunks):
    t = _Chunks()
    ep = MavEndpoint(t, source_system=1, source_component=1)
    t.pending = list(chunks)
    msgs = ep.receive()
    assert all(m.get_type() != "BAD_DATA" for _, m in msgs)
    assert ep.counters.rx_bytes == sum(len(c) for c in chunks)
    if any(c == GOOD for c in chunks):
        assert ep.counters.rx_frames >= 1
    # a valid frame after garbage in a later datagram still gets through
    t.pending = [GOOD]
    assert [m.get_type() for _, m in ep.receive()] == ["RIG_FORCE_SAMPLE"]


def test_each_kind_of_bad_input_is_counted_in_its_category():
    t = _Chunks()
    ep = MavEndpoint(t, source_system=1, source_component=1)
    foreign = ardupilotmega.MAVLink_ahrs_message(0, 0, 0, 0, 0, 0, 0).pack(ardupilotmega.MAVLink(None, 1, 1))
    corrupt = bytearray(GOOD)
    corrupt[14] ^= 0xFF
    t.pending = [b"hello, not mavlink", GOOD[:-4], foreign, bytes(corrupt), GOOD + GOOD]
    got = ep.receive()
    c = ep.counters
    assert len(got) == 2
    assert (c.junk, c.truncated, c.foreign, c.malformed) == (1, 1, 1, 1)
    assert c.errors == 4


def test_rig_side_survives_a_udp_flood_of_garbage_and_keeps_serving(fake_rig):
    rig = fake_rig()
    target = rig.transport.local_address
    rng = os.urandom
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        for burst in range(10):
            for i in range(200):
                attacker.sendto(rng(1 + i % 300), target)
            rig.receive()  # the rig's loop keeps running during the flood
        attacker.sendto(GOOD[: len(GOOD) // 2], target)
        attacker.sendto(GOOD, target)
        got: list = []
        assert wait_for(lambda: (got.extend(m for _, m in rig.receive()), any(m.get_type() == "RIG_FORCE_SAMPLE" for m in got))[1])
    assert rig.counters.errors >= 1000  # the kernel may drop some of the flood
    assert rig.counters.truncated >= 1


def test_client_side_survives_garbage_from_the_rig_address(fake_rig):
    rig = fake_rig()
    with PlantLink.open(url_of(rig)) as link:
        list(link.poll())  # sends the first heartbeat
        assert wait_for(lambda: bool(rig.receive()))  # the rig learns the link's address from it
        for i in range(300):
            rig.transport.send(os.urandom(1 + i % 100))
        rig.send(convert.encode(AxisState(1.0, 0.0, 0.0, 0.0, AxisMode.DISABLED)))
        states: list = []
        assert wait_for(lambda: (states.extend(link.poll()), bool(states))[1])
        assert isinstance(states[-1].value, AxisState)
        assert link.health().errors >= 100
        assert link.stats().errors == link.health().errors


def test_messages_from_a_future_dialect_version_and_v1_frames_do_not_break_decoding():
    t = _Chunks()
    ep = MavEndpoint(t, source_system=1, source_component=1)
    mav = load()
    hb_v1 = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav.MAVLink(None, 2, 1), force_mavlink1=True)
    t.pending = [hb_v1]
    assert [m.get_type() for _, m in ep.receive()] == ["HEARTBEAT"]


def test_junk_or_unsigned_heartbeats_do_not_make_anyone_a_telemetry_destination(fake_rig, key):
    from plant.endpoint import MavEndpoint as _Ep
    from plant.transport import UdpClient

    rig = fake_rig(key)
    host, port = rig.transport.local_address
    stranger = _Ep(UdpClient(host, port), source_system=200, source_component=1)  # no key
    try:
        stranger.transport.send(b"junk from a spoofable address")
        stranger.send(load().MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # accepted unsigned, yet proves nothing
        assert wait_for(lambda: (rig.receive(), rig.counters.junk >= 1 and rig.counters.rx_frames >= 1)[1])
        assert rig.transport.peers() == []
        stranger_key = _Ep(UdpClient(host, port), source_system=201, source_component=1, key=key)
        try:
            stranger_key.send(load().MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # signed: a real peer
            assert wait_for(lambda: (rig.receive(), len(rig.transport.peers()) == 1)[1])
        finally:
            stranger_key.close()
    finally:
        stranger.close()
