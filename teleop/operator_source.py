"""Where the slave's operator input comes from: one small interface, two sources.

The slave process (:class:`teleop.node_slave.SlaveNode`) runs one loop with one
:class:`~teleop.slave.SlaveCore`; only the source of the operator's commands
and heartbeats differs:

- :class:`ZenohMaster` (the default): the master over zenoh through
  :class:`~teleop.link.SlaveLink` — the exclusive claim, the master's heartbeat
  for the core's 50 ms watchdog, feedback/events/status published back, the
  slave's own heartbeat;
- :class:`LocalOperator`: a scripted operator
  (:mod:`haptics.scripted_operator`, a profile of :mod:`haptics.operator_profiles`) in the same process, for bench tests of
  the real-time chain (slave loop, MAVLink link, rig) without a network.

Each period the loop calls :meth:`OperatorSource.inputs` once, steps the core,
and hands every message the core produced to :meth:`OperatorSource.publish`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import TYPE_CHECKING, Any, Protocol

from teleop.protocol.messages import CollisionEvent, Feedback, Heartbeat, OperatorCommand, SafetyStatus

if TYPE_CHECKING:
    from haptics.scripted_operator import ScriptedOperator
    from teleop.link.slave import SlaveLink
    from teleop.transport_options import TransportOptions

log = logging.getLogger("teleop.slave.node")

#: what the core produces for the operator's side
SlaveMessage = Feedback | CollisionEvent | SafetyStatus


class OperatorSource(Protocol):
    """The operator's side of the slave loop."""

    #: ``"zenoh"`` or ``"local:<profile>"`` (for the report)
    name: str

    def open(self) -> str:
        """Connect (may raise :class:`~teleop.core.errors.UserError`); returns this node's id."""
        ...

    def start(self, now_s: float) -> None:
        """The loop's first period starts at ``now_s`` (the slave's monotonic clock)."""
        ...

    def inputs(self, now_s: float) -> tuple[OperatorCommand | None, Heartbeat | None]:
        """The command and heartbeat that arrived since the previous period (None: nothing new)."""
        ...

    def publish(self, msg: SlaveMessage) -> float:
        """Hand one message to the operator's side; returns its send stamp (wall clock, s)."""
        ...

    def send_heartbeat(self) -> None:
        """The slave's heartbeat (called at 100 Hz)."""
        ...

    def stats(self) -> dict[str, Any]:
        """Per-stream link statistics (empty without a link)."""
        ...

    def close(self) -> None: ...


class ZenohMaster:
    """The master over zenoh: :class:`~teleop.link.SlaveLink` as an operator source.

    Parameters
    ----------
    options
        Shared transport options (:class:`~teleop.transport_options.TransportOptions`).
    node_id
        Defaults to ``slave-<host>-<pid>``.
    """

    name = "zenoh"

    def __init__(self, options: TransportOptions, node_id: str | None = None) -> None:
        self.options = options
        self.node_id = node_id
        self.link: SlaveLink | None = None
        self._last_command: OperatorCommand | None = None
        self._last_beat: Heartbeat | None = None
        self._holder = ""

    def _open(self) -> SlaveLink:
        if self.link is None:
            raise RuntimeError("ZenohMaster: open() first")
        return self.link

    def open(self) -> str:
        from teleop.link import SlaveLink  # zenoh: only when a master is the source

        self.link = SlaveLink(self.options, self.node_id)
        return str(self.link.node_id)

    def start(self, now_s: float) -> None:
        pass

    def inputs(self, now_s: float) -> tuple[OperatorCommand | None, Heartbeat | None]:
        inputs = self._open().inputs(now_s)
        # The core takes what arrived *since the last period* (None if
        # nothing): it re-accepts a repeated message once its watchdog has
        # expired (a restarted master's sequence starts again), so handing it
        # the same stale heartbeat every period would keep it alive.
        command = inputs.command if inputs.command is not self._last_command else None
        beat = inputs.last_heartbeat if inputs.last_heartbeat is not self._last_beat else None
        if self._holder and not inputs.master_id and self._last_command is not None:
            # The holder's session is gone (killed: its TCP connection closed).
            # Nobody holds the deadman any more: say so now rather than wait
            # out the heartbeat watchdog.
            command = dataclasses.replace(self._last_command, seq=self._last_command.seq + 1, deadman=False,
                                          acknowledge=False, force_cmd_n=0.0)
            log.warning("%s: master %s gone: deadman released", self._open().node_id, self._holder)
        self._holder = inputs.master_id
        self._last_command, self._last_beat = inputs.command, inputs.last_heartbeat
        return command, beat

    def publish(self, msg: SlaveMessage) -> float:
        return float(self._open().publish(msg).t_s)

    def send_heartbeat(self) -> None:
        self._open().send_heartbeat()

    def stats(self) -> dict[str, Any]:
        return {k: v.as_dict() for k, v in self.link.stats().items()} if self.link is not None else {}

    def security_counters(self) -> dict[str, int]:
        """Forged commands/heartbeats/claims the link refused (docs/security.md)."""
        return self.link.security_counters() if self.link is not None else {}

    def close(self) -> None:
        if self.link is not None:
            self.link.close()


