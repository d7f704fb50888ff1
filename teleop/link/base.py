"""What master and slave links share: a zenoh session, liveliness, stamping, stats."""

from __future__ import annotations

import dataclasses
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

from teleop.core.errors import UserError
from teleop.link.config import open_session
from teleop.protocol.keys import NAME_PATTERN, RigKeys
from teleop.protocol.stats import StreamStats, StreamSummary
from teleop.protocol.messages import Heartbeat, M, Message, WireError, decode, encode
from teleop.transport_options import TransportOptions

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("teleop.link")

#: Wire stamps (``t_s`` of every message): the wall clock, the only time base
#: two hosts can share (PTP/chrony). Watchdogs use the local monotonic clock.
wire_clock: Callable[[], float] = time.time
local_clock: Callable[[], float] = time.monotonic


class LinkError(UserError):
    """The link cannot do what was asked (no slave answering, claim refused, …)."""


class ClaimRefused(LinkError):
    """Another master holds the rig."""


def default_node_id(role: str) -> str:
    """``<role>-<host>-<pid>``: unique enough that two masters never share an id."""
    host = "".join(c if NAME_PATTERN.match(c) else "-" for c in socket.gethostname())[:32] or "host"
    return f"{role}-{host}-{os.getpid()}"


class LinkBase:
    """A zenoh session joined to one rig, with a liveliness token for this node.

    Subclasses declare their publishers and subscribers. Every received payload
    goes through :meth:`_receive`, which decodes it, counts a bad one and never
    lets an exception escape into zenoh's thread.
    """

    role = ""

    def __init__(self, options: TransportOptions, node_id: str | None = None) -> None:
        self.options = options
        self.keys = RigKeys(options.rig_id)
        self.node_id = node_id or default_node_id(self.role)
        if not NAME_PATTERN.match(self.node_id):
            raise LinkError(f"node id {self.node_id!r}: use 1-64 letters, digits, '_', '.' or '-'")
        self._lock = threading.Lock()
        self._seq: dict[type, int] = {}
        self._stats: dict[str, StreamStats] = {}
        self.callback_errors = 0
        self._closed = False
        self.session = open_session(options, self.role)
        self._publishers: dict[type, zenoh.Publisher] = {}
        self._declared: list[zenoh.Subscriber[None] | zenoh.Queryable[None]] = []  # undeclared on close
        self._token: zenoh.LivelinessToken | None = None

    def _announce(self) -> None:
        """Declare this node's liveliness token.

        Subclasses call it last, once every key a peer may use on seeing the
        token is declared: a master reclaims a restarted slave as soon as its
        token appears, so the slave's claim queryable must already answer.
        """
        try:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.role, self.node_id))
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot declare liveliness for {self.node_id}: {exc}") from None

    # -- sending ---------------------------------------------------------
    def _publisher(self, cls: type, key: str, priority: zenoh.Priority) -> None:
        # DROP, never BLOCK: a frozen peer must not stall a 1 kHz control loop;
        # every stream is periodic or backed by a periodic one (events by the
        # feedback's state), and TCP is reliable while the queue has room.
        self._publishers[cls] = self.session.declare_publisher(
            key,
            express=True,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=priority,
            reliability=zenoh.Reliability.RELIABLE,
        )

    def publish(self, message: M) -> M:
        """Stamp ``message`` with this node's wire clock and next sequence number, and send it.

        Returns the message as sent (for recording).
        """
        cls = type(message)
        pub = self._publishers.get(cls)
        if pub is None:
            raise LinkError(f"a {self.role} link does not send {cls.__name__}")
        with self._lock:
            seq = self._seq.get(cls, 0)
            self._seq[cls] = seq + 1
        sent = dataclasses.replace(message, t_s=wire_clock(), seq=seq)
        payload = encode(sent)
        attachment = self._attachment(sent, payload)
        if attachment is None:
            pub.put(payload)
        else:
            pub.put(payload, attachment=attachment)
        return sent

    def _attachment(self, message: Message, payload: bytes) -> bytes | None:
        """What travels with ``payload`` as its zenoh attachment (the master's claim tag)."""
        return None

    def send_heartbeat(self) -> Heartbeat:
        """One heartbeat (call every :data:`~teleop.protocol.heartbeat.HEARTBEAT_PERIOD_S`)."""
        return self.publish(Heartbeat(0.0, 0, self.node_id))

    # -- receiving -------------------------------------------------------
    def _stream(self, name: str) -> StreamStats:
        stats = self._stats.get(name)
        if stats is None:
            stats = self._stats[name] = StreamStats()
        return stats

    def _subscribe(
        self, key: str, name: str, cls: type, handler: Callable[..., None], *, authenticated: bool = False
    ) -> None:
        """Decode every sample on ``key`` and call ``handler(msg, rx_local, rx_wire)``.

        ``authenticated``: the handler also gets ``(payload, attachment)``
        to check the sender's claim tag (:mod:`teleop.protocol.auth`).
        """
        stats = self._stream(name)

        def on_sample(sample: zenoh.Sample) -> None:
            rx_local = local_clock()
            rx_wire = wire_clock()
            payload = sample.payload.to_bytes()
            try:
                msg: Message = decode(payload, expected=cls)
            except WireError as exc:
                with self._lock:
                    stats.decode_errors += 1
                log.warning("%s: dropped a bad payload on %s: %s", self.node_id, key, exc)
                return
            try:
                if authenticated:
                    attachment = sample.attachment
                    handler(msg, rx_local, rx_wire, payload, None if attachment is None else attachment.to_bytes())
                else:
                    handler(msg, rx_local, rx_wire)
            except Exception:  # a bug in a handler must not kill zenoh's thread
                self.callback_errors += 1
                log.exception("%s: handler for %s failed", self.node_id, key)

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _observe(self, name: str, msg: Message, rx_wire: float) -> bool:
        """Stats for a decoded message; False if it is a duplicate or out of order."""
        with self._lock:
            return self._stream(name).observe(msg.t_s, rx_wire, msg.seq)

    def _reject(self, name: str) -> None:
        with self._lock:
            self._stream(name).rejected += 1

    def _watch_liveliness(self, role: str, on_change: Callable[[str, bool], None]) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            node = RigKeys.node_of(str(sample.key_expr))
            try:
                on_change(node, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                self.callback_errors += 1
                log.exception("%s: liveliness handler failed", self.node_id)

        self._declared.append(
            self.session.liveliness().declare_subscriber(self.keys.alive(role), on_sample, history=True)
        )

    def stats(self) -> dict[str, StreamSummary]:
        """Latency, jitter and loss of every stream this node receives."""
        with self._lock:
            return {name: s.summary() for name, s in self._stats.items()}

    def latencies_s(self, name: str) -> np.ndarray:
        """Recent one-way latencies (s) of one received stream, as a numpy array."""
        with self._lock:
            return self._stream(name).latencies_s()

    # -- lifetime --------------------------------------------------------
    def close(self) -> None:
        """Leave the network: the liveliness token disappears for the peers at once."""
        if self._closed:
            return
        self._closed = True
        try:
            self.session.close()
        except zenoh.ZError as exc:  # closing twice or during interpreter exit
            log.debug("closing %s: %s", self.node_id, exc)

    def __enter__(self) -> LinkBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
