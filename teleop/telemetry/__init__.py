"""Live view and recordings in the ecosystem's tools: Foxglove WebSocket and MCAP.

- :mod:`teleop.telemetry.channels`: every channel's topic and JSON schema, derived once
  from :mod:`plant.interface` and :mod:`teleop.protocol.messages`;
- :mod:`teleop.telemetry.hub`: :class:`Telemetry`, what the nodes call (``emit``), and
  the :class:`ChannelSink` protocol;
- :mod:`teleop.telemetry.sinks`: the Foxglove WebSocket server and the MCAP file;
- :mod:`teleop.telemetry.mcap_read`: reading a recording back (``detect``, tests).

This package imports nothing heavy at import time: foxglove-sdk is loaded when a sink opens.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the CLI imports this package for its flags: keep numpy & co out of --help
    from teleop.telemetry.channels import ChannelSpec
    from teleop.telemetry.hub import ChannelSink, Telemetry

__all__ = ["Telemetry", "add_telemetry_arguments", "close_telemetry", "open_telemetry", "server_port"]


def __getattr__(name: str) -> Any:
    if name in ("Telemetry", "ChannelSink", "TelemetryLogHandler"):
        from teleop.telemetry import hub

        return getattr(hub, name)
    raise AttributeError(name)


def add_telemetry_arguments(parser: argparse.ArgumentParser, *, record: bool = True) -> None:
    """``--foxglove HOST:PORT`` (and ``--record FILE.mcap``) on a node."""
    parser.add_argument("--foxglove", metavar="HOST:PORT", default=None,
                        help="serve a Foxglove live view (WebSocket) there, e.g. 127.0.0.1:8765 "
                             "(open it in the Foxglove app: docs/foxglove.md)")
    if record:
        parser.add_argument("--record", metavar="FILE.mcap", type=Path, default=None,
                            help="record every channel (and the raw MAVLink frames, on the slave) to a new MCAP file")


def open_telemetry(
    channels: Sequence[ChannelSpec],
    *,
    foxglove: str | None = None,
    record: Path | None = None,
    server_name: str = "fracture-teleop",
    metadata: dict[str, dict[str, str]] | None = None,
    log_level: int = logging.INFO,
) -> Telemetry | None:
    """The node's telemetry for ``--foxglove`` / ``--record`` (None if neither is given).

    The log handler is attached to the root logger (records at ``log_level`` and
    above reach ``/log`` whatever ``-v`` sets for stderr); :meth:`Telemetry.close`
    does not remove it — :func:`close_telemetry` does.

    Raises
    ------
    UserError
        A bad ``HOST:PORT``, a port in use, an existing or unwritable recording.
    """
    if foxglove is None and record is None:
        return None
    from teleop.telemetry.hub import ChannelSink, Telemetry, TelemetryLogHandler
    from teleop.telemetry.sinks import FoxgloveServerSink, McapFileSink, parse_host_port

    sinks: list[ChannelSink] = []
    if record is not None:
        if record.suffix.lower() != ".mcap":
            from teleop.core.errors import UserError

            raise UserError(f"--record {record}: the recording is an MCAP file (name it *.mcap)")
        sinks.append(McapFileSink(record, metadata))
    if foxglove is not None:
        host, port = parse_host_port(foxglove)
        try:
            sinks.append(FoxgloveServerSink(host, port, server_name, channels))
        except BaseException:
            for s in sinks:
                s.close()
            raise
    telemetry = Telemetry(sinks, channels)
    handler = TelemetryLogHandler(telemetry, log_level)
    root = logging.getLogger()
    root.addHandler(handler)
    if root.level > log_level or root.level == logging.NOTSET:
        # the stderr handlers keep their own level (set by -v); the records must reach this one
        for h in root.handlers:
            if h is not handler and h.level == logging.NOTSET:
                h.setLevel(root.level if root.level != logging.NOTSET else logging.WARNING)
        root.setLevel(log_level)
    telemetry._log_handler = handler  # type: ignore[attr-defined]  # removed by close_telemetry
    return telemetry


def close_telemetry(telemetry: Telemetry | None) -> None:
    """Close ``telemetry`` (write what is queued, close the files) and detach its log handler."""
    if telemetry is None:
        return
    handler = getattr(telemetry, "_log_handler", None)
    if handler is not None:
        logging.getLogger().removeHandler(handler)
    telemetry.close()


def server_port(telemetry: Telemetry | None) -> int | None:
    """The Foxglove server's port (after ``--foxglove HOST:0``), None without one."""
    from teleop.telemetry.sinks import FoxgloveServerSink

    for sink in telemetry.sinks if telemetry is not None else ():
        if isinstance(sink, FoxgloveServerSink):
            return sink.port
    return None
