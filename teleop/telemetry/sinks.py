"""Thin :class:`~teleop.telemetry.hub.ChannelSink` adapters over foxglove-sdk: a live WebSocket server, an MCAP file.

Both use the SDK's own writer (the Rust core of ``foxglove-sdk``): the server
speaks the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the
same frames as ``foxglove.websocket.v1``) and keeps its own per-client queues,
so a slow or stalled client loses messages, never stalls the node; the MCAP
writer compresses in chunks and is flushed once a second by the hub.

Channels carry JSON messages with JSON schemas (``jsonschema`` encoding),
derived in :mod:`teleop.telemetry.channels`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from teleop.core.errors import UserError
from teleop.telemetry.channels import TELEMETRY_VERSION, ChannelSpec

#: MCAP chunk size: compressing one costs well under a millisecond (see McapFileSink)
CHUNK_SIZE_BYTES = 128 * 1024

_HOST_PORT = re.compile(r"^(?P<host>\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")


def parse_host_port(text: str, flag: str = "--foxglove") -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8765`` for IPv6; port 0 = any free port) -> ``(host, port)``.

    Raises
    ------
    UserError
        Not ``HOST:PORT`` or a port outside 0..65535.
    """
    m = _HOST_PORT.match(text.strip())
    if m is None:
        raise UserError(f"{flag} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8765")
    port = int(m["port"])
    if port > 65535:
        raise UserError(f"{flag} {text!r}: port {port} is not 0..65535")
    return m["host"].strip("[]"), port


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError:  # pragma: no cover - a base dependency; a broken install says so
        raise UserError("the live view and MCAP recording need the foxglove-sdk package: "
                        "python -m pip install foxglove-sdk") from None
    return foxglove


def _schema(fox: Any, spec: ChannelSpec) -> Any:
    return fox.Schema(name=spec.schema_name, encoding="jsonschema", data=spec.schema_bytes)


class _FoxgloveChannels:
    """foxglove-sdk channels of one context, opened once per :class:`ChannelSpec` (shared by both sinks)."""

    _fox: Any
    _context: Any
    _channels: dict[int, Any]
    #: a live view skips channels that only a recording carries (e.g. raw MAVLink frames)
    _live_only: bool = False

    def advertise(self, channels: Sequence[ChannelSpec]) -> None:
        for spec in channels:
            if (spec.live or not self._live_only) and id(spec) not in self._channels:
                self._channels[id(spec)] = self._fox.Channel(
                    spec.topic, schema=_schema(self._fox, spec), message_encoding="json", context=self._context,
                    metadata={"telemetry_version": str(TELEMETRY_VERSION)},
                )

    def write(self, channel: ChannelSpec, payload: bytes, log_time_ns: int) -> None:
        ch = self._channels.get(id(channel))
        if ch is not None:
            ch.log(payload, log_time=log_time_ns)


class FoxgloveServerSink(_FoxgloveChannels):
    """A Foxglove WebSocket server carrying the live channels (``ChannelSpec.live``).

    Parameters
    ----------
    host, port
        Where to listen (port 0: a free port; read :attr:`port`).
    name
        The server name the Foxglove app shows.
    channels
        The node's channels, opened before the server listens. Pass them all here: a channel
        advertised later (:meth:`advertise`) may be lost to a client that connects meanwhile.
    """

    _live_only = True

    def write(self, channel: ChannelSpec, payload: bytes, log_time_ns: int) -> None:
        """Every message, except that a channel with ``live_max_hz`` is thinned to that rate."""
        if channel.live_max_hz is not None:
            key = id(channel)
            last = self._last_live_ns.get(key)
            if last is not None and log_time_ns - last < 1e9 / channel.live_max_hz:
                return
            self._last_live_ns[key] = log_time_ns
        super().write(channel, payload, log_time_ns)

    def __init__(self, host: str, port: int, name: str = "fracture-teleop",
                 channels: Sequence[ChannelSpec] = ()) -> None:
        fox = _foxglove()
        self._fox = fox
        self.name = f"foxglove ws://{host}:{port}"
        self._context = fox.Context()
        self._channels: dict[int, Any] = {}
        self._last_live_ns: dict[int, int] = {}  #: per thinned channel: the log time last served
        # Every channel exists before the server listens. foxglove-sdk 0.30 races a channel created
        # while a client is connecting: the client is advertised it, but its subscribe is refused
        # ("Unknown channel ID"), so it never gets a message of it. The first channel created
        # (the slave's /rig/force) was hit in 25 of 100 trials of a client connecting just then.
        self.advertise(channels)
        try:
            self.server = fox.start_server(name=name, host=host, port=port, context=self._context)
        except Exception as exc:  # the SDK raises its own error type for a taken port or bad address
            for ch in self._channels.values():
                ch.close()
            raise UserError(f"--foxglove {host}:{port}: cannot serve the live view: {exc}") from None
        self.host = host
        self.port = int(self.server.port)
        self.name = f"foxglove ws://{host}:{self.port}"

    def flush(self) -> None:
        pass

    def close(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        self.server.stop()


class McapFileSink(_FoxgloveChannels):
    """One new MCAP file with every channel (live or not) and its schema.

    Parameters
    ----------
    path
        The file to create; an existing one is never overwritten (a recording is evidence).
    metadata
        ``name -> {key: value}`` records written at the start (node, versions, options).
    """

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None) -> None:
        fox = _foxglove()
        self._fox = fox
        self.path = Path(path)
        self.name = f"mcap {self.path}"
        if self.path.exists():
            raise UserError(f"cannot record to {self.path}: it already exists (a recording is never overwritten: "
                            "choose another name or remove it)")
        if not self.path.parent.is_dir():
            raise UserError(f"cannot record to {self.path}: no folder {self.path.parent}")
        self._context = fox.Context()
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        # The SDK compresses a finished chunk inside the log call that fills it, holding the
        # interpreter lock: with its defaults (1 MiB chunks, multithreaded zstd) that stalled
        # another thread for up to tens of ms (measured on a loaded 2-core host). Small chunks
        # and zstd level 1 on the calling thread keep each stall short (the file is ~10 % larger).
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_level=1, compression_threads=0,
                                   chunk_size=CHUNK_SIZE_BYTES)
        try:
            self.writer = fox.open_mcap(self.path, allow_overwrite=False, context=self._context,
                                        writer_options=options)
        except Exception as exc:  # noqa: BLE001 - the SDK's error for an unwritable path
            raise UserError(f"cannot record to {self.path}: {exc}") from None
        for name, values in (metadata or {}).items():
            self.writer.write_metadata(name, {k: str(v) for k, v in values.items()})
        self._channels: dict[int, Any] = {}


    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
