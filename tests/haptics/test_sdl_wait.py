"""Start-up hot-plug of the SDL backend: the master waits for a joystick to be plugged in.

A real SDL virtual joystick is attached from another thread while the device
waits in ``SDL_WaitEventTimeout``; the CLI is driven through ``teleop.cli.main``.
"""

from __future__ import annotations

import _thread
import math
import signal
import threading
import time
from collections.abc import Iterator

import pytest

from haptics.sdl_device import WAITING_MESSAGE, SdlConfig, SdlDevice, load_sdl, wait_for_joystick
from teleop.cli import main
from teleop.cli_master import DEVICE_WAIT_UNATTENDED_S, device_wait_s
from teleop.core.errors import ConfigError, UserError
from tests.haptics.test_sdl import VirtualStick

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock

sdl2 = load_sdl()
FLAGS = sdl2.SDL_INIT_JOYSTICK | sdl2.SDL_INIT_HAPTIC


@pytest.fixture
def sdl_up() -> Iterator[list[VirtualStick]]:
    """SDL's joystick subsystem with no joystick; sticks attached later are detached at the end."""
    assert sdl2.SDL_InitSubSystem(FLAGS) == 0
    assert sdl2.SDL_NumJoysticks() == 0
    sticks: list[VirtualStick] = []
    yield sticks
    for vs in sticks:
        if sdl2.SDL_JoystickGetAttached(vs.handle):
            vs.detach()
    sdl2.SDL_QuitSubSystem(FLAGS)


def _plug_in_later(sticks: list[VirtualStick], delay_s: float) -> threading.Thread:
    def plug() -> None:
        time.sleep(delay_s)
        sticks.append(VirtualStick(naxes=3, nbuttons=5))

    thread = threading.Thread(target=plug, daemon=True)
    thread.start()
    return thread


def test_waits_then_opens_the_joystick_plugged_in(sdl_up: list[VirtualStick]) -> None:
    said: list[str] = []
    thread = _plug_in_later(sdl_up, 0.2)
    t0 = time.monotonic()
    dev = SdlDevice(SdlConfig(joystick="virtual stick", wait_s=5.0), on_wait=said.append)
    try:
        waited = time.monotonic() - t0
        thread.join()
        assert said == ["waiting up to 5 s for a force-feedback joystick (plug one in; Ctrl-C to stop)"]
        assert 0.15 < waited < 4.0  # opened on the hot-plug event, not at the time-out
        caps = dev.capabilities()
        assert caps.name == "fracture-teleop virtual stick"
        assert (caps.n_axes, caps.n_buttons) == (3, 5)
        sdl_up[0].set(axis=2, value=32767, button=4, pressed=True)
        reading = dev.read()
        assert reading.connected and reading.axes[2] == 1.0 and reading.buttons[4]
    finally:
        dev.close()


def test_wait_function_indefinite_message_and_timeout(sdl_up: list[VirtualStick]) -> None:
    said: list[str] = []
    thread = _plug_in_later(sdl_up, 0.1)
    assert wait_for_joystick(sdl2, 0, math.inf, on_wait=said.append) == 0
    thread.join()
    assert said == [WAITING_MESSAGE]
    assert WAITING_MESSAGE == "waiting for a force-feedback joystick (plug one in; Ctrl-C to stop)"
    said.clear()
    assert wait_for_joystick(sdl2, "other stick", 0.0, on_wait=said.append) is None
    assert said == []  # no wait: nothing to announce
    t0 = time.monotonic()
    assert wait_for_joystick(sdl2, "other stick", 0.15, on_wait=said.append) is None
    assert time.monotonic() - t0 >= 0.15 and len(said) == 1
    with pytest.raises(ConfigError, match="wait"):
        wait_for_joystick(sdl2, 0, -1.0)


def test_timeout_is_a_one_line_user_error_and_sdl_is_released(sdl_up: list[VirtualStick]) -> None:
    with pytest.raises(UserError, match=r"^no joystick 'late stick' found within 0.1 s \(SDL sees: none\)$"):
        SdlDevice(SdlConfig(joystick="late stick", wait_s=0.1), on_wait=lambda _msg: None)
    with pytest.raises(ConfigError, match="wait_s"):
        SdlConfig(wait_s=-0.5)


def test_master_device_wait_0_fails_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    assert main(["master", "--device", "sdl", "--device-wait", "0"]) == 2
    assert time.monotonic() - t0 < 2.0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == "fracture-teleop master: error: no joystick 0 found (SDL sees: none)\n"


def test_master_device_wait_timeout(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["master", "--device", "sdl", "--device-wait", "0.2"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "fracture-teleop master: waiting up to 0.2 s for a force-feedback joystick (plug one in; Ctrl-C to stop)",
        "fracture-teleop master: error: no joystick 0 found within 0.2 s (SDL sees: none)",
    ]


def test_master_ctrl_c_while_waiting_stops_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    def ctrl_c() -> None:
        time.sleep(0.3)
        _thread.interrupt_main()  # SIGINT's KeyboardInterrupt, raised in the main thread

    # Python's own SIGINT handler, as in a terminal: interrupt_main does nothing while SIGINT is ignored,
    # and a clean-clone run had this test's process ignore it (the wait, unbounded, then never ended)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=ctrl_c, daemon=True).start()
    t0 = time.monotonic()
    try:
        assert main(["master", "--device", "sdl", "--device-wait", "inf"]) == 130
    finally:
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - t0 < 1.5  # within one wait slice of the interrupt
    assert capsys.readouterr().err.splitlines() == [
        f"fracture-teleop master: {WAITING_MESSAGE}",
        "fracture-teleop master: interrupted",
    ]
    # SDL was shut down again: a fresh device sees the subsystem from scratch
    assert sdl2.SDL_WasInit(sdl2.SDL_INIT_JOYSTICK) == 0


def test_bad_device_wait_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["master", "--device", "sdl", "--device-wait", "-1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--device-wait" in err


def test_device_wait_default() -> None:
    assert device_wait_s(None, interactive=True) == math.inf
    assert device_wait_s(None, interactive=False) == DEVICE_WAIT_UNATTENDED_S == 30.0
    assert device_wait_s(0.0, interactive=True) == 0.0


def test_master_starts_its_link_only_once_the_joystick_is_plugged_in(
    sdl_up: list[VirtualStick], capsys: pytest.CaptureFixture[str]
) -> None:
    # No slave here: the master gets as far as looking for one, which proves the
    # device came first and the zenoh session (hence any claim or command) after it.
    thread = _plug_in_later(sdl_up, 0.2)
    argv = ["master", "--device", "sdl", "--device-wait", "5", "--slave-wait", "0.2", "--listen", "tcp/127.0.0.1:0"]
    assert main(argv) == 2
    thread.join()
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "fracture-teleop master: " + WAITING_MESSAGE.replace("waiting", "waiting up to 5 s")
    assert err[-1].startswith("fracture-teleop master: error: no slave on rig ")
    assert len(err) == 2
