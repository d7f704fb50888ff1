"""tlog: every frame of a link recorded, read back identical, by us and by pymavlink's tools."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

from plant.dialect import convert
from plant.interface import AxisCommand, AxisMode, ForceSample
from plant.link import PlantLink
from plant.tlog import TlogWriter, read_force_curve, read_tlog
from teleop.core.errors import UserError

from .conftest import url_of, wait_for


def _session(fake_rig, tmp_path, key=None, key_file=None, n=50):
    rig = fake_rig(key)
    path = tmp_path / "session.tlog"
    sent = []
    with PlantLink.open(url_of(rig), key_file=key_file, tlog=path) as link:
        link.send(AxisCommand(0.0, AxisMode.VELOCITY, 0.003, 0.01, 40.0, 1))
        assert wait_for(lambda: bool(rig.receive()))
        for i in range(n):
            sent.append(rig.send(convert.encode(ForceSample(0.01 * i, 0.8 - 0.01 * i, i))))
        got = []
        assert wait_for(lambda: (got.extend(link.poll()), len(got) >= n)[1])
    return path, sent


def test_tlog_write_read_identical(fake_rig, tmp_path, key, key_file):
    path, sent = _session(fake_rig, tmp_path, key, key_file)
    records = read_tlog(path)
    kinds = [r.msg.get_type() for r in records]
    assert kinds[:2] == ["HEARTBEAT", "RIG_AXIS_COMMAND"]
    rx_frames = [r.frame for r in records if r.msg.get_type() == "RIG_FORCE_SAMPLE"]
    assert rx_frames == sent  # byte for byte, signatures included
    stamps = [r.unix_s for r in records]
    assert stamps == sorted(stamps) and stamps[0] > 1.7e9  # Unix microseconds
    t, f = read_force_curve(path)
    np.testing.assert_allclose(t, 0.01 * np.arange(50), atol=1e-6)
    np.testing.assert_allclose(f, 0.8 - 0.01 * np.arange(50), rtol=1e-6)


def test_pymavlink_mavutil_reads_our_tlog(fake_rig, tmp_path):
    from pymavlink import mavutil

    path, sent = _session(fake_rig, tmp_path, n=10)
    before = mavutil.current_dialect
    try:
        log = mavutil.mavlink_connection(str(path), dialect="fracture_rig")
        frames = []
        while (m := log.recv_match(type="RIG_FORCE_SAMPLE")) is not None:
            frames.append(bytes(m.get_msgbuf()))
        log.close()
    finally:
        mavutil.set_dialect(before)  # mavutil's dialect is process-global
    assert frames == sent


def test_mavlogdump_command_documented_in_protocol_md_works(fake_rig, tmp_path):
    path, _ = _session(fake_rig, tmp_path, n=5)
    out = subprocess.run(
        [sys.executable, "-m", "plant.mavlogdump", "--types", "RIG_FORCE_SAMPLE", "--format", "csv", str(path)],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout.splitlines()
    assert out[0].startswith("timestamp,RIG_FORCE_SAMPLE.time_usec")
    assert len(out) == 6


def test_corrupt_or_empty_tlogs_are_one_line_user_errors(tmp_path):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 8 + b"not a frame at all" * 10)
    with pytest.raises(UserError, match="not a MAVLink tlog") as exc:
        read_force_curve(junk)
    assert "\n" not in str(exc.value)
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="no RIG_FORCE_SAMPLE"):
        read_force_curve(empty)
    with pytest.raises(UserError):
        read_force_curve(tmp_path / "missing.tlog")
    good = tmp_path / "crc.tlog"
    frame = bytearray(_pack(ForceSample(0.0, 1.0, 0)))
    frame[12] ^= 0x40
    good.write_bytes(struct.pack(">Q", 1) + bytes(frame))
    with pytest.raises(UserError, match="corrupt record at byte 0"):
        read_force_curve(good)


def test_truncated_tail_is_tolerated_and_duplicates_dropped(tmp_path):
    path = tmp_path / "cut.tlog"
    with TlogWriter(path) as w:
        for i in range(3):
            frame = _pack(ForceSample(0.01 * i, float(i), i))
            w.write(frame)
            w.write(frame)  # recorded twice (e.g. two links into one file)
    path.write_bytes(path.read_bytes()[:-5])
    t, f = read_force_curve(path)
    assert list(f) == [0.0, 1.0, 2.0][: len(f)] and len(f) == 3


def _pack(value):
    from plant.dialect import load

    mav = load()
    return convert.encode(value).pack(mav.MAVLink(None, 1, 1))


def test_an_existing_recording_is_never_overwritten(tmp_path):
    from teleop.core.errors import UserError

    path = tmp_path / "session.tlog"
    path.write_bytes(b"an earlier session")
    with pytest.raises(UserError, match="already exists"):
        TlogWriter(path)
    assert path.read_bytes() == b"an earlier session"
    with TlogWriter(path, overwrite=True) as w:  # only when asked for
        w.write(b"\xfd", unix_s=1.0)
    assert path.read_bytes() != b"an earlier session"
