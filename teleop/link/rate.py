"""Pacing a node's real-time loop (1 kHz) and measuring how well it keeps time.

Sleeping to an absolute deadline keeps the period p99 within about 0.06 ms
of nominal at 1 kHz in CPython (DEPENDENCY-NOTES: p99 1.063 ms); spinning the
last 0.2 ms before each deadline tightens that to about 0.03 ms but costs a
fifth of a core per loop, which on a 2-core host running plant, slave and
master starves the other loops. Nodes therefore sleep only (``spin_s=0``)
unless asked to spin. A late tick is counted as an overrun and the
schedule is re-based instead of bursting to catch up: a control loop must
never run several periods back to back on stale inputs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class LoopStats:
    """Timing of a periodic loop over its recent window (ms)."""

    ticks: int
    overruns: int  #: ticks that started more than one period late
    period_p50_ms: float
    period_p99_ms: float
    period_max_ms: float
    error_p99_ms: float  #: p99 of |period - nominal|

    def as_dict(self) -> dict[str, float | int]:
        return {name: getattr(self, name) for name in self.__slots__}


class Ticker:
    """Wake up every ``period_s`` on ``clock``.

    Parameters
    ----------
    period_s
        Nominal period.
    spin_s
        How long before each deadline to stop sleeping and spin.
    window
        Periods kept for the statistics.
    """

    def __init__(
        self,
        period_s: float,
        *,
        spin_s: float = 0.0,
        window: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (0.0 < period_s <= 10.0):
            raise ValueError(f"period_s must be in (0, 10] s, got {period_s}")
        self.period_s = period_s
        self.spin_s = max(0.0, min(spin_s, period_s))
        self._clock = clock
        self._sleep = sleep
        self._periods = np.full(window, np.nan)
        self._n = 0
        self.overruns = 0
        self._next = math.nan
        self._last = math.nan

    def start(self) -> float:
        """Set the first deadline one period from now; returns now."""
        now = self._clock()
        self._next = now + self.period_s
        self._last = now
        return now

    def wait(self) -> float:
        """Sleep until the next deadline and return the clock at wake-up."""
        if math.isnan(self._next):
            self.start()
        clock = self._clock
        target = self._next
        remaining = target - clock() - self.spin_s
        if remaining > 0.0:
            self._sleep(remaining)
        now = clock()
        while now < target:
            now = clock()
        if now - target > self.period_s:
            self.overruns += 1
            self._next = now + self.period_s  # re-base: never burst to catch up
        else:
            self._next = target + self.period_s
        self._periods[self._n % self._periods.size] = now - self._last
        self._n += 1
        self._last = now
        return now

    def stats(self) -> LoopStats:
        periods = self._periods[: min(self._n, self._periods.size)]
        if periods.size == 0:
            return LoopStats(0, 0, math.nan, math.nan, math.nan, math.nan)
        p50, p99 = np.percentile(periods, [50.0, 99.0]) * 1e3
        err99 = float(np.percentile(np.abs(periods - self.period_s), 99.0)) * 1e3
        return LoopStats(self._n, self.overruns, float(p50), float(p99), float(periods.max()) * 1e3, err99)
