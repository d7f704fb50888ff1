"""teleop.core.realtime: DeadlineLoop and LoopStats with an injected clock (behaviour, not speed)."""

from __future__ import annotations

import pytest

from teleop.core.realtime import DeadlineLoop, LoopStats, quiet_gc


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.t += 1e-6  # every reading costs a microsecond: the spin terminates
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt


def test_wakes_on_absolute_deadlines_sleeping_then_spinning() -> None:
    clk = FakeClock()
    loop = DeadlineLoop(0.001, spin_s=0.0002, clock=clk, sleep=clk.sleep)
    t0 = loop.start()
    wakes = [loop.wait() for _ in range(5)]
    for k, w in enumerate(wakes, start=1):
        assert w == pytest.approx(t0 + k * 0.001, abs=3e-6)  # no drift: absolute deadlines
    assert all(s == pytest.approx(0.0008, abs=5e-6) for s in clk.sleeps[1:])  # sleep to 0.2 ms before


def test_an_overrun_is_counted_and_the_schedule_rebased_without_a_burst() -> None:
    clk = FakeClock()
    loop = DeadlineLoop(0.001, spin_s=0.0002, clock=clk, sleep=clk.sleep)
    t0 = loop.start()
    loop.wait()
    clk.t += 0.0035  # a step that took 3.5 periods
    w = loop.wait()
    assert w == pytest.approx(t0 + 0.001 + 0.0035, abs=5e-6)  # runs at once, late
    assert loop.stats.overruns == 1 and loop.stats.missed_periods == 2
    # after the overrun the schedule restarts from the late wake-up: no catch-up steps
    nxt = loop.wait()
    assert nxt - w == pytest.approx(0.001, abs=5e-6)
    s = loop.stats.summary()
    assert s.periods == 3 and s.period_max_s == pytest.approx(0.0035, abs=1e-5)
    assert s.overruns == 1 and s.missed_periods == 2 and s.step_max_s >= 0.0035
    assert s.to_json_dict()["overruns"] == 1


def test_a_slightly_late_step_runs_at_once_and_keeps_the_phase() -> None:
    clk = FakeClock()
    loop = DeadlineLoop(0.001, spin_s=0.0, clock=clk, sleep=clk.sleep)
    t0 = loop.start()
    loop.wait()
    clk.t += 0.0013  # 0.3 ms past the second deadline
    w = loop.wait()
    assert w == pytest.approx(t0 + 0.0023, abs=5e-6)
    assert loop.stats.late == 1 and loop.stats.overruns == 0
    assert loop.wait() == pytest.approx(t0 + 0.003, abs=5e-6)  # back on the grid


def test_sleep_only_and_bad_arguments() -> None:
    clk = FakeClock()
    loop = DeadlineLoop(0.001, spin_s=0.0, clock=clk, sleep=clk.sleep)
    t0 = loop.start()
    assert [loop.wait() for _ in range(3)] == pytest.approx([t0 + 0.001 * k for k in (1, 2, 3)], abs=5e-6)
    with pytest.raises(ValueError, match="period_s"):
        DeadlineLoop(0.0)
    with pytest.raises(ValueError, match="spin_s"):
        DeadlineLoop(0.001, spin_s=0.002)


def test_stats_percentiles_and_ring() -> None:
    st = LoopStats(0.001, capacity=100)
    for i in range(1000):
        st.add_period(0.001 + (0.0005 if i % 100 == 0 else 0.0))
    s = st.summary()
    assert s.periods == 1000  # the whole run, although the ring holds 100
    assert s.period_p50_s == pytest.approx(0.001, rel=1e-3)  # HDR: within 0.1 %
    assert s.period_max_s == pytest.approx(0.0015)  # exact
    assert LoopStats(0.001).summary().periods == 0


def test_quiet_gc_restores_the_collector() -> None:
    import gc

    assert gc.isenabled()
    with quiet_gc():
        assert not gc.isenabled()
    assert gc.isenabled()


