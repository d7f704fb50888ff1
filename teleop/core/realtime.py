"""Pacing a real-time loop on a general-purpose OS, and measuring how well it keeps time.

The one pacing module of the project: the slave's 1 kHz control loop, the
master's 1 kHz render loop and the benchmarks all run on :class:`DeadlineLoop`.

It waits for absolute deadlines ``t0 + k·T`` (never ``sleep(T)``, which
accumulates drift): it sleeps until ``spin_s`` before the deadline and
busy-waits the rest. Measured on this kind of 2-core machine
(DEPENDENCY-NOTES): ``sleep(0.001)`` gives a median period of 1.10 ms;
sleeping to an absolute deadline p99 1.063 ms; sleep to 0.2 ms before, then
spin, p99 1.029 ms. Spinning costs about a fifth of a core per loop, so on a
host that runs plant, slave and master together the nodes sleep only
(``spin_s=0``) unless told otherwise.

A late wake-up never starts a burst of catch-up periods (a control loop must
not run several steps back to back on stale inputs; the time is passed in,
so a late step simply sees a longer period):

- work that ended after its deadline but less than one period late runs the
  next step at once and keeps the phase (counted as ``late``);
- a loop one period or more behind (a long step, the process descheduled or
  stopped) is an *overrun*: it runs at once and re-bases the schedule on that
  wake-up, counting the event (``overruns``) and the deadlines it skipped
  (``missed_periods``).

:class:`LoopStats` keeps the statistics of the **whole run** in constant memory:
an HDR histogram (the ``hdrhistogram`` package) per quantity — period, its
|error| against the nominal period, step — at 3 significant digits (every
percentile within 0.1 %, far inside the 1 % the reports promise) over
1 ns … 1 h, plus the exact maximum. A stall anywhere in a run of any length
shows in ``period_max``. A fixed ring of the newest periods (no allocation in
the loop) serves the status lines' "last N periods" summaries. Recording costs
3.6–5.3 µs per period on this kind of 2-core machine at load 0.8–2.6 (three
histogram records and two ring writes; ``python benchmarks/loop_stats.py``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse

    import numpy as np

__all__ = ["DeadlineLoop", "LoopStats", "LoopSummary", "quiet_gc", "realtime_refusal", "set_realtime_priority",
           "add_rt_priority_argument", "apply_rt_priority"]


class quiet_gc:  # noqa: N801 - used like a function: ``g = quiet_gc(); …; g.close()``
    """Freeze what exists and switch the cyclic garbage collector off until :meth:`close`.

    A generation-0 collection lands at a random period and can take longer
    than the whole period; the slave's per-period objects (commands, samples,
    messages) hold no reference cycles, so reference counting frees them and
    the collector is not needed while the loop runs.

    ``off=False`` only freezes: the collector keeps running over what the
    loop creates (and frees its cycles), but a full collection no longer
    scans everything the process imported. For a loop that does create some
    cycles (the simulated rig's: ≈ 300 objects freed by the collector in a
    4 s demo), where switching the collector off would grow memory for as
    long as it runs. Measured in the simulated rig of ``demo --record``
    (2026-12-24): full collections of 26–33 ms, which left the slave without
    force samples long enough for FORCE_STALE in every run, became 5–7 ms.
    """

    def __init__(self, off: bool = True) -> None:
        import gc

        self._gc = gc
        self._was = gc.isenabled()
        gc.collect()
        gc.freeze()
        if off:
            gc.disable()

    def close(self) -> None:
        if self._was:
            self._gc.enable()
        self._gc.unfreeze()

    def __enter__(self) -> quiet_gc:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def set_realtime_priority(priority: int) -> str:
    """Run this process under ``SCHED_FIFO`` at ``priority`` (1–99); returns what was done.

    On a shared 2-core machine the loop's worst periods come from being
    descheduled, not from the sleep: a real-time policy removes most of them.
    The loop still sleeps most of each period, so it cannot starve the other
    processes. Needs CAP_SYS_NICE (or root); without it the loop runs at
    normal priority and the message says so.
    """
    import os

    if not 1 <= priority <= 99:
        raise ValueError(f"priority = {priority}: must be 1 … 99")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as exc:
        return f"SCHED_FIFO {priority} not available ({exc}); normal priority"
    return f"SCHED_FIFO priority {priority}"


#: capability bit of CAP_SYS_NICE in /proc/PID/status CapEff (linux/capability.h)
_CAP_SYS_NICE = 23


def realtime_refusal(priority: int) -> str | None:
    """Why this process could not run under ``SCHED_FIFO`` at ``priority``, or None if it could.

    Asked without changing this process's scheduling (the demo asks before
    passing ``--rt-priority`` to its children): allowed with CAP_SYS_NICE in
    the effective set, or when ``RLIMIT_RTPRIO`` reaches ``priority``.
    """
    import os
    import resource

    if not hasattr(os, "SCHED_FIFO"):
        return "no SCHED_FIFO on this OS"
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (AttributeError, OSError, ValueError):
        soft = 0
    if soft == resource.RLIM_INFINITY or soft >= priority:
        return None
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            cap_eff = next((int(line.split()[1], 16) for line in f if line.startswith("CapEff:")), 0)
    except (OSError, ValueError):
        cap_eff = 0
    if cap_eff >> _CAP_SYS_NICE & 1:
        return None
    return f"needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority} (ulimit -r is {soft})"


def add_rt_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority N`` as the slave and the simulated rig declare it."""
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run under SCHED_FIFO at priority N (1-99; needs CAP_SYS_NICE); 0 = normal")


