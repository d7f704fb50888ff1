"""Byte transports under a MAVLink link: UDP (client or listener) and serial.

URLs (the ``mavutil``/MAVProxy spelling, with the role made explicit):

``udp:HOST:PORT`` / ``udpout:HOST:PORT``
    Client: bound to an ephemeral local port, *connected* to the rig at
    HOST:PORT (the kernel drops datagrams from anyone else).
``udpin:HOST:PORT``
    Listener: bound to HOST:PORT; replies go to every peer that sent an
    authentic frame (well formed, and signed if signing is on) in the last
    :attr:`UdpListener.peer_timeout_s` seconds (at most
    :attr:`UdpListener.max_peers`), plus any fixed ``--out`` destinations.
    The simulated rig's ``--listen udp:HOST:PORT`` means this.
``serial:DEVICE:BAUD``
    A serial port through pyserial (``pip install fracture-teleop[serial]``),
    e.g. ``serial:/dev/ttyUSB0:921600``.

Every transport is non-blocking: :meth:`recv` returns what has arrived (a list
of chunks: datagrams for UDP, byte runs for serial) and never waits.
"""

from __future__ import annotations

import contextlib
import errno
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from teleop.core.errors import UserError

#: largest datagram read; a MAVLink 2 frame is at most 280 bytes
MAX_DATAGRAM = 4096
#: datagrams read per recv() call at most, so a flood cannot stall the caller's loop
MAX_DATAGRAMS_PER_RECV = 512


@dataclass(frozen=True, slots=True)
class LinkUrl:
    scheme: str  #: "udp" (client), "udpin" (listener) or "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_url(url: str, *, udp_means: str = "udp") -> LinkUrl:
    """Parse a link URL; ``udp_means`` says whether a bare ``udp:`` is a client or a listener.

    Raises
    ------
    UserError
        Unknown scheme, missing or out-of-range port or baud rate.
    """
    scheme, sep, rest = url.partition(":")
    scheme = scheme.lower()
    if not sep:
        raise UserError(f"link {url!r}: expected udp:HOST:PORT, udpin:HOST:PORT or serial:DEVICE:BAUD")
    if scheme == "serial":
        device, sep, baud_s = rest.rpartition(":")
        if not sep or not device:
            raise UserError(f"link {url!r}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:921600")
        try:
            baud = int(baud_s)
        except ValueError:
            raise UserError(f"link {url!r}: baud rate {baud_s!r} is not an integer (bit/s)") from None
        if baud <= 0:
            raise UserError(f"link {url!r}: baud rate must be positive (bit/s)")
        return LinkUrl("serial", device=device, baud=baud)
    if scheme in ("udp", "udpout", "udpin"):
        host, sep, port_s = rest.rpartition(":")
        if not sep or not host:
            raise UserError(f"link {url!r}: expected {scheme}:HOST:PORT")
        try:
            port = int(port_s)
        except ValueError:
            raise UserError(f"link {url!r}: port {port_s!r} is not an integer") from None
        if not 0 <= port <= 65535:
            raise UserError(f"link {url!r}: port {port} outside 0..65535")
        resolved = {"udpout": "udp", "udpin": "udpin", "udp": udp_means}[scheme]
        return LinkUrl(resolved, host=host.strip("[]"), port=port)
    raise UserError(f"link {url!r}: unknown scheme {scheme!r} (udp, udpin, udpout, serial)")


class Transport(Protocol):
    def send(self, data: bytes) -> int:
        """Send to the transport's destination(s); returns how many sends failed."""
        ...

    def recv(self) -> list[bytes] | list[tuple[bytes, object]]:
        """Chunks received, optionally each with an opaque source token (see ``accept_peer``)."""
        ...

    def close(self) -> None: ...

    @property
    def description(self) -> str: ...

    @property
    def datagrams(self) -> bool:
        """True if each chunk is a whole datagram (a frame never spans two chunks)."""
        ...


