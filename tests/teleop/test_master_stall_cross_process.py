"""Issue 10 "Done when", across processes: sim-plant, ``fracture-teleop slave`` and ``master --device virtual``.

The master is frozen with SIGSTOP for 2 s in the middle of the approach, then continued; then the slave
is frozen while a second slave starts on the same rig, and again while a raw usurper streams commands
(the commander lease, docs/safety.md). Everything is judged from the rig's own telemetry, decoded by an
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
from tests.support import free_udp_port, rt_argv
from tests.support.rig_monitor import RigMonitor, usurp

pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]

STILL_M = 1e-5  # "stopped": within 10 µm (five encoder counts of the simulated drive)



LEASE_S = 10.0  # the rig's commander lease here: longer than a loaded host's interpreter start (see below)


def _wait_line(path: Path, needle: str, proc: subprocess.Popen[str], timeout_s: float) -> str | None:
    """The first line of the file ``path`` (a process's stderr) containing ``needle``; None if it exited first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            if needle in line:
                return line
        if proc.poll() is not None:
            return None
        time.sleep(0.01)
    return None


@pytest.fixture(scope="module")
def stalled_master_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One rig, slave and master for the whole module; the phases, in order:

    1. the master frozen (SIGSTOP) for 2 s mid-approach, then continued (issue 10);
    2. 0.3 s later the *slave* frozen, and a second slave started on the rig meanwhile: it finds the drive
       held by a stalled commander and waits for the lease (one line); 0.5 s after it said so the first
       slave is continued, gets its drive back, and the second exits 2 (busy). Before the commander lease
       this happened only when a loaded host stalled the slave > 100 ms at that moment — and then the
       second slave took the drive and pushed (issue 10's open finding, up to 5.3 mm);
    3. the slave frozen again for 0.5 s while a raw usurper (not project code) streams commands toward
       the bone at 1 kHz.

    The rig's lease is 10 s so that phase 2 does not depend on how long the second interpreter takes
    to start on a loaded host (the default 1.5 s lease is covered by tests/plant/test_commander_lease.py
    and tests/teleop/test_commander_lease_node.py). The rig and the slave run under SCHED_FIFO where
    allowed, as deployed: at normal priority on a host at load 11 they missed their periods, the slave
    held the axis on FORCE_STALE / RIG_LINK_DELAYED after 1.5 s of FOLLOWING and the approach this test
    needs never came ("the axis never approached the bone", 2 of 3 runs on main at db5bb37).
    """
    tmp = tmp_path_factory.mktemp("stall")
    env = dict(os.environ)  # the session's shared cache (tests/conftest.py)
    port, endpoint, rig_id = free_udp_port(), free_tcp_endpoint(), f"stall{os.getpid()}"
    zenoh_cfg = tmp / "zenoh.json5"
    zenoh_cfg.write_text("{ mode: 'peer', scouting: { multicast: { enabled: false } } }\n")
    monitor = RigMonitor()
    procs: list[subprocess.Popen[str]] = []
    run: dict[str, Any] = {"monitor": monitor, "csv": tmp / "slave.csv"}
    files = {name: open(tmp / f"{name}.err", "w", encoding="utf-8") for name in ("slave", "master", "second")}  # noqa: SIM115
    try:
        rig = subprocess.Popen(
            [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--out", monitor.url,
             "--experiment", "4.5", "--gap-mm", "4", "--duration", "90", "--json",
             "--commander-lease-s", str(LEASE_S), *rt_argv()],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs.append(rig)
        assert rig.stderr is not None
        assert any("listening" in line for line in iter(rig.stderr.readline, "")), "the rig did not start"
        slave = subprocess.Popen(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--zenoh-config",
             str(zenoh_cfg), "--listen", endpoint, "--rig-id", rig_id, "--spin-ms", "0", "--duration", "60",
             "--status-period", "0.5", "--json", "--record-csv", str(run["csv"]), *rt_argv()],
            stdout=subprocess.PIPE, stderr=files["slave"], text=True, env=env)
        procs.append(slave)
        master = subprocess.Popen(
            [sys.executable, "-m", "teleop", "master", "--device", "virtual", "--operator", "steady", "--connect",
             endpoint, "--rig-id", rig_id, "--duration", "40", "--slave-wait", "30", "--json"],
            stdout=subprocess.PIPE, stderr=files["master"], text=True, env=env)
        procs.append(master)
        # mid-approach: the axis moves toward the bone at more than 2.5 mm/s, not yet 3 mm into its 4 mm gap
        deadline = time.monotonic() + 60
        start_pos, v_max = None, 0.0
        while time.monotonic() < deadline:
            time.sleep(0.005)
            if not monitor.axis:
                continue
            a = monitor.axis[-1]
            start_pos = monitor.axis[0].pos_m if start_pos is None else start_pos
            v_max = max(v_max, a.vel_mps)
            if a.vel_mps > 2.5e-3 and a.pos_m - start_pos < 3e-3:
                break
            if slave.poll() is not None or master.poll() is not None:
                break
        else:
            start_pos = None
        if start_pos is None or not monitor.axis or monitor.axis[-1].vel_mps <= 2.5e-3:
            tail = {n: (tmp / f"{n}.err").read_text(errors="replace")[-1500:] for n in ("slave", "master")}
            travelled = (monitor.axis[-1].pos_m - monitor.axis[0].pos_m) * 1e3 if monitor.axis else math.nan
            pytest.fail(f"the axis never approached the bone: {len(monitor.axis)} rig states, fastest "
                        f"{v_max * 1e3:.2f} mm/s, {travelled:.2f} mm travelled; slave {slave.poll()}, master "
                        f"{master.poll()}; stderr tails: {tail}")
        run["approach_v_mps"] = monitor.axis[-1].vel_mps
        os.kill(master.pid, signal.SIGSTOP)
        run["t_stop"], run["t_stop_wall"] = time.monotonic(), time.time()
        time.sleep(2.0)
        run["t_cont"] = time.monotonic()  # before the signal, as t_slave_cont below
        os.kill(master.pid, signal.SIGCONT)
        time.sleep(0.3)
        # phase 2: a second slave on the rig while the first is stalled
        os.kill(slave.pid, signal.SIGSTOP)
        run["t_slave_stop"] = t0 = time.monotonic()
        second = subprocess.Popen(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "steady",
             "--duration", "10", "--spin-ms", "0"], stdout=subprocess.PIPE, stderr=files["second"], text=True, env=env)
        procs.append(second)
        run["second_waiting"] = _wait_line(tmp / "second.err", "waiting up to", second, 40.0)
        time.sleep(0.5)
        # the time *before* the signal: stamped after it, the monitor thread could already hold the rig's
        # RIG_STATUS of the slave's return inside the "frozen" window (a clean-clone run: idle 500, 1001, 0 ms)
        run["t_slave_cont"] = time.monotonic()
        os.kill(slave.pid, signal.SIGCONT)
        second.communicate(timeout=60)
        run["second_rc"], run["second_s"] = second.returncode, time.monotonic() - t0
        run["second_exit_after_cont_s"] = time.monotonic() - run["t_slave_cont"]
        run["second_err"] = (tmp / "second.err").read_text(encoding="utf-8", errors="replace")
        # phase 3: the slave stalled 0.5 s while a raw usurper streams commands toward the bone
        time.sleep(0.5)
        os.kill(slave.pid, signal.SIGSTOP)
        run["t_usurp"] = time.monotonic()
        run["usurp_sent"] = usurp(port, vel_mps=0.005, duration_s=0.5)
        os.kill(slave.pid, signal.SIGCONT)
        run["t_usurp_end"] = time.monotonic()
        time.sleep(max(0.5, run["t_cont"] + 3.3 - time.monotonic()))
        run["t_end"] = time.monotonic()
        master.send_signal(signal.SIGTERM)
        master.communicate(timeout=30)
        slave.send_signal(signal.SIGTERM)
        out, _ = slave.communicate(timeout=30)
        run["slave_report"] = json.loads(out.strip().splitlines()[-1])
        run["slave_err"] = (tmp / "slave.err").read_text(encoding="utf-8", errors="replace")
        rig.terminate()
        rig_out, rig_err = rig.communicate(timeout=20)
        run["truth"] = json.loads(rig_out.strip().splitlines()[-1])
        run["rig_err"] = rig_err
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)  # a test that failed while a process was frozen
                proc.kill()
                proc.wait(timeout=10)
        for f in files.values():
            f.close()
        monitor.close()
    return run


def _commanders(mon: RigMonitor, t0: float, t1: float) -> list[tuple[float, int, int]]:
    """(time after t0, commander system, session) at each change the rig reported in [t0, t1]."""
    out: list[tuple[float, int, int]] = []
    for s in mon.status_between(t0, t1):
        if not out or out[-1][1:] != (s.commander_system, s.commander_session):
            out.append((round(s.rx_s - t0, 3), s.commander_system, s.commander_session))
    return out


def _slave_states(run: dict[str, Any], ref_wall: float, before_s: float, after_s: float) -> list[tuple[float, str]]:
    """(time after ref_wall, state) at each change of the slave's recorded state from ``before_s`` before
    ``ref_wall`` to ``after_s`` after it (the slave's feedback send stamps, host wall clock)."""
    out: list[tuple[float, str]] = []
    for row in csv.DictReader(Path(run["csv"]).read_text(encoding="utf-8").splitlines()):
        dt = float(row["wall_s"]) - ref_wall
        if -before_s <= dt <= after_s and (not out or out[-1][1] != row["state"]):
            out.append((round(dt, 3), row["state"]))
    return out


def test_a_frozen_master_stops_the_axis_within_150ms_and_it_stays_stopped(stalled_master_run: dict[str, Any]) -> None:
    run = stalled_master_run
    mon: RigMonitor = run["monitor"]
    t_stop, t_cont = run["t_stop"], run["t_cont"]
    # judged on the rig's own clock: when the rig produced each state, not when this (normal-priority,
    # loaded) process got round to reading it — a receiving thread 0.33 s behind the rig read as "still
    # moving 380 ms after SIGSTOP" in one clean-clone CI run although the axis was long still
    offset_s = mon.rig_clock_offset(t_stop - 3.0, t_cont + 1.0)
    frozen = mon.axis_produced_between(t_stop, t_cont, offset_s)
    assert len(frozen) > 1000, "the rig's telemetry did not reach the monitor"
    arrival_lag_ms = max(a.rx_s - a.t_s - offset_s for a in frozen) * 1e3
    # stopped: from that sample on the position stays within STILL_M of it while the master is frozen (the
    # drive's velocity estimate flickers by a few tenths of a mm/s on one-count encoder steps: not motion)
    stop_latency_s = math.inf
    hi = lo = frozen[-1].pos_m
    for a in reversed(frozen):
        hi, lo = max(hi, a.pos_m), min(lo, a.pos_m)
        if hi - lo > STILL_M:
            break
        stop_latency_s = a.t_s + offset_s - t_stop
    run["stop_latency_s"] = stop_latency_s
    print(f"approach {run['approach_v_mps'] * 1e3:.2f} mm/s; stopped {stop_latency_s * 1e3:.1f} ms after SIGSTOP "
          f"(rig clock; the monitor read states up to {arrival_lag_ms:.1f} ms after the rig produced them)")
    assert stop_latency_s <= 0.150, f"still moving {stop_latency_s * 1e3:.0f} ms after SIGSTOP (approach at " \
                                    f"{run['approach_v_mps'] * 1e3:.1f} mm/s; monitor lag up to {arrival_lag_ms:.0f} ms; " \
                                    f"the slave's states after SIGSTOP: " \
                                    f"{_slave_states(run, run['t_stop_wall'], 0.1, 1.0)})"
    # ... and stays stopped while the master is frozen
    late = [a for a in frozen if a.t_s + offset_s > t_stop + 0.2]
    assert (max(a.pos_m for a in late) - min(a.pos_m for a in late)) * 1e3 <= 0.05


def test_after_sigcont_the_axis_stays_stopped_for_3s(stalled_master_run: dict[str, Any]) -> None:
    """From SIGCONT of the master to the end (≥ 3 s, through phases 2 and 3): the rig's axis does not move,
    and the rig names one commander — the first slave — throughout."""
    run = stalled_master_run
    mon: RigMonitor = run["monitor"]
    t_cont, t_end = run["t_cont"], max(run["t_end"], run["t_cont"] + 3.0)
    after = mon.axis_between(t_cont, t_end)
    assert len(after) > 1500
    drift_mm = (max(a.pos_m for a in after) - min(a.pos_m for a in after)) * 1e3
    run["drift_mm"] = drift_mm
    commanders = _commanders(mon, t_cont, t_end)
    print(f"travel in the {t_end - t_cont:.1f} s after SIGCONT: {drift_mm:.4f} mm; rig commanders {commanders}")
    assert drift_mm <= 0.05, f"the axis moved {drift_mm:.3f} mm after SIGCONT; the rig named {commanders}"
    assert len({c[1:] for c in commanders}) == 1 and commanders[0][1] != 0, commanders


def test_a_second_slave_on_the_rig_is_refused_and_the_rig_never_takes_two_streams(
    stalled_master_run: dict[str, Any]
) -> None:
    """Phase 2: started while the first slave was frozen, the second waits for the lease; the first comes
    back within it and keeps its rig; the second exits 2 (busy) as soon as the rig says so."""
    run = stalled_master_run
    err = run["second_err"].strip()
    print(f"second slave exited {run['second_rc']} after {run['second_s']:.2f} s "
          f"({run['second_exit_after_cont_s']:.2f} s after the first was continued): {err}")
    assert run["second_waiting"] is not None and "stalled commander" in run["second_waiting"], err
    lines = err.splitlines()
    assert run["second_rc"] == 2 and len(lines) == 2 and lines[0] == run["second_waiting"], err
    assert "is busy" in lines[1] and "came back within its lease" in lines[1], err
    # the rig said at once that its commander was back (RIG_STATUS when a stall ends): not the lease's end
    assert run["second_exit_after_cont_s"] < 5.0, run["second_exit_after_cont_s"]
    mon: RigMonitor = run["monitor"]
    sessions = {s.commander_session for s in mon.status if s.commander_system}
    assert len(sessions) == 1, sessions
    # while the first slave was frozen the rig reported it stalled (silent > its 100 ms command timeout)
    frozen = mon.status_between(run["t_slave_stop"] + 0.2, run["t_slave_cont"])
    assert frozen and all(s.commander_idle_ms > 100 for s in frozen), [s.commander_idle_ms for s in frozen]
    # accepted-command rate from the rig's own counters: one 1 kHz stream, never two
    status = mon.status
    rates = [(b.commands_accepted - a.commands_accepted) / (b.rx_s - a.rx_s)
             for a, b in zip(status, status[1:]) if b.rx_s - a.rx_s >= 0.4]
    print(f"rig accepted at most {max(rates):.0f} commands/s over a 0.5 s status interval")
    assert rates and max(rates) < 1300.0, max(rates)
    truth = run["truth"]
    assert truth["commander_lease_s"] == LEASE_S and truth["commander_stalls_kept"] >= 2, truth


def test_a_usurper_never_moves_the_axis_while_the_slave_is_stalled(stalled_master_run: dict[str, Any]) -> None:
    """Phase 3: raw commands toward the bone at 1 kHz for the 0.5 s the slave is frozen: refused, the axis still."""
    run = stalled_master_run
    mon: RigMonitor = run["monitor"]
    t0, t1 = run["t_usurp"], run["t_usurp_end"] + 0.1
    during = mon.axis_between(t0, t1)
    assert len(during) > 300, "the rig's telemetry did not reach the monitor"
    advance_mm = (max(a.pos_m for a in during) - during[0].pos_m) * 1e3
    status = mon.status_between(t0 - 0.6, t1 + 0.6)
    refused = status[-1].commands_refused_busy - status[0].commands_refused_busy
    print(f"usurper sent {run['usurp_sent']} commands in 0.5 s; rig refused {refused} as busy; the axis advanced "
          f"{advance_mm:.4f} mm; rig commanders {_commanders(mon, t0 - 0.6, t1 + 0.6)}")
    assert advance_mm <= 0.05, advance_mm
    assert refused >= 0.8 * run["usurp_sent"], (refused, run["usurp_sent"])
    assert len({c[1:] for c in _commanders(mon, t0 - 0.6, t1 + 0.6)}) == 1
    # and the first slave had its drive back: the rig executed its commands again after SIGCONT
    later = [s for s in mon.status if s.rx_s > run["t_usurp_end"]]
    assert later and later[-1].commands_accepted > status[0].commands_accepted, "the slave never got its rig back"
    report = run["slave_report"]
    assert not {name for _, name in report["faults"]} & {"COMMANDER_LOST", "DRIVE_MISMATCH"}, report["faults"]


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

