"""Signing over real UDP: unsigned, wrong key, replayed and bit-flipped commands are dropped and counted."""

from __future__ import annotations

import os
import socket

import pytest

from plant.dialect import convert
from plant.interface import AxisCommand, AxisMode
from plant.link import PlantLink
from plant.signing import SignatureVerifier, Verdict, load_key, new_key_file
from teleop.core.errors import UserError

from .conftest import url_of, wait_for

CMD = AxisCommand(0.5, AxisMode.VELOCITY, 0.002, 0.01, 40.0, 1)


def _commands(ep, got):
    for _, m in ep.receive():
        if m.get_type() == "RIG_AXIS_COMMAND":
            got.append(convert.decode(m))
    return got


def _drain_until(ep, counter_name, at_least=1, got=None):
    got = [] if got is None else got
    assert wait_for(lambda: (_commands(ep, got), getattr(ep.counters, counter_name) >= at_least)[1])
    return got


def test_signed_command_accepted(fake_rig, key, key_file):
    rig = fake_rig(key)
    with PlantLink.open(url_of(rig), key_file=key_file) as link:
        link.send(CMD)
        got = []
        assert wait_for(lambda: bool(_commands(rig, got)))
    assert got[0].seq == 1 and rig.counters.errors == 0


def test_unsigned_command_dropped_but_unsigned_heartbeat_accepted(fake_rig, key):
    rig = fake_rig(key)
    with PlantLink.open(url_of(rig)) as link:  # no key: heartbeat + command unsigned
        link.send(CMD)
        got = _drain_until(rig, "unsigned_dropped")
    assert got == []
    assert rig.counters.unsigned_dropped == 1
    assert rig.counters.rx_frames == 1  # the HEARTBEAT


def test_wrong_key_dropped(fake_rig, key, tmp_path):
    rig = fake_rig(key)
    other = new_key_file(tmp_path / "other.key")
    with PlantLink.open(url_of(rig), key_file=other) as link:
        link.send(CMD)
        got = _drain_until(rig, "bad_signature", 2)  # heartbeat and command
    assert got == [] and rig.counters.bad_signature == 2


def _raw_client(rig):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(rig.transport.local_address)
    return sock


def _signed_frame(key, cmd=CMD):
    from plant.endpoint import MavEndpoint

    class _Null:
        datagrams = True

        def send(self, data):
            return 0

        def recv(self):
            return []

        def close(self):
            pass

    ep = MavEndpoint(_Null(), source_system=255, source_component=190, key=key)
    return ep.pack(convert.axis_command_msg(cmd, 1, 1))


def test_replayed_command_dropped(fake_rig, key):
    rig = fake_rig(key)
    frame = _signed_frame(key)
    with _raw_client(rig) as sock:
        sock.send(frame)
        got = []
        assert wait_for(lambda: bool(_commands(rig, got)))
        sock.send(frame)  # an attacker replays the captured bytes
        _drain_until(rig, "replayed", got=got)
    assert len(got) == 1 and rig.counters.replayed == 1


def test_bit_flipped_commands_dropped(fake_rig, key):
    rig = fake_rig(key)
    frame = bytearray(_signed_frame(key))
    payload_flip = bytearray(frame)
    payload_flip[12] ^= 0x10  # inside the payload: CRC fails
    sig_flip = bytearray(frame)
    sig_flip[-1] ^= 0x01  # inside the signature: CRC fine, signature wrong
    crc_fixed_flip = bytearray(_signed_frame(key, AxisCommand(0.5, AxisMode.VELOCITY, 0.004, 0.01, 40.0, 2)))
    crc_fixed_flip[-13] ^= 0x02  # link id changed: signature covers it
    with _raw_client(rig) as sock:
        for f in (payload_flip, sig_flip, crc_fixed_flip):
            sock.send(bytes(f))
        got = []
        assert wait_for(lambda: (_commands(rig, got), rig.counters.errors >= 3)[1])
    assert got == []
    assert rig.counters.malformed == 1 and rig.counters.bad_signature == 2


def test_forged_future_timestamp_does_not_lock_out_the_real_sender(key):
    """pymavlink's own check stores a stream's timestamp before verifying the hash; ours must not."""
    v = SignatureVerifier(key)
    good = bytearray(_signed_frame(key))
    forged = bytearray(good)
    forged[-12:-6] = (2**48 - 1).to_bytes(6, "little")
    assert v.check(forged, 48000, 255, 190) is Verdict.BAD_SIGNATURE
    assert v.check(good, 48000, 255, 190) is Verdict.ACCEPT


def test_stale_capture_refused_by_a_fresh_verifier(key):
    frame = _signed_frame(key)
    later = SignatureVerifier(key, now_timestamp=SignatureVerifier(key).now_timestamp + 61 * 100_000)
    assert later.check(frame, 48000, 255, 190) is Verdict.REPLAY


def test_key_file_permissions_and_size(tmp_path):
    p = tmp_path / "k"
    p.write_bytes(os.urandom(32))
    os.chmod(p, 0o644)
    with pytest.raises(UserError, match="chmod 600") as exc:
        load_key(p)
    assert "\n" not in str(exc.value)
    os.chmod(p, 0o600)
    assert len(load_key(p)) == 32
    short = tmp_path / "short"
    short.write_bytes(b"x" * 31)
    os.chmod(short, 0o600)
    with pytest.raises(UserError, match="31 bytes"):
        load_key(short)
    with pytest.raises(UserError):
        load_key(tmp_path / "missing")
    made = new_key_file(tmp_path / "new.key")
    assert (made.stat().st_mode & 0o777) == 0o600 and len(load_key(made)) == 32
    with pytest.raises(UserError, match="exists"):
        new_key_file(made)
