"""Faults across processes: the simulated rig, the slave node and the master node each in
its own process on loopback; a zenoh observer in the test watches the rig's keys.

- master SIGKILLed or SIGSTOPped -> the slave HOLDs within its 50 ms heartbeat watchdog;
- slave SIGKILLed -> the simulated drive holds on its command timeout, and the
  master shows the lost link (LINK_LOST cue).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from teleop.link import free_tcp_endpoint, open_session
from teleop.protocol.messages import Feedback, Heartbeat, SafetyState, SafetyStatus, WireError, decode
from teleop.transport_options import TransportOptions
from tests.support import rt_argv

pytestmark = pytest.mark.multiprocess

WATCHDOG_S = 0.050
#: scheduling slack on a shared 2-core machine (the slave's 1 kHz loop, the observer's callbacks)
SLACK_S = 0.025
MOTION = (SafetyState.FOLLOWING, SafetyState.COLLISION_CLAMPED)


@dataclass
class Observer:
    """A passive zenoh peer that stamps what it sees on the rig's keys (monotonic clock)."""

    rig_id: str
    endpoint: str
    lock: threading.Lock = field(default_factory=threading.Lock)
    last_master_hb: float = float("nan")
    states: list[tuple[float, SafetyState]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.session = open_session(TransportOptions(rig_id=self.rig_id, connect=(self.endpoint,)))
        prefix = f"fracture/{self.rig_id}"
        self.subs = [
            self.session.declare_subscriber(f"{prefix}/heartbeat/master", self._hb),
            self.session.declare_subscriber(f"{prefix}/feedback", self._state),
            self.session.declare_subscriber(f"{prefix}/status", self._state),
        ]

    def _hb(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            decode(sample.payload.to_bytes(), expected=Heartbeat)
        except WireError:
            return
        with self.lock:
            self.last_master_hb = now

    def _state(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            msg = decode(sample.payload.to_bytes())
        except WireError:
            return
        if isinstance(msg, (Feedback, SafetyStatus)):
            with self.lock:
                if not self.states or self.states[-1][1] != msg.state:
                    self.states.append((now, msg.state))

    @property
    def state(self) -> SafetyState | None:
        with self.lock:
            return self.states[-1][1] if self.states else None

    def wait_state(self, wanted: tuple[SafetyState, ...], timeout_s: float, after: float = 0.0) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                for t, st in self.states:
                    if t >= after and st in wanted:
                        return t
            time.sleep(0.002)
        raise AssertionError(f"never saw {[s.name for s in wanted]} within {timeout_s} s; saw {self.states}")

    def close(self) -> None:
        self.session.close()


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(argv: list[str], log: str) -> subprocess.Popen[bytes]:
    with open(log, "wb") as err:
        return subprocess.Popen(
            [sys.executable, *argv], stdout=subprocess.PIPE, stderr=err, env=dict(os.environ, PYTHONUNBUFFERED="1")
        )


def _end(proc: subprocess.Popen[bytes]) -> dict:
    """Stop a child (SIGTERM, then SIGKILL) and return its last JSON line, if any."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=5.0)
    out = out.decode() if out else ""
    lines = [line for line in out.splitlines() if line.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


@dataclass
class Rig:
    rig_id: str
    endpoint: str
    plant: subprocess.Popen[bytes]
    slave: subprocess.Popen[bytes]
    master: subprocess.Popen[bytes]
    observer: Observer


@pytest.fixture
def rig(tmp_path) -> Iterator[Rig]:  # noqa: ANN001
    rig_id, endpoint, udp = f"f{os.getpid()}", free_tcp_endpoint(), f"udp:127.0.0.1:{_udp_port()}"
    plant = _spawn(["-m", "teleop", "sim-plant", "--listen", udp, "--experiment", "4.5", "--json",
                    "--gap-mm", "6", "--duration", "60", *rt_argv()], str(tmp_path / "plant.log"))
    # the rig and the slave under SCHED_FIFO where allowed, as deployed: at normal priority a loaded host
    # (load 10) starved them into HOLD/FAULT before the operator's motion began (setup error, 15 s)
    slave = _spawn(["-m", "teleop", "slave", "--plant", udp, "--listen", endpoint, "--rig-id", rig_id, "--spin-ms", "0",
                    "--duration", "60", *rt_argv()], str(tmp_path / "slave.log"))
    observer = Observer(rig_id, endpoint)
    master = _spawn(["-m", "teleop", "master", "--connect", endpoint, "--rig-id", rig_id, "--operator", "steady",
                     "--duration", "60", "--json"], str(tmp_path / "master.log"))
    r = Rig(rig_id, endpoint, plant, slave, master, observer)
    try:
        observer.wait_state(MOTION, timeout_s=15.0)  # the operator has enabled the slave
        yield r
    finally:
        for proc in (master, slave, plant):
            _end(proc)
        observer.close()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["sigkill", "sigstop"])
def test_master_killed_or_frozen_makes_the_slave_hold_within_the_watchdog(rig: Rig, sig: int) -> None:
    obs = rig.observer
    assert obs.state in MOTION
    time.sleep(0.1)
    sent = time.monotonic()
    os.kill(rig.master.pid, sig)
    held = obs.wait_state((SafetyState.HOLD,), timeout_s=1.0, after=sent)
    with obs.lock:
        last_hb = obs.last_master_hb
    gap = held - last_hb
    print(f"{signal.Signals(sig).name}: HOLD {gap * 1e3:.1f} ms after the last master heartbeat")
    assert 0.0 < gap <= WATCHDOG_S + SLACK_S
    assert held - sent <= WATCHDOG_S + 0.010 + SLACK_S  # heartbeats come every 10 ms


def test_slave_killed_makes_the_drive_hold_and_the_master_show_the_lost_link(rig: Rig) -> None:
    time.sleep(0.2)
    os.kill(rig.slave.pid, signal.SIGKILL)
    rig.slave.wait(5.0)
    time.sleep(0.6)  # > the rig's 100 ms command timeout and the renderer's 100 ms feedback timeout
    master = _end(rig.master)
    plant = _end(rig.plant)
    assert plant["command_timeouts"] >= 1  # the drive decelerated and held on its own
    cues = [c for _, c in master["cues"]]
    assert "LINK_LOST" in cues and master["link_lost"] >= 1
