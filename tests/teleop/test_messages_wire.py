"""Wire encoding of the master-slave messages: round trips and rejection of bad payloads."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from teleop.protocol import messages as m

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
anyfloat = st.floats(width=64)
seqs = st.integers(min_value=0, max_value=2**64 - 1)
states = st.sampled_from(list(m.SafetyState))
short_text = st.text(max_size=40)

commands = st.builds(m.OperatorCommand, finite, seqs, finite, st.booleans(), st.booleans(), seqs, st.booleans())
heartbeats = st.builds(m.Heartbeat, finite, seqs, short_text)
events = st.builds(m.CollisionEvent, finite, seqs, anyfloat, anyfloat, anyfloat)
statuses = st.builds(
    m.SafetyStatus, finite, seqs, states, st.lists(short_text, max_size=5).map(tuple), st.text(max_size=200),
    st.text(max_size=100), st.text(max_size=200), st.sampled_from(list(m.Awaiting)),
)
claims = st.builds(m.ClaimRequest, finite, seqs, short_text, st.booleans())
replies = st.builds(m.ClaimReply, finite, seqs, st.booleans(), seqs, short_text, st.text(max_size=100))
feedbacks = st.builds(m.Feedback, finite, seqs, anyfloat, anyfloat, anyfloat, anyfloat, states)
any_message = st.one_of(commands, heartbeats, events, statuses, claims, replies, feedbacks)


def _same(a: object, b: object) -> bool:
    """Field-wise equality where NaN equals NaN (measurements may legitimately be NaN)."""
    if type(a) is not type(b):
        return False
    for name in a.__slots__:  # type: ignore[attr-defined]
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


@given(any_message)
def test_every_message_round_trips(msg: m.Message) -> None:
    data = m.encode(msg)
    assert data[0] == m.SCHEMA_VERSION
    back = m.decode(data)
    assert _same(back, msg)
    assert m.decode(data, expected=type(msg)) is not None


def test_fixed_messages_are_compact() -> None:
    assert len(m.encode(m.OperatorCommand(0.0, 0, 0.0, True))) == 35
    assert len(m.encode(m.Feedback(0.0, 0, 0.0, 0.0, 0.0, 0.0, m.SafetyState.FOLLOWING))) == 51
    assert len(m.encode(m.CollisionEvent(0.0, 0, 0.0, 0.0, 0.0))) == 42


def test_enum_and_bool_types_survive() -> None:
    back = m.decode(m.encode(m.Feedback(1.0, 1, -2.0, 0.1, 0.0, 3.5, m.SafetyState.COLLISION_CLAMPED)))
    assert back.state is m.SafetyState.COLLISION_CLAMPED
    cmd = m.decode(m.encode(m.OperatorCommand(1.0, 1, 2.0, deadman=False, acknowledge=True, token=9)))
    assert cmd.deadman is False and cmd.acknowledge is True and cmd.token == 9


def test_old_constructor_without_token_still_works() -> None:
    assert m.OperatorCommand(0.0, 1, 2.0, True).token == 0


def test_schema_2_status_names_the_cause_and_commands_carry_a_reset_request() -> None:
    st_ = m.SafetyStatus(1.0, 2, m.SafetyState.FAULT, ("PLANT_FAULT",), "", "PLANT_FAULT",
                         "operator reset once PLANT_FAULT is gone, or restart the slave", m.Awaiting.RESET)
    back = m.decode(m.encode(st_), expected=m.SafetyStatus)
    assert back.cause == "PLANT_FAULT" and back.awaiting is m.Awaiting.RESET and "reset" in back.clears
    cmd = m.decode(m.encode(m.OperatorCommand(1.0, 1, 0.0, False, reset=True)), expected=m.OperatorCommand)
    assert cmd.reset is True and cmd.deadman is False
    # a version-1 status (no awaiting byte, no cause/clears) is refused by version, not misread
    v1 = bytearray(m.encode(st_))
    v1[0] = 1
    with pytest.raises(m.SchemaVersionError, match="schema version 1"):
        m.decode(bytes(v1))


def test_wrong_schema_version_is_a_clear_error() -> None:
    data = bytearray(m.encode(m.Heartbeat(1.0, 1, "master-a")))
    data[0] = m.SCHEMA_VERSION + 1
    with pytest.raises(m.SchemaVersionError, match=rf"schema version {m.SCHEMA_VERSION + 1}.*speaks {m.SCHEMA_VERSION}"):
        m.decode(bytes(data))


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"", "shorter than the 2-byte header"),
        (b"\x01", "shorter than the 2-byte header"),
        (bytes([m.SCHEMA_VERSION, 99]), "unknown message type 99"),
        (m.encode(m.OperatorCommand(1.0, 1, 2.0, True))[:-1], "OperatorCommand: 34 bytes, expected 35"),
        (m.encode(m.OperatorCommand(1.0, 1, 2.0, True)) + b"\0", "36 bytes, expected 35"),
        (m.encode(m.Heartbeat(1.0, 1, "abc"))[:-1], "truncated in node_id"),
        (m.encode(m.Heartbeat(1.0, 1, "abc")) + b"x", "1 unexpected trailing bytes"),
        (m.encode(m.SafetyStatus(1.0, 1, m.SafetyState.HOLD, ("a",), "d"))[:-2], "truncated"),
    ],
)
def test_malformed_payloads_are_rejected(payload: bytes, match: str) -> None:
    with pytest.raises(m.MalformedMessage, match=match):
        m.decode(payload)


def test_non_finite_stamp_and_command_are_rejected() -> None:
    with pytest.raises(m.MalformedMessage, match="t_s is nan"):
        m.decode(m.encode(m.Heartbeat(math.nan, 1, "a")))
    with pytest.raises(m.MalformedMessage, match="force_cmd_n is inf"):
        m.decode(m.encode(m.OperatorCommand(1.0, 1, math.inf, True)))


def test_unknown_flags_and_states_are_rejected() -> None:
    data = bytearray(m.encode(m.OperatorCommand(1.0, 1, 2.0, True)))
    data[2 + 8 + 8 + 8] = 0x80  # the flags byte
    with pytest.raises(m.MalformedMessage, match="unknown flag bits 0x80"):
        m.decode(bytes(data))
    data = bytearray(m.encode(m.Feedback(1.0, 1, 0.0, 0.0, 0.0, 0.0, m.SafetyState.HOLD)))
    data[-1] = 17
    with pytest.raises(m.MalformedMessage, match="unknown safety state 17"):
        m.decode(bytes(data))


def test_invalid_utf8_is_rejected() -> None:
    data = m.encode(m.Heartbeat(1.0, 1, "ab"))[:-2] + b"\xff\xfe"
    with pytest.raises(m.MalformedMessage, match="node_id is not UTF-8"):
        m.decode(data)


def test_type_bound_to_a_key_is_enforced() -> None:
    with pytest.raises(m.MalformedMessage, match="expected Feedback, got Heartbeat"):
        m.decode(m.encode(m.Heartbeat(1.0, 1, "a")), expected=m.Feedback)


def test_encode_rejects_what_does_not_fit() -> None:
    with pytest.raises(m.WireError, match="cannot encode OperatorCommand"):
        m.encode(m.OperatorCommand(1.0, -1, 2.0, True))
    with pytest.raises(m.WireError, match="node_id is 300 bytes"):
        m.encode(m.Heartbeat(1.0, 1, "x" * 300))
    with pytest.raises(m.WireError, match="not a master-slave message: str"):
        m.encode("hello")  # type: ignore[arg-type]


@given(st.binary(max_size=80))
def test_random_bytes_never_raise_anything_but_wire_errors(data: bytes) -> None:
    try:
        m.decode(data)
    except m.WireError:
        pass


@given(any_message, st.integers(min_value=0, max_value=400), st.integers(min_value=0, max_value=255))
def test_bit_flips_decode_or_raise_wire_errors(msg: m.Message, index: int, value: int) -> None:
    data = bytearray(m.encode(msg))
    data[index % len(data)] = value
    try:
        m.decode(bytes(data))
    except m.WireError:
        pass


def test_header_layout_is_version_then_type() -> None:
    data = m.encode(m.CollisionEvent(2.5, 7, 12.0, -3.0, 0.004))
    version, kind, t_s, seq = struct.unpack_from("<BBdQ", data)
    assert (version, kind, t_s, seq) == (m.SCHEMA_VERSION, m.MessageType.COLLISION_EVENT, 2.5, 7)
    assert m.message_type(data) is m.MessageType.COLLISION_EVENT
