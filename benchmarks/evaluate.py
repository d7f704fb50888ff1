"""Cost of each compared detector: offline samples/s and streaming µs per sample.

Run: python benchmarks/evaluate.py [--seconds 60] [--rate-hz 100]

Prints numbers only (nothing is asserted). The signal is a tissue ramp with a
contact kink and Nano-17-like noise; scores are computed by the offline
``score_curve`` over the whole record and by ``update`` sample by sample on
its first ``--stream-samples``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from detection.contract import SensorContext
from detection.registry import DETECTORS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="record length, s")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="sensor rate, Hz")
    ap.add_argument("--stream-samples", type=int, default=3000, help="samples fed through update()")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    t = np.arange(0.0, args.seconds, 1.0 / args.rate_hz)
    tc = 0.8 * args.seconds
    f = 3.0 - 0.3 * t - 30.0 * np.clip(t - tc, 0, None) + rng.normal(0, 0.003, t.size)
    ctx = SensorContext(args.rate_hz, 0.0035)
    print(f"{t.size} samples at {args.rate_hz:g} Hz")
    print(f"{'detector':<14} {'offline Msamples/s':>19} {'streaming us/sample':>20}")
    for key, spec in DETECTORS.items():
        det = spec.make(ctx)
        t0 = time.perf_counter()
        det.score_curve(t, f)
        off = t.size / (time.perf_counter() - t0) / 1e6
        det.reset()
        n = min(args.stream_samples, t.size)
        t0 = time.perf_counter()
        for i in range(n):
            det.update(float(t[i]), float(f[i]))
        us = (time.perf_counter() - t0) / n * 1e6
        print(f"{key:<14} {off:>19.2f} {us:>20.1f}")


if __name__ == "__main__":
    main()
