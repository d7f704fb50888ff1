"""SDL2 backend: a real SDL virtual joystick for axes, buttons, hot-plug and rumble;
the SDL_HapticEffect structures and SDL_Haptic calls checked field by field."""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest

from haptics.device import PeriodicEffect, Waveform
from haptics.output import DeviceWriter
from haptics.renderer import Renderer, RendererConfig
from haptics.sdl_device import (
    SdlConfig,
    SdlDevice,
    SdlHapticOutput,
    constant_effect,
    load_sdl,
    periodic_effect,
    rumble_strengths,
)
from teleop.core.errors import ConfigError, UserError
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState

sdl2 = load_sdl()
NAME = b"fracture-teleop virtual stick"


class VirtualStick:
    """An SDL virtual joystick with a Rumble callback that records what SDL sends."""

    def __init__(self, naxes: int = 2, nbuttons: int = 4) -> None:
        self.rumble: list[tuple[int, int]] = []
        rumble_type = dict(sdl2.SDL_VirtualJoystickDesc._fields_)["Rumble"]

        def on_rumble(_userdata: Any, low: int, high: int) -> int:
            self.rumble.append((low, high))
            return 0

        self._cb = rumble_type(on_rumble)  # keep a reference: SDL holds only the pointer
        desc = sdl2.SDL_VirtualJoystickDesc()
        desc.version = sdl2.SDL_VIRTUAL_JOYSTICK_DESC_VERSION
        desc.type = sdl2.SDL_JOYSTICK_TYPE_UNKNOWN
        desc.naxes, desc.nbuttons = naxes, nbuttons
        desc.name = NAME
        desc.Rumble = self._cb
        self._desc = desc
        self.index = -1
        self.attach()

    def attach(self) -> None:
        self.index = sdl2.SDL_JoystickAttachVirtualEx(ctypes.byref(self._desc))
        assert self.index >= 0, sdl2.SDL_GetError()
        self.handle = sdl2.SDL_JoystickOpen(self.index)  # a second handle to drive the virtual inputs

    def detach(self) -> None:
        sdl2.SDL_JoystickClose(self.handle)
        assert sdl2.SDL_JoystickDetachVirtual(self.index) == 0

    def set(self, axis: int | None = None, value: int = 0, button: int | None = None, pressed: bool = False) -> None:
        if axis is not None:
            sdl2.SDL_JoystickSetVirtualAxis(self.handle, axis, value)
        if button is not None:
            sdl2.SDL_JoystickSetVirtualButton(self.handle, button, int(pressed))


@pytest.fixture
def stick() -> Iterator[VirtualStick]:
    assert sdl2.SDL_InitSubSystem(sdl2.SDL_INIT_JOYSTICK | sdl2.SDL_INIT_HAPTIC) == 0
    vs = VirtualStick()
    yield vs
    if sdl2.SDL_JoystickGetAttached(vs.handle):
        vs.detach()
    sdl2.SDL_QuitSubSystem(sdl2.SDL_INIT_JOYSTICK | sdl2.SDL_INIT_HAPTIC)


def test_axes_and_buttons_from_a_virtual_joystick(stick: VirtualStick) -> None:
    dev = SdlDevice(SdlConfig(joystick="virtual stick"))
    try:
        stick.set(axis=1, value=-16384, button=0, pressed=True)
        reading = dev.read()
        assert reading.connected
        assert reading.axes == (0.0, pytest.approx(-16384 / 32767))
        assert reading.buttons == (True, False, False, False)
        stick.set(axis=1, value=-32768, button=0, pressed=False)
        reading = dev.read()
        assert reading.axes[1] == -1.0 and not reading.buttons[0]  # -32768 clipped to -1
    finally:
        dev.close()


