"""An attacker and a judge that do not use the project's link code.

Everything here speaks the wire directly: raw ``zenoh`` sessions (plain, with
a foreign certificate, or with a stolen observer certificate), message bytes
built with ``struct`` from the layout in docs/protocol.md (only the schema
version byte is copied from a captured payload), raw UDP datagrams of captured
MAVLink frames, and a pymavlink parser on the rig's own telemetry
(``sim-plant --out``) as the judge of what the axis did. The only project
module used is the generated MAVLink dialect (the wire definition itself).
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

# -- zenoh ------------------------------------------------------------------------


def raw_session(connect: str | list[str], *, ca: Path | None = None, cert: Path | None = None, key: Path | None = None,
                listen: str | None = None) -> zenoh.Session:
    """A zenoh peer; with ``ca``/``cert``/``key`` it speaks TLS with those files."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([connect] if isinstance(connect, str) else connect))
    c.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    c.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}")
    if ca is not None:
        tls = {"root_ca_certificate": str(ca), "enable_mtls": True}
        if cert is not None and key is not None:
            tls.update(connect_certificate=str(cert), connect_private_key=str(key),
                       listen_certificate=str(cert), listen_private_key=str(key))
        c.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(c)


@dataclass
class Captured:
    """One sample an eavesdropper saw: when, where, the payload and its attachment."""

    rx_s: float
    key: str
    payload: bytes
    attachment: bytes | None


@dataclass
class Eavesdropper:
    """Subscribes to everything of a rig and keeps every sample and liveliness key it sees."""

    session: zenoh.Session
    rig_id: str
    samples: list[Captured] = field(default_factory=list)
    alive: set[str] = field(default_factory=set)
    _handles: list[Any] = field(default_factory=list)

    def start(self) -> Eavesdropper:
        prefix = f"fracture/{self.rig_id}"

        def on_sample(s: zenoh.Sample) -> None:
            att = s.attachment
            self.samples.append(Captured(time.monotonic(), str(s.key_expr), s.payload.to_bytes(),
                                         None if att is None else att.to_bytes()))

        def on_alive(s: zenoh.Sample) -> None:
            if s.kind == zenoh.SampleKind.PUT:
                self.alive.add(str(s.key_expr))

        self._handles.append(self.session.declare_subscriber(f"{prefix}/**", on_sample))
        self._handles.append(self.session.liveliness().declare_subscriber(f"{prefix}/alive/**", on_alive,
                                                                          history=True))
        return self

    def on(self, suffix: str) -> list[Captured]:
        return [c for c in self.samples if c.key == f"fracture/{self.rig_id}/{suffix}"]


def replay(session: zenoh.Session, captured: list[Captured], *, with_attachments: bool = True) -> int:
    """Put every captured sample again, in order; returns how many."""
    for c in captured:
        if with_attachments and c.attachment is not None:
            session.put(c.key, c.payload, attachment=c.attachment)
        else:
            session.put(c.key, c.payload)
    return len(captured)


# -- message bytes (docs/protocol.md: little-endian, header version + type) --------

OPERATOR_COMMAND, HEARTBEAT, CLAIM_REQUEST, CLAIM_REPLY = 1, 2, 6, 7


def version_of(payload: bytes) -> int:
    return payload[0]


def heartbeat_node(payload: bytes) -> str:
    """The node id in a heartbeat: header(2) t_s(8) seq(8) len(1) id."""
    n = payload[18]
    return payload[19:19 + n].decode()


def command_fields(payload: bytes) -> tuple[float, int, float, int, int]:
    """(t_s, seq, force_cmd_n, flags, token) of an OperatorCommand."""
    _, _, t_s, seq, force, flags, token = struct.unpack_from("<BBdQdBQ", payload)
    return t_s, seq, force, flags, token


def forge_command(version: int, seq: int, force_n: float, token: int, deadman: bool = True) -> bytes:
    return struct.pack("<BBdQdBQ", version, OPERATOR_COMMAND, time.time(), seq, force_n, 1 if deadman else 0, token)


