"""Issue 10's lockstep reproduction: does HOLD hold once its cause has cleared?

Experiment 4.5 at 9 mm/s, the hurried operator (keeps the deadman held), a
0.2 s heartbeat loss 0.3 s into the push; then a frozen master (heartbeat
0.2 s and commands 0.22 s lost, deadman held throughout). Prints, for each:
the periods in HOLD with a setpoint toward the bone, the largest such
setpoint, the travel toward the bone while in HOLD, the final state and the
invariant monitor's verdict (teleop.slave.invariants) over every period.

    python benchmarks/hold_after_cause.py
"""

from __future__ import annotations

import numpy as np

from teleop.protocol.messages import SafetyState
from teleop.studies import Injection, SessionSpec, run_session
from teleop.slave.invariants import format_violations


def main() -> None:
    cases = {
        "heartbeat loss 0.2 s": (Injection("heartbeat_loss", 0.3, 0.2),),
        "frozen master 0.2 s": (Injection("heartbeat_loss", 0.3, 0.2), Injection("command_loss", 0.3, 0.22)),
    }
    for name, injections in cases.items():
        r = run_session(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=True, max_duration_s=2.6,
                                    injections=injections))
        assert r.trace is not None
        st = np.asarray(r.trace["state"])
        v = np.asarray(r.trace["v_setpoint_mps"])
        pos = np.asarray(r.trace["pos_m"])
        hold = st == SafetyState.HOLD
        idx = np.nonzero(hold)[0]
        travel = (pos[idx].max() - pos[idx[0]]) * 1e3 if idx.size else 0.0
        print(f"{name}: {int(hold.sum())} periods in HOLD, {int(np.sum(hold & (v > 0)))} with a setpoint toward "
              f"the bone (max {v[hold].max() * 1e3 if idx.size else 0.0:.3f} mm/s), travel in HOLD {travel:.3f} mm, "
              f"final {r.final_state}; {format_violations(r.violations, first=1)}")


if __name__ == "__main__":
    main()
