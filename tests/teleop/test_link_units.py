"""Pure parts of the link: options, keys, claim arbiter, heartbeat monitor, stream stats."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from teleop.core.errors import ConfigError, UserError
from teleop.link import zenoh_config
from teleop.protocol.claim import ClaimArbiter
from teleop.protocol.heartbeat import HeartbeatMonitor
from teleop.protocol.keys import RigKeys
from teleop.protocol.stats import StreamStats
from teleop.protocol.messages import Heartbeat
from teleop.transport_options import TransportOptions, add_transport_arguments


def _parse(argv: list[str]) -> TransportOptions:
    parser = argparse.ArgumentParser()
    add_transport_arguments(parser)
    return TransportOptions.from_args(parser.parse_args(argv))


def test_transport_flags_parse_and_round_trip_through_argv() -> None:
    opts = _parse(
        ["--mode", "peer", "--connect", "tcp/127.0.0.1:7447,tcp/127.0.0.1:7448",
         "--listen", "tcp/127.0.0.1:0", "--rig-id", "or-3", "--lease-ms", "500"]
    )
    assert opts.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")
    assert opts.listen == ("tcp/127.0.0.1:0",) and opts.rig_id == "or-3" and opts.lease_ms == 500
    assert _parse(opts.to_argv()) == opts


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rig_id": "a/b"}, "rig_id 'a/b'"),
        ({"rig_id": ""}, "rig_id ''"),
        ({"mode": "server"}, "mode 'server'"),
        ({"connect": ("127.0.0.1:7447",)}, "connect endpoint '127.0.0.1:7447'.*PROTOCOL/ADDRESS"),
        ({"lease_ms": 10}, r"TransportOptions\.lease_ms = 10 ms: must be >= 100"),
        ({"mode": "client"}, "mode 'client' needs --connect"),
        ({"config_file": "/nonexistent/z.json5"}, "config_file '/nonexistent/z.json5'"),
    ],
)
def test_bad_transport_options_name_the_field(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        TransportOptions(**kwargs)


def _get(cfg, key: str):
    return json.loads(cfg.get_json(key))


def test_zenoh_config_has_low_lease_no_multicast_and_endpoints() -> None:
    cfg = zenoh_config(TransportOptions(connect=("tcp/127.0.0.1:7447",), lease_ms=800))
    assert _get(cfg, "mode") == "peer"
    assert _get(cfg, "transport/link/tx/lease") == 800
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


def test_config_file_is_the_base_and_flags_override(tmp_path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.9:7447"] },'
                 ' transport: { link: { tx: { lease: 3000 } } } }')
    cfg = zenoh_config(TransportOptions(config_file=f))
    assert _get(cfg, "mode") == "client"
    assert _get(cfg, "transport/link/tx/lease") == 3000  # the file's own lease is kept
    cfg = zenoh_config(TransportOptions(config_file=f, mode="peer", connect=("tcp/127.0.0.1:1",)))
    assert _get(cfg, "mode") == "peer" and _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:1"]


def test_unreadable_config_file_is_a_user_error(tmp_path) -> None:
    f = tmp_path / "bad.json5"
    f.write_text("{ mode: ")
    with pytest.raises(UserError, match="zenoh configuration in .*bad.json5"):
        zenoh_config(TransportOptions(config_file=f))


def test_rig_keys() -> None:
    k = RigKeys("rig7")
    assert [k.command, k.heartbeat_master, k.heartbeat_slave, k.feedback, k.events, k.status, k.claim] == [
        f"fracture/rig7/{s}"
        for s in ("command", "heartbeat/master", "heartbeat/slave", "feedback", "events", "status", "claim")
    ]
    assert k.alive("master", "m-1") == "fracture/rig7/alive/master/m-1"
    assert k.alive("slave") == "fracture/rig7/alive/slave/*"
    assert RigKeys.node_of(k.alive("slave", "s1")) == "s1"
    with pytest.raises(ConfigError, match="role"):
        k.alive("observer")
    with pytest.raises(ConfigError, match="node_id"):
        k.alive("master", "a*b")


KEY_A, KEY_B, KEY_X = b"a" * 32, b"b" * 32, b"x" * 32


def test_claim_is_exclusive_idempotent_and_released() -> None:
    arb = ClaimArbiter("rig0")
    first = arb.request("A", 0.0, new_token=11, key=KEY_A)
    assert first.granted and first.token == 11 and arb.accepts(11) and arb.claims == 1
    again = arb.request("A", 0.1, new_token=22, key=KEY_A)
    assert again.granted and again.token == 11 and arb.claims == 1  # a retried claim keeps its token
    second = arb.request("B", 0.2, new_token=33, key=KEY_B)
    assert not second.granted and second.token == 0 and second.holder == "A"
    assert "claimed by master 'A'" in second.reason
    assert not arb.accepts(33) and not arb.accepts(0)
    assert not arb.release("B").granted and arb.holder == "A"
    assert arb.release("A").granted and arb.holder == "" and not arb.accepts(11)
    assert arb.request("B", 0.3, new_token=44, key=KEY_B).granted


def test_claim_is_bound_to_the_claiming_session_not_to_its_id() -> None:
    arb = ClaimArbiter("rig0")
    assert not arb.request("A", 0.0, new_token=1).granted  # no key: no claim
    assert arb.request("A", 0.0, new_token=11, key=KEY_A).granted
    forged = arb.request("A", 0.1, new_token=22, key=KEY_X)  # the holder's id read off a heartbeat
    assert not forged.granted and forged.token == 0 and "another session" in forged.reason
    assert not arb.release("A", authentic=False).granted and arb.holder == "A"
    assert arb.forged == 2 and arb.key == KEY_A
    assert arb.release("A", authentic=True).granted and arb.key == b""


def test_claim_ends_when_the_holder_falls_silent_despite_a_liveliness_token() -> None:
    arb = ClaimArbiter("rig0", silence_s=2.0)
    arb.request("A", 0.0, new_token=1, key=KEY_A)
    for t in (0.5, 1.0, 2.5):
        arb.heard(t)
        assert not arb.update(t, alive_masters={"A"})
    assert arb.update(4.6, alive_masters={"A"})  # a spoofed token alone does not keep it
    assert arb.holder == ""


def test_claim_follows_the_holders_liveliness() -> None:
    arb = ClaimArbiter("rig0", liveliness_grace_s=2.0)
    arb.request("A", 0.0, new_token=1, key=KEY_A)
    assert not arb.update(1.0, alive_masters=set())  # token not seen yet: within grace
    assert not arb.update(1.1, alive_masters={"A"})
    assert arb.update(1.2, alive_masters=set())  # seen, then gone: freed at once
    assert arb.holder == ""
    arb.request("B", 2.0, new_token=2, key=KEY_B)
    assert arb.update(4.5, alive_masters={"A"})  # never seen within the grace


def test_heartbeat_monitor_ages_counts_gaps_and_ignores_stale() -> None:
    mon = HeartbeatMonitor()
    assert mon.age_s(5.0) == math.inf and math.isnan(mon.view.last_rx_s)
    assert mon.observe(Heartbeat(0.0, 0, "m"), 1.00)
    assert mon.observe(Heartbeat(0.0, 3, "m"), 1.03)
    assert not mon.observe(Heartbeat(0.0, 2, "m"), 1.04)  # older: does not refresh
    assert mon.view.gaps == 2 and mon.view.count == 2
    assert mon.age_s(1.08) == pytest.approx(0.05)
    mon.reset()
    assert mon.observe(Heartbeat(0.0, 0, "m"), 2.0)  # a new claim starts the sequence again


def test_stream_stats_latency_jitter_loss() -> None:
    st = StreamStats(window=100)
    for i in range(10):
        st.observe(sent_s=i * 0.01, rx_s=i * 0.01 + 0.001, seq=i)
    assert not st.observe(0.5, 0.6, 5)  # reordered
    st.observe(sent_s=0.12, rx_s=0.121, seq=12)  # 10 and 11 lost
    s = st.summary()
    assert (s.received, s.lost, s.reordered) == (11, 2, 1)
    assert s.latency_p50_ms == pytest.approx(1.0) and s.latency_max_ms == pytest.approx(1.0)
    assert s.jitter_ms == pytest.approx(0.0, abs=1e-9)  # constant transit time: no jitter
    empty = StreamStats().summary()
    assert empty.received == 0 and math.isnan(empty.latency_p99_ms)


def test_stream_stats_jitter_follows_rfc3550() -> None:
    st = StreamStats()
    st.observe(0.0, 0.001, 0)
    st.observe(0.01, 0.013, 1)  # transit grew by 2 ms: J = 2/16 ms
    assert st.summary().jitter_ms == pytest.approx(2.0 / 16.0)
