"""A rig that hands its drive to another commander while the slave drives it (issue 10 item 3).

The real slave node (:class:`teleop.node_slave.SlaveNode`, scripted operator) against the simulated
rig's server over loopback UDP, in this process; the rig's single-commander gate is then made to
name another source, as a rig would after this slave's commands had stopped for its timeout and
another source had enabled the drive.
"""

from __future__ import annotations

import io
import threading
import time

import pytest

from plant.commander import Source
from plant.link import PlantLink
from teleop.node_slave import SlaveNode, SlaveNodeConfig
from teleop.operator_source import LocalOperator
from haptics.scripted_operator import ScriptedParams, make_operator
from teleop.slave import SlaveConfig
from tests.plant.test_sim_server import serving

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def test_the_rig_naming_another_commander_is_a_fault_of_the_slave() -> None:
    cfg = SlaveConfig()
    with serving(state_rate_hz=1000.0) as (server, url):
        plant = PlantLink.open(url)
        operator = LocalOperator(make_operator("steady", ScriptedParams(
            speed_mps=0.002, damping_n_s_per_m=cfg.admittance.damping_n_s_per_m)), cfg.control_period_s)
        node = SlaveNode(operator, plant, cfg, SlaveNodeConfig(duration_s=3.0, spin_s=0.0), detector=None,
                         status_out=io.StringIO())
        result: list[object] = []
        thread = threading.Thread(target=lambda: result.append(node.run()), daemon=True)
        thread.start()
        deadline = time.monotonic() + 10.0
        while server.commander.commander is None and time.monotonic() < deadline:
            time.sleep(0.005)  # until the slave's first enabling command made it the commander
        assert server.commander.commander is not None and server.commander.commander.session == plant.session_id
        time.sleep(0.3)
        # another source takes the drive (this slave's own commands are from now on refused as busy)
        server.commander._set(Source(("127.0.0.1", 9), 200, 1, 0xBEEF), server.rig.t_s)
        thread.join(timeout=15.0)
    assert result, "the slave node did not finish"
    report = node.report
    faults = {name for _, name in report.faults}
    assert "COMMANDER_LOST" in faults, report.faults
    assert report.final_state == "FAULT"
    # its commands were refused while the other source held the drive (until that one's 100 ms timeout)
    assert server.commander.refused_busy >= 50
