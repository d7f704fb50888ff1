"""The telemetry channels: each topic's message and JSON schema, defined once.

Every channel a node shows live (Foxglove WebSocket) or records (MCAP) is a
:class:`ChannelSpec` here: a topic, a schema name and the dataclass whose
fields it carries. The JSON schema and the record encoder are *derived* from
that dataclass (:func:`json_schema`, :func:`record_of`), so the rig's values
(:mod:`plant.interface`) and the master-slave messages (:mod:`teleop.protocol.messages`)
appear under exactly their own field names and units (``force_n``, ``pos_m``,
``vel_mps``, ``t_s``); a field added there appears here without an edit.

Derivation rules: ``float`` -> ``number`` (a NaN/inf is left out of the
record: JSON has no such numbers), ``int`` -> ``integer``, ``bool`` -> ``boolean``, ``str``
-> ``string``, ``tuple[str, ...]`` -> array of strings; an ``IntEnum`` field
is written twice — its code (``state``, plottable) and its name
(``state_name``); an ``IntFlag`` field as its bits and ``<field>_names``
(``"A|B"``); an ``Optional`` field that is None is left out. Each property has
one ``type``, never a list such as ``["number", "null"]``: the JSON-schema
reader of Foxglove-lineage viewers (Lichtblick's ``parseJsonSchema``) refuses a
list ("Unsupported type") and then decodes no message of the channel, so an
absent property, not ``null``, says "no value" (no property is ``required``).
Every record also carries ``session_t_s``: seconds since the
recording node's session started (its monotonic clock), the time base of the
CSV and the plots.

Telemetry-only values (detector score with its threshold, fault edges, link
statistics, raw MAVLink frames, cue changes) are small frozen dataclasses
below; log lines use Foxglove's well-known ``foxglove.Log`` layout so its Log
panel shows them.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import json
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from plant.interface import AxisState, ForceSample
from teleop.core.jsonable import finite_or_none
from teleop.protocol.stats import StreamSummary
from teleop.protocol.messages import CollisionEvent, Feedback, OperatorCommand, SafetyStatus

#: Bumped on any incompatible change of a channel's fields (written into channel metadata).
TELEMETRY_VERSION = 1


# ---------------------------------------------------------------------------
# telemetry-only values
# ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class DetectorScore:
    """The slope-ratio detector after a force sample: its score and the threshold it is compared with."""

    t_s: float  #: the force sample's time (sensor clock)
    kr_opt: float  #: KR_opt (paper Eq. 11), dimensionless
    threshold: float  #: the detector fires when kr_opt exceeds this
    armed: bool  #: enough history (a + b samples) to decide
    clamp_engaged: bool  #: the collision clamp holds motion toward the proximal fragment


@dataclass(frozen=True, slots=True)
class FaultChange:
    """A fault raised (``active``) or cleared, at the control period that saw it."""

    t_s: float
    fault: str  #: the fault's name (docs/safety.md)
    active: bool


@dataclass(frozen=True, slots=True)
class LinkLatency:
    """One received stream's one-way latency, jitter and loss (:class:`teleop.protocol.stats.StreamSummary`)."""

    t_s: float
    stream: str  #: e.g. ``command`` (at the slave), ``feedback`` (at the master)
    summary: StreamSummary


@dataclass(frozen=True, slots=True)
class MavlinkFrame:
    """One raw MAVLink frame as on the wire (signature included): the tlog record, losslessly."""

    unix_s: float  #: the tlog record's timestamp (wall clock)
    frame: bytes


@dataclass(frozen=True, slots=True)
class CueChange:
    """The master's haptic cue changed (``NONE``, ``COLLISION``, ``LINK_LOST``, …)."""

    t_s: float
    cue: str


@dataclass(frozen=True, slots=True)
class LogLine:
    """A log record of the node (``logging``)."""

    unix_s: float
    level: int  #: Python logging level (10 DEBUG … 50 CRITICAL)
    name: str  #: the logger
    message: str
    file: str
    line: int


