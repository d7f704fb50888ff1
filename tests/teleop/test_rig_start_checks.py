"""``fracture-teleop slave`` checks the rig before it enables (issue 10 items 3 and 8): one commander per rig,
and a configuration the drive can carry out. Real processes over loopback UDP; the rig's side is read by an
independent pymavlink monitor on ``sim-plant --out``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support import free_udp_port, rt_argv
from tests.support.rig_monitor import RigMonitor

pytestmark = pytest.mark.multiprocess



@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return dict(os.environ)  # the session's shared cache (tests/conftest.py)


def _sim_plant(port: int, env: dict[str, str], *extra: str) -> subprocess.Popen[str]:
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--experiment", "4.5",
         "--duration", "60", "--json", *extra, *rt_argv()],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert rig.stderr is not None
    assert any("listening" in line for line in iter(rig.stderr.readline, "")), "the rig did not start"
    return rig


def _slave(port: int, env: dict[str, str], *extra: str, rt: bool = False) -> list[str]:
    """``rt``: under SCHED_FIFO where allowed, as deployed (at normal priority on a loaded host a slave that
    should drive the axis was starved into a HOLD before it did); it then prints one line more."""
    return [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--spin-ms", "0", *extra,
            *(rt_argv() if rt else [])]


def _stop(rig: subprocess.Popen[str]) -> dict[str, object]:
    rig.terminate()
    out, _ = rig.communicate(timeout=20)
    return json.loads(out.strip().splitlines()[-1])


def test_a_second_slave_on_a_busy_rig_exits_2_naming_the_rig_busy(env: dict[str, str]) -> None:
    port, monitor = free_udp_port(), RigMonitor()
    rig = _sim_plant(port, env, "--out", monitor.url)
    # runs until stopped below: with a fixed duration a loaded host's slow start of the second slave let the
    # first one end first, and the second then found the rig free (rc 0)
    first = subprocess.Popen(_slave(port, env, "--operator", "hurried", "--speed-mm-s", "9", "--duration", "60",
                                    "--json", "--status-period", "0.1", rt=True),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert first.stderr is not None
        for line in first.stderr:  # wait until the first slave drives the axis
            if "FOLLOWING" in line:
                break
        t0 = time.monotonic()
        second = subprocess.run(_slave(port, env, "--operator", "steady", "--duration", "5"),
                                capture_output=True, text=True, timeout=60, env=env)
        took = time.monotonic() - t0
        first.send_signal(signal.SIGTERM)  # a clean stop: the report is printed
        out, _ = first.communicate(timeout=60)
        truth = _stop(rig)
    finally:
        for proc in (first, rig):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        monitor.close()
    # one line; on a loaded host the first slave may be stalled (> its 100 ms command timeout) just when the
    # second looks: then one line more, that it waits for the lease, until the first is back (docs/safety.md)
    lines = second.stderr.splitlines()
    assert second.returncode == 2 and lines and all("waiting up to" in ln for ln in lines[:-1]), second.stderr
    assert "is busy" in lines[-1] and "another source commands its drive" in lines[-1], second.stderr
    # promptly, not at the end of its --duration (5 s of control) nor of a lease: the interpreter's start alone
    # took up to 7 s at load 15 on this 2-core host, so the bound is loose
    assert took < 20.0, took
    # the first slave kept the drive: nothing of the second reached it (on a loaded 2-core host the
    # second interpreter's start may starve it into a HOLD, which is not what is judged here)
    report = json.loads(out)
    faults = {name for _, name in report["faults"]}
    assert first.returncode == 0 and not faults & {"COMMANDER_LOST", "DRIVE_MISMATCH"}, report["faults"]
    assert "FOLLOWING" in [s for _, s in report["states"]]
    # the rig's own word: one commander session throughout, and it never executed more than one stream
    sessions = {s.commander_session for s in monitor.status if s.commander_system}
    assert len(sessions) == 1, sessions
    assert truth["commands_accepted"] <= report["loop"]["periods"] + 5, (truth, report["loop"])


def test_two_slaves_started_together_the_one_that_enables_first_commands(env: dict[str, str]) -> None:
    """Both idle in DISABLED (the rig is free); the first to enable takes the drive, the other exits 2 busy."""
    port, monitor = free_udp_port(), RigMonitor()
    rig = _sim_plant(port, env, "--out", monitor.url)
    try:
        procs = [subprocess.Popen(_slave(port, env, "--operator", op, "--speed-mm-s", "9", "--duration", "4"),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
                 for op in ("hurried", "steady")]
        results = [p.communicate(timeout=60) for p in procs]
        truth = _stop(rig)
    finally:
        for proc in [rig, *locals().get("procs", [])]:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        monitor.close()
    codes = sorted(p.returncode for p in procs)
    busy = [err for p, (_, err) in zip(procs, results) if p.returncode == 2]
    assert codes == [0, 2] and "is busy" in busy[0], [(p.returncode, e[-300:]) for p, (_, e) in zip(procs, results)]
    assert len({s.commander_session for s in monitor.status if s.commander_system}) == 1
    assert truth["commander_changes"] <= 2  # taken once, released once at the end: never handed over


def test_a_configuration_outside_the_rigs_limits_is_refused_before_enabling(
    env: dict[str, str], tmp_path: Path
) -> None:
    """Issue 10 item 8: compared with RIG_AXIS_CONFIG at start, exit 2 and one line; the drive never enabled."""
    cfg = tmp_path / "slave.toml"  # four violations at once (one stability proof, one process): all named
    cfg.write_text("[limits]\nmax_speed_mps = 0.9\ndrive_force_limit_n = 500\npos_min_m = -0.2\nmax_decel_mps2 = 0.9\n")
    port, monitor = free_udp_port(), RigMonitor()
    rig = _sim_plant(port, env, "--out", monitor.url)
    try:
        r = subprocess.run(_slave(port, env, "--config", str(cfg), "--operator", "hurried", "--duration", "3"),
                           capture_output=True, text=True, timeout=60, env=env)
        truth = _stop(rig)
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()
        monitor.close()
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "refused by the rig's limits" in r.stderr, r.stderr
    for needle in ("limits.max_speed_mps 0.9 m/s vs rig max 0.05 m/s", "limits.drive_force_limit_n 500 N vs rig max "
                   "150 N", "outside the rig's travel", "velocity ramp 0.5 m/s"):
        assert needle in r.stderr, (needle, r.stderr)
    assert truth["commands_accepted"] == 0 and truth["commander_changes"] == 0
    assert monitor.axis and all(a.mode == 0 for a in monitor.axis)  # DISABLED throughout
