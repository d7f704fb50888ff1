"""A plain Foxglove WebSocket client for tests: the ``websockets`` package and the protocol spec, no foxglove-sdk.

It speaks the Foxglove WebSocket protocol as specified (ws-protocol,
``foxglove.websocket.v1``): the server sends ``serverInfo`` and ``advertise``
as JSON text frames; the client sends ``subscribe``; each message arrives as a
binary frame ``0x01 | u32 subscription id | u64 log time (ns) | payload``
(little endian). foxglove-sdk >= 0.16 accepts the protocol only under its new
subprotocol name ``foxglove.sdk.v1`` (identical frames), so both names are
offered and the server picks.
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


@dataclass
class Capture:
    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  #: channel id -> advertisement
    messages: list[tuple[str, int, bytes]] = field(default_factory=list)  #: (topic, log time ns, payload)
    subscribed_at: float = float("nan")
    #: when the first message of ``start_topic`` arrived (monotonic; NaN: none, or no start topic)
    first_data_at: float = float("nan")
    statuses: list[dict[str, Any]] = field(default_factory=list)  #: the server's ``status`` messages (e.g. refusals)

    def by_topic(self) -> dict[str, dict[str, Any]]:
        return {c["topic"]: c for c in self.channels.values()}

    def count(self, topic: str) -> int:
        return sum(1 for t, _, _ in self.messages if t == topic)

    def decoded(self, topic: str) -> list[dict[str, Any]]:
        return [json.loads(p) for t, _, p in self.messages if t == topic]


async def _capture(url: str, listen_s: float, want_topics: set[str], connect_timeout_s: float,
                   start_topic: str | None = None) -> Capture:
    import websockets

    cap = Capture()
    deadline = time.monotonic() + connect_timeout_s
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=2, max_size=None)  # type: ignore[arg-type]
            break
        except (OSError, asyncio.TimeoutError, websockets.InvalidHandshake):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    async with ws:
        cap.subprotocol = ws.subprotocol
        subs: dict[int, int] = {}  # subscription id -> channel id
        end = time.monotonic() + connect_timeout_s  # until the wanted channels are advertised
        while True:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
            except asyncio.TimeoutError:
                if cap.subscribed_at == cap.subscribed_at:
                    return cap  # the listening time is over
                raise AssertionError(f"not advertised within {connect_timeout_s} s: "
                                     f"{sorted(want_topics - set(cap.by_topic()))}") from None
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    cap.server_info = msg
                elif msg["op"] == "status":
                    cap.statuses.append(msg)
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        cap.channels[ch["id"]] = ch
                        new.append(ch["id"])
                    sub = [{"id": len(subs) + i + 1, "channelId": cid} for i, cid in enumerate(new)]
                    for s in sub:
                        subs[s["id"]] = s["channelId"]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": sub}))
                    if want_topics <= set(cap.by_topic()) and cap.subscribed_at != cap.subscribed_at:
                        cap.subscribed_at = time.monotonic()
                        # with a start topic: until it flows (a node advertises before its loop runs)
                        end = cap.subscribed_at + (listen_s if start_topic is None else connect_timeout_s)
            elif frame[0] == _MESSAGE_DATA and cap.subscribed_at == cap.subscribed_at:
                _, sub_id, log_ns = _HEADER.unpack_from(frame)
                topic = cap.channels[subs[sub_id]]["topic"]
                cap.messages.append((topic, log_ns, bytes(frame[_HEADER.size:])))
                if topic == start_topic and cap.first_data_at != cap.first_data_at:
                    cap.first_data_at = time.monotonic()
                    end = cap.first_data_at + listen_s
            if cap.subscribed_at == cap.subscribed_at and time.monotonic() >= end:
                return cap


def capture(url: str, listen_s: float, want_topics: set[str], connect_timeout_s: float = 20.0,
            start_topic: str | None = None) -> Capture:
    """Connect (retrying until the server is up), subscribe to everything, record ``listen_s`` of messages.

    With ``start_topic`` the ``listen_s`` start when its first message arrives (at most
    ``connect_timeout_s`` after subscribing): a node serves its channels from start-up, before its
    loop runs, and on a loaded host the rig may take seconds to answer the slave.
    """
    return asyncio.run(_capture(url, listen_s, want_topics, connect_timeout_s, start_topic))
