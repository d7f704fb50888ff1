"""``fracture-teleop slave`` against ``fracture-teleop sim-plant`` over MAVLink on loopback UDP,
its operator scripted in-process or a real ``fracture-teleop master`` over zenoh."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from teleop.link import free_tcp_endpoint
from tests.support import rt_argv

pytestmark = pytest.mark.multiprocess


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    # the session's shared cache (tests/conftest.py): the stability proof runs once, not per process
    return dict(os.environ)


def test_slave_process_runs_the_core_against_the_simulated_rig(env) -> None:
    port = _free_udp_port()
    rig = _sim_plant(port, env, 40)
    try:
        # rig and slave under SCHED_FIFO where allowed, as deployed: at normal priority on a loaded host the
        # loop's period p50 (asserted below) and the approach itself are the host's, not the slave's
        slave = subprocess.run(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "hurried",
             "--speed-mm-s", "9", "--duration", "6", "--json", "--status-period", "0.5", "--check-invariants",
             *rt_argv()],
            capture_output=True, text=True, timeout=60, env=env,
        )
        assert slave.returncode == 0, slave.stderr
        report = json.loads(slave.stdout)
        states = [s for _, s in report["states"]]
        assert states[0] == "DISABLED" and "FOLLOWING" in states
        # the scripted operator pulls 4 mm away and pushes back into the bone: detected and clamped
        why = {k: report.get(k) for k in ("detections", "states", "faults", "final_cause", "loop", "plant")}
        assert report["detections"] >= 1 and report["final_state"] == "COLLISION_CLAMPED", why
        assert report["loop"]["periods"] > 1000
        assert report["loop"]["period_p50_ms"] == pytest.approx(1.0, abs=0.05)
        assert report["plant"]["force_rate_hz"] > 50.0 and report["operator"] == "local:hurried"
        assert "period p50" in slave.stderr  # status lines carry the loop timing
        # the independent invariant monitor judged every period of the real-time loop
        inv = report["invariants"]
        assert inv["periods"] >= report["loop"]["periods"] - 1 and inv["violations"] == 0, inv
        assert "cause=" in slave.stderr  # the DISABLED lines name their cause
    finally:
        rig.terminate()
        rig.wait(timeout=10)
        rig.stderr.close()


def _sim_plant(port: int, env: dict[str, str], duration_s: float = 60) -> subprocess.Popen[str]:
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--experiment", "4.5",
         "--duration", str(duration_s), *rt_argv()],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
    )
    assert rig.stderr is not None
    # "sim-plant: … listening …" once the socket is bound (after the SCHED_FIFO line, if any)
    lines = []
    for line in iter(rig.stderr.readline, ""):
        lines.append(line)
        if "listening" in line:
            return rig
    raise AssertionError(f"sim-plant did not start: {lines}")


def test_slave_process_follows_a_real_master_over_zenoh(env, tmp_path) -> None:
    """Three real processes: sim-plant, the slave (zenoh source) and the master with its virtual operator."""
    port, endpoint, rig_id = _free_udp_port(), free_tcp_endpoint(), f"s{os.getpid()}"
    zenoh_cfg = tmp_path / "zenoh.json5"
    zenoh_cfg.write_text("{ mode: 'peer', scouting: { multicast: { enabled: false } } }\n")  # --zenoh-config is read
    procs: list[subprocess.Popen[str]] = []
    try:
        procs.append(_sim_plant(port, env))
        slave = subprocess.Popen(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--zenoh-config",
             str(zenoh_cfg), "--listen", endpoint, "--rig-id", rig_id, "--spin-ms", "0", "--duration", "40",
             "--status-period", "0.5", "--json", "--record-csv", str(tmp_path / "fb.csv"), "--check-invariants",
             *rt_argv()],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )
        procs.append(slave)
        master = subprocess.run(
            [sys.executable, "-m", "teleop", "master", "--device", "virtual", "--operator", "steady", "--connect",
             endpoint, "--rig-id", rig_id, "--duration", "3", "--slave-wait", "30", "--json"],
            capture_output=True, text=True, timeout=90, env=env,
        )
        assert master.returncode == 0, master.stderr
        slave.send_signal(signal.SIGTERM)  # a clean stop: the drive is left holding, the report printed
        out, err = slave.communicate(timeout=20)
        assert slave.returncode == 0, err
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)
            if proc.stderr is not None:
                proc.stderr.close()
    report = json.loads(out.strip().splitlines()[-1])
    assert report["operator"] == "zenoh"
    states = [s for _, s in report["states"]]
    assert "FOLLOWING" in states, states
    assert report["streams"]["command"]["received"] > 100  # the master's commands arrived …
    m = json.loads(master.stdout.strip().splitlines()[-1])
    assert m["streams"]["feedback"]["received"] > 100  # … and the slave's feedback reached the master
    assert "FOLLOWING" in [s for _, s in m["slave_states"]]
    rows = (tmp_path / "fb.csv").read_text().splitlines()
    assert rows[0].startswith("wall_s,t_s,force_n") and len(rows) > 100
    loop = report["loop"]  # loop timing in the report …
    assert loop["periods"] > 1000 and loop["period_p50_ms"] == pytest.approx(1.0, abs=0.1)
    for key in ("period_p99_ms", "period_max_ms", "error_p99_ms", "overruns"):
        assert key in loop
    status = [ln for ln in err.splitlines() if ln.startswith("slave t=")]
    assert status and all("period p50" in ln and "overruns" in ln for ln in status)  # … and in the status lines
    assert any("FOLLOWING" in ln for ln in status)
    assert report["invariants"]["violations"] == 0, report["invariants"]
    # the master displayed the slave's state with its cause and what clears it
    assert any(line.startswith("slave DISABLED (") for _, line in m["slave_messages"]), m["slave_messages"]


def test_operator_and_zenoh_options_together_are_refused(env) -> None:
    r = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", "udp:127.0.0.1:9", "--operator", "steady",
                        "--connect", "tcp/127.0.0.1:7447"], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "replaces the zenoh master" in r.stderr


def test_slave_process_without_rig_fails_in_one_line(env) -> None:
    port = _free_udp_port()
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--duration", "1",
                        "--telemetry-wait", "0.5"], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "no telemetry" in r.stderr and "within 0.5 s" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 50
