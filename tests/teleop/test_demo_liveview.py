"""Done-when of issue 18: ``demo --record DIR --foxglove HOST:PORT`` seen by a plain Foxglove client, and its MCAP."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.teleop.foxglove_client import capture

pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]

#: what a supervisor must see live and find in the recording
WANTED = {"/rig/force": "fracture.ForceSample", "/slave/detector": "fracture.DetectorScore",
          "/slave/safety": "fracture.SafetyStatus", "/rig/axis": "fracture.AxisState",
          "/slave/collision": "fracture.CollisionEvent"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_demo_live_view_and_mcap_recording(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    port = _free_port()
    demo = subprocess.Popen(
        # the default 12 s: the master waits for its slave at most its own duration, and a slave that proves
        # its stability on a cold cache takes ~10 s to come up (a 7 s demo failed so: "no slave within 7 s")
        [sys.executable, "-m", "teleop", "demo", "--json", "--record", str(rec), "--foxglove", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # 6 s from the first force sample: the slave serves from start-up, its loop runs once the rig answers
        cap = capture(f"ws://127.0.0.1:{port}", 6.0, set(WANTED) - {"/slave/collision"}, connect_timeout_s=30.0,
                      start_topic="/rig/force")
    finally:
        out, err = demo.communicate(timeout=90)
    assert demo.returncode == 0, err[-2000:]
    summary = json.loads(out)
    chans = cap.by_topic()
    for topic in set(WANTED) - {"/slave/collision"}:
        assert chans[topic]["schemaName"] == WANTED[topic]
        assert chans[topic]["schemaEncoding"] == "jsonschema" and json.loads(chans[topic]["schema"])["properties"]
    assert "/slave/collision" in chans  # advertised up front, even before the first collision
    assert not cap.statuses, cap.statuses  # a refused subscription ("Unknown channel ID") lost a channel once
    wait = cap.first_data_at - cap.subscribed_at
    counts_live = {t: cap.count(t) for t in sorted(chans)}
    print(f"plain client: {len(cap.messages)} messages from subscribing to 6 s after the first force sample, which "
          f"came {wait:.2f} s after subscribing ({cap.subprotocol}): {counts_live}")
    assert cap.first_data_at == cap.first_data_at, ("no /rig/force message within 30 s of subscribing", counts_live,
                                                    summary.get("faults"), summary.get("states"))
    # per topic in the message: a run once had 12,610 live messages but none on /rig/force
    assert len(cap.messages) >= 100, counts_live
    assert cap.count("/rig/force") >= 100, (counts_live, summary.get("faults"), summary.get("states"))

    with (rec / "session.mcap").open("rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        by_topic = {c.topic: (c, s.schemas[c.schema_id]) for c in s.channels.values()}
        counts = {c.topic: s.statistics.channel_message_counts.get(cid, 0) for cid, c in s.channels.items()}
        print(f"session.mcap: {counts}")
        for topic, schema_name in WANTED.items():
            if topic == "/slave/collision" and summary["detection_time_s"] is None:
                continue  # a channel is written with its first message
            channel, schema = by_topic[topic]
            assert schema.name == schema_name and schema.encoding == "jsonschema" and channel.message_encoding == "json"
        assert counts["/rig/force"] >= 500
        force = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/rig/force"])]
    seqs = [r["seq"] for r in force]
    assert len(seqs) == len(set(seqs)), "a force sample recorded twice"
    # nothing from the tlog lost: the raw MAVLink channel holds every tlog record
    from plant.tlog import _records

    tlog = list(_records((rec / "session.tlog").read_bytes(), "session.tlog"))
    assert counts["/rig/mavlink"] == len(tlog)
