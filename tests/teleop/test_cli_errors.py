"""Bad input on ``master`` and ``demo``: one line on stderr naming the problem, exit 2.

Every case fails before a zenoh session or a child process is started, so
these stay fast.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from teleop.cli import main
from teleop.link.config import zenoh_error_text


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and ".rs:" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{ mode: "peer", \n', "line 2, column 1: expected identifier or string"),
        ('{"mode": "bogus"}', "line 1, column 10: unknown variant `bogus`"),
        ("{ foo: 1 }", "line 1, column 3: unknown field `foo`"),
    ],
)
def test_unreadable_zenoh_config_is_one_line(
    tmp_path: Path, text: str, needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "zenoh.json5"
    cfg.write_text(text)
    assert main(["master", "--config", str(cfg), "--duration", "0.2", "--slave-wait", "0.2"]) == 2
    line = _one_line(capsys)
    assert line.startswith(f"fracture-teleop master: error: zenoh configuration in {cfg}: ") and needle in line


def test_config_that_is_a_directory_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["master", "--config", str(tmp_path), "--duration", "0.2"]) == 2
    assert "a directory, not a file" in _one_line(capsys)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--listen", "tcp/127.0.0.1:99999"], "cannot open the zenoh session (listen tcp/127.0.0.1:99999): invalid port"),
        (["--connect", "nonsense"], "connect endpoint 'nonsense'"),
        (["--seed", "-1"], "VirtualOperatorConfig.seed = -1"),
        (["--render-rate-hz", "0"], "MasterNodeConfig.render_rate_hz = 0 Hz"),
        (["--lease-ms", "5"], "TransportOptions.lease_ms = 5 ms"),
    ],
)
def test_bad_master_options(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["master", "--duration", "0.2", "--slave-wait", "0.2", *argv]) == 2
    assert needle in _one_line(capsys)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--experiment", "9.9"], "unknown experiment '9.9'"),
        (["--seed", "-2"], "--seed -2: must be a non-negative integer"),
        (["--duration", "0"], "--duration 0.0 s"),
        (["--gap-mm", "nan"], "--gap-mm nan mm"),
        (["--device-wait", "-1"], "--device-wait -1.0 s"),
    ],
)
def test_bad_demo_options_fail_before_any_process_starts(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", *argv]) == 2
    line = _one_line(capsys)
    assert needle in line and "process exited" not in line


def test_demo_record_into_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("keep me")
    assert main(["demo", "--record", str(blocker)]) == 2
    assert f"--record {blocker}" in _one_line(capsys)
    assert blocker.read_text() == "keep me"


def test_zenoh_error_text_drops_the_rust_location() -> None:
    class Fake(Exception):
        pass

    assert zenoh_error_text(Fake("invalid socket address at /x/y/src/lib.rs:62.")) == "invalid socket address"
    nested = "Can not create a listener: [127.0.0.1:7447: Address already in use (os error 98) at /x/tcp.rs:61.]"
    assert zenoh_error_text(Fake(nested)) == (
        "Can not create a listener: [127.0.0.1:7447: Address already in use (os error 98)]"
    )


def test_zenoh_port_in_use_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["master", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "0.2", "--slave-wait", "0.2"]) == 2
    assert "Address already in use" in _one_line(capsys)


def test_demo_never_records_over_an_earlier_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "session.tlog").write_bytes(b"earlier")
    assert main(["demo", "--record", str(tmp_path)]) == 2
    assert "already holds a recorded session (session.tlog)" in _one_line(capsys)
    assert (tmp_path / "session.tlog").read_bytes() == b"earlier"


def test_demo_plant_child_reports_a_user_error_in_one_line() -> None:
    """What the demo quotes when its rig process fails: one line, no traceback."""
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", "udp:nonsense", "--experiment", "4.5",
         "--gap-mm", "4", "--duration", "1"],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "fracture-teleop sim-plant: error: link 'udp:nonsense': expected udp:HOST:PORT"
    ]


@pytest.mark.multiprocess
def test_demo_with_a_joystick_that_never_comes_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A trainee's demo (``--device sdl``) with no joystick plugged in: the master waits, then the demo says why."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    assert main(["demo", "--device", "sdl", "--device-wait", "0.5", "--duration", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("demo: rig ")  # the demo's start line, then the error, nothing else
    assert len(err) == 2 and "Traceback" not in err[1]
    assert err[1].startswith("fracture-teleop demo: error: the master process gave no report")
    assert "no joystick 0 found within 0.5 s" in err[1]
