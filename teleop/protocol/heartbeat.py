"""Application heartbeat bookkeeping: when was a peer last heard, by sequence number.

Pure: the receiver passes in its own clock. Liveliness tokens alone only see
a *frozen* peer after the transport lease (about a second); the heartbeat,
sent at 100 Hz, lets a watchdog act within tens of milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop.protocol.messages import Heartbeat

#: The master's and slave's heartbeat period: 5 beats fit in the slave's 50 ms watchdog.
HEARTBEAT_PERIOD_S = 0.010


@dataclass(frozen=True, slots=True)
class HeartbeatView:
    """The last heartbeat heard from a peer, on the receiver's clock."""

    node_id: str  #: "" before the first heartbeat
    seq: int  #: -1 before the first heartbeat
    last_rx_s: float  #: receiver clock; NaN before the first heartbeat
    count: int
    gaps: int  #: heartbeats missing by sequence number

    def age_s(self, now_s: float) -> float:
        """Seconds since the last heartbeat; +inf before the first."""
        return math.inf if math.isnan(self.last_rx_s) else now_s - self.last_rx_s


class HeartbeatMonitor:
    """Tracks one peer's heartbeats; a duplicate or older beat does not refresh it."""

    def __init__(self) -> None:
        self._view = HeartbeatView("", -1, math.nan, 0, 0)

    def observe(self, beat: Heartbeat, rx_s: float) -> bool:
        """Account for a heartbeat received at ``rx_s``; False if stale (ignored)."""
        v = self._view
        if beat.node_id == v.node_id and beat.seq <= v.seq:
            return False
        gaps = v.gaps + (beat.seq - v.seq - 1 if beat.node_id == v.node_id else 0)
        self._view = HeartbeatView(beat.node_id, beat.seq, rx_s, v.count + 1, gaps)
        return True

    def reset(self) -> None:
        """Forget the peer (a new claim: its sequence numbers start afresh)."""
        self._view = HeartbeatView("", -1, math.nan, 0, 0)

    @property
    def view(self) -> HeartbeatView:
        return self._view

    def age_s(self, now_s: float) -> float:
        return self._view.age_s(now_s)
