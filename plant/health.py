"""Link-health bookkeeping: arrival rates, sequence gaps, last-seen times.

Pure bookkeeping with times passed in; :class:`plant.link.PlantLink` feeds it
receive times and reads :class:`plant.interface.LinkHealth` snapshots.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from plant.interface import LinkHealth

_SEQ_MOD = 1 << 32


@dataclass
class RateMeter:
    """Arrivals per second over the last ``window_s`` seconds."""

    window_s: float = 1.0
    _times: deque[float] = field(default_factory=deque, repr=False)
    last_s: float = math.nan

    def add(self, t_s: float) -> None:
        self._times.append(t_s)
        self.last_s = t_s
        self._trim(t_s)

    def _trim(self, now_s: float) -> None:
        cutoff = now_s - self.window_s
        while self._times and self._times[0] <= cutoff:
            self._times.popleft()

    def rate_hz(self, now_s: float) -> float:
        self._trim(now_s)
        return len(self._times) / self.window_s


@dataclass
class SeqTracker:
    """Counts values missing from a uint32 sequence; a large backward jump is a restart."""

    gaps: int = 0
    restarts: int = 0
    last: int | None = None

    def update(self, seq: int) -> int:
        """Register ``seq``; returns how many values were missing just before it."""
        missing = 0
        if self.last is not None:
            step = (seq - self.last) % _SEQ_MOD
            if step == 0:
                missing = 0  # duplicate
            elif step < _SEQ_MOD // 2:
                missing = step - 1
            else:
                self.restarts += 1  # sender restarted (or reordered): not a loss
        self.gaps += missing
        self.last = seq
        return missing


@dataclass
class HealthMeter:
    """Everything :class:`LinkHealth` reports, fed sample by sample."""

    window_s: float = 1.0
    force: RateMeter = field(init=False)
    state: RateMeter = field(init=False)
    force_seq: SeqTracker = field(default_factory=SeqTracker)

    def __post_init__(self) -> None:
        self.force = RateMeter(self.window_s)
        self.state = RateMeter(self.window_s)

    def on_force(self, rx_s: float, seq: int) -> int:
        """Register a force sample; returns the number of samples lost before it."""
        self.force.add(rx_s)
        return self.force_seq.update(seq)

    def on_state(self, rx_s: float) -> None:
        self.state.add(rx_s)

    def snapshot(self, now_s: float, errors: int) -> LinkHealth:
        return LinkHealth(
            force_rate_hz=self.force.rate_hz(now_s),
            state_rate_hz=self.state.rate_hz(now_s),
            last_force_rx_s=self.force.last_s,
            last_state_rx_s=self.state.last_s,
            force_gaps=self.force_seq.gaps,
            errors=errors,
        )