def test_no_force_feedback_gives_one_clear_line_and_rumble_fallback(
    stick: VirtualStick, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="haptics.sdl_device"):
        dev = SdlDevice(SdlConfig(joystick=stick.index))
    try:
        caps = dev.capabilities()
        assert (caps.has_constant_force, caps.has_periodic, caps.has_rumble) == (False, False, True)
        assert (caps.n_axes, caps.n_buttons) == (2, 4)
        assert dev.notice == (
            "joystick 'fracture-teleop virtual stick' has no force feedback: "
            "forces cannot be displayed; cues fall back to rumble"
        )
        assert [r.getMessage() for r in caplog.records] == [dev.notice]
        dev.command_force(2.0)  # no haptic device: silently nothing
        assert stick.rumble == []
    finally:
        dev.close()


def test_rumble_bytes_for_collision_and_alert_cues(stick: VirtualStick) -> None:
    dev = SdlDevice(SdlConfig(joystick="virtual", max_force_n=3.0))
    try:
        dev.play_effect(PeriodicEffect(100.0, 3.0))  # collision burst: high-frequency motor, full
        dev.play_effect(PeriodicEffect(100.0, 1.5))  # collision hold: half
        dev.play_effect(PeriodicEffect(50.0, 1.2))  # alert: low-frequency motor
        dev.stop_effect()
        assert stick.rumble == [(0, 0xFFFF), (0, 0x8000), (round(0.4 * 0xFFFF), 0), (0, 0)]
    finally:
        dev.close()


def test_renderer_collision_cue_reaches_the_rumble_motor(stick: VirtualStick) -> None:
    dev = SdlDevice(SdlConfig(joystick="virtual"))
    try:
        renderer = Renderer(RendererConfig.for_device(dev.capabilities()))
        writer = DeviceWriter(dev)
        stick.set(button=0, pressed=True)
        for i in range(20):
            fb = Feedback(i * 0.001, i, -2.0, 0.0, 0.0, 1.0, SafetyState.FOLLOWING)
            writer.write(renderer.step(dev.read(), i * 0.001, feedback=fb))
        assert stick.rumble == []
        ev = CollisionEvent(0.02, 0, 2.5, -5.0, 0.0)
        writer.write(renderer.step(dev.read(), 0.02, collision=ev))
        assert stick.rumble == [(0, 0xFFFF)]
    finally:
        dev.close()


def test_hot_unplug_releases_and_replug_reconnects(stick: VirtualStick, caplog: pytest.LogCaptureFixture) -> None:
    dev = SdlDevice(SdlConfig(joystick="virtual stick"))
    try:
        stick.set(axis=1, value=-30000, button=0, pressed=True)
        assert dev.read().buttons[0]
        with caplog.at_level(logging.WARNING, logger="haptics.sdl_device"):
            stick.detach()
            gone = dev.read()
            assert not gone.connected and gone.axes == (0.0, 0.0) and not any(gone.buttons)
            assert not dev.connected
            dev.play_effect(PeriodicEffect(100.0, 1.5))  # nothing to play on: no error, but remembered
            stick.attach()
            back = dev.read()
        assert back.connected and dev.connected
        assert stick.rumble[-1] == (0, 0x8000)  # the cue that was wanted resumes on the new device
        assert any("unplugged" in r.getMessage() for r in caplog.records)
        assert any("plugged in" in r.getMessage() for r in caplog.records)
    finally:
        dev.close()


def test_missing_joystick_is_a_user_error(stick: VirtualStick) -> None:
    with pytest.raises(UserError, match=r"no joystick 'no such stick' found \(SDL sees: 'fracture-teleop"):
        SdlDevice(SdlConfig(joystick="no such stick"))
    waiting = SdlDevice(SdlConfig(joystick="later stick", require_present=False))
    try:
        assert not waiting.read().connected
    finally:
        waiting.close()


def test_rumble_strengths() -> None:
    assert rumble_strengths(None, 3.0) == (0, 0)
    assert rumble_strengths(PeriodicEffect(100.0, 6.0), 3.0) == (0, 0xFFFF)  # clipped
    assert rumble_strengths(PeriodicEffect(50.0, 0.75), 3.0) == (round(0.25 * 0xFFFF), 0)


