"""A real-time 20 mm approach (issue 17): ``sim-plant --gap-mm 20`` + ``slave --operator hurried``.

Judged from outside: the rig's own ground truth (``sim-plant --json``: peak
contact force) and its telemetry decoded by an independent pymavlink monitor
(``tests/support/rig_monitor.py``: position, velocity, sensor Fz), never the
slave's own account of itself. The experiment is 4.5 (the hardest: 45°,
heaviest tissue at that angle), the operator hurried at 9 mm/s, who keeps
pushing after contact.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.support import free_udp_port, rt_argv
from tests.support.rig_monitor import RigMonitor

pytestmark = [pytest.mark.multiprocess]

GAP_MM = 20.0
CONTACT_POS_M = 0.0  # sim_plant.params.ContactParams.contact_pos_m: the rig starts GAP_MM before it


def test_a_real_time_20_mm_hurried_approach_is_detected_below_10_n(tmp_path) -> None:
    env = dict(os.environ)  # the session's shared cache (tests/conftest.py)
    port = free_udp_port()
    monitor = RigMonitor()
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--out", monitor.url,
         "--experiment", "4.5", "--gap-mm", str(GAP_MM), "--duration", "30", "--json", *rt_argv()],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert rig.stderr is not None  # its first lines: the scheduling it got, then where it listens
        assert any("listening" in line for line in iter(rig.stderr.readline, ""))
        slave = subprocess.run(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "hurried",
             "--gap-mm", str(GAP_MM), "--duration", "5.5", "--spin-ms", "0", "--json", *rt_argv()],
            capture_output=True, text=True, timeout=60, env=env)
        assert slave.returncode == 0, slave.stderr[-2000:]
        report = json.loads(slave.stdout)
    finally:
        rig.send_signal(2)
        out, _ = rig.communicate(timeout=20)
        monitor.close()
        if rig.stderr is not None:
            rig.stderr.close()
    truth = json.loads(out.strip().splitlines()[-1])
    states = [s for _, s in report["states"]]
    assert truth["contact_wall_s"] is not None, (states, report["faults"])  # the axis reached the bone
    # the rig's own account: the bone felt at most 10 N
    assert truth["peak_contact_force_n"] <= 10.0, (truth, states)
    assert report["detections"] >= 1 and "COLLISION_CLAMPED" in states, (report["faults"], states)
    # its telemetry, decoded independently: the axis stopped at the bone, the sensor never saw 10 N of push
    assert monitor.axis and monitor.forces
    assert max(a.pos_m for a in monitor.axis) - CONTACT_POS_M <= 0.5e-3
    assert abs(monitor.axis[-1].vel_mps) < 1e-4
    assert min(f.fz_n for f in monitor.forces) >= -10.0
