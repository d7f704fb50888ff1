"""The invariant monitor attached to the slave tests (teleop.slave.invariants).

``run_checked`` runs a lockstep session and fails the test on any invariant
violation in any period; :class:`MonitoredCore` records what a synthetic bench
fed a :class:`~teleop.slave.SlaveCore` and what it commanded, so a unit test
can check the whole trace, not only its final state.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from plant.interface import ForceSample, Received
from teleop.messages import Heartbeat, OperatorCommand
from teleop.session import RunResult, SessionSpec, run_session
from teleop.slave.core import SlaveCore, SlaveOutput
from teleop.slave.invariants import (
    InputWatch,
    InvariantMonitor,
    MonitorLimits,
    PeriodRecord,
    assert_invariants,
    commanded_velocity,
)


def run_checked(spec: SessionSpec, rig_params: Any = None) -> RunResult:
    """:func:`run_session`, failing on any invariant violation."""
    r = run_session(spec, rig_params)
    assert_invariants(r.violations)
    return r


class MonitoredCore:
    """Steps a core and checks every period from outside (inputs, command, reported state).

    ``pos_m`` / ``force_n`` of the axis come from the bench's own model
    (what the axis really did), passed to :meth:`step`.
    """

    def __init__(self, core: SlaveCore, limits: MonitorLimits | None = None) -> None:
        self.core = core
        self.monitor = InvariantMonitor(limits or MonitorLimits.from_config(core.config))
        self.watch = InputWatch.from_config(core.config)
        self.records: list[PeriodRecord] = []

    def step(self, t_s: float, command: OperatorCommand | None, heartbeat: Heartbeat | None,
             telemetry: Iterable[Received], *, pos_m: float = float("nan"),
             force_n: float = float("nan")) -> SlaveOutput:
        tel = list(telemetry)
        out = self.core.step(t_s, command, heartbeat, tel)
        w = self.watch
        deadman = w.command(t_s, command) if command is not None else None
        if heartbeat is not None:
            w.heartbeat(t_s, heartbeat.node_id, heartbeat.seq, heartbeat.t_s)
        for r in tel:
            if isinstance(r.value, ForceSample):
                w.force(r.rx_s, r.value)
            else:
                w.axis(r.rx_s, r.value)
        rec = PeriodRecord(t_s, self.core.state, self.core.cause, commanded_velocity(out.command), deadman,
                           w.cause_present(t_s), force_n, pos_m, w.force_n)
        self.records.append(rec)
        self.monitor.observe(rec)
        return out

    def check(self) -> None:
        assert_invariants(self.monitor.violations)
