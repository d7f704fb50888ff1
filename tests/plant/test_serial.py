"""PlantLink over a serial port (a pseudo-terminal pair stands in for the USB-serial cable)."""

from __future__ import annotations

import os
import tty

import pytest

pytest.importorskip("serial")

from plant.dialect import convert  # noqa: E402
from plant.endpoint import MavEndpoint  # noqa: E402
from plant.interface import AxisCommand, AxisMode, ForceSample  # noqa: E402
from plant.link import PlantLink  # noqa: E402

from .conftest import wait_for  # noqa: E402


class _Pty:
    """The rig's end of the line: raw reads/writes on the pty master."""

    datagrams = False

    def __init__(self, fd):
        self.fd = fd
        os.set_blocking(fd, False)

    def send(self, data):
        os.write(self.fd, data)
        return 0

    def recv(self):
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return []
        return [data] if data else []

    def close(self):
        os.close(self.fd)


def test_serial_link_frames_a_byte_stream_split_anywhere():
    master, slave = os.openpty()
    tty.setraw(slave)
    device = os.ttyname(slave)
    rig = MavEndpoint(_Pty(master), source_system=1, source_component=1)
    try:
        with PlantLink.open(f"serial:{device}:115200") as link:
            frames = b"".join(rig.pack(convert.encode(ForceSample(0.01 * i, float(i), i))) for i in range(20))
            # junk on the line, then frames cut at arbitrary points (a stream has no datagram edges)
            stream = b"\x00\x55garbage" + frames
            for i in range(0, len(stream), 7):
                rig.transport.send(stream[i : i + 7])
            got = []
            assert wait_for(lambda: (got.extend(link.poll()), len(got) >= 20)[1])
            assert [r.value.seq for r in got] == list(range(20))
            assert link.stats().junk >= 1 and link.stats().truncated == 0
            link.send(AxisCommand(0.0, AxisMode.DISABLED, 0.0, 0.01, 10.0, 3))
            cmds = []
            assert wait_for(lambda: (cmds.extend(m for _, m in rig.receive() if m.get_type() == "RIG_AXIS_COMMAND"), bool(cmds))[1])
            assert convert.decode(cmds[0]).seq == 3
    finally:
        rig.close()
        os.close(slave)


def test_missing_serial_device_is_a_user_error():
    from teleop.core.errors import UserError

    with pytest.raises(UserError, match="serial:/dev/does-not-exist"):
        PlantLink.open("serial:/dev/does-not-exist:115200")


def test_without_pyserial_the_error_names_the_extra(monkeypatch):
    import sys

    from teleop.core.errors import UserError

    monkeypatch.setitem(sys.modules, "serial", None)  # import serial -> ImportError
    with pytest.raises(UserError, match=r"fracture-teleop\[serial\]"):
        PlantLink.open("serial:/dev/ttyUSB0:921600")
