#!/usr/bin/env python3
"""Speed of the slope-ratio detector (prints numbers; nothing is asserted).

1. Streaming: ``SlopeRatioDetector.update`` per sample, against refitting both
   windows with ``numpy.polyfit`` at every sample (the naive real-time
   implementation). Target: >= 20x faster.
2. Offline: ``slope_ratio_curves`` throughput in samples/s. Target: >= 5 M/s.
3. Stability: an hour of 1 kHz data starting at t = 1e9 s with a 5 kN force
   offset (``--hours`` to change), streaming vs offline at the end.

Usage::

    python benchmarks/detector.py [--a 5] [--b 40] [--hours 1.0] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from detection import SlopeRatioDetector, slope_ratio_curves


def _signal(n: int, rate_hz: float, seed: int = 1, t0: float = 0.0, f0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate_hz + rng.uniform(-0.1, 0.1, n) / rate_hz
    u = t - t0
    f = f0 + 3.0 - 0.2 * u + 0.5 * np.sin(u / 5.0) + rng.normal(0.0, 0.005, n)
    return t, f


def _best_of(repeats: int, fn) -> float:  # noqa: ANN001
    """Best wall time of ``repeats`` runs (the CPU time of that run is in _LAST_CPU)."""
    global _LAST_CPU
    best = float("inf")
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        fn()
        wall = time.perf_counter() - start
        if wall < best:
            best, _LAST_CPU = wall, time.process_time() - cpu
    return best


#: CPU seconds of the best run: on a shared machine wall time includes waiting
#: for a core, CPU time does not, so both are printed
_LAST_CPU = 0.0


def bench_streaming(a: int, b: int, n: int, n_polyfit: int, rounds: int = 5) -> tuple[float, float, float, float]:
    """Per-sample cost of the streaming update and of a polyfit refit of both windows.

    The two are timed alternately, ``rounds`` times each, and the best of each
    kept, so that a burst of load from other processes hits both alike.
    """
    t, f = _signal(n, 1000.0)
    tl, fl = t.tolist(), f.tolist()
    det = SlopeRatioDetector(a, b)

    def stream() -> None:
        det.reset()
        update = det.update
        for ti, fi in zip(tl, fl):
            update(ti, fi)

    def refit() -> None:
        # what a naive detector does per sample: two fresh polyfits
        for i in range(a + b, a + b + n_polyfit):
            ta, fa = t[i - a : i + 1], f[i - a : i + 1]
            tb, fb = t[i - a - b : i - a + 1], f[i - a - b : i - a + 1]
            k_anew = np.polyfit(ta - ta[0], fa, 1)[0]
            k_ba = np.polyfit(tb - tb[0], fb, 1)[0]
            _ = k_anew / k_ba

    best = {"stream": (np.inf, np.inf), "refit": (np.inf, np.inf)}
    for _ in range(rounds):
        for name, fn, count in (("stream", stream, n), ("refit", refit, n_polyfit)):
            wall = _best_of(1, fn) / count
            if wall < best[name][0]:
                best[name] = (wall, _LAST_CPU / count)
    return best["stream"][0], best["refit"][0], best["stream"][1], best["refit"][1]


def bench_offline(a: int, b: int, n: int) -> tuple[float, float]:
    t, f = _signal(n, 1000.0)
    slope_ratio_curves(t[:10000], f[:10000], a, b)  # warm up
    seconds = _best_of(3, lambda: slope_ratio_curves(t, f, a, b))
    return n / seconds, n / max(_LAST_CPU, 1e-9)


def stability(a: int, b: int, hours: float) -> tuple[int, float, float, float]:
    n = max(int(hours * 3600 * 1000), 2000)
    t, f = _signal(n, 1000.0, seed=2, t0=1e9, f0=5e3)
    det = SlopeRatioDetector(a, b)
    update = det.update
    start = time.perf_counter()
    for ti, fi in zip(t[:-1000].tolist(), f[:-1000].tolist()):
        update(ti, fi)
    last = [update(ti, fi) for ti, fi in zip(t[-1000:].tolist(), f[-1000:].tolist())]
    seconds = time.perf_counter() - start
    curves = slope_ratio_curves(t, f, a, b)
    k_anew = np.array([r.k_anew for r in last])
    k_ba = np.array([r.k_ba for r in last])
    scale = float(np.median(np.abs(curves.k_ba[-1000:])))
    err_anew = float(np.max(np.abs(k_anew - curves.k_anew[-1000:]) / (np.abs(curves.k_anew[-1000:]) + scale)))
    err_ba = float(np.max(np.abs(k_ba - curves.k_ba[-1000:]) / (np.abs(curves.k_ba[-1000:]) + scale)))
    # and against a fresh centred least-squares fit of the very last windows
    ta, fa = t[-a - 1 :], f[-a - 1 :]
    fresh = np.polyfit(ta - ta.mean(), fa - fa.mean(), 1)[0]
    err_fresh = abs(last[-1].k_anew - fresh) / (abs(fresh) + scale)
    return n, seconds, max(err_anew, err_ba), err_fresh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a", type=int, default=5)
    parser.add_argument("--b", type=int, default=40)
    parser.add_argument("--hours", type=float, default=1.0, help="length of the stability run at 1 kHz")
    parser.add_argument("--quick", action="store_true", help="smaller runs (and a 0.05 h stability run)")
    args = parser.parse_args()
    quick = args.quick
    n_stream = 20_000 if quick else 100_000
    n_polyfit = 500 if quick else 2_000
    n_offline = 2_000_000 if quick else 10_000_000
    hours = 0.05 if quick else args.hours

    stream_s, polyfit_s, stream_cpu, polyfit_cpu = bench_streaming(args.a, args.b, n_stream, n_polyfit)
    print(f"slope-ratio detector, a={args.a}, b={args.b}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"streaming update:         {stream_s * 1e6:8.2f} µs/sample wall, {stream_cpu * 1e6:.2f} CPU  ({n_stream} samples, best of 5)")
    print(f"polyfit refit per sample: {polyfit_s * 1e6:8.2f} µs/sample wall, {polyfit_cpu * 1e6:.2f} CPU  ({n_polyfit} samples, best of 5, alternating)")
    print(f"speed-up:                 {polyfit_s / stream_s:8.1f} x wall, {polyfit_cpu / stream_cpu:.1f} x CPU  (target >= 20 x)")
    rate, rate_cpu = bench_offline(args.a, args.b, n_offline)
    print(
        f"offline curves:           {rate / 1e6:8.2f} M samples/s wall, {rate_cpu / 1e6:.2f} per CPU-second"
        f"  ({n_offline} samples, target >= 5 M/s)"
    )
    n, seconds, err, err_fresh = stability(args.a, args.b, hours)
    print(
        f"stability: {n} samples ({hours:g} h at 1 kHz) from t = 1e9 s, 5 kN offset, streamed in {seconds:.1f} s: "
        f"max scaled deviation from offline over the last 1000 samples {err:.2e}, "
        f"last K_anew vs fresh polyfit {err_fresh:.2e} (required <= 1e-9)"
    )


if __name__ == "__main__":
    main()
