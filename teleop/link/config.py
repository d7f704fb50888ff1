"""Turn :class:`~teleop.transport_options.TransportOptions` into a zenoh session."""

from __future__ import annotations

import json
import re
import socket

import zenoh

from teleop.core.errors import UserError
from teleop.transport_options import TransportOptions


_RETRY = "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}"

# zenoh's errors end with the Rust source location, and its JSON5 parser (pest)
# draws a multi-line caret diagram: neither belongs in a one-line CLI error.
_RUST_LOCATION = re.compile(r"\s+at\s+[^\s\]]+\.rs:\d+\.?")
_PEST = re.compile(r"-->\s*(\d+):(\d+).*?=\s*(.+)$", re.S)
_SERDE = re.compile(r'msg:\s*"(.*?)",\s*location:\s*Some\(Location\s*\{\s*line:\s*(\d+),\s*column:\s*(\d+)', re.S)


def zenoh_error_text(exc: BaseException) -> str:
    """One readable line from a zenoh error: ``line L, column C: what``, no Rust source path."""
    text = _RUST_LOCATION.sub("", str(exc)).strip()
    m = _PEST.search(text)
    if m:
        return f"line {m.group(1)}, column {m.group(2)}: {' '.join(m.group(3).split())}"
    m = _SERDE.search(text)
    if m:
        return f"line {m.group(2)}, column {m.group(3)}: {m.group(1)}"
    return " ".join(text.split())


def zenoh_config(options: TransportOptions, role: str = "observer") -> zenoh.Config:
    """The zenoh configuration for a node of ``role`` (master, slave, observer, router).

    The ``--config`` file (JSON5) is the base; the explicit options override
    it. Unless the file sets them itself, the lease is set low (a frozen peer
    leaves liveliness in about a second) and connection retries start at
    100 ms (a node may start before its peer listens). With ``keys_dir``
    the node presents ``role``'s certificate over mutual TLS and enforces the
    rig's access control (:mod:`teleop.link.security`); it then listens
    only where told (zenoh's default plain-TCP listener is removed).

    Raises
    ------
    UserError
        The config file cannot be parsed, or zenoh rejects a value.
    """
    try:
        if options.config_file is not None:
            cfg = zenoh.Config.from_file(str(options.config_file))
        else:
            cfg = zenoh.Config()
        if options.mode is not None or options.config_file is None:
            cfg.insert_json5("mode", json.dumps(options.effective_mode))
        if options.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
        if options.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
        if options.config_file is None or not options.multicast_scouting:
            cfg.insert_json5("scouting/multicast/enabled", json.dumps(options.multicast_scouting))
        if options.config_file is None or _unset(cfg, "transport/link/tx/lease"):
            cfg.insert_json5("transport/link/tx/lease", str(options.lease_ms))
        if options.config_file is None or _unset(cfg, "connect/retry"):
            # zenoh's default first retry is 1 s: too slow for a node that
            # starts a moment before its peer or reconnects after a restart.
            cfg.insert_json5("connect/retry", _RETRY)
        if options.keys_dir is not None:
            from teleop.protocol.credentials import KeysDir
            from teleop.link.security import secure

            if not options.listen and (options.config_file is None or _is_default_listen(cfg)):
                cfg.insert_json5("listen/endpoints", "[]")
            secure(cfg, KeysDir(options.keys_dir), role, options.rig_id)
    except zenoh.ZError as exc:
        where = f" in {options.config_file}" if options.config_file else ""
        raise UserError(f"zenoh configuration{where}: {zenoh_error_text(exc)}") from None
    return cfg


def _unset(cfg: zenoh.Config, key: str) -> bool:
    try:
        return json.loads(cfg.get_json(key)) is None
    except zenoh.ZError:
        return True


def _is_default_listen(cfg: zenoh.Config) -> bool:
    return json.loads(cfg.get_json("listen/endpoints")) == json.loads(zenoh.Config().get_json("listen/endpoints"))


def open_session(options: TransportOptions, role: str = "observer") -> zenoh.Session:
    """Open a zenoh session for ``options`` as ``role``; a bad endpoint is a :class:`UserError`."""
    cfg = zenoh_config(options, role)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        eps = ", ".join([*(f"listen {e}" for e in options.listen), *(f"connect {e}" for e in options.connect)])
        if not eps:
            eps = f"endpoints of {options.config_file}" if options.config_file else "default endpoints"
        raise UserError(f"cannot open the zenoh session ({eps}): {zenoh_error_text(exc)}") from None


def free_tcp_endpoint(host: str = "127.0.0.1", protocol: str = "tcp") -> str:
    """A ``tcp/HOST:PORT`` (or ``tls/…``) endpoint on a port that is free right now (tests, demo)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return f"{protocol}/{host}:{s.getsockname()[1]}"