class LocalOperator:
    """A scripted operator in the slave's process (no network, no master).

    It sees what a master would (the newest feedback, the period's status and
    collision events) one period later, and answers with a command every
    period and a heartbeat every 10 ms, stamped on the slave's clock.

    Parameters
    ----------
    operator
        A :class:`haptics.scripted_operator.ScriptedOperator` (``observe``/``act``).
    period_s
        The control period (the operator's ``dt``).
    node_id
        The name its heartbeats carry.
    """

    def __init__(self, operator: ScriptedOperator, period_s: float, node_id: str = "local-operator") -> None:
        self.operator = operator
        self.period_s = period_s
        self.node_id = node_id
        self.name = f"local:{getattr(operator, 'name', type(operator).__name__)}"
        self._hb_every = max(1, round(0.01 / period_s))
        self._t0 = math.nan
        self._k = 0
        self._feedback: Feedback | None = None
        self._status: SafetyStatus | None = None
        self._events: list[CollisionEvent] = []

    def open(self) -> str:
        return "slave-local"

    def start(self, now_s: float) -> None:
        self._t0 = now_s

    def inputs(self, now_s: float) -> tuple[OperatorCommand | None, Heartbeat | None]:
        if math.isnan(self._t0):
            self._t0 = now_s
        t = now_s - self._t0
        # The scripted operator keeps time from the loop's start (its protocol
        # phases and reaction delay are relative); the core stamps its messages
        # on the slave's monotonic clock: shift them into the operator's frame.
        t0 = self._t0
        fb = self._feedback
        self.operator.observe(
            t,
            dataclasses.replace(fb, t_s=fb.t_s - t0) if fb is not None else None,
            dataclasses.replace(self._status, t_s=self._status.t_s - t0) if self._status is not None else None,
            tuple(dataclasses.replace(ev, t_s=ev.t_s - t0) for ev in self._events),
        )
        self._status, self._events = None, []
        a = self.operator.act(t, self.period_s)
        self._k += 1
        command = OperatorCommand(now_s, self._k, a.force_cmd_n, a.deadman, a.acknowledge)
        beat = Heartbeat(now_s, self._k // self._hb_every, self.node_id) if self._k % self._hb_every == 0 else None
        return command, beat

    def publish(self, msg: SlaveMessage) -> float:
        import time

        if isinstance(msg, Feedback):
            self._feedback = msg
        elif isinstance(msg, SafetyStatus):
            self._status = msg
        else:
            self._events.append(msg)
        return time.time()

    def send_heartbeat(self) -> None:
        pass

    def stats(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        pass
