"""The exclusive master claim: only one master commands a rig at a time.

Pure decision logic run by the slave (its zenoh queryable on
``fracture/<rig>/claim`` calls it). A master asks; the claim is granted when
the rig is free or already held by that same master *session* (an idempotent
retry: same master id and the same claim key, see :mod:`teleop.protocol.auth`),
and refused otherwise, naming the holder. A request that names the holder
but brings another key (a forged claim with an id read from a heartbeat) is
refused, and so is a release without the holder's key. The holder keeps the
claim until it releases it or its liveliness token disappears (process
killed, session closed, or frozen for longer than the zenoh lease). The slave
then drops every command that does not carry the holder's token *and* a
valid tag under the holder's key, so a refused master -- or anyone who read
the token off the wire -- can publish but never move the rig.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

from teleop.protocol.auth import same_key

#: A granted master whose liveliness token never shows up loses the claim after this.
DEFAULT_LIVELINESS_GRACE_S = 2.0
#: A holder that sends no authenticated heartbeat for this long loses the claim, even if
#: a liveliness token with its id is still present (anyone may declare one without --keys).
DEFAULT_SILENCE_S = 2.0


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

    def __init__(
        self,
        rig_id: str,
        liveliness_grace_s: float = DEFAULT_LIVELINESS_GRACE_S,
        silence_s: float = DEFAULT_SILENCE_S,
    ) -> None:
        if not liveliness_grace_s > 0:
            raise ValueError("liveliness_grace_s must be > 0 s")
        if not silence_s > 0:
            raise ValueError("silence_s must be > 0 s")
        self.rig_id = rig_id
        self.grace_s = liveliness_grace_s
        self.silence_s = silence_s
        self._heard_s = math.nan
        self.holder = ""
        self.token = 0
        self.key = b""  #: the holder's claim key (b"" when free)
        self.claims = 0  #: claims granted afresh (each starts new sequence state)
        self.forged = 0  #: claim/release requests naming the holder without its key
        self._granted_at = math.nan
        self._seen_alive = False

    def request(self, master_id: str, now_s: float, new_token: int, key: bytes = b"") -> ClaimDecision:
        """A master session asks for the rig with its claim ``key``.

        ``new_token`` (non-zero) is used if the claim is granted afresh.
        """
        if not master_id:
            return ClaimDecision(False, 0, self.holder, "a claim needs a master id")
        if not key:
            return ClaimDecision(False, 0, self.holder, "a claim needs a claim key (update the master)")
        if self.holder == master_id:
            if same_key(self.key, key):
                return ClaimDecision(True, self.token, self.holder, "already held by this master")
            self.forged += 1
            return ClaimDecision(
                False, 0, self.holder, f"rig {self.rig_id} is claimed by another session of master {master_id!r}"
            )
        if self.holder:
            return ClaimDecision(
                False, 0, self.holder, f"rig {self.rig_id} is claimed by master {self.holder!r}"
            )
        if new_token == 0:
            raise ValueError("new_token must be non-zero (0 means 'no claim')")
        self.holder, self.token, self.key = master_id, new_token, bytes(key)
        self.claims += 1
        self._granted_at, self._seen_alive, self._heard_s = now_s, False, now_s
        return ClaimDecision(True, new_token, master_id, "granted")

    def release(self, master_id: str, authentic: bool = True) -> ClaimDecision:
        """The holder gives the rig back; ``authentic``: the request carried a valid tag under its key."""
        if self.holder and self.holder == master_id:
            if not authentic:
                self.forged += 1
                return ClaimDecision(False, 0, self.holder, f"release of rig {self.rig_id} not signed by the holder")
            self._free()
            return ClaimDecision(True, 0, "", "released")
        return ClaimDecision(False, 0, self.holder, f"{master_id!r} does not hold rig {self.rig_id}")

    def update(self, now_s: float, alive_masters: Collection[str]) -> bool:
        """Re-check the holder against the masters whose liveliness is present.

        Returns True if the claim was freed (the holder is gone).
        """
        if not self.holder:
            return False
        if now_s - self._heard_s > self.silence_s:
            self._free()
            return True
        if self.holder in alive_masters:
            self._seen_alive = True
            return False
        if self._seen_alive or now_s - self._granted_at > self.grace_s:
            self._free()
            return True
        return False

    def heard(self, now_s: float) -> None:
        """The holder sent an authenticated heartbeat at ``now_s``."""
        if self.holder:
            self._heard_s = max(self._heard_s, now_s)

    def accepts(self, token: int) -> bool:
        """A command with ``token`` comes from the current holder."""
        return self.token != 0 and token == self.token

    def _free(self) -> None:
        self.holder, self.token, self.key = "", 0, b""
        self._granted_at, self._seen_alive, self._heard_s = math.nan, False, math.nan
