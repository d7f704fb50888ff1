"""Cost of each registered detector: offline samples/s and streaming µs per sample through the contract.

Run: python benchmarks/evaluate.py [--seconds 60] [--rate-hz 100] [--stream-samples 3000] [--repeats 5]

Prints numbers only (nothing is asserted). The signal is a tissue ramp against
the drive's travel at 1 mm/s with a contact kink and Nano-17-like noise;
offline scores come from ``score_curve`` over the whole record, streaming
ones from ``step(ForceSample, AxisState)`` sample by sample (what the slave
pays per force sample, the two objects built outside the timed loop), the fastest
of ``--repeats`` passes with its CPU time (a loaded machine's wall time includes
waiting for a core).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from detection.contract import SensorContext
from detection.registry import DETECTORS
from plant.interface import AxisMode, AxisState, ForceSample


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="record length, s")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="sensor rate, Hz")
    ap.add_argument("--stream-samples", type=int, default=3000, help="samples fed through step()")
    ap.add_argument("--keys", default=None, help="comma-separated registry keys (default: all but aliases)")
    ap.add_argument("--repeats", type=int, default=5,
                    help="streaming passes per detector; the fastest is printed (on a shared machine a pass "
                         "includes waiting for a core: its CPU time is printed beside it)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    t = np.arange(0.0, args.seconds, 1.0 / args.rate_hz)
    v = np.full(t.size, 1e-3)
    x = t * 1e-3
    tc = 0.8 * args.seconds
    f = 3.0 - 300.0 * x - 2e4 * np.clip(x - tc * 1e-3, 0, None) + rng.normal(0, 0.003, t.size)
    ctx = SensorContext(args.rate_hz, 0.0035)
    keys = args.keys.split(",") if args.keys else [k for k in DETECTORS if k != "default"]
    n = min(args.stream_samples, t.size)
    samples = [ForceSample(float(t[i]), float(f[i]), i + 1) for i in range(n)]
    axes = [AxisState(float(t[i]), float(x[i]), float(v[i]), 0.0, AxisMode.VELOCITY) for i in range(n)]
    print(f"{t.size} samples at {args.rate_hz:g} Hz; streaming over the first {n}")
    print(f"{'detector':<18} {'offline Msamples/s':>19} {'streaming us/sample':>20} {'(CPU us/sample)':>16}")
    for key in keys:
        spec = DETECTORS[key]
        det = spec.make(ctx)
        t0 = time.perf_counter()
        det.score_curve(t, f, x, v)
        off = t.size / (time.perf_counter() - t0) / 1e6
        step = det.step
        us = cpu_us = float("inf")
        for _ in range(max(1, args.repeats)):
            det.reset()
            t0, c0 = time.perf_counter(), time.process_time()
            for s, a in zip(samples, axes):
                step(s, a)
            wall = (time.perf_counter() - t0) / n * 1e6
            if wall < us:
                us, cpu_us = wall, (time.process_time() - c0) / n * 1e6
        print(f"{key:<18} {off:>19.2f} {us:>20.1f} {cpu_us:>16.1f}")


if __name__ == "__main__":
    main()