def resolve_udp(host: str, port: int, *, what: str, family: int | None = None) -> tuple[int, tuple[str, int]]:
    """Resolve ``host`` once, up front: ``(address family, (ip, port))``.

    A name is looked up here and never again: ``sendto`` with a host *name*
    would ask the resolver on every datagram (milliseconds each, at 1 kHz), and
    a name that does not resolve must be a one-line error at start-up, not
    silently lost telemetry.

    Raises
    ------
    UserError
        The name does not resolve to an address of ``family`` (default: IPv4,
        or IPv6 for a literal with colons).
    """
    if family is None:
        # IPv4 unless the host is an IPv6 literal: "localhost" must not turn into ::1
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        infos = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        version = "IPv6" if family == socket.AF_INET6 else "IPv4"
        raise UserError(f"{what} udp:{host}:{port}: cannot resolve {host!r} to an {version} address: {reason}") from None
    fam, _, _, _, addr = infos[0]
    return fam, (str(addr[0]), int(addr[1]))


def _udp_socket(family: int) -> socket.socket:
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setblocking(False)
    # room for bursts between two polls of a slow loop (the kernel may cap it lower)
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return sock


def _drain(sock: socket.socket, on_refused: Callable[[], None] | None = None) -> list[tuple[bytes, tuple[str, int]]]:
    chunks: list[tuple[bytes, tuple[str, int]]] = []
    for _ in range(MAX_DATAGRAMS_PER_RECV):
        try:
            data, addr = sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            break
        except ConnectionRefusedError:
            # ICMP port unreachable from an earlier send (the peer is not up yet)
            if on_refused is not None:
                on_refused()
            continue
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                break
            raise
        chunks.append((data, (addr[0], addr[1])))
    return chunks


class UdpClient:
    """UDP socket connected to one remote endpoint (the rig)."""

    datagrams = True

    def __init__(self, host: str, port: int) -> None:
        if port == 0:
            raise UserError(f"udp:{host}:{port}: the rig's port cannot be 0")
        family, addr = resolve_udp(host, port, what="link")
        self._sock = _udp_socket(family)
        try:
            self._sock.connect(addr)
        except OSError as exc:
            self._sock.close()
            raise UserError(f"udp:{host}:{port}: {exc.strerror or exc}") from None
        self._remote = (host, port)
        #: ICMP "port unreachable" replies seen (sends or receives refused): nothing listens there. A
        #: rig that listens but never answers (MAVLink signing, no key here) gives none.
        self.refused = 0

    @property
    def description(self) -> str:
        local = self._sock.getsockname()
        return f"udp {local[0]}:{local[1]} -> {self._remote[0]}:{self._remote[1]}"

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def send(self, data: bytes) -> int:
        try:
            self._sock.send(data)
        except ConnectionRefusedError:
            self.refused += 1
            return 1  # nobody listening (yet): a lost datagram, like on a wire
        except (BlockingIOError, InterruptedError):
            return 1  # buffer full: a lost datagram
        except OSError:
            return 1
        return 0

    def recv(self) -> list[bytes]:
        return [data for data, _ in _drain(self._sock, self._count_refused)]

    def _count_refused(self) -> None:
        self.refused += 1

    def close(self) -> None:
        self._sock.close()


