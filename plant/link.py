"""``PlantLink``: the slave's connection to a rig -- real or simulated -- over MAVLink 2.

It implements :class:`plant.interface.Plant`, hides the transport (UDP client,
UDP listener, serial) and knows nothing about which rig is on the other end::

    with PlantLink.open("udp:127.0.0.1:14560", key_file="rig.key", tlog="session.tlog") as rig:
        rig.send(AxisCommand(...))
        for rx in rig.poll():          # never blocks
            ...
        rig.health()                   # rates, gaps, last-seen, errors

No threads: heartbeats to the rig go out from :meth:`PlantLink.send` and
:meth:`PlantLink.poll` when due, so call one of them at least every second.
"""

from __future__ import annotations

import heapq
import os
import secrets
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from plant.dialect import (
    HEARTBEAT_PERIOD_S,
    RIG_COMPONENT_ID,
    RIG_SYSTEM_ID,
    SLAVE_COMPONENT_ID,
    SLAVE_SYSTEM_ID,
    load,
)
from plant.dialect.convert import (
    AxisConfig,
    ConversionError,
    RigStatus,
    SensorConfig,
    axis_command_msg,
    to_axis_config,
    to_axis_state,
    to_force_sample,
    to_rig_status,
    to_sensor_config,
)
from plant.endpoint import LinkStats, MavEndpoint
from plant.health import HealthMeter
from plant.interface import AxisCommand, ForceSample, LinkHealth, Received, SensorFlag
from plant.signing import TimestampReservation, load_key, timestamps_path
from plant.tlog import TlogWriter
from plant.transport import open_transport


class ForceSource(Protocol):
    """An external force sensor that replaces the rig's own force samples (e.g. :mod:`plant.netft`)."""

    def poll(self) -> list[tuple[float, ForceSample]]:
        """``(rx_s, sample)`` pairs received since the last call; never blocks."""
        ...

    @property
    def errors(self) -> int: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class StatusText:
    """A STATUSTEXT from the rig (e.g. why a command was refused)."""

    rx_s: float
    severity: int  #: MAV_SEVERITY (0 emergency .. 7 debug)
    text: str


