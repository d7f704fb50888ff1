"""One MAVLink endpoint over a transport: framing, signing, counting, recording.

Used by both sides -- the hardware link (:mod:`plant.link`) and the simulated
rig's server (:mod:`sim_plant.server`) -- so both treat bad input the same way:
nothing that arrives can raise out of :meth:`MavEndpoint.receive`; every
rejected chunk or frame lands in one :class:`LinkCounters` category.

pymavlink does the framing, CRC and payload decoding (robust mode) and signs
outgoing frames; incoming signatures are checked by
:class:`plant.signing.SignatureVerifier` (see there why not pymavlink's).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from plant.dialect import load
from plant.signing import SignatureVerifier, TimestampReservation, Verdict, is_signed, signing_timestamp
from plant.tlog import TlogWriter
from plant.transport import Transport

MSG_ID_HEARTBEAT = 0
MSG_ID_RADIO_STATUS = 109  # injected unsigned by SiK-style telemetry radios
#: messages accepted unsigned when a key is configured; commands never are
DEFAULT_ALLOW_UNSIGNED = frozenset({MSG_ID_HEARTBEAT, MSG_ID_RADIO_STATUS})


@dataclass
class LinkCounters:
    """Traffic and error counters of one endpoint (monotonic since opening)."""

    rx_frames: int = 0  #: frames accepted and passed on
    rx_bytes: int = 0
    tx_frames: int = 0
    tx_bytes: int = 0
    tx_failed: int = 0  #: sends the OS refused (no listener, buffer full)
    junk: int = 0  #: runs of bytes that are not MAVLink at all
    malformed: int = 0  #: frame-shaped but bad CRC / length / header
    truncated: int = 0  #: a datagram ended inside a frame
    foreign: int = 0  #: well-framed messages of another dialect (unknown id)
    unsigned_dropped: int = 0  #: signing on, frame unsigned and not allowed unsigned
    bad_signature: int = 0  #: signing on, wrong key or altered frame
    replayed: int = 0  #: signing on, timestamp not newer than before
    invalid_values: int = 0  #: decoded, but values the interface cannot hold (set by users of the endpoint)
    io_errors: int = 0  #: transport read failures

    ERROR_FIELDS = (
        "junk",
        "malformed",
        "truncated",
        "foreign",
        "unsigned_dropped",
        "bad_signature",
        "replayed",
        "invalid_values",
        "io_errors",
    )

    @property
    def errors(self) -> int:
        """Everything received that was not passed on."""
        return sum(getattr(self, name) for name in self.ERROR_FIELDS)

    def snapshot(self) -> LinkStats:
        return LinkStats(**asdict(self), errors=self.errors)


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Frozen copy of :class:`LinkCounters` with the error total."""

    rx_frames: int
    rx_bytes: int
    tx_frames: int
    tx_bytes: int
    tx_failed: int
    junk: int
    malformed: int
    truncated: int
    foreign: int
    unsigned_dropped: int
    bad_signature: int
    replayed: int
    invalid_values: int
    io_errors: int
    errors: int


