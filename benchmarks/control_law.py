"""Per-period cost of a user's control law (``--controller``) vs the built-in admittance (prints, asserts nothing).

    python benchmarks/control_law.py [--periods 200000]

Times the admittance stage alone (``free_velocity`` + ``commit``, what the
slave core calls once per control period) for the built-in
:class:`~teleop.slave.admittance.Admittance` and for
:class:`~teleop.slave.control_law.ConditionedLaw` running the laws of
``examples/controllers.py`` (1 and 2 states) and a 6-state law, then the
whole ``SlaveCore.step`` with the built-in and with the equivalent user law.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import control
import numpy as np

from slave_loop import step_cost  # benchmarks/ is on the path when this script runs
from teleop.slave import SlaveConfig, SlaveCore
from teleop.slave.admittance import Admittance
from teleop.slave.control_law import ConditionedLaw, LinearLaw, load_controller

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "controllers.py"


def stage_cost(law: object, periods: int) -> float:
    free, commit = law.free_velocity, law.commit  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    for k in range(periods):
        v = free(10.0 + (k & 7))
        commit(v * 0.9)
    return (time.perf_counter() - t0) / periods


def core_cost(law: LinearLaw | None, periods: int) -> float:
    return step_cost(SlaveCore(SlaveConfig(), law=law), periods)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--periods", type=int, default=200_000)
    args = ap.parse_args()
    T = SlaveConfig().control_period_s
    n = args.periods
    equivalent = load_controller(f"{EXAMPLES}:builtin_equivalent", T)
    dual = load_controller(f"{EXAMPLES}:dual_damping", T)
    poles = np.exp(-T * np.array([20.0, 60.0, 150.0, 400.0, 900.0, 1500.0]))
    # six first-order branches in the built-in's form (output = the branch's new value): passive, minimum phase
    gains = (1.0 - poles) / 12000.0
    six = LinearLaw.from_statespace(control.ss(np.diag(poles), gains[:, None], poles[None, :], [[gains.sum()]], T),
                                    T, "six_states")
    print(f"admittance stage per period (mean over {n}; machine load {open('/proc/loadavg').read().split()[0]}):")
    base = stage_cost(Admittance(SlaveConfig().admittance, T), n)
    print(f"  built-in Admittance              {base * 1e6:6.3f} µs")
    for law in (equivalent, dual, six):
        c = stage_cost(ConditionedLaw(law), n)
        print(f"  ConditionedLaw {law.name:<22} {c * 1e6:6.3f} µs  ({law.n_states} states, {law.conditioning}; "
              f"+{(c - base) * 1e6:.3f} µs)")
    m = max(5000, n // 40)
    a, b = core_cost(None, m), core_cost(equivalent, m)
    print(f"SlaveCore.step per period (mean over {m}): built-in {a * 1e6:.1f} µs, "
          f"user law equal to it {b * 1e6:.1f} µs")


if __name__ == "__main__":
    sys.exit(main())
