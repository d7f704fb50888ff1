"""``fracture-teleop sim-plant`` as a separate process: serves, records, stops cleanly on SIGTERM."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest

from plant.interface import ForceSample
from plant.link import PlantLink
from plant.tlog import read_tlog
from teleop.cli import main

from .conftest import wait_for


@pytest.mark.multiprocess
def test_sim_plant_process_serves_and_shuts_down_on_sigterm(tmp_path, key_file):
    rec = tmp_path / "server.tlog"
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", "udp:127.0.0.1:0", "--experiment", "4.5",
         "--signing-key", str(key_file), "--record", str(rec), "--state-rate", "50", "--duration", "60"],
        stderr=subprocess.PIPE, text=True, env={**os.environ, "FRACTURE_TELEOP_DEBUG": ""},
    )
    try:
        first = proc.stderr.readline()
        m = re.search(r"listening on 127\.0\.0\.1:(\d+)", first)
        assert m, first
        with PlantLink.open(f"udp:127.0.0.1:{m.group(1)}", key_file=key_file) as link:
            got = []
            # RIG_STATUS comes at its own (slower) rate: wait for it as well as for a sample
            # instead of assuming it arrives before the first force sample.
            assert wait_for(lambda: (got.extend(link.poll()),
                                     any(isinstance(r.value, ForceSample) for r in got)
                                     and link.rig_status is not None)[1], 10)
            assert link.rig_status is not None and link.rig_status.signing
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=10)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()  # a failed assertion above must not leak the pipe into the next test
    assert proc.returncode == 0
    assert "stopped at rig t" in rest and "Traceback" not in rest
    assert any(r.msg.get_type() == "RIG_FORCE_SAMPLE" for r in read_tlog(rec))


def test_world_readable_key_is_refused_with_one_line(tmp_path, capsys):
    key = tmp_path / "k"
    key.write_bytes(os.urandom(32))
    os.chmod(key, 0o644)
    assert main(["sim-plant", "--listen", "udp:127.0.0.1:0", "--signing-key", str(key), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chmod 600" in err[0]


def test_bad_listen_url_is_a_one_line_error(capsys):
    assert main(["sim-plant", "--listen", "tcp:1.2.3.4:5", "--duration", "0.1"]) == 2
    assert "unknown scheme" in capsys.readouterr().err


def test_unknown_experiment_is_a_user_error(capsys):
    assert main(["sim-plant", "--experiment", "9.9", "--duration", "0.1"]) == 2


def test_scenario_rig_is_served(capsys):
    from sim_plant.scenarios import scenario_names

    name = scenario_names()[0]
    assert main(["sim-plant", "--listen", "udp:127.0.0.1:0", "--scenario", name, "--duration", "0.05"]) == 0
    assert name in capsys.readouterr().err
    assert main(["sim-plant", "--scenario", "no-such-rig", "--duration", "0.05"]) == 2


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--out", "udp:no-such-host.invalid:14550"], "--out udp:no-such-host.invalid:14550: cannot resolve"),
        (["--out", "udp:127.0.0.1:0"], "--out udp:127.0.0.1:0: the port cannot be 0"),
        (["--listen", "udp:no-such-host.invalid:0"], "--listen udp:no-such-host.invalid:0: cannot resolve"),
        (["--duration", "-1"], "--duration -1.0 s: must be > 0"),
        (["--seed", "-1"], "seed = -1: must be a non-negative integer"),
    ],
)
def test_bad_options_are_one_line_errors(argv, needle, capsys):
    base = ["sim-plant", "--listen", "udp:127.0.0.1:0", "--duration", "0.05"]
    assert main([*base, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_busy_port_is_a_one_line_error(capsys):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        assert main(["sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--duration", "0.05"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fracture-teleop sim-plant: error: cannot listen on udp:127.0.0.1:{port}: Address already in use"]


def test_bad_key_file_and_record_path_are_one_line_errors(tmp_path, capsys):
    short = tmp_path / "short.key"
    short.write_bytes(os.urandom(31))
    os.chmod(short, 0o600)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for extra, needle in (
        (["--signing-key", str(short)], "31 bytes, need exactly 32"),
        (["--signing-key", str(tmp_path / "missing.key")], "No such file or directory"),
        (["--record", str(blocker / "x.tlog")], "cannot record to"),
        (["--record", str(blocker)], "already exists"),
    ):
        assert main(["sim-plant", "--listen", "udp:127.0.0.1:0", "--duration", "0.05", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_out_hostname_is_resolved_once(capsys):
    """A --out name is looked up at start (never per datagram): the loop keeps real time."""
    from plant.transport import UdpListener

    listener = UdpListener("127.0.0.1", 0, outputs=(("localhost", 14550),))
    try:
        assert "+out 127.0.0.1:14550" in listener.description
    finally:
        listener.close()
