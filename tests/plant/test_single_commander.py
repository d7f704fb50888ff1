"""One commander per rig (issue 10 item 3): the rule as a table, and the simulated rig over real UDP."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from plant.commander import CommanderGate, Source
from plant.interface import AxisCommand, AxisMode, AxisState
from plant.link import PlantLink

from .conftest import wait_for
from .test_sim_server import serving

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

A = Source(("127.0.0.1", 1000), 255, 190, 0xA)
B = Source(("127.0.0.1", 1001), 255, 190, 0xB)
A_NEW_SESSION = Source(("127.0.0.1", 1000), 255, 190, 0xC)  # a restarted slave on the dead one's port


def test_the_first_source_that_enables_commands_until_it_disables() -> None:
    gate = CommanderGate(0.1)
    assert gate.admits(B, 0.0)
    gate.executed(B, False, 0.0)  # DISABLED while free: nobody commands
    assert gate.commander is None
    assert gate.admits(A, 0.01)
    gate.executed(A, True, 0.01)
    assert gate.commander == A and gate.since_s == 0.01
    # everyone else is refused, DISABLED included (it would switch the drive off under A)
    for who in (B, A_NEW_SESSION):
        assert not gate.admits(who, 0.02)
    assert gate.refused_busy == 2
    assert gate.admits(A, 0.03)
    gate.executed(A, False, 0.03)  # A disables: the drive is free
    assert gate.commander is None
    assert gate.admits(B, 0.04)
    gate.executed(B, True, 0.04)
    assert gate.commander == B and gate.changes == 3


def test_a_silent_commander_loses_the_drive_with_the_lease() -> None:
    gate = CommanderGate(0.1)  # no lease given: the command timeout (the rule before the lease)
    gate.executed(A, True, 1.0)
    gate.heard(A, 1.05)  # a refused (out-of-limits) command still comes from the commander
    assert not gate.admits(B, 1.15)
    assert gate.admits(B, 1.1501)  # 100 ms after A's last command
    assert gate.commander is None
    gate.executed(B, True, 1.1501)
    assert gate.commander == B
    with pytest.raises(ValueError):
        CommanderGate(0.0)


PULL = AxisCommand(0.0, AxisMode.VELOCITY, -0.003, 0.01, 100.0, 0)
OFF = AxisCommand(0.0, AxisMode.DISABLED, 0.0, 0.01, 100.0, 0)


def _drive(links_and_commands: list[tuple[PlantLink, AxisCommand | None]], wall_s: float,
           seen: dict[int, list[AxisState]]) -> int:
    """Send each link's command (None: silent) every 2 ms and collect the axis states each receives.

    Returns how many rounds were sent (fewer than ``wall_s / 2 ms`` on a loaded host)."""
    end = time.monotonic() + wall_s
    seq = 0
    while time.monotonic() < end:
        seq += 1
        for link, cmd in links_and_commands:
            if cmd is not None:
                link.send(replace(cmd, seq=seq, t_s=time.monotonic()))
            seen.setdefault(id(link), []).extend(r.value for r in link.poll() if isinstance(r.value, AxisState))
        time.sleep(0.002)
    return seq


def _commander(link: PlantLink) -> str:
    list(link.poll())  # read what arrived (RIG_STATUS among it)
    return link.commander()


def test_the_rig_refuses_a_second_commander_and_says_so() -> None:
    with serving(state_rate_hz=500.0) as (server, url), PlantLink.open(url) as a, PlantLink.open(url) as b:
        seen: dict[int, list[AxisState]] = {}
        _drive([(a, PULL), (b, None)], 0.2, seen)  # A enables first
        assert wait_for(lambda: _commander(a) == "self" and _commander(b) == "other")
        accepted_before = server.commands_accepted
        sent = _drive([(a, PULL), (b, OFF)], 0.5, seen)  # B idles in DISABLED (a second slave at start)
        refused_min = min(100, int(0.8 * sent))  # every one of B's commands is refused (some still in flight)
        # B's commands never reached the drive: it stayed enabled, moving away at A's speed
        late = [s for s in seen[id(a)] if s.t_s > seen[id(a)][-1].t_s - 0.3]
        assert late and all(s.mode is AxisMode.VELOCITY for s in late)
        assert sent >= 20, f"the host was too loaded to send ({sent} rounds in 0.5 s)"
        assert server.commander.refused_busy >= refused_min
        assert server.commands_accepted - accepted_before <= sent + 10  # A's stream only (~250 in 0.5 s)
        # the rig told B (its RIG_STATUS counts them); A has gone quiet, so by now the drive may be free again
        assert wait_for(lambda: _commander(b) in ("other", "free") and b.rig_status is not None
                        and b.rig_status.commands_refused_busy >= refused_min)
        texts = [t.text for t in b.status_texts]
        busy = [t for t in texts if "rig busy" in t]
        assert busy and "commanded by" in busy[0]
        assert len(busy) <= 2  # named at most once a second per source, however many were refused
        # A disables: the drive is free, and B may take it
        _drive([(a, OFF)], 0.05, seen)
        assert server.commander.commander is None
        _drive([(a, OFF), (b, PULL)], 0.1, seen)
        assert wait_for(lambda: _commander(b) == "self" and _commander(a) == "other")
        # B falls silent: past the drive's command timeout (100 ms) it keeps the drive (its lease, 1.5 s),
        # then the drive is free again
        _drive([(b, None)], 0.3, seen)
        assert server.commander.commander is not None and server.commander.stalled(server.rig.t_s)
        assert wait_for(lambda: _commander(b) == "free", timeout_s=3.0)