class UdpListener:
    """UDP socket bound to a local address; talks to whoever talks to it, plus fixed outputs."""

    datagrams = True
    peer_timeout_s = 5.0
    max_peers = 16

    def __init__(
        self,
        host: str,
        port: int,
        outputs: tuple[tuple[str, int], ...] = (),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        family, local = resolve_udp(host, port, what="--listen")
        # --out destinations in the listener's address family (one socket sends to all)
        outs = []
        for out_host, out_port in outputs:
            if out_port == 0:
                raise UserError(f"--out udp:{out_host}:{out_port}: the port cannot be 0")
            outs.append(resolve_udp(out_host, out_port, what="--out", family=family)[1])
        self._sock = _udp_socket(family)
        try:
            self._sock.bind(local)
        except OSError as exc:
            self._sock.close()
            raise UserError(f"cannot listen on udp:{host}:{port}: {exc.strerror or exc}") from None
        self._outputs = tuple(outs)
        self._peers: dict[tuple[str, int], float] = {}
        self._clock = clock
        self.joined = 0  #: peers that appeared (or came back after going stale) so far

    @property
    def description(self) -> str:
        local = self._sock.getsockname()
        outs = "".join(f" +out {h}:{p}" for h, p in self._outputs)
        return f"udp listening on {local[0]}:{local[1]}{outs}"

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def peers(self) -> list[tuple[str, int]]:
        """Peers heard from recently (stale ones are forgotten)."""
        now = self._clock()
        stale = [a for a, t in self._peers.items() if now - t > self.peer_timeout_s]
        for addr in stale:
            del self._peers[addr]
        return list(self._peers)

    def accept_peer(self, addr: object) -> None:
        """Make ``addr`` a destination: called by the endpoint for a source of authentic frames.

        Peers are not learned from raw datagrams, so junk or spoofed packets
        cannot turn the rig into a telemetry source (or reflector) for anyone.
        """
        if not (isinstance(addr, tuple) and len(addr) == 2):
            return
        now = self._clock()
        last = self._peers.get(addr)
        if last is None or now - last > self.peer_timeout_s:
            self.joined += 1
            if last is None and len(self._peers) >= self.max_peers:
                oldest = min(self._peers, key=self._peers.__getitem__)
                del self._peers[oldest]
        self._peers[addr] = now

    def send(self, data: bytes) -> int:
        failed = 0
        targets = dict.fromkeys([*self.peers(), *self._outputs])
        for addr in targets:
            try:
                self._sock.sendto(data, addr)
            except OSError:
                failed += 1
        return failed

    def recv(self) -> list[tuple[bytes, object]]:
        return list(_drain(self._sock))

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A serial port via pyserial (imported lazily: an optional extra)."""

    datagrams = False

    def __init__(self, device: str, baud: int) -> None:
        try:
            import serial
        except ImportError:
            raise UserError(
                "serial links need pyserial: pip install 'fracture-teleop[serial]'"
            ) from None
        try:
            self._port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise UserError(f"serial:{device}:{baud}: {exc}") from None
        self._name = f"serial {device} @ {baud} bit/s"
        self._serial_exc = serial.SerialException
        self.io_errors = 0  #: failed reads (port gone, driver error)

    @property
    def description(self) -> str:
        return self._name

    def send(self, data: bytes) -> int:
        try:
            self._port.write(data)
        except (self._serial_exc, OSError):
            return 1
        return 0

    def recv(self) -> list[bytes]:
        try:
            waiting = self._port.in_waiting
            return [self._port.read(waiting)] if waiting else []
        except (self._serial_exc, OSError):
            self.io_errors += 1
            return []

    def close(self) -> None:
        self._port.close()


def is_loopback(url: str, *, udp_means: str = "udp") -> bool:
    """True if the link stays on this host (UDP on 127.0.0.0/8, ::1 or ``localhost``).

    Anything else -- a network address, ``0.0.0.0``, a serial line -- can be
    reached by someone else: unsigned, any sender there moves the axis.
    """
    import ipaddress

    parsed = parse_url(url, udp_means=udp_means)
    if parsed.scheme == "serial":
        return False
    if parsed.host == "localhost":
        return True
    try:
        return ipaddress.ip_address(parsed.host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: could resolve anywhere


def open_transport(
    url: str,
    *,
    udp_means: str = "udp",
    outputs: tuple[str, ...] = (),
    clock: Callable[[], float] = time.monotonic,
) -> UdpClient | UdpListener | SerialTransport:
    """Open the transport a URL names (see the module docstring)."""
    parsed = parse_url(url, udp_means=udp_means)
    if outputs and parsed.scheme != "udpin":
        raise UserError(f"--out needs a UDP listener, not {url!r}")
    if parsed.scheme == "udp":
        return UdpClient(parsed.host, parsed.port)
    if parsed.scheme == "udpin":
        outs = []
        for out in outputs:
            o = parse_url(out, udp_means="udp")
            if o.scheme != "udp":
                raise UserError(f"--out {out!r}: expected udp:HOST:PORT")
            outs.append((o.host, o.port))
        return UdpListener(parsed.host, parsed.port, tuple(outs), clock=clock)
    return SerialTransport(parsed.device, parsed.baud)
