"""The channel sink interface the nodes call, and the hub that feeds every sink off the real-time loop.

A node holds one :class:`Telemetry` and calls :meth:`Telemetry.emit` with a
:class:`~teleop.telemetry.channels.ChannelSpec` and the value (a
:class:`~plant.interface.ForceSample`, a :class:`~teleop.protocol.messages.Feedback`, …)
from inside its loop. ``emit`` only appends a tuple to a deque (a few hundred
ns, no lock, no I/O); a background thread wakes every ``flush_period_s``,
encodes each value once to JSON (:meth:`ChannelSpec.payload`) and hands the
bytes to every :class:`ChannelSink` that carries the channel — the Foxglove
WebSocket server and the MCAP file are thin adapters of that protocol
(:mod:`teleop.telemetry.sinks`). So nothing in the loop waits on a WebSocket
client, a disk or the JSON encoder; if the thread falls behind (a stalled
disk), the queue's bound drops the newest values and counts them rather than
growing without limit.

The drain thread gives up the interpreter lock every few messages
(``time.sleep(0)``): a batch of encoding must not hold back the control loop
when its sleep ends.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from teleop.telemetry.channels import LOG, ChannelSpec, LogLine

log = logging.getLogger("teleop.telemetry")


class ChannelSink(Protocol):
    """Where telemetry goes: a live server, a file. Called from the hub's thread only."""

    name: str

    def advertise(self, channels: Sequence[ChannelSpec]) -> None:
        """Declare the channels (topic + schema) before the first message."""
        ...

    def write(self, channel: ChannelSpec, payload: bytes, log_time_ns: int) -> None:
        """One JSON-encoded message of ``channel``, stamped ``log_time_ns`` (ns since the epoch)."""
        ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class TelemetryStats:
    """What the hub did (counts of messages)."""

    emitted: int
    written: int  #: messages encoded and handed to the sinks
    dropped: int  #: refused by a full queue (the drain thread fell behind)
    errors: int  #: values that failed to encode or a sink refused

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


class Telemetry:
    """Fan-out of a node's channels to its sinks, off the real-time thread.

    Parameters
    ----------
    sinks
        The destinations (each advertised every channel of ``channels`` it carries).
    channels
        Every channel this node may emit on.
    clock
        The node's monotonic clock: ``emit``'s ``t_s`` and the session start are on it.
    flush_period_s
        How often the drain thread wakes.
    max_queue
        Values waiting at most; beyond it ``emit`` drops (and counts).
    """

    def __init__(
        self,
        sinks: Sequence[ChannelSink],
        channels: Sequence[ChannelSpec],
        *,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        flush_period_s: float = 0.01,
        max_queue: int = 200_000,
    ) -> None:
        self.sinks = list(sinks)
        self.channels = tuple(channels)
        self._known = frozenset(id(c) for c in self.channels)
        self._clock = clock
        self._wall_clock = wall_clock
        self._flush_period_s = flush_period_s
        self._max_queue = max_queue
        self._queue: deque[tuple[ChannelSpec, Any, float]] = deque()
        self._pollers: list[tuple[float, Callable[[], Iterable[tuple[ChannelSpec, Any]]]]] = []
        self.session_start_s = clock()
        self._wall_offset_s = wall_clock() - self.session_start_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._emitted = self._written = self._dropped = self._errors = 0
        self._closed = False
        for sink in self.sinks:
            sink.advertise(self.channels)

    # ------------------------------------------------------------------ the loop's side
    def emit(self, channel: ChannelSpec, value: Any, t_s: float | None = None) -> None:
        """Queue one value (``t_s``: when it happened, on the node's monotonic clock; default now)."""
        q = self._queue
        if len(q) >= self._max_queue:
            self._dropped += 1
            return
        q.append((channel, value, self._clock() if t_s is None else t_s))
        self._emitted += 1

    def every(self, period_s: float, poll: Callable[[], Iterable[tuple[ChannelSpec, Any]]]) -> None:
        """Call ``poll`` in the drain thread every ``period_s``; it returns ``(channel, value)`` pairs.

        For values that are costly to compute (link statistics): the loop never pays for them.
        """
        self._pollers.append((period_s, poll))

    # ------------------------------------------------------------------ lifetime
    def start(self, session_start_s: float | None = None) -> Telemetry:
        """Start the drain thread; ``session_start_s`` (monotonic) is ``session_t_s = 0``."""
        if session_start_s is not None:
            self.session_start_s = session_start_s
        self._wall_offset_s = self._wall_clock() - self._clock()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Write what is queued, then close every sink (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
        self._drain(final=True)
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as exc:  # noqa: BLE001 - one sink's failure must not lose another's file
                log.warning("telemetry: closing %s failed: %s", sink.name, exc)

    def __enter__(self) -> Telemetry:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> TelemetryStats:
        return TelemetryStats(self._emitted, self._written, self._dropped, self._errors)

    # ------------------------------------------------------------------ the drain thread
    def _run(self) -> None:
        next_poll = [self._clock() + p for p, _ in self._pollers]
        next_flush = self._clock() + 1.0
        while not self._stop.wait(self._flush_period_s):
            now = self._clock()
            for i, (period, poll) in enumerate(self._pollers):
                if now >= next_poll[i]:
                    next_poll[i] = now + period
                    try:
                        for channel, value in poll():
                            self.emit(channel, value, now)
                    except Exception as exc:  # noqa: BLE001 - a failing statistic never stops telemetry
                        self._errors += 1
                        log.debug("telemetry poll failed: %s", exc)
            self._drain()
            if now >= next_flush:  # bound what a crash can lose
                next_flush = now + 1.0
                self._wall_offset_s = self._wall_clock() - self._clock()
                for sink in self.sinks:
                    try:
                        sink.flush()
                    except Exception:  # noqa: BLE001
                        self._errors += 1

    def _drain(self, final: bool = False) -> None:
        q = self._queue
        sinks = self.sinks
        t0, off = self.session_start_s, self._wall_offset_s
        n = len(q)
        for i in range(n):
            channel, value, t_s = q.popleft()
            try:
                payload = channel.payload(value, t_s - t0)
            except Exception as exc:  # noqa: BLE001 - a value that does not encode is counted, not fatal
                self._errors += 1
                log.debug("telemetry: cannot encode %s: %s", channel.topic, exc)
                continue
            ns = int((t_s + off) * 1e9)
            for sink in sinks:
                try:
                    sink.write(channel, payload, ns)
                except Exception:  # noqa: BLE001
                    self._errors += 1
            self._written += 1
            if not final and i % 16 == 15:
                time.sleep(0)  # hand the interpreter lock to the control loop if it waits


class TelemetryLogHandler(logging.Handler):
    """``logging`` records to the ``/log`` channel (Foxglove's Log panel)."""

    def __init__(self, telemetry: Telemetry, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.telemetry = telemetry

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("teleop.telemetry"):
            return  # never feed the hub's own complaints back into it
        try:
            line = LogLine(record.created, record.levelno, record.name, record.getMessage(), record.filename,
                           record.lineno)
        except Exception:  # noqa: BLE001 - a bad format string is logging's problem, not the loop's
            return
        self.telemetry.emit(LOG, line)
