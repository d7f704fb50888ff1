"""Smaller defects a new user hit (issue 18), each pinned: one clear line, at once, naming the flag."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from teleop.cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _one_line(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize("endpoint", ["tcp/not-a-host:abc", "tcp/127.0.0.1:99999", "tcp/127.0.0.1"])
def test_a_bad_connect_endpoint_fails_at_once_naming_the_flag(endpoint: str, capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    assert main(["master", "--connect", endpoint, "--duration", "30"]) == 2
    assert time.monotonic() - t0 < 3.0  # not after the 10 s slave wait
    _one_line(capsys.readouterr().err, "connect endpoint", endpoint)


@pytest.mark.parametrize("node", ["master", "observe"])
def test_a_missing_zenoh_config_names_the_flag(node: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([node, "--zenoh-config", str(tmp_path / "nope.json5")]) == 2
    err = capsys.readouterr().err
    _one_line(err, "--zenoh-config", "no such file")
    assert "config_file" not in err


def test_slave_names_the_zenoh_config_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["slave", "--plant", "udp:127.0.0.1:9", "--zenoh-config", str(tmp_path / "nope.json5")]) == 2
    _one_line(capsys.readouterr().err, "--zenoh-config")


@pytest.mark.multiprocess
def test_a_short_master_session_waits_for_its_slave_no_longer_than_itself() -> None:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "teleop", "master", "--duration", "1", "--connect",
                           f"tcp/127.0.0.1:{_free_port()}", "--rig-id", f"nobody{_free_port()}"],
                          capture_output=True, text=True, timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2 and "within 1 s" in proc.stderr, proc.stderr
    assert elapsed < 8.0  # start-up + 1 s, not the 10 s default wait


@pytest.mark.multiprocess
def test_master_waits_for_an_evdev_device_as_asked() -> None:
    pytest.importorskip("evdev")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "teleop", "master", "--device", "evdev", "--device-wait", "1.5",
                           "--evdev-path", "/dev/input/event-that-is-not-there", "--connect", "tcp/127.0.0.1:9"],
                          capture_output=True, text=True, timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    assert "waited 1.5 s" in proc.stderr and elapsed >= 1.4, (elapsed, proc.stderr)


@pytest.mark.multiprocess
@pytest.mark.slow
def test_a_slave_without_the_rigs_signing_key_is_told_so(tmp_path: Path) -> None:
    key = tmp_path / "rig.key"
    subprocess.run([sys.executable, "-m", "plant.signing", "new", str(key)], check=True, capture_output=True)
    port = _free_port()
    rig = subprocess.Popen([sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}",
                            "--signing-key", str(key), "--duration", "20"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert rig.stderr is not None and "listening" in rig.stderr.readline()
        slave = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}",
                                "--operator", "hurried", "--duration", "2", "--telemetry-wait", "1.5"],
                               capture_output=True, text=True, timeout=60)
    finally:
        rig.terminate()
        rig.wait(10)
        if rig.stderr is not None:
            rig.stderr.close()
    assert slave.returncode == 2
    _one_line(slave.stderr.strip().splitlines()[-1], "signing", "--signing-key")