# ---------------------------------------------------------------------------
# derivation
# ---------------------------------------------------------------------------
def _field_codec(name: str, tp: Any) -> tuple[dict[str, Any], Callable[[Any, dict[str, Any]], None]]:
    """The JSON-schema properties of one field and a writer that puts its value into a record."""
    if isinstance(tp, type) and issubclass(tp, enum.IntFlag):
        names = [m.name for m in tp if m.name and m.value]

        def put_flag(v: Any, out: dict[str, Any], tp: Any = tp) -> None:
            bits = int(v)
            out[name] = bits
            out[name + "_names"] = "|".join(m.name for m in tp if m.value and bits & m.value and m.name)

        return ({name: {"type": "integer", "description": f"bits of {tp.__name__}"},
                 name + "_names": {"type": "string", "description": f"set bits of {tp.__name__}: {', '.join(names)}"}},
                put_flag)
    if isinstance(tp, type) and issubclass(tp, enum.IntEnum):
        def put_enum(v: Any, out: dict[str, Any], tp: Any = tp) -> None:
            out[name] = int(v)
            out[name + "_name"] = tp(v).name

        return ({name: {"type": "integer", "description": ", ".join(f"{m.value} {m.name}" for m in tp)},
                 name + "_name": {"type": "string", "enum": [m.name for m in tp]}}, put_enum)
    if tp is float:
        def put_float(v: Any, out: dict[str, Any]) -> None:
            f = finite_or_none(v)
            if f is not None:  # NaN/inf: no value (see the module's derivation rules)
                out[name] = f

        return {name: {"type": "number"}}, put_float
    if tp is bool:
        def put_bool(v: Any, out: dict[str, Any]) -> None:
            out[name] = bool(v)

        return {name: {"type": "boolean"}}, put_bool
    if tp is int:
        def put_int(v: Any, out: dict[str, Any]) -> None:
            out[name] = int(v)

        return {name: {"type": "integer"}}, put_int
    if tp is str:
        def put_str(v: Any, out: dict[str, Any]) -> None:
            out[name] = str(v)

        return {name: {"type": "string"}}, put_str
    if tp is bytes:
        def put_bytes(v: Any, out: dict[str, Any]) -> None:
            out[name] = base64.b64encode(bytes(v)).decode("ascii")

        return {name: {"type": "string", "contentEncoding": "base64"}}, put_bytes
    if typing.get_origin(tp) is tuple and typing.get_args(tp)[:1] == (str,):
        def put_strs(v: Any, out: dict[str, Any]) -> None:
            out[name] = [str(x) for x in v]

        return {name: {"type": "array", "items": {"type": "string"}}}, put_strs
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):  # nested (LinkLatency.summary): its fields flattened into this record
        props, writers = _codecs(tp, ())

        def put_nested(v: Any, out: dict[str, Any]) -> None:
            for attr, write in writers:
                write(getattr(v, attr), out)

        return props, put_nested
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:  # Optional[X]: X's properties, left out when None
            props, put = _field_codec(name, args[0])

            def put_optional(v: Any, out: dict[str, Any], put: Any = put) -> None:
                if v is not None:
                    put(v, out)

            return props, put_optional
    raise TypeError(f"telemetry: no JSON mapping for field {name!r} of type {tp!r}")


def _codecs(cls: type, exclude: tuple[str, ...]) -> tuple[dict[str, Any], list[tuple[str, Callable[[Any, dict[str, Any]], None]]]]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    writers: list[tuple[str, Callable[[Any, dict[str, Any]], None]]] = []
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        p, w = _field_codec(f.name, hints[f.name])
        props.update(p)
        writers.append((f.name, w))
    return props, writers


