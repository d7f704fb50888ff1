"""The invariant monitor attached to the slave tests (teleop.slave.invariants).

``run_checked`` runs a lockstep session and fails the test on any invariant
violation in any period; :class:`MonitoredCore` steps a
:class:`~teleop.slave.SlaveCore` for a synthetic bench and judges every period
from outside (:class:`~teleop.slave.invariants.SlaveObserver`), so a unit test
checks the whole trace, not only its final state.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from plant.interface import Received
from teleop.protocol.messages import Heartbeat, OperatorCommand
from teleop.studies import RunResult, SessionSpec, run_session
from teleop.slave.core import SlaveCore, SlaveOutput
from teleop.slave.invariants import MonitorLimits, SlaveObserver, assert_invariants


def run_checked(spec: SessionSpec, rig_params: Any = None) -> RunResult:
    """:func:`run_session`, failing on any invariant violation."""
    r = run_session(spec, rig_params)
    assert_invariants(r.violations)
    return r


class MonitoredCore:
    """Steps a core and checks every period from outside (inputs, command, reported state).

    ``pos_m`` / ``force_n``: what the bench's axis really did (its own model).
    """

    def __init__(self, core: SlaveCore, limits: MonitorLimits | None = None) -> None:
        self.core = core
        self.observer = SlaveObserver(core.config, limits, keep_records=True)
        self.monitor = self.observer.monitor

    @property
    def records(self) -> list:
        return self.observer.records or []

    def step(self, t_s: float, command: OperatorCommand | None, heartbeat: Heartbeat | None,
             telemetry: Iterable[Received], *, pos_m: float = float("nan"),
             force_n: float = float("nan")) -> SlaveOutput:
        tel = list(telemetry)
        out = self.core.step(t_s, command, heartbeat, tel)
        self.observer.observe(t_s, command, heartbeat, tel, self.core.state, self.core.cause, out.command,
                              force_n=force_n, pos_m=pos_m)
        return out

    def check(self) -> None:
        assert_invariants(self.monitor.violations)