class PlantLink:
    """The rig behind a MAVLink endpoint, as a :class:`plant.interface.Plant`.

    Parameters
    ----------
    endpoint
        An open :class:`plant.endpoint.MavEndpoint` (owned).
    force_source
        If given, force samples come from it and the rig's RIG_FORCE_SAMPLE
        messages are ignored (counted in :attr:`ignored_rig_force_samples`).
    clock
        Receive-time clock; must be the endpoint's clock.
    target_system, target_component
        The rig's address, written into every command.
    """

    def __init__(
        self,
        endpoint: MavEndpoint,
        *,
        force_source: ForceSource | None = None,
        clock: Callable[[], float] = time.monotonic,
        target_system: int = RIG_SYSTEM_ID,
        target_component: int = RIG_COMPONENT_ID,
        heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
        health_window_s: float = 1.0,
        keep_status_texts: int = 100,
    ) -> None:
        self.endpoint = endpoint
        self.force_source = force_source
        self._clock = clock
        self._target = (target_system, target_component)
        self._heartbeat_period_s = heartbeat_period_s
        self._next_heartbeat_s = -float("inf")
        self._health = HealthMeter(health_window_s)
        self._mav = load()
        self.rig_status: RigStatus | None = None
        self.sensor_config: SensorConfig | None = None
        self.axis_config: AxisConfig | None = None
        self.last_heartbeat_rx_s = float("nan")
        self.rig_system_status: int | None = None  #: MAV_STATE of the rig's last HEARTBEAT
        self.status_texts: deque[StatusText] = deque(maxlen=keep_status_texts)
        self.ignored_rig_force_samples = 0
        self._chunks: dict[tuple[int, int, int], list[bytes]] = {}
        self._closed = False
        #: this link's commander session, sent with every command (RIG_AXIS_COMMAND.session_id): random,
        #: nonzero, so the slave recognises itself in RIG_STATUS.commander_session (docs/protocol.md)
        self.session_id = secrets.randbits(32) or 1

    @classmethod
    def open(
        cls,
        url: str,
        *,
        key_file: str | os.PathLike[str] | None = None,
        tlog: str | os.PathLike[str] | None = None,
        force_source: ForceSource | None = None,
        clock: Callable[[], float] = time.monotonic,
        source_system: int = SLAVE_SYSTEM_ID,
        source_component: int = SLAVE_COMPONENT_ID,
        link_id: int = 0,
        **kwargs: Any,
    ) -> PlantLink:
        """Open a link from a URL: ``udp:HOST:PORT`` (rig there), ``udpin:HOST:PORT``, ``serial:DEV:BAUD``.

        ``key_file`` enables signing (commands signed, unsigned telemetry
        other than HEARTBEAT dropped) and keeps the slave's signing
        timestamps in ``<key_file>.slave-timestamps`` (no reuse after a
        restart); ``tlog`` records all traffic.

        Raises
        ------
        UserError
            Bad URL, port in use, missing pyserial, bad key file, unwritable tlog.
        """
        key = load_key(key_file) if key_file is not None else None
        stamps = TimestampReservation(timestamps_path(key_file, "slave")) if key_file is not None else None
        transport = open_transport(url, udp_means="udp", clock=clock)
        try:
            writer = TlogWriter(Path(tlog)) if tlog is not None else None
        except BaseException:
            transport.close()
            raise
        endpoint = MavEndpoint(
            transport,
            source_system=source_system,
            source_component=source_component,
            key=key,
            link_id=link_id,
            tlog=writer,
            clock=clock,
            timestamps=stamps,
        )
        return cls(endpoint, force_source=force_source, clock=clock, **kwargs)

    # --- Plant protocol -------------------------------------------------------

    def send(self, command: AxisCommand) -> None:
        """Send one axis command (signed if a key is configured)."""
        self._heartbeat_if_due()
        self.endpoint.send(axis_command_msg(command, *self._target, session_id=self.session_id))

    def poll(self) -> Iterator[Received]:
        """Every force sample and axis state received since the last call, oldest first."""
        self._heartbeat_if_due()
        out: list[Received] = []
        for rx_s, msg in self.endpoint.receive():
            try:
                value = self._handle(rx_s, msg)
            except ConversionError:
                self.endpoint.counters.invalid_values += 1
                continue
            if value is not None:
                out.append(value)
        if self.force_source is not None:
            external = []
            for rx_s, sample in self.force_source.poll():
                if self._health.on_force(rx_s, sample.seq):
                    sample = replace(sample, flags=sample.flags | SensorFlag.GAP_BEFORE)
                external.append(Received(rx_s, sample))
            out = list(heapq.merge(out, external, key=lambda r: r.rx_s))
        return iter(out)

    def health(self) -> LinkHealth:
        errors = self.endpoint.counters.errors
        if self.force_source is not None:
            errors += self.force_source.errors
        return self._health.snapshot(self._clock(), errors)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.force_source is not None:
            self.force_source.close()
        self.endpoint.close()

    # --- extras ---------------------------------------------------------------

    def commander(self) -> str:
        """Who commands the rig's drive, from its newest RIG_STATUS.

        ``"self"`` (this link's session), ``"other"`` (another source: the rig
        refuses this link's commands), ``"free"`` (nobody) or ``"unknown"``
        (no RIG_STATUS yet).
        """
        status = self.rig_status
        if status is None:
            return "unknown"
        if not status.commanded:
            return "free"
        return "self" if status.commander_session == self.session_id else "other"

    def stats(self) -> LinkStats:
        """Detailed traffic and error counters of the link."""
        return self.endpoint.counters.snapshot()

    def __enter__(self) -> PlantLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _heartbeat_if_due(self) -> None:
        now = self._clock()
        if now < self._next_heartbeat_s:
            return
        self._next_heartbeat_s = now + self._heartbeat_period_s
        mav = self._mav
        self.endpoint.send(
            mav.MAVLink_heartbeat_message(
                type=mav.MAV_TYPE_GCS,
                autopilot=mav.MAV_AUTOPILOT_INVALID,
                base_mode=0,
                custom_mode=0,
                system_status=mav.MAV_STATE_ACTIVE,
                mavlink_version=3,
            )
        )

    def _status_text(self, rx_s: float, msg: Any) -> None:
        """Collect STATUSTEXT, joining the 50-byte chunks of a longer text (same nonzero id)."""
        raw = msg.text.encode("utf-8", "surrogateescape") if isinstance(msg.text, str) else bytes(msg.text)
        chunk_id = int(getattr(msg, "id", 0))
        if chunk_id == 0:
            self.status_texts.append(StatusText(rx_s, int(msg.severity), raw.decode("utf-8", "replace")))
            return
        key = (msg.get_srcSystem(), msg.get_srcComponent(), chunk_id)
        parts = self._chunks.setdefault(key, [])
        parts.append(raw)
        if len(raw) < 50 or len(parts) >= 8:  # a short (NUL-terminated) chunk ends the text
            del self._chunks[key]
            text = b"".join(parts).decode("utf-8", "replace")
            self.status_texts.append(StatusText(rx_s, int(msg.severity), text))
        if len(self._chunks) > 16:  # senders that never finish their texts
            self._chunks.pop(next(iter(self._chunks)))

    def _handle(self, rx_s: float, msg: Any) -> Received | None:
        kind = msg.get_type()
        if kind == "RIG_FORCE_SAMPLE":
            if self.force_source is not None:
                self.ignored_rig_force_samples += 1
                return None
            sample = to_force_sample(msg)
            if self._health.on_force(rx_s, sample.seq):
                sample = replace(sample, flags=sample.flags | SensorFlag.GAP_BEFORE)
            return Received(rx_s, sample)
        if kind == "RIG_AXIS_STATE":
            state = to_axis_state(msg)
            self._health.on_state(rx_s)
            return Received(rx_s, state)
        if kind == "RIG_STATUS":
            self.rig_status = to_rig_status(msg)
        elif kind == "RIG_SENSOR_CONFIG":
            self.sensor_config = to_sensor_config(msg)
        elif kind == "RIG_AXIS_CONFIG":
            self.axis_config = to_axis_config(msg)
        elif kind == "STATUSTEXT":
            self._status_text(rx_s, msg)
        elif kind == "HEARTBEAT" and (msg.get_srcSystem(), msg.get_srcComponent()) == self._target:
            self.last_heartbeat_rx_s = rx_s
            self.rig_system_status = int(msg.system_status)
        return None
