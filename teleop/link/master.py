"""The master's end of the link: claim the rig, send commands and heartbeats,
receive feedback, collision events and safety status.

Handlers run on zenoh's threads as soon as a sample arrives (lower latency
than polling a channel): keep them short — typically store the value, or
start the collision cue on the device at once.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable

import zenoh

from teleop.protocol.auth import new_claim_key, tag
from teleop.link.base import ClaimRefused, LinkBase, LinkError, log, wire_clock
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

#: handler(message, rx_local_s): rx on the master's monotonic clock
Handler = Callable[[object, float], None]


class MasterLink(LinkBase):
    """A master node's zenoh link.

    Parameters
    ----------
    options
        Shared transport options.
    node_id
        Defaults to ``master-<host>-<pid>``.
    on_feedback, on_event, on_status
        Called on a zenoh thread with ``(message, rx_local_s)``.
    on_slave_presence
        Called on a zenoh thread with ``(slave_id, alive)`` on liveliness changes.
    """

    role = "master"

    def __init__(
        self,
        options: TransportOptions,
        node_id: str | None = None,
        *,
        on_feedback: Callable[[Feedback, float], None] | None = None,
        on_event: Callable[[CollisionEvent, float], None] | None = None,
        on_status: Callable[[SafetyStatus, float], None] | None = None,
        on_slave_presence: Callable[[str, bool], None] | None = None,
    ) -> None:
        super().__init__(options, node_id)
        self.token = 0
        #: this session's claim key (teleop.protocol.auth): sent once in the claim query, never published
        self._claim_key = new_claim_key()
        self._on_feedback = on_feedback
        self._on_event = on_event
        self._on_status = on_status
        self._on_presence = on_slave_presence
        self._slave_hb = HeartbeatMonitor()
        self._slaves: set[str] = set()
        self._feedback: tuple[Feedback, float] | None = None
        self._status: tuple[SafetyStatus, float] | None = None
        self._claim_seq = 0
        self._claim_stale = False
        self.reclaims = 0  #: claims renewed automatically after the slave came back
        try:
            self._publisher(OperatorCommand, self.keys.command, zenoh.Priority.REAL_TIME)
            self._publisher(Heartbeat, self.keys.heartbeat_master, zenoh.Priority.REAL_TIME)
            self._subscribe(self.keys.feedback, "feedback", Feedback, self._got_feedback)
            self._subscribe(self.keys.events, "events", CollisionEvent, self._got_event)
            self._subscribe(self.keys.status, "status", SafetyStatus, self._got_status)
            self._subscribe(self.keys.heartbeat_slave, "heartbeat_slave", Heartbeat, self._got_heartbeat)
            self._watch_liveliness("slave", self._slave_liveliness)
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot declare the master's keys on {self.keys.prefix}: {exc}") from None
        self._announce()

    # -- claim -----------------------------------------------------------
    def claim(self, timeout_s: float = 2.0) -> ClaimReply:
        """Ask the slave for exclusive command of the rig.

        Raises
        ------
        ClaimRefused
            Another master holds the rig (the message names it).
        LinkError
            No slave answered within ``timeout_s``.
        """
        if not self.token:
            self._claim_key = new_claim_key()  # a new claim: a new key (an old capture is worthless)
        reply = self._claim_query(release=False, timeout_s=timeout_s)
        if not reply.granted:
            raise ClaimRefused(f"claim of rig {self.options.rig_id} refused: {reply.reason}")
        self.token = reply.token
        return reply

    def release(self, timeout_s: float = 0.5) -> bool:
        """Give the rig back; False if no slave confirmed it.

        While claimed, a slave that leaves and comes back (restarted, or
        reconnected after the lease) is claimed again automatically.
        """
        if not self.token:
            return False
        try:
            return self._claim_query(release=True, timeout_s=timeout_s).granted
        except (LinkError, zenoh.ZError):  # no slave, or the session is already gone
            return False
        finally:
            self.token = 0

    def wait_for_slave(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until a slave's liveliness token is seen (True), the timeout passes or ``stop`` is set."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            if self.slave_present:
                return True
            time.sleep(0.005)
        return self.slave_present

    def _claim_query(self, *, release: bool, timeout_s: float) -> ClaimReply:
        self._claim_seq += 1
        req = ClaimRequest(wire_clock(), self._claim_seq, self.node_id, release)
        payload = encode(req)
        # a claim brings the key; a release only proves it holds the key
        attachment = tag(self._claim_key, payload) if release else self._claim_key
        replies = self.session.get(self.keys.claim, payload=payload, attachment=attachment, timeout=timeout_s)
        errors: list[str] = []
        for reply in replies:
            ok, err = reply.ok, reply.err
            if ok is None:
                # zenoh sets exactly one of ok/err; the guard only satisfies the stubs.
                if err is not None:
                    errors.append(err.payload.to_bytes().decode("utf-8", "replace"))
                continue
            try:
                return decode(ok.payload.to_bytes(), expected=ClaimReply)
            except WireError as exc:
                errors.append(str(exc))
        detail = f" ({'; '.join(errors)})" if errors else ""
        raise LinkError(
            f"no slave answered on {self.keys.claim} within {timeout_s:g} s{detail}: "
            "is the slave running with the same --rig-id and reachable endpoints?"
        )

    # -- sending ---------------------------------------------------------
    def _attachment(self, message: object, payload: bytes) -> bytes | None:
        # commands and heartbeats of a claim are tagged with its key: only
        # this session can make a tag the slave accepts
        if self.token and isinstance(message, (OperatorCommand, Heartbeat)):
            return tag(self._claim_key, payload)
        return None

    def send_command(self, force_cmd_n: float, deadman: bool, acknowledge: bool = False) -> OperatorCommand:
        """Publish the operator's command, carrying the claim token."""
        if not math.isfinite(force_cmd_n):
            raise ValueError(f"force_cmd_n is {force_cmd_n!r}, not a finite force in N")
        return self.publish(
            OperatorCommand(0.0, 0, force_cmd_n, deadman, acknowledge, self.token)
        )

    def send(self, command: OperatorCommand) -> OperatorCommand:
        """Publish a command built elsewhere (e.g. the renderer's), with this claim's token."""
        if command.token != self.token:
            command = dataclasses.replace(command, token=self.token)
        return self.publish(command)

    # -- receiving -------------------------------------------------------
    @property
    def slave_present(self) -> bool:
        """A slave's liveliness token is present (lost within ms if it is killed)."""
        with self._lock:
            return bool(self._slaves)

    def slave_heartbeat(self) -> HeartbeatView:
        with self._lock:
            return self._slave_hb.view

    def latest_feedback(self) -> tuple[Feedback, float] | None:
        """The newest feedback and its local receive time."""
        with self._lock:
            return self._feedback

    def latest_status(self) -> tuple[SafetyStatus, float] | None:
        with self._lock:
            return self._status

    def _got_feedback(self, msg: Feedback, rx_local: float, rx_wire: float) -> None:
        if self._observe("feedback", msg, rx_wire):
            with self._lock:
                self._feedback = (msg, rx_local)
            if self._on_feedback is not None:
                self._on_feedback(msg, rx_local)

    def _got_event(self, msg: CollisionEvent, rx_local: float, rx_wire: float) -> None:
        # Events go to the handler first: the cue is the latency that matters.
        if self._on_event is not None:
            self._on_event(msg, rx_local)
        self._observe("events", msg, rx_wire)

    def _got_status(self, msg: SafetyStatus, rx_local: float, rx_wire: float) -> None:
        if self._observe("status", msg, rx_wire):
            with self._lock:
                self._status = (msg, rx_local)
            if self._on_status is not None:
                self._on_status(msg, rx_local)

    def _got_heartbeat(self, msg: Heartbeat, rx_local: float, rx_wire: float) -> None:
        self._observe("heartbeat_slave", msg, rx_wire)
        with self._lock:
            self._slave_hb.observe(msg, rx_local)

    def _slave_liveliness(self, node: str, alive: bool) -> None:
        with self._lock:
            (self._slaves.add if alive else self._slaves.discard)(node)
            if not alive and self.token:
                self._claim_stale = True  # a restarted slave will not know our token
            reclaim = alive and self._claim_stale and self.token != 0 and not self._closed
            if reclaim:
                self._claim_stale = False
        if not alive:
            log.warning("%s: slave %s left", self.node_id, node)
        if reclaim:
            # Not on zenoh's callback thread: the query waits for the reply.
            threading.Thread(target=self._reclaim, name="reclaim", daemon=True).start()
        if self._on_presence is not None:
            self._on_presence(node, alive)

    def _reclaim(self, attempts: int = 5) -> None:
        # A few tries: a slave on the far side of a router may answer its
        # claim queryable a moment after its liveliness token arrives.
        for attempt in range(1, attempts + 1):
            try:
                reply = self.claim(timeout_s=1.0)
            except ClaimRefused as exc:
                log.error("%s: slave back but the claim was refused: %s", self.node_id, exc)
                return
            except LinkError as exc:
                if attempt == attempts or self._closed or not self.slave_present:
                    log.error("%s: slave back but the claim failed: %s", self.node_id, exc)
                    return
                continue
            self.reclaims += 1
            log.warning("%s: slave back; claim renewed (%s)", self.node_id, reply.reason)
            return

    def close(self) -> None:
        if not self._closed and self.token:
            self.release()
        super().close()