def apply_rt_priority(priority: int, who: str, announce: bool = True) -> str:
    """Validate ``--rt-priority`` (UserError outside 0 … 99), apply it, and say what was done on stderr.

    Returns the scheduling in words ("normal priority" for 0).
    """
    import sys

    from teleop.core.errors import UserError

    if not 0 <= priority <= 99:
        raise UserError(f"--rt-priority {priority}: must be 0 … 99")
    if priority == 0:
        return "normal priority"
    scheduling = set_realtime_priority(priority)
    if announce:
        print(f"{who}: {scheduling}", file=sys.stderr, flush=True)
    return scheduling


@dataclass(frozen=True, slots=True)
class LoopSummary:
    """Loop timing over the recorded periods (seconds)."""

    periods: int
    period_p50_s: float
    period_p99_s: float
    period_max_s: float
    error_p99_s: float  #: p99 of |period − nominal|
    error_max_s: float
    overruns: int  #: times the loop fell a period or more behind and re-based its schedule
    step_p99_s: float  #: p99 of the work done per period
    step_max_s: float
    missed_periods: int = 0  #: deadlines skipped by those overruns
    late: int = 0  #: steps that started after their deadline by less than a period (phase kept)

    def to_json_dict(self) -> dict[str, float | int]:
        ms = 1e3
        return {
            "periods": self.periods,
            "period_p50_ms": round(self.period_p50_s * ms, 4),
            "period_p99_ms": round(self.period_p99_s * ms, 4),
            "period_max_ms": round(self.period_max_s * ms, 4),
            "error_p99_ms": round(self.error_p99_s * ms, 4),
            "error_max_ms": round(self.error_max_s * ms, 4),
            "overruns": self.overruns,
            "missed_periods": self.missed_periods,
            "late": self.late,
            "step_p99_ms": round(self.step_p99_s * ms, 4),
            "step_max_ms": round(self.step_max_s * ms, 4),
        }

    def line(self) -> str:
        return (f"period p50 {self.period_p50_s * 1e3:.3f} ms, p99 {self.period_p99_s * 1e3:.3f} ms, "
                f"max {self.period_max_s * 1e3:.3f} ms; error p99 {self.error_p99_s * 1e3:.3f} ms; "
                f"overruns {self.overruns}; step p99 {self.step_p99_s * 1e3:.3f} ms")


