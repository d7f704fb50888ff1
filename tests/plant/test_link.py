"""PlantLink details: listener mode, sequence gaps, health bookkeeping, heartbeats."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from plant.dialect import convert
from plant.endpoint import MavEndpoint
from plant.health import HealthMeter, SeqTracker
from plant.interface import AxisCommand, AxisMode, ForceSample, Plant, SensorFlag
from plant.link import PlantLink
from plant.signing import SignatureVerifier, Verdict
from plant.transport import UdpClient, parse_url

from .conftest import url_of, wait_for


def test_plant_link_is_a_plant(fake_rig):
    with PlantLink.open(url_of(fake_rig())) as link:
        assert isinstance(link, Plant)
        assert list(link.poll()) == []
        h = link.health()
        assert h.force_rate_hz == 0.0 and math.isnan(h.last_force_rx_s) and h.errors == 0


def test_listener_mode_link_with_the_rig_as_client():
    with PlantLink.open("udpin:127.0.0.1:0") as link:
        host, port = link.endpoint.transport.local_address
        rig = MavEndpoint(UdpClient(host, port), source_system=1, source_component=1)
        try:
            rig.send(convert.encode(ForceSample(0.5, 1.25, 0)))
            got = []
            assert wait_for(lambda: (got.extend(link.poll()), bool(got))[1])
            assert got[0].value == ForceSample(0.5, 1.25, 0)
            link.send(AxisCommand(0.0, AxisMode.DISABLED, 0.0, 0.01, 10.0, 9))  # goes back to the rig
            cmds = []
            assert wait_for(lambda: (cmds.extend(m for _, m in rig.receive() if m.get_type() == "RIG_AXIS_COMMAND"), bool(cmds))[1])
            assert cmds[0].seq == 9 and (cmds[0].target_system, cmds[0].target_component) == (1, 1)
        finally:
            rig.close()


def test_lost_samples_are_counted_and_flagged(fake_rig):
    rig = fake_rig()
    with PlantLink.open(url_of(rig)) as link:
        list(link.poll())
        assert wait_for(lambda: bool(rig.receive()))
        for seq in (0, 1, 2, 5, 6, 10):
            rig.send(convert.encode(ForceSample(seq * 0.01, 0.0, seq)))
        got = []
        assert wait_for(lambda: (got.extend(link.poll()), len(got) >= 6)[1])
    flagged = [r.value.seq for r in got if r.value.flags & SensorFlag.GAP_BEFORE]
    assert flagged == [5, 10] and link.health().force_gaps == 5


def test_seq_tracker_wraps_and_treats_big_backward_jumps_as_restarts():
    t = SeqTracker()
    assert [t.update(s) for s in (2**32 - 2, 2**32 - 1, 0, 2)] == [0, 0, 0, 1]
    assert t.update(2) == 0  # duplicate
    assert t.update(0) == 0 and t.restarts == 1  # (2 -> 0: the sender restarted)
    assert t.gaps == 1


def test_rates_over_a_sliding_window():
    h = HealthMeter(window_s=1.0)
    for k in range(300):
        h.on_force(10.0 + k * 0.01, k)
    snap = h.snapshot(now_s=12.995, errors=3)
    assert snap.force_rate_hz == 100.0 and snap.last_force_rx_s == 12.99 and snap.errors == 3
    assert h.snapshot(now_s=20.0, errors=0).force_rate_hz == 0.0  # stale link: rate falls to zero


def test_heartbeat_once_per_period(fake_rig):
    now = [0.0]
    rig = fake_rig()
    with PlantLink.open(url_of(rig), clock=lambda: now[0]) as link:
        for k in range(30):
            now[0] = k * 0.1
            list(link.poll())
        hb = []
        assert wait_for(lambda: (hb.extend(m for _, m in rig.receive() if m.get_type() == "HEARTBEAT"), len(hb) >= 3)[1])
    assert len(hb) == 3  # t = 0, 1.0, 2.0 (s)


def test_url_parsing():
    assert str(parse_url("udp:127.0.0.1:14560")) == "udp:127.0.0.1:14560"
    assert parse_url("udp:0.0.0.0:14560", udp_means="udpin").scheme == "udpin"
    assert parse_url("udpout:h:1").scheme == "udp"
    assert parse_url("serial:/dev/ttyACM0:57600").device == "/dev/ttyACM0"


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_no_single_alteration_of_a_signed_command_is_ever_accepted(data):
    key = bytes(range(32))

    class _Null:
        datagrams = True

        def send(self, d):
            return 0

        def recv(self):
            return []

        def close(self):
            pass

    sender = MavEndpoint(_Null(), source_system=255, source_component=190, key=key)
    frame = bytearray(sender.pack(convert.axis_command_msg(AxisCommand(1.0, AxisMode.VELOCITY, 0.002, 0.01, 40, 4), 1, 1)))
    i = data.draw(st.integers(0, len(frame) - 1))
    bit = data.draw(st.integers(0, 7))
    frame[i] ^= 1 << bit
    rx = MavEndpoint(_Null(), source_system=1, source_component=1, key=key)
    rx.transport.recv = lambda: [bytes(frame)]
    assert rx.receive() == []
    assert rx.counters.errors >= 1  # one frame may count twice (e.g. a bad length leaves junk behind)
    v = SignatureVerifier(key)
    assert v.check(frame, 48000, 255, 190) is not Verdict.ACCEPT
