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


def test_master_waits_for_a_slave_as_asked_or_no_longer_than_its_session(capsys: pytest.CaptureFixture[str]) -> None:
    """``master --duration 0.5`` gives up on a slave after 0.5 s, not the default 10 s; an explicit
    ``--slave-wait`` is kept (the demo starts its master beside a slave still proving its stability)."""
    from teleop.cli_master import _slave_wait_s
    from teleop.link import free_tcp_endpoint

    assert (_slave_wait_s(None, 0.0), _slave_wait_s(None, 3.0), _slave_wait_s(15.0, 7.0)) == (10.0, 3.0, 15.0)
    assert main(["master", "--connect", free_tcp_endpoint(), "--duration", "0.5"]) == 2
    _one_line(capsys.readouterr().err, "no slave on rig", "within 0.5 s")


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


def _slave_error(url: str) -> str:
    """What a slave says when its rig at ``url`` never sends a frame (waiting 0.6 s instead of 5 s)."""
    import io

    from haptics.scripted_operator import ScriptedParams, make_operator
    from plant.link import PlantLink
    from teleop.link.base import LinkError
    from teleop.node_slave import SlaveNode, SlaveNodeConfig
    from teleop.operator_source import LocalOperator
    from teleop.slave import SlaveConfig

    cfg = SlaveConfig()
    operator = LocalOperator(make_operator("steady", ScriptedParams(
        speed_mps=0.002, damping_n_s_per_m=cfg.admittance.damping_n_s_per_m)), cfg.control_period_s)
    node = SlaveNode(operator, PlantLink.open(url), cfg,
                     SlaveNodeConfig(duration_s=2.0, spin_s=0.0, telemetry_wait_s=0.6), detector=None,
                     status_out=io.StringIO())
    with pytest.raises(LinkError) as exc:
        node.run()
    return str(exc.value)


def test_a_slave_tells_no_rig_from_a_rig_that_refuses_its_unsigned_frames() -> None:
    # nothing at the port: the kernel answers "port unreachable"
    port = _free_port()
    closed = _slave_error(f"udp:127.0.0.1:{port}")
    assert "nothing listens" in closed and "port unreachable" in closed and "signing" not in closed
    # something receives there and stays silent -- what a rig with MAVLink signing does to a slave without its key
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        said = _slave_error(f"udp:127.0.0.1:{silent.getsockname()[1]}")
        assert silent.recv(4096)  # the slave's heartbeats did arrive
    assert "refuses this slave's unsigned frames" in said and "--signing-key" in said and "\n" not in said
