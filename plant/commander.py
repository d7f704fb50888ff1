"""One commander per rig: which source may command the drive (docs/protocol.md, "One commander").

A pure table, no I/O (h11 style): the rig (``sim_plant.server``, and the
firmware of a real drive) asks :meth:`CommanderGate.admits` for every axis
command before executing it and tells :meth:`CommanderGate.executed` what
the drive did with it. The rule:

- the drive is **free** until a source's command *enables* it (any mode but
  DISABLED) and the drive executes it: that source is the **commander**;
- while there is a commander, commands of every other source — DISABLED
  included, so a second slave idling in DISABLED cannot switch off the drive
  under the first — are refused and counted (``refused_busy``);
- the commander keeps the drive until it sends DISABLED (executed) or sends
  nothing for its **lease** (``lease_s``); then the drive is free again.

The lease is separate from, and longer than, the drive's command timeout
(``command_timeout_s``, 100 ms on the simulated rig). A commander silent for
the command timeout is *stalled*: the drive decelerates and holds on its own
timeout, but the drive stays the stalled commander's until the lease runs
out, and its next command is executed again. Without the lease a slave that
stalled 100 ms on a loaded host lost its rig to any slave started at that
moment, which then drove the axis (issue 10, docs/safety.md "Commander
lease"). A peer that finds a stalled commander waits for the lease
(:func:`lease_wait_s`); one that finds a live commander is refused at once.

A source is its transport address, its MAVLink system/component id and the
``session_id`` it sends with each command (random per slave process), so two
slaves on one host, or one restarted on the port of a dead one, are different
sources.

Times are the rig's clock (seconds), the clock of the drive's command timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DEFAULT_LEASE_S", "CommanderGate", "Source", "lease_or_timeout", "lease_wait_s"]

#: the simulated rig's commander lease: 15 command timeouts. Long enough that a slave stalled by a
#: loaded host (stalls of 0.1–0.5 s were measured under load) keeps its rig; short enough that
#: the next slave after a crash waits only briefly.
DEFAULT_LEASE_S = 1.5


@dataclass(frozen=True, slots=True)
class Source:
    """Who sent a command."""

    address: object  #: the transport's token of the sender, e.g. ("127.0.0.1", 40211); None on a point-to-point link
    system: int
    component: int
    session: int = 0

    def describe(self) -> str:
        where = f"{self.address[0]}:{self.address[1]}" if isinstance(self.address, tuple) else "link"
        session = f" session {self.session:08x}" if self.session else ""
        return f"{where} (system {self.system}/{self.component}{session})"


def _check_duration(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} = {value!r} s: must be a positive number")


class CommanderGate:
    """The single-commander rule as a table of (commander, source, mode, silence) -> decision.

    Parameters
    ----------
    command_timeout_s
        The drive's command timeout: a commander silent this long is *stalled*
        (the drive decelerates and holds on its own) but keeps the drive.
    lease_s
        A commander silent this long (rig clock) loses the drive. At least
        ``command_timeout_s``; ``None``: equal to it (the rule before the
        lease, dialect version 1).
    """

    def __init__(self, command_timeout_s: float, lease_s: float | None = None) -> None:
        _check_duration("command_timeout_s", command_timeout_s)
        lease_s = command_timeout_s if lease_s is None else lease_s
        _check_duration("lease_s", lease_s)
        if lease_s < command_timeout_s:
            raise ValueError(f"lease_s = {lease_s!r} s: must be >= the command timeout ({command_timeout_s!r} s), "
                             "or a stalled commander loses the drive while the drive still runs its last command")
        self.command_timeout_s = command_timeout_s
        self.lease_s = lease_s
        self.commander: Source | None = None
        self.since_s = math.nan  #: when the commander took the drive
        self._last_s = -math.inf
        self.refused_busy = 0
        self.changes = 0  #: times the commander changed (taken, released, lease ran out)
        self.stalls_kept = 0  #: times a stalled commander (silent > command timeout) came back within its lease

    def idle_s(self, t_s: float) -> float:
        """How long the commander has been silent (0 when the drive is free)."""
        return max(0.0, t_s - self._last_s) if self.commander is not None else 0.0

    def stalled(self, t_s: float) -> bool:
        """A commander silent longer than the command timeout (its lease still running)."""
        return self.commander is not None and self.idle_s(t_s) > self.command_timeout_s

    def expire(self, t_s: float) -> bool:
        """Free the drive if its commander has been silent for the lease; True if it was freed now."""
        if self.commander is not None and t_s - self._last_s > self.lease_s:
            self._set(None, t_s)
            return True
        return False

    def admits(self, source: Source, t_s: float) -> bool:
        """May the drive execute this source's command? Counts a refusal as busy."""
        self.expire(t_s)
        if self.commander is None or self.commander == source:
            return True
        self.refused_busy += 1
        return False

    def executed(self, source: Source, enables: bool, t_s: float) -> None:
        """The drive executed an admitted command; ``enables``: its mode was not DISABLED."""
        if self.commander is None:
            if enables:
                self._set(source, t_s)
        elif self.commander == source and not enables:
            self._set(None, t_s)
        self._heard(source, t_s)

    def heard(self, source: Source, t_s: float) -> None:
        """The commander sent a command the drive did not execute (outside its limits): still its own."""
        self._heard(source, t_s)

    def _heard(self, source: Source, t_s: float) -> None:
        if self.commander == source:
            if t_s - self._last_s > self.command_timeout_s:
                self.stalls_kept += 1
            self._last_s = t_s

    def _set(self, source: Source | None, t_s: float) -> None:
        self.commander = source
        self.since_s = t_s if source is not None else math.nan
        self._last_s = t_s
        self.changes += 1


def lease_or_timeout(lease_s: float, command_timeout_s: float) -> float:
    """The lease a rig applies: its reported lease, or its command timeout if it reports none (0).

    A rig of dialect version 1 has no ``RIG_AXIS_CONFIG.commander_lease_ms``
    (reads as 0): its drive frees a commander after the command timeout.
    """
    return lease_s if lease_s > 0.0 else command_timeout_s


def lease_wait_s(idle_s: float, command_timeout_s: float, lease_s: float) -> float | None:
    """A peer's view of a drive another source commands: how long until its lease runs out.

    ``None``: the commander is live (silent for less than the command
    timeout) and keeps the drive — the rig is busy. Otherwise the commander
    is stalled, and the drive is free once its lease has run out (0 or more
    seconds from now, ignoring the age of the report); the stalled commander
    may come back before then and keep it. A silence of exactly the timeout
    counts as stalled: the rig reports the stall the moment it begins, with
    ``commander_idle_ms`` rounded to the timeout's milliseconds.
    """
    lease = lease_or_timeout(lease_s, command_timeout_s)
    if idle_s < command_timeout_s:
        return None
    return max(0.0, lease - idle_s)
