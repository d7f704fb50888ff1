"""The slave's end of the link: commands and heartbeats in, feedback out, the claim.

The slave's control loop reads :meth:`SlaveLink.inputs` once per period (a
snapshot, never blocking) and hands it to the slave core, whose watchdog turns
a heartbeat older than 50 ms into HOLD. Commands and heartbeats count only
when they come from the master *session* holding the claim: they must carry
the claim's token and a valid tag under the holder's claim key
(:mod:`teleop.protocol.auth`); anything else is dropped and counted
(:meth:`SlaveLink.security_counters`). Every new claim restarts the sequence
state of the command and heartbeat streams.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from teleop.protocol.auth import verify
from teleop.link.base import LinkBase, LinkError, local_clock, log, wire_clock
from teleop.protocol.claim import ClaimArbiter, ClaimDecision
from teleop.protocol.heartbeat import HeartbeatMonitor, HeartbeatView
from teleop.protocol.messages import (
    ClaimReply,
    ClaimRequest,
    CollisionEvent,
    Feedback,
    Heartbeat,
    OperatorCommand,
    SafetyStatus,
    WireError,
    decode,
    encode,
)
from teleop.transport_options import TransportOptions


@dataclass(frozen=True, slots=True)
class MasterInputs:
    """What the slave knows about its master at one instant (local monotonic clock)."""

    master_id: str  #: the claim holder, "" when the rig is free
    command: OperatorCommand | None  #: the holder's latest command, None since the claim
    command_rx_s: float  #: NaN without a command
    heartbeat: HeartbeatView
    master_alive: bool  #: the holder's liveliness token is present
    last_heartbeat: Heartbeat | None = None  #: the holder's newest heartbeat (for the slave core)

    def heartbeat_age_s(self, now_s: float) -> float:
        return self.heartbeat.age_s(now_s)


class SlaveLink(LinkBase):
    """A slave node's zenoh link.

    Parameters
    ----------
    options
        Shared transport options.
    node_id
        Defaults to ``slave-<host>-<pid>``.
    on_claim
        Called (zenoh thread) with every claim decision.
    on_master_lost
        Called (zenoh thread) with the holder's id when its liveliness goes.
    """

    role = "slave"

    def __init__(
        self,
        options: TransportOptions,
        node_id: str | None = None,
        *,
        on_claim: Callable[[ClaimDecision], None] | None = None,
        on_master_lost: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__(options, node_id)
        self._arbiter = ClaimArbiter(options.rig_id)
        self._heartbeat = HeartbeatMonitor()
        self._command: OperatorCommand | None = None
        self._command_rx = math.nan
        self._last_beat: Heartbeat | None = None
        self._alive_masters: set[str] = set()
        self._on_claim = on_claim
        self._on_master_lost = on_master_lost
        self.claim_replies = 0
        #: well-formed messages refused because they were not from the holder's session
        self._forged = {"command": 0, "heartbeat_master": 0}
        try:
            self._publisher(Feedback, self.keys.feedback, zenoh.Priority.DATA_HIGH)
            self._publisher(CollisionEvent, self.keys.events, zenoh.Priority.REAL_TIME)
            self._publisher(SafetyStatus, self.keys.status, zenoh.Priority.INTERACTIVE_HIGH)
            self._publisher(Heartbeat, self.keys.heartbeat_slave, zenoh.Priority.REAL_TIME)
            self._subscribe(self.keys.command, "command", OperatorCommand, self._on_command, authenticated=True)
            self._subscribe(
                self.keys.heartbeat_master, "heartbeat_master", Heartbeat, self._on_heartbeat, authenticated=True
            )
            self._watch_liveliness("master", self._on_master_liveliness)
            self._declared.append(self.session.declare_queryable(self.keys.claim, self._on_claim_query))
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot declare the slave's keys on {self.keys.prefix}: {exc}") from None
        self._announce()

    # -- inputs ----------------------------------------------------------
    def inputs(self, now_s: float | None = None) -> MasterInputs:
        """A consistent snapshot for one control period (``now_s``: local monotonic clock)."""
        now = local_clock() if now_s is None else now_s
        with self._lock:
            if self._arbiter.update(now, self._alive_masters):
                self._clear_master()
            holder = self._arbiter.holder
            return MasterInputs(
                master_id=holder,
                command=self._command,
                command_rx_s=self._command_rx,
                heartbeat=self._heartbeat.view,
                master_alive=bool(holder) and holder in self._alive_masters,
                last_heartbeat=self._last_beat,
            )

    @property
    def holder(self) -> str:
        with self._lock:
            return self._arbiter.holder

    def security_counters(self) -> dict[str, int]:
        """What the claim binding refused since start (docs/security.md).

        ``commands_forged`` / ``heartbeats_forged``: carried the holder's
        token or id but no valid tag of its session (sniffed and re-sent, or
        replayed across claims); ``claims_forged``: claim or release requests
        naming the holder without its key; ``claims_granted``: fresh claims.
        """
        with self._lock:
            return {
                "commands_forged": self._forged["command"],
                "heartbeats_forged": self._forged["heartbeat_master"],
                "claims_forged": self._arbiter.forged,
                "claims_granted": self._arbiter.claims,
            }

    def _from_holder(self, name: str, claimed: bool, payload: bytes, attachment: bytes | None) -> bool:
        """Under the lock: ``claimed`` (token / id of the holder) and tagged with its key."""
        if not claimed:
            return False
        if verify(self._arbiter.key, payload, attachment):
            return True
        self._forged[name] += 1
        return False

    def _on_command(
        self, cmd: OperatorCommand, rx_local: float, rx_wire: float, payload: bytes, attachment: bytes | None
    ) -> None:
        with self._lock:
            accepted = self._from_holder("command", self._arbiter.accepts(cmd.token), payload, attachment)
        if not accepted:
            self._reject("command")
            return
        if self._observe("command", cmd, rx_wire):
            with self._lock:
                if self._arbiter.accepts(cmd.token):
                    self._command, self._command_rx = cmd, rx_local

    def _on_heartbeat(
        self, beat: Heartbeat, rx_local: float, rx_wire: float, payload: bytes, attachment: bytes | None
    ) -> None:
        with self._lock:
            named = bool(self._arbiter.holder) and beat.node_id == self._arbiter.holder
            from_holder = self._from_holder("heartbeat_master", named, payload, attachment)
        if not from_holder:
            self._reject("heartbeat_master")
            return
        if not self._observe("heartbeat_master", beat, rx_wire):
            return  # a replay of an earlier beat of this claim refreshes nothing
        with self._lock:
            if beat.node_id == self._arbiter.holder and self._heartbeat.observe(beat, rx_local):
                self._last_beat = beat
                self._arbiter.heard(rx_local)

    def _on_master_liveliness(self, node: str, alive: bool) -> None:
        lost = ""
        with self._lock:
            if alive:
                self._alive_masters.add(node)
            else:
                self._alive_masters.discard(node)
            if self._arbiter.update(local_clock(), self._alive_masters):
                lost = node
                self._clear_master()
        if lost:
            log.warning("%s: master %s left; the rig is free", self.node_id, lost)
            if self._on_master_lost is not None:
                self._on_master_lost(lost)

    def _clear_master(self, *, new_claim: bool = False) -> None:
        # The last heartbeat stays visible (its age keeps growing for the
        # watchdog) until a new claim starts a new sequence.
        if new_claim:
            self._heartbeat.reset()
            self._last_beat = None
            for name in ("command", "heartbeat_master"):
                self._stream(name).restart()
        self._command, self._command_rx = None, math.nan

    def _on_claim_query(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            raw = payload.to_bytes() if payload is not None else b""
            req = decode(raw, expected=ClaimRequest)
        except WireError as exc:
            self._reject("claim")
            query.reply_err(f"bad claim request: {exc}".encode())
            return
        attached = query.attachment
        attachment = attached.to_bytes() if attached is not None else None
        with self._lock:
            if req.release:
                # a release carries the tag of the holder's key, never the key itself
                decision = self._arbiter.release(req.master_id, verify(self._arbiter.key, raw, attachment))
                if decision.granted:
                    self._clear_master()
            else:
                # a claim carries the master session's fresh claim key as its attachment
                claims = self._arbiter.claims
                decision = self._arbiter.request(
                    req.master_id, local_clock(), secrets.randbits(63) or 1, attachment or b""
                )
                if self._arbiter.claims != claims:
                    self._clear_master(new_claim=True)
            self.claim_replies += 1
            seq = self.claim_replies
        reply = ClaimReply(wire_clock(), seq, decision.granted, decision.token, decision.holder, decision.reason)
        query.reply(query.key_expr, encode(reply))
        log.info("%s: claim by %s: %s", self.node_id, req.master_id, decision.reason)
        if self._on_claim is not None:
            try:
                self._on_claim(decision)
            except Exception:
                self.callback_errors += 1
                log.exception("%s: on_claim failed", self.node_id)
