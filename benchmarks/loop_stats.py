"""Cost of the whole-run loop statistics (teleop.core.realtime.LoopStats, HDR histograms): prints, asserts nothing.

    python benchmarks/loop_stats.py [--periods 200000]

Per period the loop records one period and one step (three histogram records
and two ring writes); the whole-run summary reads the three histograms.
"""

from __future__ import annotations

import argparse
import time

from teleop.core.realtime import LoopStats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=200_000)
    args = ap.parse_args()
    n = args.periods
    stats = LoopStats(0.001)
    t0 = time.perf_counter()
    for i in range(n):
        stats.add_period(0.001 + 1e-7 * (i % 1000))
        stats.add_step(3e-5)
    per_period = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    s = stats.summary()
    whole = time.perf_counter() - t0
    t0 = time.perf_counter()
    stats.summary(last=1000)
    recent = time.perf_counter() - t0
    print(f"{n} periods: record {per_period * 1e6:.2f} µs per period (period + step); whole-run summary "
          f"{whole * 1e3:.2f} ms, last-1000 summary {recent * 1e3:.3f} ms; p50 {s.period_p50_s * 1e3:.4f} ms, "
          f"p99 {s.period_p99_s * 1e3:.4f} ms, max {s.period_max_s * 1e3:.4f} ms")


if __name__ == "__main__":
    main()
