"""Master <-> slave messages: defined here once, used by every node.

Every message carries ``t_s`` (sender's clock, seconds) and ``seq`` (per-sender,
per-message-type counter) so receivers can measure one-way latency, jitter and
loss. The wire encoding (:func:`encode` / :func:`decode`, a two-byte header of
:data:`SCHEMA_VERSION` and :class:`MessageType` followed by a fixed ``struct``
layout) is defined beside these types; no other module re-declares them.

Sign conventions are those of :mod:`plant.interface` (+x toward the proximal
fragment; ``force_n`` is the sensor's Fz).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import TypeVar, overload

from teleop.core.frozen import fast_init

#: Bumped on any incompatible change of a message layout.
#: 2: SafetyStatus carries ``awaiting``, ``cause`` and ``clears``; OperatorCommand a ``reset`` flag.
SCHEMA_VERSION = 2


class SafetyState(IntEnum):
    """The slave supervisor's state (see docs/safety.md)."""

    DISABLED = 0  #: axis not servoed by the slave; no motion possible
    FOLLOWING = 1  #: admittance control follows the operator's command
    COLLISION_CLAMPED = 2  #: bone contact detected: motion toward the proximal fragment clamped
    HOLD = 3  #: a recoverable fault: decelerate within limits and hold position
    FAULT = 4  #: an unrecoverable fault: hold, then disable; needs a reset