def forge_heartbeat(version: int, seq: int, node_id: str) -> bytes:
    raw = node_id.encode()
    return struct.pack("<BBdQB", version, HEARTBEAT, time.time(), seq, len(raw)) + raw


def forge_claim(version: int, master_id: str, release: bool, seq: int = 1) -> bytes:
    raw = master_id.encode()
    return struct.pack("<BBdQBB", version, CLAIM_REQUEST, time.time(), seq, 1 if release else 0, len(raw)) + raw


def claim_reply(payload: bytes) -> tuple[bool, int, str]:
    """(granted, token, holder) of a ClaimReply."""
    _, _, _, _, granted, token = struct.unpack_from("<BBdQBQ", payload)
    n = payload[27]
    return bool(granted), token, payload[28:28 + n].decode()


def ask(session: zenoh.Session, key: str, payload: bytes, attachment: bytes | None = None,
        timeout_s: float = 1.0) -> list[bytes]:
    """A raw query; the ok replies' payloads."""
    kwargs: dict[str, Any] = {"payload": payload, "timeout": timeout_s}
    if attachment is not None:
        kwargs["attachment"] = attachment
    out = []
    for r in session.get(key, **kwargs):
        if r.ok is not None:
            out.append(r.ok.payload.to_bytes())
    return out


# -- the rig's own telemetry as the judge ------------------------------------------


@dataclass(frozen=True)
class AxisSample:
    rx_s: float  #: monotonic receive time here
    pos_m: float
    vel_mps: float


class RigMonitor:
    """Listens where ``sim-plant --out udp:127.0.0.1:PORT`` sends all telemetry; parses with pymavlink."""

    def __init__(self) -> None:
        from plant.dialect import load  # the generated wire dialect (pymavlink), nothing else

        self._mav = load().MAVLink(None)
        self._mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.axis: list[AxisSample] = []
        self.status: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def out_url(self) -> str:
        return f"udp:127.0.0.1:{self.port}"

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            now = time.monotonic()
            for msg in self._mav.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "RIG_AXIS_STATE":
                    self.axis.append(AxisSample(now, float(msg.pos_m), float(msg.vel_mps)))
                elif kind == "RIG_STATUS":
                    self.status = msg.to_dict()

    def wait(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return bool(predicate())

    def since(self, t0: float) -> list[AxisSample]:
        return [a for a in list(self.axis) if a.rx_s >= t0]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


def command_frames_from_tlog(path: Path) -> list[bytes]:
    """The RIG_AXIS_COMMAND frames in a .tlog, exactly as sent (8-byte time stamp + frame per record)."""
    from plant.dialect import load

    mav = load().MAVLink(None)
    mav.robust_parsing = True
    frames = []
    for msg in mav.parse_buffer(_strip_tlog_stamps(path.read_bytes())) or []:
        if msg.get_type() == "RIG_AXIS_COMMAND":
            frames.append(bytes(msg.get_msgbuf()))
    return frames


def _strip_tlog_stamps(data: bytes) -> bytes:
    """Concatenate the frames of a tlog (each record: >Q usec, then one MAVLink 2 frame)."""
    out = bytearray()
    i = 0
    while i + 8 + 12 <= len(data):
        i += 8
        if data[i] != 0xFD:
            break
        length = data[i + 1]
        signed = data[i + 2] & 0x01
        n = 10 + length + 2 + (13 if signed else 0)
        out += data[i:i + n]
        i += n
    return bytes(out)


def send_datagrams(url: str, frames: list[bytes], period_s: float = 0.001) -> None:
    """Send raw frames to ``udp:HOST:PORT``, one per datagram, about ``period_s`` apart."""
    _, host, port = url.split(":")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for frame in frames:
            s.sendto(frame, (host, int(port)))
            time.sleep(period_s)
