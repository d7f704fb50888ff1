"""The generated dialect module matches fracture_rig.xml; conversions round-trip."""

from __future__ import annotations

import math
from dataclasses import replace
import xml.etree.ElementTree as ET

import pytest
from pymavlink.generator.mavcrc import x25crc

import plant.dialect as dialect
from plant.dialect import convert
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, SensorFlag

_SIZES = {"uint64_t": 8, "int64_t": 8, "double": 8, "uint32_t": 4, "int32_t": 4, "float": 4,
          "uint16_t": 2, "int16_t": 2, "uint8_t": 1, "int8_t": 1, "char": 1}


def _xml_messages():
    """(id, name, fields): fields in XML order; MAVLink 2 extension fields (after <extensions/>) last."""
    root = ET.parse(dialect.XML_PATH).getroot()
    for m in root.iter("message"):
        fields = []
        extension = False
        for f in m:
            if f.tag == "extensions":
                extension = True
            if f.tag != "field":
                continue
            base, _, rest = f.get("type").partition("[")
            fields.append((f.get("name"), base, int(rest.rstrip("]")) if rest else 0, f.get("units"), extension))
        yield int(m.get("id")), m.get("name"), fields


def _crc_extra(name, wire_fields):
    """CRC_EXTRA per the MAVLink spec, computed independently of mavgen."""
    crc = x25crc((name + " ").encode())
    for fname, base, array_len, _, _ in wire_fields:
        crc.accumulate_str(base + " ")
        crc.accumulate_str(fname + " ")
        if array_len:
            crc.accumulate([array_len])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


XML = list(_xml_messages())


def test_every_rig_message_is_in_the_private_range_and_generated():
    mav = dialect.load()
    assert len(XML) == 6
    for msg_id, name, _ in XML:
        assert msg_id in dialect.MSG_ID_RANGE
        assert mav.mavlink_map[msg_id].msgname == name


@pytest.mark.parametrize(("msg_id", "name", "fields"), XML, ids=[n for _, n, _ in XML])
def test_generated_class_matches_xml(msg_id, name, fields):
    cls = dialect.load().mavlink_map[msg_id]
    assert cls.id == msg_id
    assert cls.fieldnames == [f[0] for f in fields]
    assert cls.fieldtypes == [f[1] for f in fields]
    # wire order: base fields by a stable sort on element size, largest first; then the extension
    # fields in XML order (MAVLink 2), which the CRC_EXTRA does not cover (old senders stay compatible)
    base = sorted((f for f in fields if not f[4]), key=lambda f: -_SIZES[f[1]])
    extensions = [f for f in fields if f[4]]
    assert cls.ordered_fieldnames == [f[0] for f in base + extensions]
    assert cls.crc_extra == _crc_extra(name, base)
    for fname, _, _, units, _ in fields:
        assert cls.fieldunits_by_name.get(fname) == units


def test_standard_messages_come_from_common_xml():
    mav = dialect.load()
    assert mav.MAVLINK_MSG_ID_HEARTBEAT == 0 and mav.MAVLINK_MSG_ID_STATUSTEXT == 253


def test_generation_into_a_fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FRACTURE_TELEOP_CACHE", str(tmp_path))
    folder = dialect.generated_dir()
    assert folder.parent == tmp_path / "mavlink"
    assert folder.name.endswith(dialect.dialect_hash())
    text = (folder / "fracture_rig.py").read_text()
    assert "MAVLINK_MSG_ID_RIG_FORCE_SAMPLE = 48002" in text
    assert dialect.generated_dir() == folder  # second call reuses it


def _roundtrip(msg):
    mav = dialect.load()
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mav.MAVLink(None)
    return parser.parse_buffer(msg.pack(packer))[0]


def test_force_sample_round_trip():
    s = ForceSample(t_s=12.345678, force_n=-3.25, seq=2**32 - 1, flags=SensorFlag.SATURATED | SensorFlag.GAP_BEFORE)
    back = convert.decode(_roundtrip(convert.encode(s)))
    assert back == s


def test_axis_state_and_command_round_trip_within_float32():
    st = AxisState(1.5, 0.0123, -0.004, 7.5, AxisMode.POSITION, DriveFault.COMMAND_TIMEOUT | DriveFault.FORCE_LIMIT)
    back = convert.decode(_roundtrip(convert.encode(st)))
    assert back.mode is AxisMode.POSITION and back.faults == st.faults and back.t_s == st.t_s
    assert math.isclose(back.pos_m, st.pos_m, rel_tol=1e-7) and math.isclose(back.vel_mps, st.vel_mps, rel_tol=1e-7)
    cmd = AxisCommand(2.0, AxisMode.VELOCITY, 0.005, 0.009, 40.0, 17)
    back = convert.decode(_roundtrip(convert.axis_command_msg(cmd, 1, 1)))
    assert back.seq == 17 and back.mode is AxisMode.VELOCITY
    assert math.isclose(back.setpoint, 0.005, rel_tol=1e-7)


