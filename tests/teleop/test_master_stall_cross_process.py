"""Issue 10 "Done when", across processes: sim-plant, ``fracture-teleop slave`` and ``master --device virtual``.

The master is frozen with SIGSTOP for 2 s in the middle of the approach, then continued; a second slave
is started on the same rig meanwhile. Everything is judged from the rig's own telemetry, decoded by an
independent pymavlink monitor on ``sim-plant --out`` (``tests/support/rig_monitor.py``), and the recorded
trace is fed to the invariant monitor (:mod:`teleop.slave.invariants`).
"""

from __future__ import annotations

import bisect
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from teleop.link import free_tcp_endpoint
from tests.support import free_udp_port
from tests.support.rig_monitor import RigMonitor

pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]

STILL_M = 1e-5  # "stopped": within 10 µm (five encoder counts of the simulated drive)



@pytest.fixture(scope="module")
def stalled_master_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("stall")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "cache"))
    port, endpoint, rig_id = free_udp_port(), free_tcp_endpoint(), f"stall{os.getpid()}"
    zenoh_cfg = tmp / "zenoh.json5"
    zenoh_cfg.write_text("{ mode: 'peer', scouting: { multicast: { enabled: false } } }\n")
    monitor = RigMonitor()
    procs: list[subprocess.Popen[str]] = []
    run: dict[str, Any] = {"monitor": monitor, "csv": tmp / "slave.csv"}
    try:
        rig = subprocess.Popen(
            [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--out", monitor.url,
             "--experiment", "4.5", "--gap-mm", "4", "--duration", "90", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs.append(rig)
        assert rig.stderr is not None and "listening" in rig.stderr.readline()
        slave = subprocess.Popen(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--zenoh-config",
             str(zenoh_cfg), "--listen", endpoint, "--rig-id", rig_id, "--spin-ms", "0", "--duration", "60",
             "--status-period", "0.5", "--json", "--record-csv", str(run["csv"])],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs.append(slave)
        master = subprocess.Popen(
            [sys.executable, "-m", "teleop", "master", "--device", "virtual", "--operator", "steady", "--connect",
             endpoint, "--rig-id", rig_id, "--duration", "30", "--slave-wait", "30", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs.append(master)
        # mid-approach: the axis moves toward the bone at more than 2.5 mm/s, not yet 3 mm into its 4 mm gap
        deadline = time.monotonic() + 60
        start_pos = None
        while time.monotonic() < deadline:
            time.sleep(0.005)
            if not monitor.axis:
                continue
            a = monitor.axis[-1]
            start_pos = monitor.axis[0].pos_m if start_pos is None else start_pos
            if a.vel_mps > 2.5e-3 and a.pos_m - start_pos < 3e-3:
                break
        else:
            pytest.fail("the axis never approached the bone")
        run["approach_v_mps"] = monitor.axis[-1].vel_mps
        os.kill(master.pid, signal.SIGSTOP)
        run["t_stop"] = time.monotonic()
        time.sleep(2.0)
        os.kill(master.pid, signal.SIGCONT)
        run["t_cont"] = time.monotonic()
        # a second slave on the same rig, while the first one holds the drive
        time.sleep(0.3)
        t0 = time.monotonic()
        second = subprocess.run(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "steady",
             "--duration", "10", "--spin-ms", "0"], capture_output=True, text=True, timeout=60, env=env)
        run["second"], run["second_s"] = second, time.monotonic() - t0
        time.sleep(max(0.0, run["t_cont"] + 3.3 - time.monotonic()))
        run["t_end"] = time.monotonic()
        master.send_signal(signal.SIGTERM)
        master.communicate(timeout=30)
        slave.send_signal(signal.SIGTERM)
        out, err = slave.communicate(timeout=30)
        run["slave_report"] = json.loads(out.strip().splitlines()[-1])
        run["slave_err"] = err
        rig.terminate()
        rig_out, _ = rig.communicate(timeout=20)
        run["truth"] = json.loads(rig_out.strip().splitlines()[-1])
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)  # a test that failed while the master was frozen
                proc.kill()
                proc.wait(timeout=10)
        monitor.close()
    return run


def test_a_frozen_master_stops_the_axis_within_150ms_and_it_stays_stopped(stalled_master_run: dict[str, Any]) -> None:
    run = stalled_master_run
    mon: RigMonitor = run["monitor"]
    t_stop, t_cont = run["t_stop"], run["t_cont"]
    frozen = mon.axis_between(t_stop, t_cont)
    assert len(frozen) > 1000, "the rig's telemetry did not reach the monitor"
    # stopped: from that sample on the position stays within STILL_M of it while the master is frozen (the
    # drive's velocity estimate flickers by a few tenths of a mm/s on one-count encoder steps: not motion)
    stop_latency_s = math.inf
    hi = lo = frozen[-1].pos_m
    for a in reversed(frozen):
        hi, lo = max(hi, a.pos_m), min(lo, a.pos_m)
        if hi - lo > STILL_M:
            break
        stop_latency_s = a.rx_s - t_stop
    run["stop_latency_s"] = stop_latency_s
    print(f"approach {run['approach_v_mps'] * 1e3:.2f} mm/s; stopped {stop_latency_s * 1e3:.1f} ms after SIGSTOP")
    assert stop_latency_s <= 0.150, f"still moving {stop_latency_s * 1e3:.0f} ms after SIGSTOP (approach at " \
                                    f"{run['approach_v_mps'] * 1e3:.1f} mm/s)"
    # ... and stays stopped while the master is frozen
    late = [a for a in frozen if a.rx_s > t_stop + 0.2]
    assert (max(a.pos_m for a in late) - min(a.pos_m for a in late)) * 1e3 <= 0.05


def test_after_sigcont_the_axis_stays_stopped_for_3s(stalled_master_run: dict[str, Any]) -> None:
    run = stalled_master_run
    mon: RigMonitor = run["monitor"]
    t_cont = run["t_cont"]
    after = mon.axis_between(t_cont, t_cont + 3.0)
    assert len(after) > 1500
    drift_mm = (max(a.pos_m for a in after) - min(a.pos_m for a in after)) * 1e3
    run["drift_mm"] = drift_mm
    print(f"travel in the 3 s after SIGCONT: {drift_mm:.4f} mm")
    assert drift_mm <= 0.05, f"the axis moved {drift_mm:.3f} mm in the 3 s after SIGCONT"


def test_a_second_slave_on_the_rig_is_refused_and_the_rig_never_takes_two_streams(
    stalled_master_run: dict[str, Any]
) -> None:
    run = stalled_master_run
    second = run["second"]
    print(f"second slave exited {second.returncode} after {run['second_s']:.2f} s: {second.stderr.strip()}")
    assert second.returncode != 0 and run["second_s"] < 6.0, (second.returncode, run["second_s"], second.stderr)
    assert second.returncode == 2 and "is busy" in second.stderr and second.stderr.count("\n") == 1, second.stderr
    mon: RigMonitor = run["monitor"]
    sessions = {s.commander_session for s in mon.status if s.commander_system}
    assert len(sessions) == 1, sessions
    # accepted-command rate from the rig's own counters: one 1 kHz stream, never two
    status = mon.status
    rates = [(b.commands_accepted - a.commands_accepted) / (b.rx_s - a.rx_s)
             for a, b in zip(status, status[1:]) if b.rx_s - a.rx_s >= 0.4]
    print(f"rig accepted at most {max(rates):.0f} commands/s over a 0.5 s status interval")
    assert rates and max(rates) < 1300.0, max(rates)


def test_the_recorded_rig_trace_keeps_the_safety_invariants(stalled_master_run: dict[str, Any]) -> None:
    """The rig's measured velocity and position under the slave's recorded state, period by period."""
    from teleop.protocol.messages import SafetyState
    from teleop.slave import SlaveConfig
    from teleop.slave.invariants import MonitorLimits, PeriodRecord, check_trace, format_violations

    run = stalled_master_run
    rows = list(csv.DictReader(Path(run["csv"]).read_text(encoding="utf-8").splitlines()))
    assert rows, "the slave recorded no feedback"
    walls = [float(r["wall_s"]) for r in rows]
    records = []
    for a in run["monitor"].axis:
        i = bisect.bisect_right(walls, a.wall_s) - 1
        if i < 0:
            continue
        records.append(PeriodRecord(t_s=a.t_s, state=SafetyState[rows[i]["state"]], cause=None,
                                    v_cmd_mps=a.vel_mps, pos_m=a.pos_m))
    # measured on the rig: the drive's ramp and the feedback's 2 ms lag (ramp_delay), velocity-estimate noise
    limits = MonitorLimits.from_config(SlaveConfig(), ramp_delay_s=0.03, speed_tolerance_mps=5e-4,
                                       check_resume=False)
    violations = check_trace(records, limits)
    assert not violations, format_violations(violations)

