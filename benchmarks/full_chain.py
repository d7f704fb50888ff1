"""The whole chain in one process (teleop.studies.chain): how fast it runs (prints numbers, asserts nothing).

    python benchmarks/full_chain.py [--seconds 3] [--profile steady]

Virtual device -> renderer -> wire bytes over the in-process link -> SlaveCore (detector) -> SimRig,
one control period per step; prints the wall time per simulated period, the real-time factor and what
the link carried, with the load average (the machine is shared: say so when quoting).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

# `python benchmarks/full_chain.py` puts benchmarks/ first on sys.path, where other
# benchmark scripts (haptics.py, ...) would shadow the packages of the same name.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def main() -> None:
    from haptics.virtual_operator import VirtualOperatorConfig
    from teleop.studies.chain import ChainSpec, FullChain

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated time (default 3 s)")
    ap.add_argument("--profile", default="steady", help="the virtual operator's profile")
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs)")
    chain = FullChain(ChainSpec(operator=VirtualOperatorConfig(profile=args.profile, seed=0), link_latency_s=0.02))
    n = round(args.seconds / chain.period_s)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        chain.step(k * chain.period_s)
    wall = time.perf_counter() - t0
    chain.close()
    print(f"{n} periods ({args.seconds:g} s simulated) in {wall:.2f} s: {wall / n * 1e6:.0f} µs per period, "
          f"{args.seconds / wall:.1f}x real time; final state {chain.core.state.name}, "
          f"{len(chain.violations)} invariant violations")
    print(f"link: master->slave {chain.to_slave.messages} messages / {chain.to_slave.bytes} B, "
          f"slave->master {chain.to_master.messages} / {chain.to_master.bytes} B")


if __name__ == "__main__":
    main()
