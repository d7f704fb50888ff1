"""One-way latency, jitter and loss of a message stream, from ``t_s`` and ``seq``.

Pure bookkeeping: the receiver passes in each message's send stamp, its own
receive time and the sequence number. One-way latency is ``rx - t_s`` and
needs both clocks on one time base: exact between processes on one host, and
across hosts only as good as their synchronisation (PTP/chrony); the jitter
estimate (RFC 3550 interarrival jitter) and the loss count need no clock
synchronisation at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class StreamSummary:
    """What a receiver knows about one stream; latencies in ms, NaN before any sample."""

    received: int
    lost: int  #: messages missing by sequence number
    reordered: int  #: duplicates or older than the newest (dropped by latest-value receivers)
    decode_errors: int  #: payloads that failed :func:`teleop.protocol.messages.decode`
    rejected: int  #: well-formed but refused (e.g. a command without the claim token)
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    jitter_ms: float

    def as_dict(self) -> dict[str, float | int]:
        return {name: getattr(self, name) for name in self.__slots__}


class StreamStats:
    """Running statistics of one stream over the last ``window`` messages.

    Parameters
    ----------
    window
        How many recent latencies the percentiles cover.
    """

    def __init__(self, window: int = 4096) -> None:
        if window < 1:
            raise ValueError("window must be >= 1 sample")
        self._lat = np.full(window, np.nan)
        self._n = 0
        self._last_seq: int | None = None
        self._last_sent = math.nan
        self._last_rx = math.nan
        self._jitter = 0.0
        self.lost = 0
        self.reordered = 0
        self.decode_errors = 0
        self.rejected = 0

    @property
    def received(self) -> int:
        return self._n

    def observe(self, sent_s: float, rx_s: float, seq: int) -> bool:
        """Account for one message; False if it is a duplicate or out of order."""
        if self._last_seq is not None:
            if seq <= self._last_seq:
                self.reordered += 1
                return False
            self.lost += seq - self._last_seq - 1
            # RFC 3550 §6.4.1: J += (|D| - J) / 16, D the change in transit time.
            d = (rx_s - self._last_rx) - (sent_s - self._last_sent)
            self._jitter += (abs(d) - self._jitter) / 16.0
        self._last_seq = seq
        self._last_sent = sent_s
        self._last_rx = rx_s
        self._lat[self._n % self._lat.size] = rx_s - sent_s
        self._n += 1
        return True

    def restart(self) -> None:
        """A new sender session (a new claim): forget its sequence, keep the counts.

        Without this, one message at a huge sequence number would make every
        later one look old and lock the real sender out.
        """
        self._last_seq = None
        self._last_sent = math.nan
        self._last_rx = math.nan

    def latencies_s(self) -> np.ndarray:
        """The recent one-way latencies in s (oldest first is not guaranteed)."""
        return self._lat[: min(self._n, self._lat.size)].copy()

    def summary(self) -> StreamSummary:
        lat = self.latencies_s()
        if lat.size:
            p50, p99 = np.percentile(lat, [50.0, 99.0]) * 1e3
            mx = float(lat.max()) * 1e3
        else:
            p50 = p99 = mx = math.nan
        return StreamSummary(
            received=self._n,
            lost=self.lost,
            reordered=self.reordered,
            decode_errors=self.decode_errors,
            rejected=self.rejected,
            latency_p50_ms=float(p50),
            latency_p99_ms=float(p99),
            latency_max_ms=mx,
            jitter_ms=self._jitter * 1e3 if self._n > 1 else math.nan,
        )