class MavEndpoint:
    """Send and receive dialect messages over a :class:`plant.transport.Transport`.

    Parameters
    ----------
    transport
        The byte transport (owned: closed by :meth:`close`).
    source_system, source_component
        This node's MAVLink address.
    key
        32-byte signing key; ``None`` disables signing (accept anything well formed).
    link_id
        Signing link id of this endpoint's outgoing frames.
    allow_unsigned
        Message ids accepted unsigned when ``key`` is set.
    tlog
        Records every frame sent and every frame accepted.
    clock
        Receive-time clock (``rx_s`` of :meth:`receive`).
    timestamps
        With ``key``: the persistent signing timestamps of this endpoint
        (:class:`plant.signing.TimestampReservation`), so that after a restart
        it neither signs nor accepts a timestamp it may have used before.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        source_system: int,
        source_component: int,
        key: bytes | None = None,
        link_id: int = 0,
        allow_unsigned: frozenset[int] = DEFAULT_ALLOW_UNSIGNED,
        tlog: TlogWriter | None = None,
        clock: Callable[[], float] = time.monotonic,
        timestamps: TimestampReservation | None = None,
    ) -> None:
        mav = load()
        self.transport = transport
        self.counters = LinkCounters()
        self.tlog = tlog
        self._clock = clock
        self._tx = mav.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._rx = mav.MAVLink(None)
        self._rx.robust_parsing = True
        self._verifier: SignatureVerifier | None = None
        self.timestamps = timestamps if key is not None else None
        if key is not None:
            self._verifier = SignatureVerifier(
                key, allow_unsigned=frozenset(allow_unsigned), reservation=self.timestamps
            )
            self._tx.signing.secret_key = key
            self._tx.signing.link_id = link_id
            self._tx.signing.sign_outgoing = True
            floor = self.timestamps.tx_floor + 1 if self.timestamps is not None else 0
            self._tx.signing.timestamp = max(signing_timestamp(), floor)

    @property
    def signing(self) -> bool:
        return self._verifier is not None

    @property
    def source_system(self) -> int:
        return int(self._tx.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self._tx.srcComponent)

    # --- sending ------------------------------------------------------------

    def pack(self, msg: Any) -> bytes:
        """Frame (and sign) a message with this endpoint's address and sequence."""
        if self._verifier is not None:
            # keep the signing clock on wall time: pymavlink only adds 1 per frame
            self._tx.signing.timestamp = max(self._tx.signing.timestamp, signing_timestamp())
            if self.timestamps is not None:
                # pymavlink signs with timestamp (+1 per frame): reserve it before it leaves
                self.timestamps.cover("tx", int(self._tx.signing.timestamp) + 1)
        buf = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        return buf

    def send(self, msg: Any) -> bytes:
        """Send one message; returns the frame as sent."""
        return self.send_frame(self.pack(msg))

    def send_frame(self, frame: bytes) -> bytes:
        """Send an already packed frame (and record it)."""
        self.counters.tx_frames += 1
        self.counters.tx_bytes += len(frame)
        self.counters.tx_failed += self.transport.send(frame)
        if self.tlog is not None:
            self.tlog.write(frame)
        return frame

    # --- receiving ----------------------------------------------------------

    def _reset_parser(self) -> None:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = 8  # HEADER_LEN_V1 + 2: pymavlink's idle state
        rx.have_prefix_error = False

    def _classify(self, msg: Any, accepted: list[Any]) -> bool:
        """Count ``msg``; append it to ``accepted`` if it passes. Returns True if it was authenticated."""
        kind = msg.get_type()
        c = self.counters
        if kind == "BAD_DATA":
            if str(getattr(msg, "reason", "")).startswith("Bad prefix"):
                c.junk += 1
            else:
                c.malformed += 1
            return False
        if kind.startswith("UNKNOWN_"):
            c.foreign += 1
            return False
        frame = msg.get_msgbuf()
        authentic = True
        if self._verifier is not None:
            verdict = self._verifier.check(frame, msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent())
            if verdict is Verdict.UNSIGNED:
                c.unsigned_dropped += 1
                return False
            if verdict is Verdict.BAD_SIGNATURE:
                c.bad_signature += 1
                return False
            if verdict is Verdict.REPLAY:
                c.replayed += 1
                return False
            authentic = is_signed(frame)  # an allowed unsigned HEARTBEAT proves nothing
        c.rx_frames += 1
        if self.tlog is not None:
            self.tlog.write(frame)
        accepted.append(msg)
        return authentic

    def receive(self) -> list[tuple[float, Any]]:
        """Everything that arrived since the last call: ``[(rx_s, msg), ...]``, oldest first.

        Never blocks and never raises for bad input (see :class:`LinkCounters`).
        """
        return [(rx_s, msg) for rx_s, msg, _ in self.receive_from()]

    def receive_from(self) -> list[tuple[float, Any, object]]:
        """As :meth:`receive`, with each message's transport source: ``[(rx_s, msg, source), ...]``.

        ``source`` is the transport's opaque token of the sender (``(host, port)``
        on a UDP listener) or None where the transport has one peer (serial, UDP client).
        """
        chunks = self.transport.recv()
        self.counters.io_errors = getattr(self.transport, "io_errors", 0)
        if not chunks:
            return []
        rx_s = self._clock()
        accepted: list[Any] = []
        out: list[tuple[float, Any, object]] = []
        per_datagram = bool(getattr(self.transport, "datagrams", False))
        accept_peer = getattr(self.transport, "accept_peer", None)
        for item in chunks:
            chunk, source = item if isinstance(item, tuple) else (item, None)
            self.counters.rx_bytes += len(chunk)
            try:
                msgs = self._rx.parse_buffer(chunk) or []
            except Exception:  # robust mode should not raise; odd input still might
                self.counters.malformed += 1
                self._reset_parser()
                continue
            authentic = False
            for msg in msgs:
                authentic |= self._classify(msg, accepted)
            out.extend((rx_s, m, source) for m in accepted)
            accepted.clear()
            if authentic and source is not None and accept_peer is not None:
                accept_peer(source)
            if per_datagram and self._rx.buf_len() > 0:
                # a UDP frame never continues in the next datagram
                self.counters.truncated += 1
                self._reset_parser()
        return out

    def close(self) -> None:
        self.transport.close()
        if self.tlog is not None:
            self.tlog.close()
