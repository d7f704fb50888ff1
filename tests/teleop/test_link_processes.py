"""The link between real processes on loopback: flow, claim, and a peer killed or frozen.

Every peer is a separate Python process (multiprocessing, spawn) with its own
zenoh session, on tcp/127.0.0.1 with a free port and multicast scouting off.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections.abc import Iterator

import pytest

from teleop.link import ClaimRefused, MasterLink, SlaveLink, free_tcp_endpoint
from teleop.protocol.heartbeat import HEARTBEAT_PERIOD_S
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState
from teleop.transport_options import TransportOptions

pytestmark = pytest.mark.multiprocess

CTX = mp.get_context("spawn")
WATCHDOG_S = 0.050  # the slave's heartbeat watchdog
#: scheduling slack for the polling test process on a shared 2-core machine
SLACK_S = 0.025


# -- child processes (module level: spawn imports them by name) -------------
def _run_master(endpoint: str, rig: str, node_id: str, report: mp.Queue, run_s: float) -> None:
    """A master that claims, then sends commands at 500 Hz and heartbeats at 100 Hz."""
    feedback: list[Feedback] = []
    events: list[CollisionEvent] = []
    link = MasterLink(
        TransportOptions(rig_id=rig, connect=(endpoint,)), node_id,
        on_feedback=lambda m, _t: feedback.append(m), on_event=lambda m, _t: events.append(m),
    )
    try:
        link.wait_for_slave(5.0)
        link.claim(timeout_s=3.0)
        report.put(("claimed", link.token))
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < run_s:
            link.send_command(force_cmd_n=0.001 * n, deadman=True)
            if n % 5 == 0:
                link.send_heartbeat()
            n += 1
            time.sleep(0.002)
        report.put(("done", n, len(feedback), len(events), link.stats()["feedback"].lost))
    finally:
        link.close()


def _run_slave(endpoint: str, rig: str, report: mp.Queue, run_s: float,
               until: tuple[int, int] | None = None) -> None:
    """A slave that publishes feedback at 200 Hz and reports what it accepted.

    ``until`` = (commands, rejected heartbeats): report as soon as this many commands (accepted or
    rejected) and rejected master heartbeats have arrived, or after ``run_s`` at the latest, so a slow
    set-up on a loaded host cannot end the window before the last message.
    """
    link = SlaveLink(TransportOptions(rig_id=rig, listen=(endpoint,)), "slave-under-test")

    def arrived() -> bool:
        if until is None:
            return False
        st = link.stats()
        commands = st["command"].received + st["command"].rejected if "command" in st else 0
        heartbeats = st["heartbeat_master"].rejected if "heartbeat_master" in st else 0
        return commands >= until[0] and heartbeats >= until[1]

    try:
        report.put(("ready",))
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < run_s and not arrived():
            link.publish(Feedback(0.0, 0, -0.5, 0.001 * n, 0.0, 1.0, SafetyState.FOLLOWING))
            if n % 2 == 0:
                link.send_heartbeat()
            n += 1
            time.sleep(0.005)
        inputs = link.inputs()
        s = link.stats()
        report.put(("done", inputs.master_id, s["command"].received, s["command"].rejected,
                    s["heartbeat_master"].rejected))
    finally:
        link.close()


def _wait(report: mp.Queue, tag: str, timeout_s: float = 10.0) -> tuple:
    item = report.get(timeout=timeout_s)
    assert item[0] == tag, item
    return item


@pytest.fixture
def rig() -> Iterator[tuple[str, str]]:
    yield free_tcp_endpoint(), f"t{os.getpid()}"


def _start(target, *args) -> mp.Process:  # noqa: ANN001
    proc = CTX.Process(target=target, args=args, daemon=True)
    proc.start()
    return proc


def _stop(proc: mp.Process) -> None:
    if proc.is_alive():
        os.kill(proc.pid, signal.SIGCONT)
        proc.kill()
    proc.join(5.0)


# -- tests ---------------------------------------------------------------
def test_commands_and_feedback_flow_between_processes(rig: tuple[str, str]) -> None:
    endpoint, rig_id = rig
    report = CTX.Queue()
    slave = SlaveLink(TransportOptions(rig_id=rig_id, listen=(endpoint,)), "slave-a")
    master = _start(_run_master, endpoint, rig_id, "master-a", report, 0.6)
    try:
        _wait(report, "claimed")
        deadline = time.monotonic() + 3.0
        while slave.inputs().command is None and time.monotonic() < deadline:
            time.sleep(0.002)
        for i in range(100):
            slave.publish(Feedback(0.0, 0, -1.0, 0.001 * i, 0.0, 2.0, SafetyState.FOLLOWING))
            time.sleep(0.002)
        slave.publish(CollisionEvent(0.0, 0, 12.5, -3.0, 0.004))
        inputs = slave.inputs()
        assert inputs.master_id == "master-a" and inputs.master_alive
        assert inputs.command is not None and inputs.command.deadman
        assert inputs.heartbeat.node_id == "master-a"
        assert inputs.heartbeat_age_s(time.monotonic()) < WATCHDOG_S
        _, sent, fb, ev, lost = _wait(report, "done")
        stats = slave.stats()["command"]
        # Publishers DROP rather than block under congestion (a frozen peer must not stall
        # a 1 kHz loop), so a scheduling stall may lose a few commands: they must be counted.
        assert stats.received >= 0.9 * sent and stats.decode_errors == 0
        assert stats.lost <= 0.05 * sent and stats.received + stats.lost <= sent
        assert 0.0 < stats.latency_p50_ms < 50.0  # one host, one clock
        assert fb == 100 and ev == 1 and lost == 0
    finally:
        _stop(master)
        slave.close()


def test_a_second_master_is_refused_and_cannot_command(rig: tuple[str, str]) -> None:
    endpoint, rig_id = rig
    report = CTX.Queue()
    slave = _start(_run_slave, endpoint, rig_id, report, 20.0, (100, 50))
    opts = TransportOptions(rig_id=rig_id, connect=(endpoint,))
    first = MasterLink(opts, "first")
    second = MasterLink(opts, "second")
    try:
        _wait(report, "ready")
        assert first.wait_for_slave(5.0) and second.wait_for_slave(5.0)
        assert first.claim(timeout_s=3.0).granted
        with pytest.raises(ClaimRefused, match="claimed by master 'first'"):
            second.claim(timeout_s=3.0)
        for _ in range(50):
            second.send_command(50.0, deadman=True)  # without the token: ignored
            second.send_heartbeat()
            first.send_command(1.0, deadman=True)
            first.send_heartbeat()
            # at 100 Hz, not 500: at 500 Hz messages went missing on a loaded host (accepted/rejected/
            # rejected heartbeats 50/50/49 in a clean-clone run, 50/49/49 locally). The streams drop rather
            # than block by design (a frozen peer must not stall the sender); which queue dropped them was
            # not pinned down. 0 missing in 12 local runs at 100 Hz, 6 of them beside a CPU-bound job
            time.sleep(0.01)
        _, holder, accepted, rejected, hb_rejected = _wait(report, "done", timeout_s=25.0)
        assert (accepted, rejected, hb_rejected) == (50, 50, 50) and holder == "first", \
            (holder, accepted, rejected, hb_rejected)
    finally:
        first.close()
        second.close()
        _stop(slave)


def _watch_heartbeat(slave: SlaveLink, budget_s: float) -> tuple[float, float, bool]:
    """Poll at ~1 kHz until the heartbeat is older than the watchdog.

    Returns (seen_at, last_rx, master_alive_at_that_moment), monotonic clock.
    """
    deadline = time.monotonic() + budget_s
    while time.monotonic() < deadline:
        now = time.monotonic()
        inputs = slave.inputs(now)
        if inputs.heartbeat_age_s(now) > WATCHDOG_S:
            return now, inputs.heartbeat.last_rx_s, inputs.master_alive
        time.sleep(0.001)
    raise AssertionError(f"heartbeat never went stale within {budget_s} s")


def _slave_with_master(rig: tuple[str, str], report: mp.Queue) -> tuple[SlaveLink, mp.Process]:
    endpoint, rig_id = rig
    slave = SlaveLink(TransportOptions(rig_id=rig_id, listen=(endpoint,)), "slave-w")
    master = _start(_run_master, endpoint, rig_id, "master-w", report, 30.0)
    _wait(report, "claimed")
    deadline = time.monotonic() + 3.0
    while slave.inputs().heartbeat.count < 5 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert slave.inputs().heartbeat.count >= 5
    return slave, master


def test_sigkill_of_the_master_is_seen_within_the_watchdog(rig: tuple[str, str]) -> None:
    report = CTX.Queue()
    slave, master = _slave_with_master(rig, report)
    try:
        killed = time.monotonic()
        os.kill(master.pid, signal.SIGKILL)
        seen, last_rx, _alive = _watch_heartbeat(slave, budget_s=1.0)
        # The watchdog acts on the gap after the last heartbeat, plus one poll.
        assert seen - last_rx <= WATCHDOG_S + SLACK_S
        assert seen - killed <= WATCHDOG_S + HEARTBEAT_PERIOD_S + SLACK_S
        # TCP closes at once: liveliness (and with it the claim) goes in milliseconds.
        deadline = killed + 1.0
        while slave.inputs().master_alive and time.monotonic() < deadline:
            time.sleep(0.001)
        assert not slave.inputs().master_alive
        assert slave.holder == ""  # the rig is free for another master
    finally:
        _stop(master)
        slave.close()


def test_sigstop_of_the_master_is_seen_by_heartbeat_not_liveliness(rig: tuple[str, str]) -> None:
    report = CTX.Queue()
    slave, master = _slave_with_master(rig, report)
    try:
        stopped = time.monotonic()
        os.kill(master.pid, signal.SIGSTOP)
        seen, last_rx, alive = _watch_heartbeat(slave, budget_s=1.0)
        assert seen - last_rx <= WATCHDOG_S + SLACK_S
        assert seen - stopped <= WATCHDOG_S + HEARTBEAT_PERIOD_S + SLACK_S
        assert alive  # a frozen peer keeps its liveliness until the lease: hence the heartbeat
        gaps_before = slave.inputs().heartbeat.gaps
        os.kill(master.pid, signal.SIGCONT)
        deadline = time.monotonic() + 1.0
        while slave.inputs().heartbeat_age_s(time.monotonic()) > WATCHDOG_S and time.monotonic() < deadline:
            time.sleep(0.002)
        inputs = slave.inputs()
        assert inputs.heartbeat_age_s(time.monotonic()) <= WATCHDOG_S  # it recovers
        assert inputs.master_id == "master-w" and inputs.heartbeat.gaps >= gaps_before
    finally:
        _stop(master)
        slave.close()


def test_the_master_sees_a_killed_slave_leave(rig: tuple[str, str]) -> None:
    endpoint, rig_id = rig
    report = CTX.Queue()
    slave = _start(_run_slave, endpoint, rig_id, report, 30.0)
    master = MasterLink(TransportOptions(rig_id=rig_id, connect=(endpoint,)), "master-k")
    try:
        _wait(report, "ready")
        assert master.wait_for_slave(5.0)
        deadline = time.monotonic() + 2.0
        while master.slave_heartbeat().count < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        killed = time.monotonic()
        os.kill(slave.pid, signal.SIGKILL)
        while master.slave_present and time.monotonic() - killed < 1.0:
            time.sleep(0.001)
        assert not master.slave_present
        assert master.slave_heartbeat().age_s(time.monotonic()) > 0.0
    finally:
        master.close()
        _stop(slave)
