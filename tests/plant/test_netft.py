"""Net F/T force source against a local fake RDT server speaking the real UDP protocol."""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest

pynetft = pytest.importorskip("pynetft")

from plant.interface import SensorFlag  # noqa: E402
from plant.link import PlantLink  # noqa: E402
from plant.netft import NetFTForceSource  # noqa: E402

from .conftest import url_of, wait_for  # noqa: E402

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

COUNTS_PER_N = 1_000_000


class FakeRdt:
    """Answers an RDT start request (``>HHI``, header 0x1234) with ``>III6i`` records."""

    def __init__(self, fz_n, status=None, skip=()):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.requests = []
        self._fz = fz_n
        self._status = status or [0] * len(fz_n)
        self._skip = set(skip)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        data, addr = self.sock.recvfrom(64)
        self.requests.append(struct.unpack(">HHI", data))
        for i, (fz, status) in enumerate(zip(self._fz, self._status)):
            if i in self._skip:
                continue
            counts = round(fz * COUNTS_PER_N)
            self.sock.sendto(struct.pack(">III6i", i + 1, 1000 + 7 * i, status, 0, 0, counts, 0, 0, 0), addr)
            time.sleep(0.001)

    def close(self):
        self.thread.join(timeout=3)
        self.sock.close()


def _source(rdt, **kw):
    cal = pynetft.Calibration(COUNTS_PER_N, COUNTS_PER_N, pynetft.ForceUnit.NEWTON, pynetft.TorqueUnit.NEWTON_METER)
    return NetFTForceSource("127.0.0.1", rdt_port=rdt.port, calibration=cal, **kw)


def test_netft_samples_become_force_samples_with_sign_flags_and_gaps():
    # an error status makes pynetft reconnect, so it comes last
    rdt = FakeRdt([0.5, -1.25, 2.0, 40.0, 3.0, 1.0], status=[0, 0, 0, 0, 0, 0x80000000], skip={2})
    src = _source(rdt, sign=-1.0, saturation_n=35.0)
    try:
        got = []
        assert wait_for(lambda: (got.extend(src.poll()), len(got) >= 5)[1], timeout_s=5.0)
    finally:
        src.close()
        rdt.close()
    assert rdt.requests[0][0] == 0x1234
    samples = [s for _, s in got]
    assert [s.force_n for s in samples] == [-0.5, 1.25, -40.0, -3.0, -1.0]
    assert [s.seq for s in samples] == [1, 2, 4, 5, 6]
    assert samples[2].flags & SensorFlag.SATURATED
    assert samples[4].flags & SensorFlag.INVALID and not samples[3].flags & SensorFlag.INVALID
    assert abs(samples[0].t_s - time.monotonic()) < 5.0  # receive time on CLOCK_MONOTONIC


def test_plant_link_takes_force_from_the_netft_and_counts_its_gaps(fake_rig):
    rdt = FakeRdt([0.1 * i for i in range(20)], skip={5, 6})
    rig = fake_rig()
    try:
        with PlantLink.open(url_of(rig), force_source=_source(rdt)) as link:
            got = []
            assert wait_for(lambda: (got.extend(link.poll()), len(got) >= 18)[1], timeout_s=5.0)
            assert link.health().force_gaps == 2
    finally:
        rdt.close()
    gap_flagged = [r.value.seq for r in got if r.value.flags & SensorFlag.GAP_BEFORE]
    assert gap_flagged == [8]
