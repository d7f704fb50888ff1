"""Speed of the simulated rig: the 19-experiment protocol and real-time factors.

Run: ``python benchmarks/sim.py [--reference]``. Prints wall and CPU time (CPU
time is the number to trust on a shared machine), the simulated time and the
real-time factor (simulated seconds per wall second). By default the rig steps
the compiled kernel (:mod:`sim_plant.rig_kernel`; loaded before the timing),
``--reference`` the pure-Python ``rig_step``.
"""

from __future__ import annotations

import os
import sys
import time

from plant.interface import AxisCommand, AxisMode
from sim_plant.experiments import PAPER_EXPERIMENTS, rig_params_for, run_protocol
from sim_plant.params import RigParams
from sim_plant.rig import SimRig


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def protocol() -> None:
    wall0, cpu0 = _clock()
    sim_s = 0.0
    for pid in PAPER_EXPERIMENTS:
        rec = run_protocol(pid, include_pull=True)
        sim_s += rec.t_s[-1]
    wall1, cpu1 = _clock()
    wall, cpu = wall1 - wall0, cpu1 - cpu0
    print(f"{PATH}: 19-experiment protocol (Tables 1-4, 100 Hz sensor): wall {wall:.2f} s, CPU {cpu:.2f} s, "
          f"simulated {sim_s:.1f} s -> real-time factor {sim_s / wall:.1f}x (wall), {sim_s / cpu:.1f}x (CPU); "
          f"budget 10 s: {'OK' if wall < 10.0 else 'EXCEEDED'}")


def stepping(call_period_s: float, sensor_rate_hz: float, duration_s: float = 5.0) -> None:
    params = rig_params_for("4.5")
    if sensor_rate_hz != params.sensor.rate_hz:
        from dataclasses import replace

        params = replace(params, sensor=replace(params.sensor, rate_hz=sensor_rate_hz))
    rig = SimRig(params, seed=0, fast=FAST)
    n = int(round(duration_s / call_period_s))
    wall0, cpu0 = _clock()
    for k in range(1, n + 1):
        t = k * call_period_s
        v = -0.002 if t < duration_s / 2 else 0.002
        rig.advance(t, AxisCommand(t, AxisMode.VELOCITY, v, 0.01, 100.0, k))
    wall1, cpu1 = _clock()
    wall, cpu = wall1 - wall0, cpu1 - cpu0
    print(f"{PATH}: SimRig.advance every {call_period_s * 1e3:g} ms, sensor {sensor_rate_hz:g} Hz: "
          f"{wall / n * 1e6:.0f} µs per call (CPU {cpu / n * 1e6:.0f} µs), real-time factor {duration_s / wall:.1f}x")


FAST = "--reference" not in sys.argv[1:]
os.environ["FRACTURE_TELEOP_JIT"] = "1" if FAST else "0"  # run_protocol's rigs (SimRig(fast=None))
PATH = "compiled kernel" if FAST else "reference rig_step"

if __name__ == "__main__":
    if FAST:
        warm = SimRig(RigParams(), seed=0, fast=True)
        warm.advance(0.01)  # numba and the cached kernel load here, outside the timings
        if not warm.compiled:
            raise SystemExit("numba is not installed (pip install 'fracture-teleop[fast]'); try --reference")
    protocol()
    stepping(0.001, 100.0)
    stepping(0.001, 1000.0)
    stepping(0.01, 100.0)
