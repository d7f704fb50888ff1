"""A passive observer of a running rig, and the one-line status every node prints.

:class:`RigStatus` is a pure accumulator (no clock, no I/O): fed the slave's
feedback, safety status and collision events, it knows the state, the force,
the distance the axis travelled and why the rig holds, and renders the status
line ``demo``, ``master`` and ``observe`` print once a second.

:class:`Observer` joins a rig's zenoh network *passively*: it subscribes to
``fracture/<rig>/feedback``, ``status``, ``events`` and ``command`` and never
publishes, declares no liveliness token and claims nothing, so the master and
the slave cannot tell it is there (a supervisor watching from another
machine). What it hears goes to a :class:`~teleop.telemetry.Telemetry` (live
view, MCAP) and to its :class:`RigStatus`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from teleop.protocol.messages import CollisionEvent, Feedback, OperatorCommand, SafetyState, SafetyStatus

log = logging.getLogger("teleop.observer")


@dataclass(slots=True)
class RigStatus:
    """What a status line says, accumulated from the slave's messages (pure: times are the messages')."""

    state: SafetyState | None = None
    force_n: float = math.nan
    pos_m: float = math.nan
    travelled_m: float = 0.0  #: sum of |position change| between feedback messages
    faults: tuple[str, ...] = ()
    cause: str = ""  #: why HOLD/FAULT: the fault(s) that put it there (SafetyStatus.cause), kept while in it
    detail: str = ""  #: the status's detail (e.g. how old the heartbeat is)
    clears: str = ""  #: what clears it, for a person
    collisions: int = 0
    feedback_count: int = 0
    last_t_s: float = math.nan

    def on_feedback(self, fb: Feedback) -> None:
        if math.isfinite(fb.pos_m):
            if math.isfinite(self.pos_m):
                self.travelled_m += abs(fb.pos_m - self.pos_m)
            self.pos_m = fb.pos_m
        self.force_n = fb.force_n
        self.state = fb.state
        self.feedback_count += 1
        self.last_t_s = fb.t_s

    def on_status(self, st: SafetyStatus) -> None:
        self.state = st.state
        self.faults = st.faults
        self.cause = st.cause
        self.detail = st.detail
        self.clears = st.clears
        self.last_t_s = st.t_s

    def on_event(self, ev: CollisionEvent) -> None:
        self.collisions += 1

    def line(self, elapsed_s: float, who: str = "rig") -> str:
        """``rig t=  3.0s COLLISION_CLAMPED force -1.234 N travelled 4.12 mm collisions 1``, and why it holds."""
        state = self.state.name if self.state is not None else "waiting"
        force = f"{self.force_n:+.3f} N" if math.isfinite(self.force_n) else "— N"
        text = (f"{who} t={elapsed_s:6.1f}s {state:<17} force {force} travelled {self.travelled_m * 1e3:6.2f} mm"
                f" collisions {self.collisions}")
        if self.state in (SafetyState.HOLD, SafetyState.FAULT):
            # the cause stays while the state does; the faults are those active now (a cleared
            # heartbeat loss still holds until the deadman is pressed again)
            why = self.cause or ", ".join(self.faults) or "no cause reported"
            text += f" | {self.state.name.lower()} because {why}"
            if self.detail and self.detail != why:
                text += f": {self.detail}"
            if self.cause:
                now = [f for f in self.faults if f not in self.cause.split(", ")]
                if not self.faults:
                    text += " (cleared)"
                elif now:
                    text += f" (active now: {', '.join(self.faults)})"
            if self.clears:
                text += f"; {self.clears}"
        return text


class Observer:
    """Subscribe to one rig over zenoh and feed a :class:`RigStatus` (and a telemetry hub, if given).

    Parameters
    ----------
    options
        Where the rig's zenoh network is (``--connect``, ``--rig-id``, …).
    telemetry
        A :class:`~teleop.telemetry.Telemetry` over
        :data:`~teleop.telemetry.channels.OBSERVER_CHANNELS`, or None.
    """

    def __init__(self, options: Any, telemetry: Any = None) -> None:
        from teleop.protocol.keys import RigKeys
        from teleop.protocol.stats import StreamStats

        self.options = options
        self.keys = RigKeys(options.rig_id)
        self.telemetry = telemetry
        self.status = RigStatus()
        self._lock = threading.Lock()
        self._stats: dict[str, StreamStats] = {n: StreamStats() for n in ("feedback", "status", "events", "command")}
        self.decode_errors = 0
        self._session: Any = None
        self._subs: list[Any] = []

    def open(self) -> Observer:
        from teleop.link.config import open_session
        from teleop.protocol.messages import WireError, decode
        from teleop.telemetry import channels as tc

        self._session = open_session(self.options)
        channel = {"feedback": tc.FEEDBACK, "status": tc.SAFETY, "events": tc.COLLISION, "command": tc.OPERATOR_COMMAND}
        classes = {"feedback": Feedback, "status": SafetyStatus, "events": CollisionEvent, "command": OperatorCommand}
        keys = {"feedback": self.keys.feedback, "status": self.keys.status, "events": self.keys.events,
                "command": self.keys.command}
        for name, key in keys.items():
            def on_sample(sample: Any, name: str = name) -> None:
                rx = time.time()
                try:
                    msg: Any = decode(sample.payload.to_bytes(), expected=classes[name])
                except WireError:
                    with self._lock:
                        self.decode_errors += 1
                    return
                try:
                    self._handle(name, msg, rx, channel[name])
                except Exception:  # noqa: BLE001 - never let a bug kill zenoh's callback thread
                    log.exception("observer: handling %s failed", name)

            self._subs.append(self._session.declare_subscriber(key, on_sample))
        if self.telemetry is not None:
            self.telemetry.every(1.0, self._latency)
        return self

    def _handle(self, name: str, msg: Any, rx_wire: float, channel: Any) -> None:
        from teleop.telemetry import channels as tc

        new: set[str] = set()
        gone: set[str] = set()
        with self._lock:
            self._stats[name].observe(msg.t_s, rx_wire, msg.seq)
            before = (self.status.state, self.status.faults)
            if isinstance(msg, Feedback):
                self.status.on_feedback(msg)
            elif isinstance(msg, SafetyStatus):
                self.status.on_status(msg)
                gone = set(before[1]) - set(msg.faults)
                new = set(msg.faults) - set(before[1])
            elif isinstance(msg, CollisionEvent):
                self.status.on_event(msg)
        tm = self.telemetry
        if tm is not None:
            now = time.monotonic()
            tm.emit(channel, msg, now)
            if isinstance(msg, SafetyStatus):
                for f in sorted(new):
                    tm.emit(tc.FAULTS, tc.FaultChange(msg.t_s, f, True), now)
                for f in sorted(gone):
                    tm.emit(tc.FAULTS, tc.FaultChange(msg.t_s, f, False), now)

    def _latency(self) -> list[tuple[Any, Any]]:
        from teleop.telemetry import channels as tc

        now = time.monotonic()
        with self._lock:
            return [(tc.LINK_LATENCY, tc.LinkLatency(now, name, s.summary())) for name, s in self._stats.items()
                    if s.summary().received]

    def line(self, elapsed_s: float, who: str = "rig") -> str:
        with self._lock:
            return self.status.line(elapsed_s, who)

    def stats(self) -> dict[str, dict[str, float | int]]:
        with self._lock:
            return {name: s.summary().as_dict() for name, s in self._stats.items()}

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session is going anyway
                pass
        self._subs.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> Observer:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()