# -- SDL_HapticEffect structures ---------------------------------------------------


def test_constant_effect_structure() -> None:
    eff = constant_effect(sdl2, -12000, (0, 1, 0))
    assert eff.type == sdl2.SDL_HAPTIC_CONSTANT
    c = eff.constant
    assert c.type == sdl2.SDL_HAPTIC_CONSTANT
    assert c.direction.type == sdl2.SDL_HAPTIC_CARTESIAN and list(c.direction.dir) == [0, 1, 0]
    assert c.length == sdl2.SDL_HAPTIC_INFINITY == 0xFFFFFFFF
    assert (c.delay, c.button, c.interval) == (0, 0, 0)
    assert c.level == -12000
    assert (c.attack_length, c.attack_level, c.fade_length, c.fade_level) == (0, 0, 0, 0)
    assert constant_effect(sdl2, 99999, (0, 1, 0)).constant.level == 0x7FFF


def test_periodic_effect_structure() -> None:
    cue = PeriodicEffect(100.0, 1.5, Waveform.SINE, duration_s=0.3, attack_s=0.02, fade_s=0.05)
    eff = periodic_effect(sdl2, cue, 3.0, (0, 1, 0))
    assert eff.type == sdl2.SDL_HAPTIC_SINE
    p = eff.periodic
    assert p.type == sdl2.SDL_HAPTIC_SINE
    assert p.direction.type == sdl2.SDL_HAPTIC_CARTESIAN and list(p.direction.dir) == [0, 1, 0]
    assert p.length == 300 and p.delay == 0
    assert p.period == 10  # ms
    assert p.magnitude == round(0.5 * 0x7FFF)
    assert (p.offset, p.phase) == (0, 0)
    assert (p.attack_length, p.attack_level, p.fade_length, p.fade_level) == (20, 0, 50, 0)
    endless = periodic_effect(sdl2, PeriodicEffect(50.0, 9.0, Waveform.TRIANGLE), 3.0, (0, 1, 0))
    assert endless.type == sdl2.SDL_HAPTIC_TRIANGLE
    assert endless.periodic.length == sdl2.SDL_HAPTIC_INFINITY
    assert endless.periodic.period == 20 and endless.periodic.magnitude == 0x7FFF


class RecordingHaptic(SimpleNamespace):
    """The SDL_Haptic functions of pysdl2, recorded with a copy of each effect struct."""

    def __init__(self, supported: int) -> None:
        super().__init__()
        self.calls: list[tuple[Any, ...]] = []
        self._supported = supported
        self._next = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(sdl2, name)  # constants and structs are the real ones

    @staticmethod
    def _copy(ref: Any) -> Any:
        return sdl2.SDL_HapticEffect.from_buffer_copy(bytes(ref._obj))

    def SDL_HapticQuery(self, h: Any) -> int:
        return self._supported

    def SDL_HapticSetGain(self, h: Any, gain: int) -> int:
        self.calls.append(("gain", gain))
        return 0

    def SDL_HapticSetAutocenter(self, h: Any, value: int) -> int:
        self.calls.append(("autocenter", value))
        return 0

    def SDL_HapticNewEffect(self, h: Any, ref: Any) -> int:
        self.calls.append(("new", self._next, self._copy(ref)))
        self._next += 1
        return self._next - 1

    def SDL_HapticUpdateEffect(self, h: Any, eid: int, ref: Any) -> int:
        self.calls.append(("update", eid, self._copy(ref)))
        return 0

    def SDL_HapticRunEffect(self, h: Any, eid: int, iterations: int) -> int:
        self.calls.append(("run", eid, iterations))
        return 0

    def SDL_HapticStopEffect(self, h: Any, eid: int) -> int:
        self.calls.append(("stop", eid))
        return 0

    def SDL_HapticStopAll(self, h: Any) -> int:
        self.calls.append(("stop_all",))
        return 0

    def SDL_HapticDestroyEffect(self, h: Any, eid: int) -> None:
        self.calls.append(("destroy", eid))

    def SDL_HapticClose(self, h: Any) -> None:
        self.calls.append(("close",))


