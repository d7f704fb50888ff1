"""A slave started while a stalled commander holds the rig (issue 10, the commander lease).

The real slave node (:class:`teleop.node_slave.SlaveNode`, scripted operator) against the simulated rig's
server over loopback UDP, in this process. The stalled commander is a real second link that enabled the
drive and fell silent: the rig keeps the drive for it until its lease runs out. The new slave says that it
waits (one line), starts only when the drive is free, and then starts DISABLED: an operator who already
holds the deadman must release and press it before anything moves.
"""

from __future__ import annotations

import io
import threading
import time
from dataclasses import replace

import pytest

from haptics.scripted_operator import ScriptedParams, make_operator
from plant.interface import AxisCommand, AxisMode
from plant.link import PlantLink
from teleop.core.errors import UserError
from teleop.node_slave import SlaveNode, SlaveNodeConfig
from teleop.operator_source import LocalOperator
from teleop.slave import SlaveConfig
from tests.plant.conftest import wait_for
from tests.plant.test_sim_server import serving

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

HOLD_STILL = AxisCommand(0.0, AxisMode.VELOCITY, 0.0, 0.01, 100.0, 1)


def _stalled_commander(url: str, server: object) -> PlantLink:
    """A link that enables the drive once and falls silent: the rig's commander, stalled."""
    ghost = PlantLink.open(url)
    ghost.send(replace(HOLD_STILL, t_s=time.monotonic()))
    assert wait_for(lambda: server.commander.commander is not None)  # type: ignore[attr-defined]
    return ghost


def _node(url: str, duration_s: float, enable_at_s: float) -> tuple[SlaveNode, io.StringIO]:
    cfg = SlaveConfig()
    operator = LocalOperator(make_operator("steady", ScriptedParams(
        speed_mps=0.002, damping_n_s_per_m=cfg.admittance.damping_n_s_per_m, enable_at_s=enable_at_s)),
        cfg.control_period_s)
    out = io.StringIO()
    node = SlaveNode(operator, PlantLink.open(url), cfg, SlaveNodeConfig(duration_s=duration_s, spin_s=0.0),
                     detector=None, status_out=out)
    return node, out


@pytest.mark.parametrize("enable_at_s", [0.0, 0.05], ids=["deadman-held-from-the-start", "deadman-pressed-after"])
def test_a_new_slave_waits_for_the_lease_then_starts_disabled(enable_at_s: float) -> None:
    with serving(state_rate_hz=1000.0, lease_s=0.8) as (server, url):
        node, out = _node(url, 1.2, enable_at_s)  # built first: its stability proof takes a while
        ghost = _stalled_commander(url, server)
        try:
            time.sleep(0.2)  # past the drive's 100 ms command timeout: stalled, its lease still running
            pos_before = server.rig.truth.pos_m
            report = node.run()
        finally:
            ghost.close()
    lines = out.getvalue().splitlines()
    waiting = [ln for ln in lines if "waiting up to" in ln]
    assert len(waiting) == 1 and "stalled commander" in waiting[0] and "lease (0.8 s)" in waiting[0], lines[:3]
    assert any("drive is free after" in ln and "starting DISABLED" in ln for ln in lines), lines[:3]
    assert 0.0 < report.plant["lease_waited_s"] <= 0.8 + 1.1, report.plant  # the lease + two status periods
    states = [s for _, s in report.states]
    assert states[0] == "DISABLED", states
    assert not {name for _, name in report.faults} & {"COMMANDER_LOST", "DRIVE_MISMATCH"}, report.faults
    assert server.commander.changes >= 2  # the stalled commander's lease ran out, then this slave took it
    if enable_at_s == 0.0:
        # the operator held the deadman before the slave started: never a press, never motion
        assert states == ["DISABLED"], states
        assert abs(server.rig.truth.pos_m - pos_before) < 1e-5
    else:
        assert "FOLLOWING" in states, states


def test_a_new_slave_gives_up_when_the_stalled_commander_comes_back() -> None:
    with serving(state_rate_hz=1000.0, lease_s=5.0) as (server, url):
        node, out = _node(url, 1.0, 0.05)
        ghost = _stalled_commander(url, server)
        try:
            time.sleep(0.2)

            def come_back() -> None:  # the stalled commander resumes 0.5 s after the new slave began waiting
                wait_for(lambda: "waiting up to" in out.getvalue(), timeout_s=20.0)
                time.sleep(0.5)
                for k in range(50):
                    ghost.send(replace(HOLD_STILL, t_s=time.monotonic(), seq=k + 2))
                    time.sleep(0.002)

            helper = threading.Thread(target=come_back, daemon=True)
            helper.start()
            t0 = time.monotonic()
            with pytest.raises(UserError, match="is busy") as exc:
                node.run()
            took = time.monotonic() - t0
            helper.join(timeout=10)
        finally:
            ghost.close()
    assert "came back within its lease" in str(exc.value) and "\n" not in str(exc.value), exc.value
    assert took < 3.0, took  # at once when the rig says its commander is back, not at the end of the lease
    assert server.commander.changes == 1 and server.commander.stalls_kept == 1