class Awaiting(IntEnum):
    """What the slave waits for before it moves again (:attr:`SafetyStatus.awaiting`)."""

    NOTHING = 0  #: FOLLOWING: nothing
    CLEARING = 1  #: the cause is still present: wait for it to clear
    REPRESS = 2  #: release and press the deadman (the cause has cleared)
    PRESS = 3  #: press the deadman (released after the cause cleared)
    RESET = 4  #: FAULT: an operator reset request (master reset button, deadman released) or a restart
    CLAMP_RELEASE = 5  #: COLLISION_CLAMPED: retract or acknowledge


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """The master's command to the slave, sent at the master's loop rate.

    ``force_cmd_n``: the operator's commanded force along +x (the admittance
    controller's input). ``deadman``: the enable button is held; released means
    the slave must hold. ``acknowledge``: an explicit operator action that
    releases a collision clamp. ``reset``: the operator asks the slave to
    leave FAULT (honoured only in FAULT or DISABLED, with the axis at rest
    and no FAULT condition left; the master sends it only while the deadman
    is released).
    """

    t_s: float
    seq: int
    force_cmd_n: float
    deadman: bool
    acknowledge: bool = False
    #: the token the slave granted this master's claim (see :class:`ClaimReply`);
    #: the slave ignores commands that do not carry the current holder's token.
    token: int = 0
    reset: bool = False


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Liveness of a node; the slave's watchdog acts on the master's."""

    t_s: float
    seq: int
    node_id: str


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class Feedback:
    """The slave's state for force rendering, sent at the slave's feedback rate."""

    t_s: float
    seq: int
    force_n: float  #: measured reduction force (sensor Fz), latest estimate
    pos_m: float
    vel_mps: float
    kr_opt: float
    state: SafetyState


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """Published once when the detector fires (drives the master's collision cue)."""

    t_s: float
    seq: int
    kr_opt: float
    force_n: float
    pos_m: float


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class SafetyStatus:
    """Published on every supervisor state change and periodically.

    ``cause``: why the slave is in ``state`` — the fault(s) that put it there
    and any raised since, kept until the state is left (``COLLISION`` when
    clamped, ``NOT_ENABLED`` when disabled without a fault; empty only in
    FOLLOWING). ``clears``: what clears it, for a person (docs/safety.md,
    fault table); ``awaiting``: the same for a machine (the master's cue).
    """

    t_s: float
    seq: int
    state: SafetyState
    faults: tuple[str, ...] = ()  #: names of the active faults (docs/safety.md)
    detail: str = ""
    cause: str = ""
    clears: str = ""
    awaiting: Awaiting = Awaiting.NOTHING


@dataclass(frozen=True, slots=True)
class ClaimRequest:
    """A master asks the slave for exclusive command of the rig (or gives it back).

    Sent as the payload of a zenoh query on the rig's ``claim`` key; the slave
    answers with one :class:`ClaimReply`.
    """

    t_s: float
    seq: int
    master_id: str
    release: bool = False


@dataclass(frozen=True, slots=True)
class ClaimReply:
    """The slave's answer to a :class:`ClaimRequest`.

    ``granted`` with a non-zero ``token`` that the master puts in every
    :class:`OperatorCommand`; refused with the current ``holder`` and a
    ``reason`` a person can read.
    """

    t_s: float
    seq: int
    granted: bool
    token: int
    holder: str
    reason: str = ""


Message = (
    OperatorCommand
    | Heartbeat
    | Feedback
    | CollisionEvent
    | SafetyStatus
    | ClaimRequest
    | ClaimReply
)

#: Any one message class; lets :func:`decode` return the ``expected`` type.
M = TypeVar("M", bound=Message)

# ---------------------------------------------------------------------------
# Wire encoding
#
# Little-endian ``struct`` layouts, one per message type, behind a two-byte
# header ``(SCHEMA_VERSION, MessageType)``. Fixed-size messages are one
# ``pack``/``unpack`` call (a few hundred ns); strings are length-prefixed
# UTF-8. Decoding is strict: a wrong version, an unknown type, a wrong length,
# a non-finite time stamp, unknown flag bits or an out-of-range enum raise a
# :class:`WireError` subclass -- receivers count it and drop the payload.
# Any change to a layout below bumps SCHEMA_VERSION.
# ---------------------------------------------------------------------------


class MessageType(IntEnum):
    """The second header byte: which layout follows."""

    OPERATOR_COMMAND = 1
    HEARTBEAT = 2
    FEEDBACK = 3
    COLLISION_EVENT = 4
    SAFETY_STATUS = 5
    CLAIM_REQUEST = 6
    CLAIM_REPLY = 7


class WireError(ValueError):
    """A payload could not be encoded or decoded."""


class SchemaVersionError(WireError):
    """The payload was written with another :data:`SCHEMA_VERSION`."""


class MalformedMessage(WireError):
    """The payload is truncated, too long, of an unknown type or holds invalid values."""


_HEADER = struct.Struct("<BB")
_HEADER_SIZE = _HEADER.size
_STAMP = "dQ"  # t_s, seq: first in every body

_CMD = struct.Struct("<BB" + _STAMP + "dBQ")  # force_cmd_n, flags, token
_CMD_DEADMAN = 1 << 0
_CMD_ACK = 1 << 1
_CMD_RESET = 1 << 2
_FEEDBACK = struct.Struct("<BB" + _STAMP + "ddddB")  # force, pos, vel, kr_opt, state
_EVENT = struct.Struct("<BB" + _STAMP + "ddd")  # kr_opt, force, pos
_HEARTBEAT = struct.Struct("<BB" + _STAMP)  # + str8 node_id
_STATUS = struct.Struct("<BB" + _STAMP + "BBB")  # state, awaiting, n_faults; + n * str8, str16 detail, cause, clears
_CLAIM_REQ = struct.Struct("<BB" + _STAMP + "B")  # flags; + str8 master_id
_CLAIM_REQ_RELEASE = 1 << 0
_CLAIM_REP = struct.Struct("<BB" + _STAMP + "BQ")  # granted, token; + str8 holder, str16 reason
_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_STATES = frozenset(int(s) for s in SafetyState)
_AWAITING = frozenset(int(a) for a in Awaiting)


def _str8(text: str, field: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > 0xFF:
        raise WireError(f"{field} is {len(raw)} bytes of UTF-8; at most 255 fit")
    return _U8.pack(len(raw)) + raw


def _str16(text: str, field: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > 0xFFFF:
        raise WireError(f"{field} is {len(raw)} bytes of UTF-8; at most 65535 fit")
    return _U16.pack(len(raw)) + raw


def encode(message: Message) -> bytes:
    """Serialise one message with the schema header.

    Raises
    ------
    WireError
        A value does not fit its field (negative ``seq``, a string too long,
        an object that is not a message).
    """
    try:
        if isinstance(message, OperatorCommand):
            flags = ((_CMD_DEADMAN if message.deadman else 0) | (_CMD_ACK if message.acknowledge else 0)
                     | (_CMD_RESET if message.reset else 0))
            return _CMD.pack(
                SCHEMA_VERSION, MessageType.OPERATOR_COMMAND, message.t_s, message.seq,
                message.force_cmd_n, flags, message.token,
            )
        if isinstance(message, Feedback):
            return _FEEDBACK.pack(
                SCHEMA_VERSION, MessageType.FEEDBACK, message.t_s, message.seq, message.force_n,
                message.pos_m, message.vel_mps, message.kr_opt, int(message.state),
            )
        if isinstance(message, Heartbeat):
            return _HEARTBEAT.pack(
                SCHEMA_VERSION, MessageType.HEARTBEAT, message.t_s, message.seq
            ) + _str8(message.node_id, "Heartbeat.node_id")
        if isinstance(message, CollisionEvent):
            return _EVENT.pack(
                SCHEMA_VERSION, MessageType.COLLISION_EVENT, message.t_s, message.seq,
                message.kr_opt, message.force_n, message.pos_m,
            )
        if isinstance(message, SafetyStatus):
            if len(message.faults) > 0xFF:
                raise WireError(f"SafetyStatus.faults has {len(message.faults)} entries; at most 255 fit")
            parts = [
                _STATUS.pack(
                    SCHEMA_VERSION, MessageType.SAFETY_STATUS, message.t_s, message.seq,
                    int(message.state), int(message.awaiting), len(message.faults),
                )
            ]
            parts.extend(_str8(f, "SafetyStatus.faults[]") for f in message.faults)
            parts.append(_str16(message.detail, "SafetyStatus.detail"))
            parts.append(_str16(message.cause, "SafetyStatus.cause"))
            parts.append(_str16(message.clears, "SafetyStatus.clears"))
            return b"".join(parts)
        if isinstance(message, ClaimRequest):
            return _CLAIM_REQ.pack(
                SCHEMA_VERSION, MessageType.CLAIM_REQUEST, message.t_s, message.seq,
                _CLAIM_REQ_RELEASE if message.release else 0,
            ) + _str8(message.master_id, "ClaimRequest.master_id")
        if isinstance(message, ClaimReply):
            return (
                _CLAIM_REP.pack(
                    SCHEMA_VERSION, MessageType.CLAIM_REPLY, message.t_s, message.seq,
                    1 if message.granted else 0, message.token,
                )
                + _str8(message.holder, "ClaimReply.holder")
                + _str16(message.reason, "ClaimReply.reason")
            )
    except struct.error as exc:
        raise WireError(f"cannot encode {type(message).__name__}: {exc}") from None
    raise WireError(f"not a master-slave message: {type(message).__name__}")


class _Reader:
    """Cursor over the variable-length tail of a payload."""

    __slots__ = ("data", "pos", "what")

    def __init__(self, data: bytes, pos: int, what: str) -> None:
        self.data = data
        self.pos = pos
        self.what = what

    def _take(self, n: int, field: str) -> bytes:
        end = self.pos + n
        if end > len(self.data):
            raise MalformedMessage(f"{self.what}: truncated in {field}")
        chunk = self.data[self.pos : end]
        self.pos = end
        return chunk

    def str8(self, field: str) -> str:
        (n,) = _U8.unpack(self._take(1, field))
        return self._text(self._take(n, field), field)

    def str16(self, field: str) -> str:
        (n,) = _U16.unpack(self._take(2, field))
        return self._text(self._take(n, field), field)

    def _text(self, raw: bytes, field: str) -> str:
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise MalformedMessage(f"{self.what}: {field} is not UTF-8") from None

    def end(self) -> None:
        if self.pos != len(self.data):
            raise MalformedMessage(f"{self.what}: {len(self.data) - self.pos} unexpected trailing bytes")


def _fixed(layout: struct.Struct, data: bytes, what: str) -> tuple:
    if len(data) != layout.size:
        raise MalformedMessage(f"{what}: {len(data)} bytes, expected {layout.size}")
    return layout.unpack(data)


def _prefix(layout: struct.Struct, data: bytes, what: str) -> tuple:
    if len(data) < layout.size:
        raise MalformedMessage(f"{what}: {len(data)} bytes, expected at least {layout.size}")
    return layout.unpack_from(data)


def _check_stamp(t_s: float, what: str) -> None:
    if not math.isfinite(t_s):
        raise MalformedMessage(f"{what}: t_s is {t_s!r}, not a finite time in s")


def _check_state(state: int, what: str) -> SafetyState:
    if state not in _STATES:
        raise MalformedMessage(f"{what}: unknown safety state {state}")
    return SafetyState(state)


def message_type(data: bytes) -> MessageType:
    """Read and check only the header of a payload (version and type)."""
    if len(data) < _HEADER_SIZE:
        raise MalformedMessage(f"payload of {len(data)} bytes is shorter than the {_HEADER_SIZE}-byte header")
    version, kind = _HEADER.unpack_from(data)
    if version != SCHEMA_VERSION:
        raise SchemaVersionError(
            f"payload has schema version {version}, this node speaks {SCHEMA_VERSION} "
            "(update the older node)"
        )
    try:
        return MessageType(kind)
    except ValueError:
        raise MalformedMessage(f"unknown message type {kind}") from None


@overload
def decode(data: bytes | bytearray | memoryview, expected: type[M]) -> M: ...
@overload
def decode(data: bytes | bytearray | memoryview, expected: None = None) -> Message: ...
def decode(data: bytes | bytearray | memoryview, expected: type | None = None) -> Message:
    """Parse one payload written by :func:`encode`.

    Parameters
    ----------
    data
        The payload bytes.
    expected
        If given, the message class the caller accepts (e.g. the type bound to
        the key expression it arrived on); anything else is malformed.

    Raises
    ------
    SchemaVersionError
        Written by a node with another :data:`SCHEMA_VERSION`.
    MalformedMessage
        Anything else wrong with the payload.
    """
    data = bytes(data)
    kind = message_type(data)
    cls = _CLASSES[kind]
    if expected is not None and cls is not expected:
        raise MalformedMessage(f"expected {expected.__name__}, got {cls.__name__}")
    what = cls.__name__
    if kind is MessageType.OPERATOR_COMMAND:
        _, _, t_s, seq, force, flags, token = _fixed(_CMD, data, what)
        _check_stamp(t_s, what)
        if not math.isfinite(force):
            raise MalformedMessage(f"{what}: force_cmd_n is {force!r}, not a finite force in N")
        if flags & ~(_CMD_DEADMAN | _CMD_ACK | _CMD_RESET):
            raise MalformedMessage(f"{what}: unknown flag bits 0x{flags:02x}")
        return OperatorCommand(
            t_s, seq, force, bool(flags & _CMD_DEADMAN), bool(flags & _CMD_ACK), token, bool(flags & _CMD_RESET)
        )
    if kind is MessageType.FEEDBACK:
        _, _, t_s, seq, force, pos, vel, kr, state = _fixed(_FEEDBACK, data, what)
        _check_stamp(t_s, what)
        return Feedback(t_s, seq, force, pos, vel, kr, _check_state(state, what))
    if kind is MessageType.COLLISION_EVENT:
        _, _, t_s, seq, kr, force, pos = _fixed(_EVENT, data, what)
        _check_stamp(t_s, what)
        return CollisionEvent(t_s, seq, kr, force, pos)
    if kind is MessageType.HEARTBEAT:
        _, _, t_s, seq = _prefix(_HEARTBEAT, data, what)
        _check_stamp(t_s, what)
        rd = _Reader(data, _HEARTBEAT.size, what)
        node_id = rd.str8("node_id")
        rd.end()
        return Heartbeat(t_s, seq, node_id)
    if kind is MessageType.SAFETY_STATUS:
        _, _, t_s, seq, state, awaiting, n_faults = _prefix(_STATUS, data, what)
        _check_stamp(t_s, what)
        if awaiting not in _AWAITING:
            raise MalformedMessage(f"{what}: unknown awaiting value {awaiting}")
        rd = _Reader(data, _STATUS.size, what)
        faults = tuple(rd.str8("faults[]") for _ in range(n_faults))
        detail = rd.str16("detail")
        cause = rd.str16("cause")
        clears = rd.str16("clears")
        rd.end()
        return SafetyStatus(t_s, seq, _check_state(state, what), faults, detail, cause, clears, Awaiting(awaiting))
    if kind is MessageType.CLAIM_REQUEST:
        _, _, t_s, seq, flags = _prefix(_CLAIM_REQ, data, what)
        _check_stamp(t_s, what)
        if flags & ~_CLAIM_REQ_RELEASE:
            raise MalformedMessage(f"{what}: unknown flag bits 0x{flags:02x}")
        rd = _Reader(data, _CLAIM_REQ.size, what)
        master_id = rd.str8("master_id")
        rd.end()
        return ClaimRequest(t_s, seq, master_id, bool(flags & _CLAIM_REQ_RELEASE))
    # CLAIM_REPLY: the last member of MessageType
    _, _, t_s, seq, granted, token = _prefix(_CLAIM_REP, data, what)
    _check_stamp(t_s, what)
    if granted not in (0, 1):
        raise MalformedMessage(f"{what}: granted is {granted}, expected 0 or 1")
    rd = _Reader(data, _CLAIM_REP.size, what)
    holder = rd.str8("holder")
    reason = rd.str16("reason")
    rd.end()
    return ClaimReply(t_s, seq, bool(granted), token, holder, reason)


_CLASSES: dict[MessageType, type] = {
    MessageType.OPERATOR_COMMAND: OperatorCommand,
    MessageType.HEARTBEAT: Heartbeat,
    MessageType.FEEDBACK: Feedback,
    MessageType.COLLISION_EVENT: CollisionEvent,
    MessageType.SAFETY_STATUS: SafetyStatus,
    MessageType.CLAIM_REQUEST: ClaimRequest,
    MessageType.CLAIM_REPLY: ClaimReply,
}