@dataclass(frozen=True, eq=False)
class ChannelSpec:
    """One telemetry channel: topic, schema name, the dataclass it carries.

    Parameters
    ----------
    topic
        The Foxglove/MCAP topic, ``/<node side>/<what>``.
    schema_name
        The schema's name (``fracture.<Type>``; ``foxglove.Log`` for log lines).
    cls
        The dataclass whose fields the records carry (``None`` with ``schema``:
        a hand-written schema and ``encode``).
    description
        One line for the schema's ``description``.
    exclude
        Fields of ``cls`` not shown (``OperatorCommand.token``: the claim's
        secret is nobody's business on a dashboard).
    live
        Also served on the Foxglove WebSocket (raw MAVLink frames: recorded only).
    live_max_hz
        Served live at most this often (None: every message); the recording keeps
        every one. The live server drops the *oldest* queued messages of a client
        that falls behind, whatever their channel: without a cap the 1 kHz axis
        state and the 500 Hz feedback crowd out the 100 Hz force samples (a client
        reading 250 messages/s got 82 force samples in 6 s; measured).
    """

    topic: str
    schema_name: str
    cls: type | None
    description: str
    exclude: tuple[str, ...] = ()
    live: bool = True
    live_max_hz: float | None = None
    schema: dict[str, Any] | None = None
    encode: Callable[[Any], dict[str, Any]] | None = None

    def __post_init__(self) -> None:
        if self.cls is not None:
            props, writers = _codecs(self.cls, self.exclude)
            props = {"session_t_s": {"type": "number", "description": "s since the node's session started"},
                     **props}
            # nothing "required": a float without a finite value and a None are left out of a record
            schema = {"title": self.schema_name, "description": self.description, "type": "object",
                      "properties": props}
            object.__setattr__(self, "schema", schema)
            object.__setattr__(self, "_writers", tuple(writers))
        elif self.schema is None or self.encode is None:
            raise TypeError(f"channel {self.topic}: give cls, or schema and encode")

    @property
    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, separators=(",", ":")).encode()

    def record(self, value: Any, session_t_s: float) -> dict[str, Any]:
        """The JSON record of one value (a ``cls`` instance)."""
        if self.encode is not None:
            return self.encode(value)
        t = finite_or_none(session_t_s)
        out: dict[str, Any] = {} if t is None else {"session_t_s": t}
        for attr, write in self._writers:  # type: ignore[attr-defined]  # set in __post_init__
            write(getattr(value, attr), out)
        return out

    def payload(self, value: Any, session_t_s: float) -> bytes:
        """The record as compact JSON bytes (what a sink writes)."""
        return json.dumps(self.record(value, session_t_s), separators=(",", ":"), allow_nan=False).encode()


def record_of(spec: ChannelSpec, value: Any, session_t_s: float = 0.0) -> dict[str, Any]:
    """Shorthand for :meth:`ChannelSpec.record`."""
    return spec.record(value, session_t_s)


def json_schema(spec: ChannelSpec) -> dict[str, Any]:
    """The channel's JSON schema (a dict)."""
    assert spec.schema is not None
    return spec.schema