def test_quiet_gc_can_only_freeze() -> None:
    """off=False: the collector stays on, the heap that existed is out of its scans until close."""
    import gc

    assert gc.get_freeze_count() == 0
    with quiet_gc(off=False):
        assert gc.isenabled()
        assert gc.get_freeze_count() > 0
        cycle: list[object] = []
        cycle.append(cycle)
        del cycle
        assert gc.collect() >= 1  # what the loop creates is still collected
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_summary_of_the_recent_periods_only() -> None:
    st = LoopStats(0.001, capacity=100)
    for i in range(150):  # the ring wrapped: the newest ten are 2 ms, the rest 1 ms
        st.add_period(0.002 if i >= 140 else 0.001)
    assert st.summary(last=10).period_p50_s == pytest.approx(0.002)
    assert st.summary(last=20).period_p50_s == pytest.approx(0.0015)
    assert st.summary().period_p50_s == pytest.approx(0.001, rel=1e-3)  # the whole run (HDR)
    assert st.summary(last=1000).periods == 150


def test_percentiles_equal_numpy() -> None:
    """The recent-periods summary is exact; the whole-run one (HDR) is within 0.1 % with the exact maximum."""
    import numpy as np

    rng = np.random.default_rng(3)
    st = LoopStats(0.001, capacity=500)
    x = 0.001 + rng.exponential(1e-4, 777)
    for v in x:
        st.add_period(float(v))
        st.add_step(float(v) / 3)
    s = st.summary(last=500)
    ring = x[-500:]
    assert s.period_p50_s == pytest.approx(np.percentile(ring, 50), rel=1e-12)
    assert s.period_p99_s == pytest.approx(np.percentile(ring, 99), rel=1e-12)
    assert s.error_p99_s == pytest.approx(np.percentile(np.abs(ring - 0.001), 99), rel=1e-12)
    assert s.step_p99_s == pytest.approx(np.percentile(ring / 3, 99), rel=1e-12)
    whole = st.summary()
    assert whole.periods == 777
    assert whole.period_max_s == float(x.max()) and whole.step_max_s == float(x.max() / 3)
    # a percentile of the whole run lies within 0.1 % of a sample value at that rank
    for q, got in ((50, whole.period_p50_s), (99, whole.period_p99_s)):
        lo, hi = np.percentile(x, q, method="lower"), np.percentile(x, q, method="higher")
        assert lo * 0.999 <= got <= hi * 1.001, (q, got, lo, hi)
    err = np.abs(x - 0.001)
    assert np.percentile(err, 99, method="lower") * 0.999 <= whole.error_p99_s <= err.max()


def test_a_stall_late_in_a_long_run_is_in_the_whole_run_statistics() -> None:
    """Issue 10 item 7: a 405 ms stall at 6 s of a 72 s run at 1 kHz must be the run's period_max.

    The former 60 000-period ring had forgotten it by the end of the run
    (period_max 83.7 ms in the issue's run). Injected clock: 72 000 periods in well under a second.
    """
    clk = FakeClock()
    loop = DeadlineLoop(0.001, spin_s=0.0, clock=clk, sleep=clk.sleep)
    t0 = loop.start()
    stalled = False
    now = t0
    while now - t0 < 72.0:
        if not stalled and now - t0 >= 6.0:
            clk.t += 0.405  # the process was descheduled for 405 ms
            stalled = True
        now = loop.wait()
    s = loop.stats.summary()
    assert s.periods >= 71_000
    assert s.period_max_s == pytest.approx(0.405, abs=0.002)
    assert s.to_json_dict()["period_max_ms"] == pytest.approx(405.0, abs=2.0)
    assert s.overruns == 1 and s.missed_periods >= 400
    assert s.period_p50_s == pytest.approx(0.001, rel=0.01)  # percentiles exact to 1 %
    assert s.error_max_s == pytest.approx(0.404, abs=0.002)
    # the status lines' recent window does not carry the stall any more: it is 66 s old
    assert loop.stats.summary(last=10_000).period_max_s < 0.01


def test_whole_run_statistics_keep_constant_memory() -> None:
    import sys

    st = LoopStats(0.001, capacity=1000)
    before = sys.getsizeof(st._periods) + sum(sys.getsizeof(h._hist.counts) for h in
                                              (st._run_period, st._run_error, st._run_step))
    for i in range(200_000):
        st.add_period(0.001 + 1e-7 * (i % 1000))
    after = sys.getsizeof(st._periods) + sum(sys.getsizeof(h._hist.counts) for h in
                                             (st._run_period, st._run_error, st._run_step))
    assert after == before and st.summary().periods == 200_000