def _percentile(ascending: np.ndarray, q: float) -> float:
    """``numpy.percentile(x, q)`` (linear method) of an already sorted array, without its ~0.1 ms overhead."""
    pos = q / 100.0 * (ascending.size - 1)
    lo = int(pos)
    hi = min(lo + 1, ascending.size - 1)
    return float(ascending[lo] + (ascending[hi] - ascending[lo]) * (pos - lo))


class _WholeRun:
    """One quantity over the whole run: an HDR histogram in nanoseconds plus the exact maximum."""

    #: 1 ns … 1 h at 3 significant digits: ≈ 190 kB, whatever the length of the run
    HIGHEST_NS = 3_600 * 10**9
    DIGITS = 3

    def __init__(self) -> None:
        from hdrh.histogram import HdrHistogram

        self._hist = HdrHistogram(1, self.HIGHEST_NS, self.DIGITS)
        self.count = 0
        self.max_s = -math.inf

    def add(self, value_s: float) -> None:
        ns = round(value_s * 1e9) if value_s > 0.0 else 0
        # beyond an hour the histogram saturates at its top; the exact maximum is kept apart
        self._hist.record_value(ns if ns <= self.HIGHEST_NS else self.HIGHEST_NS)
        self.count += 1
        if value_s > self.max_s:
            self.max_s = value_s

    def percentile_s(self, q: float) -> float:
        """The ``q``-th percentile (within 0.1 %), never above the exact maximum."""
        if self.count == 0:
            return math.nan
        hist = self._hist
        # the middle of the value's equivalence range: half its width from either end
        raw = hist.get_value_at_percentile(q)
        mid = 0.5 * (hist.get_lowest_equivalent_value(raw) + hist.get_highest_equivalent_value(raw))
        return min(mid * 1e-9, self.max_s)


class LoopStats:
    """Whole-run loop statistics in constant memory, and a ring of the newest periods.

    :meth:`summary` without ``last`` reports the whole run from the HDR
    histograms (percentiles within 0.1 %, maxima exact); ``summary(last=n)``
    reports the newest ``n`` periods of the ring exactly (``numpy.percentile``,
    linear method).
    """

    def __init__(self, nominal_s: float, capacity: int = 60_000) -> None:
        import numpy as np

        self.nominal_s = nominal_s
        self._periods = np.zeros(capacity)
        self._steps = np.zeros(capacity)
        self._n = 0
        self._ns = 0
        self._run_period = _WholeRun()
        self._run_error = _WholeRun()
        self._run_step = _WholeRun()
        self.overruns = 0
        self.missed_periods = 0
        self.late = 0

    def add_period(self, period_s: float) -> None:
        self._periods[self._n % self._periods.size] = period_s
        self._n += 1
        self._run_period.add(period_s)
        self._run_error.add(abs(period_s - self.nominal_s))

    def add_step(self, step_s: float) -> None:
        self._steps[self._ns % self._steps.size] = step_s
        self._ns += 1
        self._run_step.add(step_s)

    def summary(self, last: int | None = None) -> LoopSummary:
        """Statistics over the whole run, or over only the ``last`` periods (from the ring).

        The whole-run summary reads three histograms (well under a
        millisecond); a recent-periods summary sorts that many values
        (``last=1000`` is well under 0.1 ms), so a loop that reports while
        it runs can ask for either.
        """
        if last is None:
            return self._whole_run()
        import numpy as np

        p = self._recent(self._periods, self._n, last)
        s = self._recent(self._steps, self._ns, last)
        if p.size == 0:
            nan = math.nan
            return LoopSummary(0, nan, nan, nan, nan, nan, self.overruns, nan, nan, self.missed_periods, self.late)
        p = np.sort(p)
        err = np.sort(np.abs(p - self.nominal_s))
        s = np.sort(s)
        return LoopSummary(
            periods=int(self._n),
            period_p50_s=_percentile(p, 50.0),
            period_p99_s=_percentile(p, 99.0),
            period_max_s=float(p[-1]),
            error_p99_s=_percentile(err, 99.0),
            error_max_s=float(err[-1]),
            overruns=self.overruns,
            step_p99_s=_percentile(s, 99.0) if s.size else math.nan,
            step_max_s=float(s[-1]) if s.size else math.nan,
            missed_periods=self.missed_periods,
            late=self.late,
        )

    def _whole_run(self) -> LoopSummary:
        per, err, step = self._run_period, self._run_error, self._run_step
        nan = math.nan
        if per.count == 0:
            return LoopSummary(0, nan, nan, nan, nan, nan, self.overruns, nan, nan, self.missed_periods, self.late)
        return LoopSummary(
            periods=per.count,
            period_p50_s=per.percentile_s(50.0),
            period_p99_s=per.percentile_s(99.0),
            period_max_s=per.max_s,
            error_p99_s=err.percentile_s(99.0),
            error_max_s=err.max_s,
            overruns=self.overruns,
            step_p99_s=step.percentile_s(99.0) if step.count else nan,
            step_max_s=step.max_s if step.count else nan,
            missed_periods=self.missed_periods,
            late=self.late,
        )

    @staticmethod
    def _recent(ring: np.ndarray, n: int, last: int | None) -> np.ndarray:
        import numpy as np

        kept = min(n, ring.size)
        if last is None or last >= kept:
            return ring[:kept]
        return ring[np.arange(n - max(last, 0), n) % ring.size]