# foxglove.Log (well-known schema): level 1 UNKNOWN, 2 DEBUG … 5 ERROR, 6 FATAL
_FOXGLOVE_LOG_LEVELS = ((40, 5), (30, 4), (20, 3), (10, 2))
_LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log line of the node (Foxglove's well-known Log schema)",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "level": {"type": "integer", "description": "1 UNKNOWN, 2 DEBUG, 3 INFO, 4 WARNING, 5 ERROR, 6 FATAL"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}


def _encode_log(v: LogLine) -> dict[str, Any]:
    sec = math.floor(v.unix_s)
    level = 6 if v.level >= 50 else next((fox for py, fox in _FOXGLOVE_LOG_LEVELS if v.level >= py), 1)
    return {"timestamp": {"sec": int(sec), "nsec": int((v.unix_s - sec) * 1e9)}, "level": level,
            "message": v.message, "name": v.name, "file": v.file, "line": v.line}


_MAVLINK_SCHEMA: dict[str, Any] = {
    "title": "fracture.MavlinkFrame",
    "description": "one raw MAVLink frame exactly as on the wire (the tlog record): decode with plant.dialect",
    "type": "object",
    "properties": {
        "unix_us": {"type": "integer", "description": "the tlog timestamp, microseconds since the epoch"},
        "msgid": {"type": "integer"}, "sysid": {"type": "integer"}, "compid": {"type": "integer"},
        "frame": {"type": "string", "contentEncoding": "base64"},
    },
}


def _encode_mavlink(v: MavlinkFrame) -> dict[str, Any]:
    fr = v.frame
    if fr[:1] == b"\xfd" and len(fr) >= 10:  # MAVLink 2: sysid 5, compid 6, msgid 7..9 (LE)
        sysid, compid, msgid = fr[5], fr[6], fr[7] | fr[8] << 8 | fr[9] << 16
    elif fr[:1] == b"\xfe" and len(fr) >= 6:
        sysid, compid, msgid = fr[3], fr[4], fr[5]
    else:
        sysid = compid = msgid = -1
    return {"unix_us": max(0, int(v.unix_s * 1e6)), "msgid": msgid, "sysid": sysid, "compid": compid,
            "frame": base64.b64encode(fr).decode("ascii")}


# ---------------------------------------------------------------------------
# the catalogue
# ---------------------------------------------------------------------------
RIG_FORCE = ChannelSpec("/rig/force", "fracture.ForceSample", ForceSample,
                        "every force-sensor sample the slave received, once each (sensor clock t_s)")
#: the live cap of the high-rate channels (the force sensor's rate: a plot shows no more)
LIVE_MAX_HZ = 100.0
RIG_AXIS = ChannelSpec("/rig/axis", "fracture.AxisState", AxisState, "drive telemetry: position, velocity, faults",
                       live_max_hz=LIVE_MAX_HZ)
RIG_MAVLINK = ChannelSpec("/rig/mavlink", "fracture.MavlinkFrame", None,
                          "raw MAVLink frames", live=False, schema=_MAVLINK_SCHEMA, encode=_encode_mavlink)
DETECTOR = ChannelSpec("/slave/detector", "fracture.DetectorScore", DetectorScore,
                       "the slope-ratio detector's KR_opt after each force sample, with its threshold")
FEEDBACK = ChannelSpec("/slave/feedback", "fracture.Feedback", Feedback,
                       "the slave's feedback to the master (force estimate, position, KR_opt, state)",
                       live_max_hz=LIVE_MAX_HZ)
SAFETY = ChannelSpec("/slave/safety", "fracture.SafetyStatus", SafetyStatus,
                     "the supervisor's state, active faults and why (on change and at 10 Hz)")
COLLISION = ChannelSpec("/slave/collision", "fracture.CollisionEvent", CollisionEvent,
                        "one message per detected bone collision")
FAULTS = ChannelSpec("/slave/faults", "fracture.FaultChange", FaultChange, "each fault raised or cleared")
OPERATOR_COMMAND = ChannelSpec("/operator/command", "fracture.OperatorCommand", OperatorCommand,
                               "the operator's command (force, deadman, acknowledge) as the node saw it",
                               exclude=("token",), live_max_hz=LIVE_MAX_HZ)
LINK_LATENCY = ChannelSpec("/link/latency", "fracture.LinkLatency", LinkLatency,
                           "one-way latency (ms), jitter and loss of each received stream, once per second")
CUE = ChannelSpec("/master/cue", "fracture.CueChange", CueChange, "the master's haptic cue, on change")
LOG = ChannelSpec("/log", "foxglove.Log", None, "log lines", schema=_LOG_SCHEMA, encode=_encode_log)

#: the slave's channels (``slave --foxglove/--record``, ``demo``)
SLAVE_CHANNELS: tuple[ChannelSpec, ...] = (
    RIG_FORCE, RIG_AXIS, RIG_MAVLINK, DETECTOR, FEEDBACK, SAFETY, COLLISION, FAULTS,
    OPERATOR_COMMAND, LINK_LATENCY, LOG,
)
#: the master's channels (what it sent and received)
MASTER_CHANNELS: tuple[ChannelSpec, ...] = (
    OPERATOR_COMMAND, FEEDBACK, SAFETY, COLLISION, FAULTS, LINK_LATENCY, CUE, LOG,
)
#: a passive observer's channels (what the rig publishes over zenoh)
OBSERVER_CHANNELS: tuple[ChannelSpec, ...] = (
    OPERATOR_COMMAND, FEEDBACK, SAFETY, COLLISION, FAULTS, LINK_LATENCY, LOG,
)
