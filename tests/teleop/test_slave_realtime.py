"""teleop.realtime: DeadlineLoop and LoopStats with an injected clock (behaviour, not speed)."""

from __future__ import annotations

import pytest

from teleop.realtime import DeadlineLoop, LoopStats, quiet_gc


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
    assert s.periods == 1000
    assert s.period_p50_s == pytest.approx(0.001)
    assert s.period_max_s == pytest.approx(0.0015)
    assert LoopStats(0.001).summary().periods == 0


def test_quiet_gc_restores_the_collector() -> None:
    import gc

    assert gc.isenabled()
    with quiet_gc():
        assert not gc.isenabled()
    assert gc.isenabled()


def test_summary_of_the_recent_periods_only() -> None:
    st = LoopStats(0.001, capacity=100)
    for i in range(150):  # the ring wrapped: the newest ten are 2 ms, the rest 1 ms
        st.add_period(0.002 if i >= 140 else 0.001)
    assert st.summary(last=10).period_p50_s == pytest.approx(0.002)
    assert st.summary(last=20).period_p50_s == pytest.approx(0.0015)
    assert st.summary().period_p50_s == pytest.approx(0.001)
    assert st.summary(last=1000).periods == 150


def test_percentiles_equal_numpy() -> None:
    import numpy as np

    rng = np.random.default_rng(3)
    st = LoopStats(0.001, capacity=500)
    x = 0.001 + rng.exponential(1e-4, 777)
    for v in x:
        st.add_period(float(v))
        st.add_step(float(v) / 3)
    s = st.summary()
    ring = x[-500:]
    assert s.period_p50_s == pytest.approx(np.percentile(ring, 50), rel=1e-12)
    assert s.period_p99_s == pytest.approx(np.percentile(ring, 99), rel=1e-12)
    assert s.error_p99_s == pytest.approx(np.percentile(np.abs(ring - 0.001), 99), rel=1e-12)
    assert s.step_p99_s == pytest.approx(np.percentile(ring / 3, 99), rel=1e-12)