class DeadlineLoop:
    """Wake at ``t0 + k·period``: sleep to ``spin_s`` before each deadline, then spin.

    Parameters
    ----------
    period_s
        The loop period (1 ms for the slave and the master), at most 10 s.
    spin_s
        How long before the deadline to stop sleeping and busy-wait
        (0: sleep only), at most one period.
    window
        Newest periods kept for ``stats.summary(last=…)`` (60 s at 1 kHz); the
        whole-run statistics do not depend on it.
    clock, sleep
        Injected for tests (defaults: ``time.monotonic``, the clock the
        slave core and the rig link share; ``time.sleep``).
    """

    def __init__(self, period_s: float, spin_s: float = 0.0002, *, window: int = 60_000,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not (0.0 < period_s <= 10.0):
            raise ValueError(f"period_s = {period_s!r} s: must be in (0, 10] s")
        if not (0.0 <= spin_s <= period_s):
            raise ValueError(f"spin_s = {spin_s!r} s: must be in [0, period_s = {period_s}] s")
        self.period_s = period_s
        self.spin_s = spin_s
        self._clock = clock
        self._sleep = sleep
        self.stats = LoopStats(period_s, capacity=window)
        self._next = math.nan
        self._last_wake = math.nan
        self._work_start = math.nan

    def start(self) -> float:
        """Set the phase: the first deadline is one period from now. Returns now."""
        now = self._clock()
        self._next = now + self.period_s
        self._last_wake = now
        self._work_start = now
        return now

    def wait(self) -> float:
        """Block until the next deadline; returns the wake-up time (the clock's seconds)."""
        if math.isnan(self._next):
            self.start()
        clock, stats, period = self._clock, self.stats, self.period_s
        now = clock()
        stats.add_step(now - self._work_start)
        behind = now - self._next
        if behind < 0.0:
            remaining = -behind - self.spin_s
            if remaining > 0.0:
                self._sleep(remaining)
            target = self._next
            now = clock()
            while now < target:
                now = clock()
            self._next = target + period
        elif behind < period:
            self._next += period  # late, but the next deadline is still ahead: keep the phase
            stats.late += 1
        else:
            stats.overruns += 1
            stats.missed_periods += int(behind // period)
            self._next = now + period  # re-base: never burst to catch up
        stats.add_period(now - self._last_wake)
        self._last_wake = now
        self._work_start = now
        return now
