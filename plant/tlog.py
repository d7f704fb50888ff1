"""``.tlog`` recording and reading (pymavlink's telemetry-log format).

A tlog is a sequence of records, each an 8-byte big-endian timestamp
(microseconds since the Unix epoch, the receiver's or sender's wall clock)
followed by one raw MAVLink frame exactly as it was on the wire (signature
included). pymavlink reads it with ``mavutil.mavlink_connection(path,
dialect="fracture_rig")`` once :func:`plant.dialect.load` has run, and its
``mavlogdump.py`` through ``python -m plant.mavlogdump`` (docs/protocol.md).

pymavlink's own writer (``mavlink_connection(path, write=True)``) is not used:
it falls into the serial code path without pyserial and never writes the
timestamps; ``mavlogfile(write=True)`` writes none either.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Protocol

import numpy as np

from teleop.core.errors import UserError

_STAMP = struct.Struct(">Q")
_V1, _V2 = 0xFE, 0xFD


def frame_length(head: bytes | bytearray) -> int | None:
    """Total length of the frame starting at ``head[0]`` (needs 3 bytes); None if not a frame start."""
    if len(head) < 3:
        return None
    if head[0] == _V2:
        return 12 + head[1] + (13 if head[2] & 0x01 else 0)
    if head[0] == _V1:
        return 8 + head[1]
    return None


class FrameRecorder(Protocol):
    """What a MAVLink endpoint records its frames to (:class:`TlogWriter`, :class:`FrameTee`)."""

    def write(self, frame: bytes | bytearray, unix_s: float | None = None) -> None: ...

    def close(self) -> None: ...


class FrameTee:
    """Every frame to a tlog (if any) *and* to ``tap(frame, unix_s)`` (the MCAP's raw MAVLink channel).

    Both get the same wall-clock stamp, so the MCAP's ``/rig/mavlink`` channel
    holds exactly the tlog's records.
    """

    def __init__(self, tlog: TlogWriter | None, tap: Callable[[bytes, float], None],
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.tlog = tlog
        self.tap = tap
        self._wall_clock = wall_clock

    def write(self, frame: bytes | bytearray, unix_s: float | None = None) -> None:
        now = self._wall_clock() if unix_s is None else unix_s
        if self.tlog is not None:
            self.tlog.write(frame, now)
        self.tap(bytes(frame), now)

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()


class TlogWriter:
    """Write timestamped raw frames to a new ``.tlog``.

    Records are buffered and flushed at most ``flush_period_s`` apart (and on
    :meth:`close`), so a crash loses at most that much of the recording. An
    existing file is never overwritten unless ``overwrite`` is set: a session
    recording is evidence, and re-running a command must not destroy it.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        flush_period_s: float = 0.25,
        wall_clock: Callable[[], float] = time.time,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        try:
            self._file: BinaryIO | None = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        except FileExistsError:
            raise UserError(
                f"cannot record to {self.path}: it already exists (a recording is never overwritten: "
                "choose another name or remove it)"
            ) from None
        except OSError as exc:
            raise UserError(f"cannot record to {self.path}: {exc.strerror or exc}") from None
        self._wall_clock = wall_clock
        self._flush_period_s = flush_period_s
        self._last_flush = wall_clock()
        self.records = 0

    def write(self, frame: bytes | bytearray, unix_s: float | None = None) -> None:
        """Record one frame, stamped with ``unix_s`` (default: now)."""
        if self._file is None:
            return
        now = self._wall_clock() if unix_s is None else unix_s
        self._file.write(_STAMP.pack(max(0, int(now * 1e6))) + bytes(frame))
        self.records += 1
        if now - self._last_flush >= self._flush_period_s:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class TlogRecord:
    unix_s: float  #: the record's timestamp
    frame: bytes  #: the raw frame
    msg: Any  #: the decoded pymavlink message


def _records(data: bytes, name: str) -> Iterator[tuple[int, float, bytes]]:
    """Split a tlog into (offset, unix_s, frame); a truncated final record is dropped."""
    pos, n = 0, len(data)
    while pos < n:
        if n - pos < 8 + 3:
            return  # truncated tail (recording cut off mid-write)
        (usec,) = _STAMP.unpack_from(data, pos)
        length = frame_length(data[pos + 8 : pos + 11])
        if length is None:
            raise UserError(f"{name}: not a MAVLink tlog (no frame start at byte {pos + 8})")
        if pos + 8 + length > n:
            return
        yield pos, usec * 1e-6, data[pos + 8 : pos + 8 + length]
        pos += 8 + length


def read_tlog(path: str | os.PathLike[str]) -> list[TlogRecord]:
    """Decode every record of a tlog with the rig dialect.

    Frames of message types the dialect does not know are skipped; anything
    else that does not decode (bad CRC, garbage) makes the file corrupt.

    Raises
    ------
    UserError
        Missing, unreadable or corrupt file (one line naming the byte offset).
    """
    from plant.dialect import load

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise UserError(f"{p}: {exc.strerror or exc}") from None
    mav_mod = load()
    parser = mav_mod.MAVLink(None)
    out: list[TlogRecord] = []
    for offset, unix_s, frame in _records(data, str(p)):
        try:
            msg = parser.decode(bytearray(frame))
        except Exception as exc:  # pymavlink raises MAVError and, on odd input, others
            reason = getattr(exc, "message", None) or str(exc)
            raise UserError(f"{p}: corrupt record at byte {offset}: {reason}") from None
        if msg.get_type().startswith("UNKNOWN"):
            continue
        out.append(TlogRecord(unix_s, frame, msg))
    return out


def read_force_curve(path: str | os.PathLike[str], sensor_id: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The force curve of a recorded session: ``(t_s, force_n)``.

    ``t_s`` comes from the sensor's timestamps (not the record times), so the
    curve is the one the sensor measured whatever the network did. Samples
    recorded twice (same seq and time) are kept once; samples without a finite
    Fz are dropped.

    Raises
    ------
    UserError
        Corrupt file, or no RIG_FORCE_SAMPLE of ``sensor_id`` in it.
    """
    from plant.dialect.convert import to_force_sample

    seen: set[tuple[int, int]] = set()
    t: list[float] = []
    f: list[float] = []
    for rec in read_tlog(path):
        msg = rec.msg
        if msg.get_type() != "RIG_FORCE_SAMPLE" or msg.sensor_id != sensor_id:
            continue
        key = (msg.seq, msg.time_usec)
        if key in seen:
            continue
        seen.add(key)
        sample = to_force_sample(msg)
        if np.isfinite(sample.force_n):
            t.append(sample.t_s)
            f.append(sample.force_n)
    if not t:
        raise UserError(f"{path}: no RIG_FORCE_SAMPLE messages (sensor {sensor_id}) in this tlog")
    return np.asarray(t, dtype=float), np.asarray(f, dtype=float)
