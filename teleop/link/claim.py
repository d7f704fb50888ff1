"""The exclusive master claim: only one master commands a rig at a time.

Pure decision logic run by the slave (its zenoh queryable on
``fracture/<rig>/claim`` calls it). A master asks; the claim is granted when
the rig is free or already held by that same master (an idempotent retry),
and refused otherwise, naming the holder. The holder keeps the claim until it
releases it or its liveliness token disappears (process killed, session
closed, or frozen for longer than the zenoh lease). The slave then drops every
command that does not carry the holder's token, so a refused master can
publish but never move the rig.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

#: A granted master whose liveliness token never shows up loses the claim after this.
DEFAULT_LIVELINESS_GRACE_S = 2.0


@dataclass(frozen=True, slots=True)
class ClaimDecision:
    granted: bool
    token: int  #: the holder's token when granted, else 0
    holder: str  #: the master holding the rig after the decision ("" = free)
    reason: str


class ClaimArbiter:
    """Who holds the rig.

    Parameters
    ----------
    rig_id
        For messages only.
    liveliness_grace_s
        How long a new holder may go without a visible liveliness token.
    """

    def __init__(self, rig_id: str, liveliness_grace_s: float = DEFAULT_LIVELINESS_GRACE_S) -> None:
        if not liveliness_grace_s > 0:
            raise ValueError("liveliness_grace_s must be > 0 s")
        self.rig_id = rig_id
        self.grace_s = liveliness_grace_s
        self.holder = ""
        self.token = 0
        self._granted_at = math.nan
        self._seen_alive = False

    def request(self, master_id: str, now_s: float, new_token: int) -> ClaimDecision:
        """A master asks for the rig; ``new_token`` (non-zero) is used if it is granted afresh."""
        if not master_id:
            return ClaimDecision(False, 0, self.holder, "a claim needs a master id")
        if self.holder == master_id:
            return ClaimDecision(True, self.token, self.holder, "already held by this master")
        if self.holder:
            return ClaimDecision(
                False, 0, self.holder, f"rig {self.rig_id} is claimed by master {self.holder!r}"
            )
        if new_token == 0:
            raise ValueError("new_token must be non-zero (0 means 'no claim')")
        self.holder, self.token = master_id, new_token
        self._granted_at, self._seen_alive = now_s, False
        return ClaimDecision(True, new_token, master_id, "granted")

    def release(self, master_id: str) -> ClaimDecision:
        if self.holder and self.holder == master_id:
            self._free()
            return ClaimDecision(True, 0, "", "released")
        return ClaimDecision(False, 0, self.holder, f"{master_id!r} does not hold rig {self.rig_id}")

    def update(self, now_s: float, alive_masters: Collection[str]) -> bool:
        """Re-check the holder against the masters whose liveliness is present.

        Returns True if the claim was freed (the holder is gone).
        """
        if not self.holder:
            return False
        if self.holder in alive_masters:
            self._seen_alive = True
            return False
        if self._seen_alive or now_s - self._granted_at > self.grace_s:
            self._free()
            return True
        return False

    def accepts(self, token: int) -> bool:
        """A command with ``token`` comes from the current holder."""
        return self.token != 0 and token == self.token

    def _free(self) -> None:
        self.holder, self.token = "", 0
        self._granted_at, self._seen_alive = math.nan, False