FULL = 0
for _flag in ("SDL_HAPTIC_CONSTANT", "SDL_HAPTIC_SINE", "SDL_HAPTIC_GAIN", "SDL_HAPTIC_AUTOCENTER"):
    FULL |= getattr(sdl2, _flag)


def test_haptic_effects_created_once_and_updated_in_place() -> None:
    api = RecordingHaptic(FULL)
    out = SdlHapticOutput(api, object(), SdlConfig(max_force_n=2.0, autocenter_percent=0))
    assert [c[0] for c in api.calls] == ["gain", "autocenter", "new", "run"]
    assert api.calls[0] == ("gain", 100) and api.calls[1] == ("autocenter", 0)
    new = api.calls[2][2]
    assert new.type == sdl2.SDL_HAPTIC_CONSTANT and new.constant.level == 0
    assert api.calls[3] == ("run", 0, 1)
    api.calls.clear()
    out.set_force(-1.0)
    out.set_force(-1.0)  # same level: no USB traffic
    out.set_force(-1.00001)  # same 16-bit level: none either
    out.set_force(0.5)
    assert [(c[0], c[1]) for c in api.calls] == [("update", 0), ("update", 0)]
    assert api.calls[0][2].constant.level == -round(0.5 * 0x7FFF)
    assert api.calls[1][2].constant.level == round(0.25 * 0x7FFF)
    api.calls.clear()
    out.play(PeriodicEffect(100.0, 2.0))
    out.play(PeriodicEffect(100.0, 1.0))
    out.stop()
    out.play(PeriodicEffect(50.0, 0.8))
    kinds = [(c[0], c[1]) for c in api.calls]
    assert kinds == [("new", 1), ("run", 1), ("update", 1), ("stop", 1), ("update", 1), ("run", 1)]
    assert api.calls[0][2].periodic.magnitude == 0x7FFF and api.calls[0][2].periodic.period == 10
    assert api.calls[2][2].periodic.magnitude == round(0.5 * 0x7FFF)
    assert api.calls[4][2].periodic.period == 20 and api.calls[4][2].periodic.magnitude == round(0.4 * 0x7FFF)
    api.calls.clear()
    out.close()
    assert api.calls[0][0] == "update" and api.calls[0][2].constant.level == 0
    assert [c[0] for c in api.calls[1:]] == ["stop_all", "destroy", "destroy", "close"]


def test_haptic_invert_force_and_waveform_change() -> None:
    api = RecordingHaptic(FULL)
    out = SdlHapticOutput(api, object(), SdlConfig(max_force_n=2.0, invert_force=True, gain_percent=None))
    api.calls.clear()
    out.set_force(1.0)
    assert api.calls[0][2].constant.level == -round(0.5 * 0x7FFF)
    out.play(PeriodicEffect(100.0, 1.0))
    api.calls.clear()
    out.play(PeriodicEffect(100.0, 1.0, Waveform.TRIANGLE))  # SDL cannot change type in place
    assert [c[0] for c in api.calls] == ["destroy", "new", "run"]


def test_haptic_without_constant_force() -> None:
    api = RecordingHaptic(sdl2.SDL_HAPTIC_SINE)
    out = SdlHapticOutput(api, object(), SdlConfig())
    assert not out.has_constant and out.has_periodic
    out.set_force(1.0)
    assert api.calls == []


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_force_n", 0.0), ("update_rate_hz", 0.0), ("force_direction", (0, 0, 0)), ("gain_percent", 101)],
)
def test_bad_config_names_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        SdlConfig(**{field: value})