def test_config_and_status_round_trip():
    cfg = convert.SensorConfig(100.0, 35.0, 1 / 160, model="ATI Nano17")
    assert convert.decode(_roundtrip(convert.encode(cfg))).model == "ATI Nano17"
    ax = convert.AxisConfig(-0.02, 0.02, 0.01, 0.1, 60.0, 0.1, 100.0)
    assert convert.decode(_roundtrip(convert.encode(ax))).command_timeout_s == pytest.approx(0.1)
    rs = convert.RigStatus(3.0, DriveFault.COMMAND_REFUSED, 5, 1, 2, 9, 3, 4, 5, 6, True)
    assert convert.decode(_roundtrip(convert.encode(rs))) == rs
    lossy = convert.RigStatus(3.0, DriveFault.NONE, 5, 1, 2, 9, 3, 4, 5, 6, True, commands_lost=3524)
    assert convert.decode(_roundtrip(convert.encode(lossy))).commands_lost == 3524
    busy = convert.RigStatus(3.0, DriveFault.NONE, 5, 1, 2, 9, 3, 4, 5, 6, False, commands_refused_busy=77,
                             commander_session=0xDEADBEEF, commander_system=255, commander_component=190)
    back = convert.decode(_roundtrip(convert.encode(busy)))
    assert back == busy and back.commanded and not rs.commanded


def test_extension_fields_are_compatible_with_a_sender_that_predates_them():
    """A RIG_STATUS / RIG_AXIS_COMMAND without the MAVLink 2 extension bytes decodes with them as 0."""
    mav = dialect.load()
    cmd = convert.axis_command_msg(AxisCommand(2.0, AxisMode.VELOCITY, 0.005, 0.009, 40.0, 17), 1, 1,
                                   session_id=0x01020304)
    packer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = bytearray(cmd.pack(packer))
    assert mav.MAVLink(None).parse_buffer(bytes(frame))[0].session_id == 0x01020304
    # rebuild the frame as an old sender would: the payload without the 4 extension bytes
    from pymavlink.generator.mavcrc import x25crc as crc

    payload = bytes(frame[10:-2])[:28]  # base payload of RIG_AXIS_COMMAND: 8 + 4 * 4 + 4 * 1 bytes
    old = bytearray(frame[:10]) + payload
    old[1] = len(payload)
    c = crc(bytes(old[1:]))
    c.accumulate([type(cmd).crc_extra])
    old += bytes([c.crc & 0xFF, c.crc >> 8])
    msg = mav.MAVLink(None).parse_buffer(bytes(old))[0]
    assert msg.get_type() == "RIG_AXIS_COMMAND" and msg.session_id == 0 and msg.seq == 17
    assert convert.to_axis_command(msg).mode is AxisMode.VELOCITY


def test_unknown_mode_is_a_conversion_error_and_negative_time_refused():
    mav = dialect.load()
    msg = mav.MAVLink_rig_axis_state_message(0, 0.0, 0.0, 0.0, 0, 0, 0, 9)
    with pytest.raises(convert.ConversionError):
        convert.decode(_roundtrip(msg))
    with pytest.raises(convert.ConversionError):
        convert.usec(-1.0)


def test_dialect_version_2_carries_the_commander_lease_and_a_version_1_peer_reads_as_before():
    import re

    assert f"<version>{dialect.DIALECT_VERSION}</version>" in dialect.XML_PATH.read_text()
    assert re.search(r"<version>(\d+)</version>", dialect.XML_PATH.read_text()).group(1) == "2"
    ax = convert.AxisConfig(-0.02, 0.02, 0.01, 0.1, 60.0, 0.1, 100.0, commander_lease_s=1.5)
    back = convert.decode(_roundtrip(convert.encode(ax)))
    assert back.commander_lease_s == pytest.approx(1.5) and back.lease_s == pytest.approx(1.5)
    rs = convert.RigStatus(3.0, DriveFault.NONE, 5, 1, 2, 9, 3, 4, 5, 6, False, commander_system=255,
                           commander_session=7, commander_idle_s=0.42)
    assert convert.decode(_roundtrip(convert.encode(rs))).commander_idle_s == pytest.approx(0.42)
    assert convert.decode(_roundtrip(convert.encode(replace(rs, commander_idle_s=1e6)))).commander_idle_s == 65.535
    # a version 1 rig sends neither extension: the lease is its command timeout, the commander never idle
    mav = dialect.load()
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    # version 1 payloads: base fields, then the extensions up to vel_ramp_mps2 / commands_lost
    for msg, base_len in ((convert.encode(ax), 24 + 2 + 1 + 4), (convert.encode(rs), 8 + 36 + 1 + 4 + 4 + 1 + 1 + 4)):
        frame = bytearray(msg.pack(packer))
        payload = bytes(frame[10:-2])[:base_len]
        old = bytearray(frame[:10]) + payload
        old[1] = len(payload)
        c = x25crc(bytes(old[1:]))
        c.accumulate([type(msg).crc_extra])
        old += bytes([c.crc & 0xFF, c.crc >> 8])
        value = convert.decode(mav.MAVLink(None).parse_buffer(bytes(old))[0])
        if isinstance(value, convert.AxisConfig):
            assert value.commander_lease_s == 0.0 and value.lease_s == pytest.approx(0.1)
        else:
            assert isinstance(value, convert.RigStatus) and value.commander_idle_s == 0.0 and value.commander_session == 7
