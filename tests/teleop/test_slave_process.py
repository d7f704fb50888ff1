"""``fracture-teleop slave`` against ``fracture-teleop sim-plant`` over MAVLink on loopback UDP."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.multiprocess


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> dict[str, str]:
    # one stability-proof cache for the module: the proof runs once, not per process
    return dict(os.environ, XDG_CACHE_HOME=str(tmp_path_factory.mktemp("cache")))


def test_slave_process_runs_the_core_against_the_simulated_rig(env) -> None:
    port = _free_udp_port()
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--experiment", "4.5",
         "--duration", "40"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        line = rig.stderr.readline()  # "sim-plant: … listening …" once the socket is bound
        assert "listening" in line, line
        slave = subprocess.run(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "hurried",
             "--speed-mm-s", "9", "--duration", "2.5", "--json", "--status-period", "0.5"],
            capture_output=True, text=True, timeout=60, env=env,
        )
        assert slave.returncode == 0, slave.stderr
        report = json.loads(slave.stdout)
        states = [s for _, s in report["states"]]
        assert states[0] == "DISABLED" and "FOLLOWING" in states
        assert report["loop"]["periods"] > 1000
        assert report["loop"]["period_p50_ms"] == pytest.approx(1.0, abs=0.05)
        assert report["link"]["force_rate_hz"] > 50.0
        assert "period p50" in slave.stderr  # status lines carry the loop timing
    finally:
        rig.terminate()
        rig.wait(timeout=10)
        rig.stderr.close()


def test_slave_process_without_rig_fails_in_one_line(env) -> None:
    port = _free_udp_port()
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--duration", "1"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "no telemetry" in r.stderr
    assert time.monotonic() - t0 < 50
