"""MAVLink 2 message signing: key files and the receive-side check.

Provisioning a key (32 random bytes, readable by its owner only)::

    python -m plant.signing new rig.key          # or:
    (umask 077; head -c 32 /dev/urandom > rig.key)

Copy the same file to the rig and the slave. A key file that is not exactly
32 bytes, or that group/others can read or write (mode other than 0600/0400),
is refused with a one-line error.

Outgoing frames are signed by pymavlink's own packer (``MAVLink.signing``).
Incoming frames are checked by :class:`SignatureVerifier` rather than by
pymavlink's ``check_signature``, because pymavlink 2.4.50 (a) records a
stream's timestamp *before* it checks the hash, so one forged frame with a
far-future timestamp makes every later genuine frame of that stream fail as
"old", and (b) reports replays and wrong keys with the same counter. The check
itself is the MAVLink 2 signing specification: SHA-256 over key + frame
without the 6-byte signature, first 48 bits; timestamps in 10 us units since
2015-01-01 that must grow per (link id, system, component) stream; a new
stream may be at most one minute older than the newest timestamp seen.

Restarts (the spec: a system that restarts must not reuse or accept old
timestamps): each endpoint keeps a :class:`TimestampReservation` in a file
beside the key (``rig.key.rig-timestamps`` for the rig, ``rig.key.slave-timestamps``
for the slave). Before it signs or accepts a timestamp beyond what the file
reserves, it reserves :data:`RESERVE_TICKS` (1 s) further ahead and writes that
down; after a restart no frame at or below the reserved timestamps is sent or
accepted. So a stream captured before a rig restart is refused after it, even
within the one-minute window (the cost: for up to 1 s after a fast restart, a
sender whose clock has not passed the reservation is refused).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import sys
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from teleop.core.errors import UserError

KEY_BYTES = 32
SIGNATURE_BLOCK_LEN = 13  # link id (1) + timestamp (6) + signature (6)
_IFLAG_SIGNED = 0x01
#: 2015-01-01T00:00:00Z, the epoch of MAVLink signing timestamps
SIGNING_EPOCH_S = 1420070400
#: a new stream may lag the newest timestamp seen by at most this (spec: one minute)
NEW_STREAM_WINDOW = 60 * 100_000
#: how far ahead a timestamp reservation reaches (1 s of signing ticks)
RESERVE_TICKS = 100_000


def signing_timestamp(unix_s: float | None = None) -> int:
    """Wall-clock time as a signing timestamp (10 us units since 2015-01-01)."""
    now = time.time() if unix_s is None else unix_s
    return max(0, int((now - SIGNING_EPOCH_S) * 100_000))


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte signing key, refusing files others could read or alter.

    Raises
    ------
    UserError
        Missing file, wrong size, or permissions wider than 0600.
    """
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise UserError(f"signing key {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise UserError(f"signing key {p}: not a regular file")
    if st.st_mode & 0o077:
        raise UserError(
            f"signing key {p}: mode {stat.S_IMODE(st.st_mode):04o} lets others read it; run: chmod 600 {p}"
        )
    if len(data) != KEY_BYTES:
        raise UserError(f"signing key {p}: {len(data)} bytes, need exactly {KEY_BYTES} (head -c 32 /dev/urandom)")
    return data


def new_key_file(path: str | os.PathLike[str]) -> Path:
    """Create a fresh random key file with mode 0600; never overwrites."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise UserError(f"signing key {p}: exists already; not overwriting") from None
    except OSError as exc:
        raise UserError(f"signing key {p}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "wb") as f:
        f.write(os.urandom(KEY_BYTES))
    return p


def timestamps_path(key_file: str | os.PathLike[str], owner: str) -> Path:
    """Where ``owner`` (``rig`` or ``slave``) keeps its timestamp reservations for ``key_file``."""
    if owner not in ("rig", "slave"):
        raise ValueError(f"owner {owner!r}: expected 'rig' or 'slave'")
    p = Path(key_file)
    return p.with_name(f"{p.name}.{owner}-timestamps")


class TimestampReservation:
    """Signing timestamps reserved on disk, so that a restart never reuses or accepts old ones.

    The file holds two integers, ``tx rx``: the highest timestamp this
    endpoint may have signed, and the highest it may have accepted. Loading
    makes them floors (sign above ``tx``, accept only above ``rx``); every
    :meth:`cover` that passes the reservation writes a new one
    :data:`RESERVE_TICKS` ahead first (atomic replace, about every 0.5 s of
    traffic), so whatever was used before a crash stays below the floors.

    Raises
    ------
    UserError
        The file is unreadable, corrupt or cannot be written (the key
        folder must be writable by the process).
    """

    def __init__(self, path: str | os.PathLike[str], reserve_ticks: int = RESERVE_TICKS) -> None:
        self.path = Path(path)
        self.reserve_ticks = int(reserve_ticks)
        self.writes = 0
        tx = rx = 0
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            text = ""
        except OSError as exc:
            raise UserError(f"signing timestamps {self.path}: {exc.strerror or exc}") from None
        if text.strip():
            try:
                tx, rx = (int(v) for v in text.split())
            except ValueError:
                raise UserError(
                    f"signing timestamps {self.path}: not two integers; it protects against replay after a "
                    "restart: restore it, or delete it only with a new key"
                ) from None
        #: floors loaded at start: nothing at or below them is signed / accepted
        self.tx_floor, self.rx_floor = tx, rx
        self._reserved = {"tx": tx, "rx": rx}
        self._write()  # fail at start, not in the control loop, if the folder is read-only

    def cover(self, direction: str, stamp: int) -> None:
        """Make sure ``stamp`` is reserved in ``direction`` (``tx`` or ``rx``) before it is used."""
        reserved = self._reserved[direction]
        if stamp > reserved - self.reserve_ticks // 2:
            self._reserved[direction] = stamp + self.reserve_ticks
            self._write()

    def _write(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(f"{self._reserved['tx']} {self._reserved['rx']}\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            raise UserError(f"signing timestamps {self.path}: {exc.strerror or exc}") from None
        self.writes += 1


def is_signed(frame: bytes | bytearray) -> bool:
    """True for a MAVLink 2 frame with the 'signed' incompatibility flag."""
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & _IFLAG_SIGNED)


class Verdict(Enum):
    ACCEPT = "accept"
    UNSIGNED = "unsigned"  #: no signature, and the message type is not allowed unsigned
    BAD_SIGNATURE = "bad_signature"  #: wrong key, or frame altered after signing
    REPLAY = "replay"  #: timestamp not newer than the stream's last, or too old for a new stream


@dataclass
class SignatureVerifier:
    """Receive-side signature check with per-stream replay protection.

    Parameters
    ----------
    key
        The 32-byte secret.
    allow_unsigned
        Message ids accepted without a signature (HEARTBEAT by default; never
        a command).
    now_timestamp
        Lower bound for the freshness window: the local clock as a signing
        timestamp, so a capture older than a minute is refused even by a rig
        that has just restarted.
    reservation
        Persistent timestamps (:class:`TimestampReservation`): nothing at or
        below its ``rx_floor`` is accepted, so a capture made before a restart
        is refused after it; every accepted timestamp is reserved first.
    """

    key: bytes
    allow_unsigned: frozenset[int] = frozenset({0})
    now_timestamp: int = field(default_factory=signing_timestamp)
    reservation: TimestampReservation | None = None
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(self.key)}")

    def check(self, frame: bytes | bytearray, msg_id: int, src_system: int, src_component: int) -> Verdict:
        """Judge one CRC-valid frame; only an ACCEPTed frame updates replay state."""
        if not is_signed(frame):
            return Verdict.ACCEPT if msg_id in self.allow_unsigned else Verdict.UNSIGNED
        if len(frame) < 12 + SIGNATURE_BLOCK_LEN:
            return Verdict.BAD_SIGNATURE
        expected = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(frame[-6:])):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, src_system, src_component)
        if self.reservation is not None and stamp <= self.reservation.rx_floor:
            return Verdict.REPLAY  # used before this process started
        last = self._streams.get(stream)
        if last is not None:
            if stamp <= last:
                return Verdict.REPLAY
        elif stamp + NEW_STREAM_WINDOW < self.now_timestamp:
            return Verdict.REPLAY
        if self.reservation is not None:
            self.reservation.cover("rx", stamp)
        self._streams[stream] = stamp
        self.now_timestamp = max(self.now_timestamp, stamp)
        return Verdict.ACCEPT


def _main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] != "new":
        print("usage: python -m plant.signing new KEYFILE", file=sys.stderr)
        return 2
    try:
        path = new_key_file(argv[1])
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} (32 random bytes, mode 0600); copy it to the rig and the slave")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
