"""The transport options every node shares: where zenoh listens and connects.

One place declares them (:func:`add_transport_arguments`) and one dataclass
holds them (:class:`TransportOptions`), so ``master``, ``slave``, ``demo`` and
any observer accept exactly the same flags::

    --mode peer|client|router   zenoh role (default: peer)
    --connect ENDPOINT          e.g. tcp/10.0.0.2:7447 (repeat or comma-separate)
    --listen ENDPOINT           e.g. tcp/0.0.0.0:7447
    --zenoh-config FILE         a zenoh JSON5 configuration file (``--config`` on nodes
                                where it is free: the slave's ``--config`` is its own)
    --rig-id ID                 key prefix fracture/<ID>/… (default: rig0)
    --lease-ms MS               transport lease: a frozen peer is declared gone after it
    --multicast-scouting        also discover peers by UDP multicast (off by default)
    --keys DIR                  mutual TLS with the role's certificate from DIR and zenoh
                                access control by certificate role (tls/ endpoints only;
                                ``fracture-teleop keys init DIR``; docs/security.md)

A zenoh configuration file is loaded first; the flags given on the command line then
override its values. This module imports nothing heavy (the CLI's ``--help``
must stay fast); :mod:`teleop.link.config` turns the options into a
``zenoh.Config``.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from teleop.core.errors import ConfigError
from teleop.core.validation import check_number
from teleop.protocol.keys import NAME_PATTERN

MODES = ("peer", "client", "router")
DEFAULT_RIG_ID = "rig0"
#: Short enough that a frozen peer (SIGSTOP, pulled cable) drops out of
#: liveliness in about a second; the 50 ms watchdog itself runs on the
#: application heartbeat, not on the lease.
DEFAULT_LEASE_MS = 1000

# zenoh locators: <protocol>/<address>[#<metadata>]; zenoh itself checks the rest.
_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/[^\s/].*$")


@dataclass(frozen=True, slots=True)
class TransportOptions:
    """Where and how a node joins the zenoh network of a rig.

    Parameters
    ----------
    rig_id
        Names the rig; every key expression is ``fracture/<rig_id>/…``.
    mode
        zenoh role, ``None`` to keep the config file's (or zenoh's default, peer).
    connect, listen
        zenoh endpoints (``tcp/127.0.0.1:7447``); empty keeps the config file's.
    config_file
        A zenoh JSON5 configuration loaded before the other options apply.
    lease_ms
        Transport lease in ms (``transport/link/tx/lease``).
    multicast_scouting
        Discover peers by multicast as well as the explicit endpoints.
    keys_dir
        A credentials directory (:mod:`teleop.credentials`): zenoh mutual TLS
        and access control; every endpoint must then be ``tls/``.
    """

    rig_id: str = DEFAULT_RIG_ID
    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    multicast_scouting: bool = False
    keys_dir: Path | None = None

    def __post_init__(self) -> None:
        if not NAME_PATTERN.match(self.rig_id):
            raise ConfigError(
                f"rig_id {self.rig_id!r}: use 1-64 letters, digits, '_', '.' or '-' "
                "(it becomes part of zenoh key expressions)"
            )
        if self.mode is not None and self.mode not in MODES:
            raise ConfigError(f"mode {self.mode!r}: expected one of {', '.join(MODES)}")
        for field, endpoints in (("connect", self.connect), ("listen", self.listen)):
            for ep in endpoints:
                if not _ENDPOINT.match(ep):
                    raise ConfigError(
                        f"{field} endpoint {ep!r}: expected PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447"
                    )
                problem = _port_problem(ep) if field == "connect" else ""  # --listen: zenoh says at once
                if problem:
                    # zenoh would retry such a --connect for its whole timeout and the master
                    # then blame the slave; --listen fails at once: check both here alike
                    raise ConfigError(f"{field} endpoint {ep!r}: {problem}, e.g. tcp/127.0.0.1:7447")
        if self.keys_dir is not None:
            for field, endpoints in (("connect", self.connect), ("listen", self.listen)):
                for ep in endpoints:
                    if not ep.startswith("tls/"):
                        raise ConfigError(
                            f"{field} endpoint {ep!r}: with --keys every endpoint is tls/HOST:PORT "
                            "(a plain tcp/udp endpoint would bypass the certificates)"
                        )
            if self.multicast_scouting:
                raise ConfigError("--multicast-scouting with --keys: discover peers by explicit tls/ endpoints only")
        check_number(self, "lease_ms", "ms", lo=100, hi=600_000, integer=True)
        if self.config_file is not None and not Path(self.config_file).is_file():
            what = "a directory, not a file" if Path(self.config_file).is_dir() else "no such file"
            raise ConfigError(f"config_file {str(self.config_file)!r}: {what}")
        if (
            self.mode == "client"
            and not self.connect
            and self.config_file is None
            and not self.multicast_scouting
        ):
            raise ConfigError(
                "mode 'client' needs --connect ROUTER_ENDPOINT (or a zenoh config file, or --multicast-scouting)"
            )

    @property
    def effective_mode(self) -> str:
        """The mode the node will run in when no config file decides it."""
        return self.mode or "peer"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> TransportOptions:
        """Build from the flags declared by :func:`add_transport_arguments` (a bad value names its flag)."""
        try:
            return cls._from_args(args)
        except ConfigError as exc:
            text = str(exc)
            for field, flag in (("config_file ", "--zenoh-config "),):
                if text.startswith(field):
                    raise ConfigError(flag + text[len(field):]) from None
            raise

    @classmethod
    def _from_args(cls, args: argparse.Namespace) -> TransportOptions:
        return cls(
            rig_id=args.rig_id,
            mode=args.mode,
            connect=_split(args.connect),
            listen=_split(args.listen),
            config_file=Path(args.zenoh_config) if args.zenoh_config else None,
            lease_ms=args.lease_ms,
            multicast_scouting=args.multicast_scouting,
            keys_dir=Path(args.keys) if getattr(args, "keys", None) else None,
        )

    @property
    def secured(self) -> bool:
        """Mutual TLS and access control are on (``--keys``)."""
        return self.keys_dir is not None

    def to_argv(self) -> list[str]:
        """The command-line flags that rebuild these options in a child process."""
        argv = ["--rig-id", self.rig_id, "--lease-ms", str(self.lease_ms)]
        if self.mode:
            argv += ["--mode", self.mode]
        for ep in self.connect:
            argv += ["--connect", ep]
        for ep in self.listen:
            argv += ["--listen", ep]
        if self.config_file is not None:
            argv += ["--zenoh-config", str(self.config_file)]  # every node accepts this spelling
        if self.multicast_scouting:
            argv.append("--multicast-scouting")
        if self.keys_dir is not None:
            argv += ["--keys", str(self.keys_dir)]
        return argv


_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def _port_problem(endpoint: str) -> str:
    """What is wrong with the port of an IP endpoint (``tcp/HOST:PORT``), or ''."""
    proto, _, address = endpoint.partition("/")
    if proto not in _IP_PROTOCOLS:
        return ""
    address = address.split("#", 1)[0]
    host, sep, port = address.rpartition(":")
    if not sep or not host:
        return "expected HOST:PORT after the protocol"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"port {port!r} is not a number 0..65535"
    return ""


def _split(values: Sequence[str] | None) -> tuple[str, ...]:
    out: list[str] = []
    for value in values or ():
        out.extend(part.strip() for part in value.split(",") if part.strip())
    return tuple(out)


def add_transport_arguments(
    parser: argparse.ArgumentParser, config_flags: Sequence[str] = ("--config", "--zenoh-config")
) -> None:
    """Declare the shared transport flags on a subcommand's parser.

    ``config_flags`` spell the zenoh configuration option; a node whose
    ``--config`` already means something else (the slave: its control
    configuration) declares only ``--zenoh-config``.
    """
    group = parser.add_argument_group("zenoh transport (shared by every node)")
    group.add_argument(
        "--mode", choices=MODES, default=None, help="zenoh role (default: peer, or the zenoh config file's)"
    )
    group.add_argument(
        "--connect", action="append", metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable, or comma-separated)",
    )
    group.add_argument(
        "--listen", action="append", metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable, or comma-separated)",
    )
    group.add_argument(*config_flags, dest="zenoh_config", metavar="FILE",
                       help="zenoh JSON5 configuration, loaded before these flags")
    group.add_argument(
        "--rig-id", default=DEFAULT_RIG_ID, metavar="ID",
        help=f"rig name in the key expressions fracture/<ID>/... (default: {DEFAULT_RIG_ID})",
    )
    group.add_argument(
        "--lease-ms", type=int, default=DEFAULT_LEASE_MS, metavar="MS",
        help=f"zenoh transport lease: a frozen peer is dropped after about this (default: {DEFAULT_LEASE_MS})",
    )
    group.add_argument(
        "--multicast-scouting", action="store_true",
        help="also discover peers by UDP multicast (default: explicit endpoints only)",
    )
    group.add_argument(
        "--keys", metavar="DIR", default=None,
        help="credentials from 'fracture-teleop keys init DIR': zenoh mutual TLS with this node's role "
        "certificate and access control by role (tls/ endpoints only); see docs/security.md",
    )
