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
  nothing for ``timeout_s`` (the drive's command timeout: the drive is then
  decelerating and holding on its own); then the drive is free again.

A source is its transport address, its MAVLink system/component id and the
``session_id`` it sends with each command (random per slave process), so two
slaves on one host, or one restarted on the port of a dead one, are different
sources.

Times are the rig's clock (seconds), the clock of the drive's command timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CommanderGate", "Source"]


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


class CommanderGate:
    """The single-commander rule as a table of (commander, source, mode) -> decision.

    Parameters
    ----------
    timeout_s
        A commander silent this long (rig clock) loses the drive: the drive's
        command timeout.
    """

    def __init__(self, timeout_s: float) -> None:
        if not (timeout_s > 0.0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s = {timeout_s!r} s: must be a positive number")
        self.timeout_s = timeout_s
        self.commander: Source | None = None
        self.since_s = math.nan  #: when the commander took the drive
        self._last_s = -math.inf
        self.refused_busy = 0
        self.changes = 0  #: times the commander changed (taken, released, timed out)

    def expire(self, t_s: float) -> bool:
        """Free the drive if its commander has been silent for the timeout; True if it was freed now."""
        if self.commander is not None and t_s - self._last_s > self.timeout_s:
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
        if self.commander == source:
            self._last_s = t_s

    def heard(self, source: Source, t_s: float) -> None:
        """The commander sent a command the drive did not execute (outside its limits): still its own."""
        if self.commander == source:
            self._last_s = t_s

    def _set(self, source: Source | None, t_s: float) -> None:
        self.commander = source
        self.since_s = t_s if source is not None else math.nan
        self._last_s = t_s
        self.changes += 1
