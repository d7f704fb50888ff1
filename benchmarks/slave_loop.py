"""Real-time slave loop: 1 kHz teleop.core.realtime.DeadlineLoop around SlaveCore.step (prints numbers, asserts nothing).

    python benchmarks/slave_loop.py [--periods 5000] [--spin-ms 0.2]

The core runs the full path every period: operator command and heartbeat,
rig telemetry (an axis state every period, a 100 Hz force sample with its
detector update), estimator, admittance, clamp, supervisor; the "rig" is a
kinematic axis in the same process, so the numbers are the slave's own
timing (no network). Target (issue 5): period p99 error <= 0.2 ms.
"""

from __future__ import annotations

import argparse
import time

from plant.interface import AxisMode, AxisState, ForceSample, Received
from teleop.protocol.messages import Heartbeat, OperatorCommand
from teleop.core.realtime import DeadlineLoop, quiet_gc, set_realtime_priority
from teleop.slave import SlaveConfig, SlaveCore


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=5000)
    ap.add_argument("--spin-ms", type=float, default=0.2)
    ap.add_argument("--rt-priority", type=int, default=20,
                    help="also run under SCHED_FIFO at this priority (0: skip that run)")
    args = ap.parse_args()
    cfg = SlaveConfig()
    core = SlaveCore(cfg)
    cost = step_cost(core, 5000)
    print(f"SlaveCore.step: {cost * 1e6:.1f} µs per period (mean over 5000, unpaced, state {core.state.name})")

    paced(cfg, args, "normal priority")
    if args.rt_priority > 0:
        paced(cfg, args, set_realtime_priority(args.rt_priority))


def step_cost(core: SlaveCore, periods: int) -> float:
    """Mean seconds per ``core.step`` without pacing (full path; a kinematic axis follows the setpoint)."""
    T = core.config.control_period_s
    pos, seq = 0.0, 0
    t0 = time.perf_counter()
    for k in range(1, periods + 1):
        t = k * T
        tel = [Received(t, AxisState(t, pos, 0.0, 0.0, AxisMode.VELOCITY))]
        if k % 10 == 0:
            seq += 1
            tel.append(Received(t, ForceSample(t - 0.002, 4.8 - 0.1 * t, seq)))
        out = core.step(t, OperatorCommand(t, k, 10.0 if k > 100 else 0.0, k > 50), Heartbeat(t, k, "m"), tel)
        if out.command.mode == AxisMode.VELOCITY:
            pos += out.command.setpoint * T
    return (time.perf_counter() - t0) / periods


def paced(cfg: SlaveConfig, args: argparse.Namespace, label: str) -> None:
    T = cfg.control_period_s
    core = SlaveCore(cfg)
    loop = DeadlineLoop(T, spin_s=args.spin_ms * 1e-3)
    no_gc = quiet_gc()
    start = loop.start()
    pos = 0.0
    seq = 0
    for k in range(1, args.periods + 1):
        now = loop.wait()
        t = now - start
        tel = [Received(t, AxisState(t, pos, 0.0, 0.0, AxisMode.VELOCITY))]
        if k % 10 == 0:
            seq += 1
            tel.append(Received(t, ForceSample(t - 0.002, 4.8 - 0.1 * t, seq)))
        out = core.step(t, OperatorCommand(t, k, 10.0 if k > 100 else 0.0, k > 50), Heartbeat(t, k, "m"), tel)
        if out.command.mode == AxisMode.VELOCITY:
            pos += out.command.setpoint * T
    no_gc.close()
    s = loop.stats.summary()
    print(f"1 kHz DeadlineLoop, {s.periods} periods, spin {args.spin_ms} ms, {label}, cyclic GC off:")
    print(f"  period p50 {s.period_p50_s * 1e3:.4f} ms  p99 {s.period_p99_s * 1e3:.4f} ms  "
          f"max {s.period_max_s * 1e3:.4f} ms  |error| p99 {s.error_p99_s * 1e3:.4f} ms  overruns {s.overruns}  late {s.late}  "
          f"step p99 {s.step_p99_s * 1e3:.4f} ms")


if __name__ == "__main__":
    main()
