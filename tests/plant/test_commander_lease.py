"""The commander lease (issue 10): a stalled commander keeps its rig; a usurper waits for the lease.

The pure table (:class:`plant.commander.CommanderGate`) by hand and over hypothesis-generated command and
timing sequences, judged by invariants stated over the trace of commands (not the gate's own state); then
the simulated rig's server over real loopback UDP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.commander import CommanderGate, Source, lease_or_timeout, lease_wait_s
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault
from plant.link import PlantLink

from .conftest import wait_for
from .test_sim_server import serving

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

TIMEOUT_S, LEASE_S = 0.1, 1.5
A = Source(("127.0.0.1", 1000), 255, 190, 0xA)
B = Source(("127.0.0.1", 1001), 255, 190, 0xB)
C = Source(None, 200, 1, 0)


def test_a_stalled_commander_keeps_the_drive_until_its_lease_runs_out() -> None:
    gate = CommanderGate(TIMEOUT_S, LEASE_S)
    gate.executed(A, True, 1.0)
    assert not gate.stalled(1.05) and gate.stalled(1.2) and gate.idle_s(1.2) == pytest.approx(0.2)
    # past the drive's command timeout (the drive decelerates and holds on its own): still A's
    assert not gate.admits(B, 1.2) and not gate.admits(B, 2.4)
    assert gate.commander == A and gate.refused_busy == 2
    assert gate.admits(A, 2.45)  # A is back after a 1.45 s stall: its command is executed again
    gate.executed(A, True, 2.45)
    assert gate.commander == A and gate.stalls_kept == 1 and gate.changes == 1
    # silent for longer than the lease: the drive is free, B may take it
    assert not gate.admits(B, 2.45 + LEASE_S)
    assert gate.admits(B, 2.4501 + LEASE_S) and gate.commander is None
    gate.executed(B, True, 2.4501 + LEASE_S)
    assert gate.commander == B and gate.idle_s(4.0) == pytest.approx(0.0499, abs=1e-9)
    assert not gate.admits(A, 4.0)  # and A, back too late, is refused


def test_the_lease_defaults_to_the_command_timeout_and_may_not_be_shorter() -> None:
    gate = CommanderGate(TIMEOUT_S)  # the rule of dialect version 1
    gate.executed(A, True, 1.0)
    assert gate.lease_s == TIMEOUT_S and gate.admits(B, 1.1001)
    for bad in ((0.0, None), (math.nan, None), (TIMEOUT_S, 0.05), (TIMEOUT_S, math.inf), (TIMEOUT_S, -1.0)):
        with pytest.raises(ValueError, match="s: must be"):
            CommanderGate(*bad)


def test_a_peer_waits_only_for_a_stalled_commander() -> None:
    assert lease_wait_s(0.002, TIMEOUT_S, LEASE_S) is None  # live: busy, refused at once
    # the rig's RIG_STATUS at the stall's start reports the silence rounded to ms: exactly the timeout
    assert lease_wait_s(TIMEOUT_S, TIMEOUT_S, LEASE_S) == pytest.approx(1.4)
    assert lease_wait_s(0.099, TIMEOUT_S, LEASE_S) is None
    assert lease_wait_s(0.4, TIMEOUT_S, LEASE_S) == pytest.approx(1.1)
    assert lease_wait_s(2.0, TIMEOUT_S, LEASE_S) == 0.0
    # a version 1 rig reports no lease (0) and no idle time (0): always busy, as before
    assert lease_or_timeout(0.0, TIMEOUT_S) == TIMEOUT_S and lease_wait_s(0.0, TIMEOUT_S, 0.0) is None


# --- invariants over generated sequences ----------------------------------------------------------------

SOURCES = (A, B, C)
#: gaps before a command: a 1 kHz stream, around the command timeout, around the lease, beyond it
GAPS = st.one_of(st.just(0.001), st.floats(0.0, 0.3), st.floats(1.2, 1.8), st.floats(0.05, 4.0))


@dataclass(frozen=True)
class Cmd:
    t_s: float
    who: int  #: index into SOURCES
    kind: str  #: "enable" (VELOCITY/POSITION), "disable" (DISABLED), "bad" (outside the drive's limits)


@st.composite
def sequences(draw: st.DrawFn) -> list[Cmd]:
    t, out = 0.0, []
    for _ in range(draw(st.integers(1, 80))):
        t += draw(GAPS)
        who = draw(st.sampled_from((0, 0, 0, 1, 2)))  # A mostly: a commander with stalls, others trying
        kind = draw(st.sampled_from(("enable", "enable", "enable", "disable", "bad")))
        out.append(Cmd(t, who, kind))
    return out


def _run(seq: list[Cmd], lease_s: float) -> list[bool]:
    """Feed the gate as the rig does (admits, then executed or heard; expire every 1 ms tick between)."""
    gate = CommanderGate(TIMEOUT_S, lease_s)
    admitted, t_tick = [], 0.0
    for c in seq:
        while t_tick + 0.001 < c.t_s:  # the rig's loop ticks between commands
            t_tick += 0.001 if c.t_s - t_tick < 0.05 else 0.02
            gate.expire(t_tick)
        ok = gate.admits(SOURCES[c.who], c.t_s)
        admitted.append(ok)
        if ok and c.kind == "bad":
            gate.heard(SOURCES[c.who], c.t_s)
        elif ok:
            gate.executed(SOURCES[c.who], c.kind == "enable", c.t_s)
    return admitted


def _holder(seq: list[Cmd], admitted: list[bool], n: int, t_s: float, lease_s: float) -> int | None:
    """Who holds the drive at ``t_s`` after the first ``n`` commands, from the trace alone: the source of the
    last executed enabling command, if it executed no DISABLED since and none of its gaps since (up to
    ``t_s``) exceeded the lease."""
    last_enable = next((j for j in range(n - 1, -1, -1) if admitted[j] and seq[j].kind == "enable"), None)
    if last_enable is None:
        return None
    who, t_prev = seq[last_enable].who, seq[last_enable].t_s
    for c, ok in zip(seq[last_enable + 1:n], admitted[last_enable + 1:n]):
        if c.who != who or not ok:
            continue
        if c.t_s - t_prev > lease_s or c.kind == "disable":
            return None
        t_prev = c.t_s
    return who if t_s - t_prev <= lease_s else None


@settings(max_examples=150, deadline=None)
@given(seq=sequences(), lease_s=st.sampled_from((TIMEOUT_S, 0.5, LEASE_S)))
def test_generated_sequences_keep_one_commander_and_the_lease(seq: list[Cmd], lease_s: float) -> None:
    admitted = _run(seq, lease_s)
    moved_by: int | None = None  # a kinematic drive: who set its velocity (None: standing still)
    last_exec_s = -math.inf
    for i, c in enumerate(seq):
        holder = _holder(seq, admitted, i, c.t_s, lease_s)
        if holder is None:
            assert admitted[i], (i, c)  # a free drive executes anyone's command
        elif holder == c.who:
            # a commander that stalled for less than its lease (past the command timeout or not) keeps the drive
            assert admitted[i], (i, c)
        else:
            # never two commanders: nobody else reaches the drive within the holder's lease, DISABLED included
            assert not admitted[i], (i, c, holder)
        if c.t_s - last_exec_s > TIMEOUT_S:
            moved_by = None  # the drive's own command timeout: decelerated, holding
        if admitted[i] and c.kind != "bad":
            moved_by, last_exec_s = (c.who if c.kind == "enable" else None), c.t_s
        # the axis moves only for the source that holds the drive: a usurper (B, C push toward the bone)
        # never moves it while the commander's lease runs
        assert moved_by is None or moved_by == _holder(seq, admitted, i + 1, c.t_s, lease_s), (i, c, moved_by)


# --- the simulated rig over real UDP ---------------------------------------------------------------------

PULL = AxisCommand(0.0, AxisMode.VELOCITY, -0.003, 0.01, 100.0, 0)
PUSH = AxisCommand(0.0, AxisMode.VELOCITY, 0.004, 0.01, 100.0, 0)  # toward the bone


def _send_for(link: PlantLink, cmd: AxisCommand | None, wall_s: float, states: list[AxisState],
              others: tuple[PlantLink, ...] = ()) -> int:
    """Send ``cmd`` every 2 ms for ``wall_s`` (polling ``others`` too); the number of commands sent."""
    import time

    end, seq = time.monotonic() + wall_s, 0
    while time.monotonic() < end:
        seq += 1
        if cmd is not None:
            link.send(replace(cmd, seq=seq, t_s=time.monotonic()))
        for lk in (link, *others):
            states.extend(r.value for r in lk.poll() if isinstance(r.value, AxisState) and lk is link)
        time.sleep(0.002)
    return seq if cmd is not None else 0


def test_the_rig_holds_the_drive_for_a_stalled_commander_and_refuses_a_usurper() -> None:
    """A stalls 0.4 s (> the 100 ms command timeout, < the 1.5 s lease) while B pushes toward the bone."""
    with serving(state_rate_hz=500.0) as (server, url), PlantLink.open(url) as a, PlantLink.open(url) as b:
        states: list[AxisState] = []
        _send_for(a, PULL, 0.2, states)
        assert wait_for(lambda: (list(a.poll()) or True) and a.commander() == "self")
        # RIG_AXIS_CONFIG comes at 1 Hz: it may follow the status that names the commander (a two-worker
        # clean-clone run asserted it before it had come). A keeps commanding meanwhile: its stall below
        # must stay the 0.4 s the test is about, within the lease
        for _ in range(25):
            if a.axis_config is not None:
                break
            _send_for(a, PULL, 0.1, states)
        assert a.axis_config is not None and a.axis_config.commander_lease_s == pytest.approx(1.5)
        pos_at_stall = server.rig.truth.pos_m
        usurped: list[AxisState] = []
        pushed = _send_for(b, PUSH, 0.4, usurped, others=(a,))  # A silent, B pushes at up to 500 Hz
        assert server.commander.commander is not None and server.commander.commander.session == a.session_id
        # every one of B's commands refused as busy (counted by the rig: a loaded host sends fewer than 200)
        assert pushed >= 20 and wait_for(lambda: server.commander.refused_busy >= pushed), \
            (pushed, server.commander.refused_busy)
        # the drive decelerated on its own timeout and held; nothing of B moved it toward the bone
        assert server.rig.truth.pos_m <= pos_at_stall + 1e-5
        assert wait_for(lambda: (list(b.poll()) or True) and b.rig_status is not None
                        and b.rig_status.commander_idle_s >= 0.1 and b.commander() == "other"
                        and b.axis_config is not None)
        assert lease_wait_s(b.rig_status.commander_idle_s, 0.1, b.axis_config.commander_lease_s) is not None
        assert wait_for(lambda: bool(server.rig.state.faults & DriveFault.COMMAND_TIMEOUT))
        # A is back within its lease: its commands are executed again
        accepted = server.commands_accepted
        _send_for(a, PULL, 0.1, states)
        assert server.commands_accepted > accepted and server.commander.stalls_kept == 1
        assert server.commander.changes == 1
