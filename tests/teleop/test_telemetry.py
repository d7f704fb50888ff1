"""Telemetry channels, hub and sinks: schemas derived once, a real Foxglove server seen by a plain client, MCAP files."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from plant.interface import AxisMode, AxisState, DriveFault, ForceSample, SensorFlag
from teleop.core.errors import UserError
from teleop.protocol.stats import StreamSummary
from teleop.protocol.messages import CollisionEvent, Feedback, OperatorCommand, SafetyState, SafetyStatus
from teleop.telemetry import channels as tc
from teleop.telemetry.hub import Telemetry
from teleop.telemetry.sinks import FoxgloveServerSink, McapFileSink, parse_host_port
from tests.teleop.foxglove_client import capture

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
names = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=20)
VALUES: dict[str, Any] = {
    "/rig/force": st.builds(ForceSample, floats, floats, st.integers(0, 2**31),
                            st.integers(0, 7).map(SensorFlag)),
    "/rig/axis": st.builds(AxisState, floats, floats, floats, floats, st.sampled_from(list(AxisMode)),
                           st.integers(0, 127).map(DriveFault), st.none() | st.integers(0, 2**32 - 1)),
    "/slave/feedback": st.builds(Feedback, floats, st.integers(0, 2**40), floats, floats, floats, floats,
                                 st.sampled_from(list(SafetyState))),
    "/slave/safety": st.builds(SafetyStatus, floats, st.integers(0, 2**40), st.sampled_from(list(SafetyState)),
                               st.lists(names, max_size=4).map(tuple), names),
    "/slave/collision": st.builds(CollisionEvent, floats, st.integers(0, 2**40), floats, floats, floats),
    "/operator/command": st.builds(OperatorCommand, floats, st.integers(0, 2**40), floats, st.booleans(),
                                   st.booleans(), st.integers(0, 2**63)),
    "/slave/detector": st.builds(tc.DetectorScore, floats, floats, floats, st.booleans(), st.booleans()),
    "/slave/faults": st.builds(tc.FaultChange, floats, names, st.booleans()),
    "/link/latency": st.builds(tc.LinkLatency, floats, names, st.builds(
        StreamSummary, *[st.integers(0, 10**9)] * 5, *[floats] * 4)),
    "/rig/mavlink": st.builds(tc.MavlinkFrame, st.floats(0, 4e9), st.binary(min_size=0, max_size=280)),
    "/master/cue": st.builds(tc.CueChange, floats, names),
    "/log": st.builds(tc.LogLine, st.floats(0, 4e9), st.sampled_from([10, 20, 30, 40, 50, 5]), names, names,
                      names, st.integers(0, 10**6)),
}


def test_every_channel_has_a_valid_json_schema_and_unique_topic() -> None:
    specs = {*tc.SLAVE_CHANNELS, *tc.MASTER_CHANNELS, *tc.OBSERVER_CHANNELS}
    topics = [s.topic for s in specs]
    assert len(topics) == len(set(topics))
    for spec in specs:
        jsonschema.Draft202012Validator.check_schema(spec.schema)
        assert json.loads(spec.schema_bytes) == spec.schema
        assert spec.topic in VALUES, spec.topic  # every channel is exercised below


def test_every_schema_property_has_one_type_as_foxglove_viewers_read_it() -> None:
    """Lichtblick (the Foxglove Studio fork) decoded no message of any channel while a property's type was
    ``["number", "null"]``: its parseJsonSchema wants one type per property ("Unsupported type
    ["number","null"] for t_s"), an object at the top, ``contentEncoding`` only base64, ``oneOf`` only of
    numeric consts, and arrays of one item type."""
    def check(schema: dict[str, Any], where: str) -> None:
        assert schema["type"] == "object", where
        for name, prop in schema.get("properties", {}).items():
            assert isinstance(prop.get("type"), str), (where, name, prop)
            assert prop["type"] in {"boolean", "string", "number", "integer", "object", "array"}, (where, name)
            assert prop.get("contentEncoding") in (None, "base64"), (where, name)
            assert "oneOf" not in prop, (where, name)
            if prop["type"] == "object":
                check(prop, f"{where}.{name}")
            if prop["type"] == "array":
                assert isinstance(prop["items"].get("type"), str), (where, name)

    for spec in {*tc.SLAVE_CHANNELS, *tc.MASTER_CHANNELS, *tc.OBSERVER_CHANNELS}:
        check(spec.schema, spec.topic)  # type: ignore[arg-type]


def test_schemas_are_derived_from_the_message_types() -> None:
    """One schema: each field of the dataclass appears under its own name (units in names)."""
    props = tc.RIG_FORCE.schema["properties"]  # type: ignore[index]
    assert {"t_s", "force_n", "seq", "flags", "flags_names", "session_t_s"} == set(props)
    fb = tc.FEEDBACK.schema["properties"]  # type: ignore[index]
    assert {"force_n", "pos_m", "vel_mps", "kr_opt", "state", "state_name"} <= set(fb)
    assert fb["state_name"]["enum"] == [s.name for s in SafetyState]
    assert "token" not in tc.OPERATOR_COMMAND.schema["properties"]  # type: ignore[index]
    safety = set(tc.SAFETY.schema["properties"])  # type: ignore[index]
    import dataclasses

    assert {f.name for f in dataclasses.fields(SafetyStatus)} <= safety  # a field added there shows here


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_record_is_strict_json_and_matches_its_schema(data: st.DataObject) -> None:
    for spec in {*tc.SLAVE_CHANNELS, *tc.MASTER_CHANNELS}:
        value = data.draw(VALUES[spec.topic])
        payload = spec.payload(value, data.draw(st.floats(-1e6, 1e6)))
        record = json.loads(payload)  # strict: NaN/inf were left out
        jsonschema.validate(record, spec.schema)
        assert None not in record.values()
        if spec.cls is not None:
            assert set(record) <= set(spec.schema["properties"])  # type: ignore[index]
            for attr in ("force_n", "pos_m", "kr_opt"):
                if hasattr(value, attr):
                    v = getattr(value, attr)
                    assert record.get(attr) == (v if math.isfinite(v) else None)


def test_mavlink_frames_round_trip_byte_exact() -> None:
    import base64

    frame = bytes.fromhex("fd0900000701c8b53a0001020304050607080912ab")
    rec = json.loads(tc.RIG_MAVLINK.payload(tc.MavlinkFrame(1.25, frame), 0.0))
    assert base64.b64decode(rec["frame"]) == frame
    assert (rec["sysid"], rec["compid"], rec["msgid"], rec["unix_us"]) == (1, 200, 0x3AB5, 1_250_000)


class ListSink:
    """An in-memory sink (the ChannelSink protocol), recording what the hub hands it."""

    name = "list"

    def __init__(self) -> None:
        self.advertised: list[str] = []
        self.rows: list[tuple[str, dict[str, Any], int, str]] = []
        self.closed = False

    def advertise(self, channels: Any) -> None:
        self.advertised = [c.topic for c in channels]

    def write(self, channel: tc.ChannelSpec, payload: bytes, log_time_ns: int) -> None:
        self.rows.append((channel.topic, json.loads(payload), log_time_ns, threading.current_thread().name))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def test_hub_writes_every_value_in_order_off_the_calling_thread() -> None:
    sink = ListSink()
    clock = [100.0]
    hub = Telemetry([sink], tc.SLAVE_CHANNELS, clock=lambda: clock[0], wall_clock=lambda: 1000.0 + clock[0],
                    flush_period_s=0.002)
    hub.start(session_start_s=100.0)
    for i in range(2000):
        hub.emit(tc.RIG_FORCE, ForceSample(i * 0.01, -0.001 * i, i), 100.0 + i * 0.01)
    deadline = time.monotonic() + 5
    while len(sink.rows) < 2000 and time.monotonic() < deadline:
        time.sleep(0.01)
    hub.close()
    assert sink.closed and sink.advertised == [c.topic for c in tc.SLAVE_CHANNELS]
    assert [r[1]["seq"] for r in sink.rows] == list(range(2000))
    assert {r[3] for r in sink.rows} == {"telemetry"}  # never the emitting thread
    r = sink.rows[10]
    assert r[1]["session_t_s"] == pytest.approx(0.1)
    assert r[2] == pytest.approx((1100.0 + 0.1) * 1e9, abs=2e3)
    assert hub.stats.as_dict() == {"emitted": 2000, "written": 2000, "dropped": 0, "errors": 0}


def test_hub_drops_and_counts_when_the_queue_is_full() -> None:
    sink = ListSink()
    hub = Telemetry([sink], tc.SLAVE_CHANNELS, max_queue=10)  # not started: nothing drains
    for i in range(25):
        hub.emit(tc.RIG_FORCE, ForceSample(i, 0.0, i))
    hub.close()  # the queued ten are still written
    assert hub.stats.dropped == 15 and len(sink.rows) == 10


def test_hub_counts_a_value_that_does_not_encode_and_goes_on() -> None:
    sink = ListSink()
    hub = Telemetry([sink], tc.SLAVE_CHANNELS)
    hub.emit(tc.RIG_FORCE, object())
    hub.emit(tc.RIG_FORCE, ForceSample(1.0, 2.0, 3))
    hub.close()
    assert hub.stats.errors == 1 and [r[1]["seq"] for r in sink.rows] == [3]


def test_mcap_file_has_every_channel_with_its_schema(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    hub = Telemetry([McapFileSink(path, {"session": {"node": "test"}})], tc.SLAVE_CHANNELS).start()
    for i in range(300):
        hub.emit(tc.RIG_FORCE, ForceSample(i * 0.01, 1.0 - 0.01 * i, i))
    hub.emit(tc.SAFETY, SafetyStatus(1.0, 1, SafetyState.HOLD, ("HEARTBEAT_LOST",), "master gone"))
    hub.emit(tc.RIG_MAVLINK, tc.MavlinkFrame(1.0, b"\xfd\x00\x00\x00\x00\x01\x01\x00\x00\x00\x00\x00"))
    hub.close()
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        # foxglove-sdk's writer writes a channel (and its schema) with its first message
        assert set(topics) == {"/rig/force", "/slave/safety", "/rig/mavlink"}
        for spec in (tc.RIG_FORCE, tc.SAFETY, tc.RIG_MAVLINK):
            assert topics[spec.topic].name == spec.schema_name
            assert topics[spec.topic].encoding == "jsonschema"
            assert json.loads(topics[spec.topic].data) == spec.schema
        force = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/rig/force"])]
        assert [r["seq"] for r in force] == list(range(300))
        (safety,) = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/slave/safety"])]
        assert safety["state_name"] == "HOLD" and safety["faults"] == ["HEARTBEAT_LOST"]
        assert [m.metadata for m in reader.iter_metadata()] == [{"node": "test"}]


def test_mcap_never_overwrites_a_recording(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    path.write_bytes(b"evidence")
    with pytest.raises(UserError, match="already exists"):
        McapFileSink(path)
    assert path.read_bytes() == b"evidence"
    with pytest.raises(UserError, match="no folder"):
        McapFileSink(tmp_path / "nope" / "s.mcap")


@pytest.mark.parametrize("text", ["8765", "host:", ":80", "a b:1", "h:70000", "h:-1", "h:1:2"])
def test_foxglove_address_is_checked(text: str) -> None:
    with pytest.raises(UserError, match="--foxglove"):
        parse_host_port(text)


def test_foxglove_address_forms() -> None:
    assert parse_host_port("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_host_port("[::1]:0") == ("::1", 0)
    assert parse_host_port("localhost:9") == ("localhost", 9)


def test_a_plain_websocket_client_sees_every_live_channel_with_its_schema() -> None:
    server = FoxgloveServerSink("127.0.0.1", 0)
    hub = Telemetry([server], tc.SLAVE_CHANNELS, flush_period_s=0.005).start()
    stop = threading.Event()

    def produce() -> None:
        i = 0
        while not stop.is_set():
            hub.emit(tc.RIG_FORCE, ForceSample(i * 0.01, 1.0, i))
            hub.emit(tc.RIG_MAVLINK, tc.MavlinkFrame(1.0, b"\xfd"))
            if i % 10 == 0:
                hub.emit(tc.SAFETY, SafetyStatus(i * 0.01, i, SafetyState.FOLLOWING))
            i += 1
            time.sleep(0.01)

    t = threading.Thread(target=produce, daemon=True)
    t.start()
    try:
        cap = capture(f"ws://127.0.0.1:{server.port}", 1.5, {"/rig/force", "/slave/safety"})
    finally:
        stop.set()
        t.join()
        hub.close()
    chans = cap.by_topic()
    assert not cap.statuses, cap.statuses  # e.g. a subscription refused
    assert set(chans) == {c.topic for c in tc.SLAVE_CHANNELS if c.live}  # raw MAVLink: recorded only
    for spec in tc.SLAVE_CHANNELS:
        if spec.live:
            adv = chans[spec.topic]
            assert adv["encoding"] == "json" and adv["schemaEncoding"] == "jsonschema"
            assert adv["schemaName"] == spec.schema_name and json.loads(adv["schema"]) == spec.schema
    forces = cap.decoded("/rig/force")
    assert len(forces) >= 50
    seqs = [r["seq"] for r in forces]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert cap.count("/slave/safety") >= 5


def test_the_live_server_opens_every_channel_before_it_listens(monkeypatch: pytest.MonkeyPatch) -> None:
    """A live demo once served no /rig/force: foxglove-sdk 0.30 advertises a channel created while a client
    is connecting, then refuses that client's subscription to it ("Unknown channel ID"), and /rig/force is
    the node's first channel (the SDK alone: the first channel lost in 25 of 100 trials of a client
    connecting 0-3 ms before it is created). So no channel may be created once the server listens."""
    import foxglove

    from teleop.telemetry import close_telemetry, open_telemetry

    calls: list[str] = []
    real_channel, real_start = foxglove.Channel, foxglove.start_server

    def channel(topic: str, *args: Any, **kwargs: Any) -> Any:
        calls.append(topic)
        return real_channel(topic, *args, **kwargs)

    def start_server(*args: Any, **kwargs: Any) -> Any:
        calls.append("<listening>")
        return real_start(*args, **kwargs)

    monkeypatch.setattr(foxglove, "Channel", channel)
    monkeypatch.setattr(foxglove, "start_server", start_server)
    hub = open_telemetry(tc.SLAVE_CHANNELS, foxglove="127.0.0.1:0")
    try:
        assert calls[-1] == "<listening>", calls
        assert set(calls[:-1]) == {c.topic for c in tc.SLAVE_CHANNELS if c.live}
    finally:
        close_telemetry(hub)


def test_the_shipped_layout_is_the_generated_one_and_names_real_fields() -> None:
    from teleop.telemetry.layout import PATHS, layout_json

    shipped = (Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text(encoding="utf-8")
    assert shipped == layout_json(), "regenerate: python -m teleop.telemetry.layout docs/foxglove-layout.json"
    for spec, field in PATHS:
        assert field in spec.schema["properties"], (spec.topic, field)  # type: ignore[index]
    import re

    used = set(re.findall(r'"(?:value|topicPath|topicToRender)": "(/[a-z_/]+)', shipped))
    topics = {c.topic for c in tc.SLAVE_CHANNELS}
    assert used and used <= topics, used - topics
    def values(node: Any) -> list[str]:
        if isinstance(node, dict):
            own = [node["value"]] if isinstance(node.get("value"), str) and node["value"].startswith("/") else []
            return own + [v for child in node.values() for v in values(child)]
        return [v for child in node for v in values(child)] if isinstance(node, list) else []

    paths = values(json.loads(shipped))
    assert len(paths) >= 10
    for path in paths:
        topic, field = re.match(r"(/[a-z_/]+)(?:\{[^}]*\})?\.(\w+)$", path).groups()  # type: ignore[union-attr]
        spec = next(c for c in tc.SLAVE_CHANNELS if c.topic == topic)
        assert field in spec.schema["properties"], path  # type: ignore[index]


def test_the_live_server_thins_the_high_rate_channels_and_serves_every_force_sample() -> None:
    """A client that falls behind loses the oldest messages of any channel: the 1 kHz axis state and the
    500 Hz feedback are capped at 100 Hz live, so the 100 Hz force samples are not crowded out."""
    server = FoxgloveServerSink("127.0.0.1", 0)
    server.advertise(tc.SLAVE_CHANNELS)
    served: dict[str, list[int]] = {}

    class Recorder:
        def __init__(self, topic: str) -> None:
            self.topic = topic

        def log(self, payload: bytes, log_time: int) -> None:
            served.setdefault(self.topic, []).append(log_time)

    for spec in (tc.RIG_AXIS, tc.FEEDBACK, tc.RIG_FORCE, tc.DETECTOR):
        server._channels[id(spec)].close()
        server._channels[id(spec)] = Recorder(spec.topic)
    try:
        for k in range(2000):  # 2 s: axis at 1 kHz, feedback at 500 Hz, force and score at 100 Hz
            t_ns = 1_000_000_000 + k * 1_000_000
            server.write(tc.RIG_AXIS, b"{}", t_ns)
            if k % 2 == 0:
                server.write(tc.FEEDBACK, b"{}", t_ns)
            if k % 10 == 0:
                server.write(tc.RIG_FORCE, b"{}", t_ns)
                server.write(tc.DETECTOR, b"{}", t_ns)
    finally:
        server._channels.clear()
        server.close()
    assert len(served["/rig/force"]) == len(served["/slave/detector"]) == 200  # every one
    for topic in ("/rig/axis", "/slave/feedback"):
        gaps = np.diff(served[topic])
        assert 190 <= len(served[topic]) <= 200 and gaps.min() >= 10_000_000, topic  # <= 100 Hz


def test_the_shipped_layout_is_in_the_apps_export_format() -> None:
    """What the Foxglove app's *Export layout* writes and *Import from file* reads: configById + a mosaic tree."""
    import re

    from teleop.telemetry.layout import LICHTBLICK_PANEL_TITLE_KEY, PANEL_TITLE_KEY

    layout = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text(encoding="utf-8"))
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    by_id = layout["configById"]

    def leaves(node: Any) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert set(node) == {"first", "second", "direction", "splitPercentage"}, node
        assert node["direction"] in ("row", "column") and 0.0 < node["splitPercentage"] < 100.0
        return leaves(node["first"]) + leaves(node["second"])

    ids = leaves(layout["layout"])
    assert sorted(ids) == sorted(by_id)  # every panel placed once, nothing placed that has no config
    for pid in ids:
        kind = re.fullmatch(r"([A-Za-z0-9 ]+)![A-Za-z0-9]+", pid)
        assert kind is not None and kind[1] in {"Plot", "StateTransitions", "RawMessages", "RosOut"}, pid
        assert by_id[pid][PANEL_TITLE_KEY]  # every panel says what it shows
        assert by_id[pid][LICHTBLICK_PANEL_TITLE_KEY] == by_id[pid][PANEL_TITLE_KEY]  # in Lichtblick too
    kinds = sorted(pid.split("!")[0] for pid in ids)
    assert kinds.count("Plot") >= 2 and "StateTransitions" in kinds  # force, score, state on one screen


def test_render_draws_a_recording(tmp_path: Path) -> None:
    from teleop.telemetry.render import render_session

    path = tmp_path / "s.mcap"
    hub = Telemetry([McapFileSink(path)], tc.SLAVE_CHANNELS)
    for i in range(200):
        hub.emit(tc.RIG_FORCE, ForceSample(i * 0.01, 1.0 - 0.01 * i, i), i * 0.01)
        hub.emit(tc.DETECTOR, tc.DetectorScore(i * 0.01, 0.1 * i, 10.0, True, i > 150), i * 0.01)
    hub.emit(tc.SAFETY, SafetyStatus(0.0, 1, SafetyState.FOLLOWING), 0.0)
    hub.emit(tc.SAFETY, SafetyStatus(1.5, 2, SafetyState.COLLISION_CLAMPED), 1.5)
    hub.emit(tc.COLLISION, CollisionEvent(1.5, 1, 15.0, -0.5, 0.004), 1.5)
    hub.close()
    out = tmp_path / "v.png"
    render_session(path, out, markers={"contact_time_s": None})
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(UserError, match="cannot read"):
        render_session(tmp_path / "v.png", tmp_path / "w.png")
