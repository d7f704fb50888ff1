"""evdev backend against a test double of ``evdev.InputDevice`` (no /dev/input here):
the ff.Effect structures and the upload/erase/write calls, down to the struct values."""

from __future__ import annotations

import errno
import logging
from collections.abc import Iterator
from typing import Any

import pytest
from evdev import InputEvent, ecodes, ff
from evdev.device import AbsInfo

from haptics.device import HapticDevice, PeriodicEffect, Waveform
from haptics.evdev_device import EvdevConfig, EvdevDevice, constant_effect, periodic_effect, rumble_effect
from teleop.core.errors import ConfigError, UserError


def snapshot(effect: ff.Effect) -> dict[str, Any]:
    """The values of an effect as the kernel would receive them."""
    out: dict[str, Any] = {"type": effect.type, "id": effect.id, "direction": effect.direction,
                           "replay": (effect.ff_replay.length, effect.ff_replay.delay),
                           "trigger": (effect.ff_trigger.button, effect.ff_trigger.interval)}  # fmt: skip
    if effect.type == ecodes.FF_CONSTANT:
        c = effect.u.ff_constant_effect
        e = c.ff_envelope
        out["level"] = c.level
        out["envelope"] = (e.attack_length, e.attack_level, e.fade_length, e.fade_level)
    elif effect.type == ecodes.FF_PERIODIC:
        p = effect.u.ff_periodic_effect
        e = p.envelope
        out.update(waveform=p.waveform, period=p.period, magnitude=p.magnitude, offset=p.offset, phase=p.phase,
                   envelope=(e.attack_length, e.attack_level, e.fade_length, e.fade_level), custom_len=p.custom_len)  # fmt: skip
    elif effect.type == ecodes.FF_RUMBLE:
        r = effect.u.ff_rumble_effect
        out["rumble"] = (r.strong_magnitude, r.weak_magnitude)
    return out


class FakeInputDevice:
    """Records what the backend asks of an InputDevice; assigns ids like the kernel."""

    def __init__(self, ff_codes: tuple[int, ...] = (ecodes.FF_CONSTANT, ecodes.FF_PERIODIC, ecodes.FF_SINE,
                                                   ecodes.FF_GAIN, ecodes.FF_AUTOCENTER)) -> None:  # fmt: skip
        self.path = "/dev/input/event7"
        self.name = "Test FF Stick"
        self.calls: list[tuple[Any, ...]] = []
        self.pending: list[InputEvent] = []
        self.unplugged = False
        self._ff = list(ff_codes)
        self._next_id = 0

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict[int, list[int]]:
        return {
            ecodes.EV_ABS: [ecodes.ABS_Y, ecodes.ABS_X],
            ecodes.EV_KEY: [ecodes.BTN_THUMB, ecodes.BTN_TRIGGER],
            ecodes.EV_FF: self._ff,
        }

    def absinfo(self, code: int) -> AbsInfo:
        return AbsInfo(value=512, min=0, max=1023, fuzz=0, flat=0, resolution=0) if code == ecodes.ABS_Y else AbsInfo(
            value=0, min=-32768, max=32767, fuzz=0, flat=0, resolution=0)  # fmt: skip

    def active_keys(self, verbose: bool = False) -> list[int]:
        return [ecodes.BTN_THUMB]

    def read(self) -> Iterator[InputEvent]:
        if self.unplugged:
            raise OSError(errno.ENODEV, "No such device")
        if not self.pending:
            raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
        events, self.pending = self.pending, []
        return iter(events)

    def upload_effect(self, effect: ff.Effect) -> int:
        if effect.id == -1:
            effect.id = self._next_id
            self._next_id += 1
        self.calls.append(("upload", snapshot(effect)))
        return effect.id

    def erase_effect(self, ff_id: int) -> None:
        self.calls.append(("erase", ff_id))

    def write(self, etype: int, code: int, value: int) -> None:
        self.calls.append(("write", etype, code, value))

    def close(self) -> None:
        self.calls.append(("close",))


def ev(etype: int, code: int, value: int) -> InputEvent:
    return InputEvent(0, 0, etype, code, value)


@pytest.fixture
def fake() -> FakeInputDevice:
    return FakeInputDevice()


def test_setup_uploads_and_starts_the_constant_effect_once(fake: FakeInputDevice) -> None:
    dev = EvdevDevice(EvdevConfig(max_force_n=2.0, autocenter=0.0), device=fake)
    assert isinstance(dev, HapticDevice)
    assert fake.calls == [
        ("write", ecodes.EV_FF, ecodes.FF_GAIN, 0xFFFF),
        ("write", ecodes.EV_FF, ecodes.FF_AUTOCENTER, 0),
        ("upload", {"type": ecodes.FF_CONSTANT, "id": 0, "direction": 0x8000, "replay": (0, 0), "trigger": (0, 0),
                    "level": 0, "envelope": (0, 0, 0, 0)}),  # fmt: skip
        ("write", ecodes.EV_FF, 0, 1),
    ]
    caps = dev.capabilities()
    assert (caps.has_constant_force, caps.has_periodic, caps.has_rumble) == (True, True, False)
    assert (caps.n_axes, caps.n_buttons, caps.max_force_n, caps.name) == (2, 2, 2.0, "Test FF Stick")
    assert dev.notice == ""


def test_force_updates_in_place_with_the_same_id(fake: FakeInputDevice) -> None:
    dev = EvdevDevice(EvdevConfig(max_force_n=2.0), device=fake)
    fake.calls.clear()
    dev.command_force(-1.0)
    dev.command_force(-1.0)  # unchanged: no upload
    dev.command_force(5.0)  # saturated at 2 N
    assert [c[0] for c in fake.calls] == ["upload", "upload"]
    assert [c[1]["id"] for c in fake.calls] == [0, 0]
    assert [c[1]["level"] for c in fake.calls] == [-round(0.5 * 0x7FFF), 0x7FFF]
    inv = EvdevDevice(EvdevConfig(max_force_n=2.0, invert_force=True), device=FakeInputDevice())
    inv._dev.calls.clear()
    inv.command_force(1.0)
    assert inv._dev.calls[0][1]["level"] == -round(0.5 * 0x7FFF)


def test_periodic_cue_uploaded_once_then_updated_in_place(fake: FakeInputDevice) -> None:
    dev = EvdevDevice(EvdevConfig(max_force_n=3.0), device=fake)
    fake.calls.clear()
    dev.play_effect(PeriodicEffect(100.0, 3.0))
    dev.play_effect(PeriodicEffect(100.0, 1.5))
    dev.stop_effect()
    dev.stop_effect()  # not playing: nothing sent
    dev.play_effect(PeriodicEffect(50.0, 1.2))
    assert [c[0] for c in fake.calls] == ["upload", "write", "upload", "write", "upload", "write"]
    first = fake.calls[0][1]
    assert first == {"type": ecodes.FF_PERIODIC, "id": 1, "direction": 0x8000, "replay": (0, 0), "trigger": (0, 0),
                     "waveform": ecodes.FF_SINE, "period": 10, "magnitude": 0x7FFF, "offset": 0, "phase": 0,
                     "envelope": (0, 0, 0, 0), "custom_len": 0}  # fmt: skip
    assert fake.calls[1] == ("write", ecodes.EV_FF, 1, 1)  # play once
    assert fake.calls[2][1]["id"] == 1 and fake.calls[2][1]["magnitude"] == round(0.5 * 0x7FFF)
    assert fake.calls[3] == ("write", ecodes.EV_FF, 1, 0)  # stop
    assert fake.calls[4][1]["id"] == 1 and fake.calls[4][1]["period"] == 20
    assert fake.calls[5] == ("write", ecodes.EV_FF, 1, 1)


def test_effect_structures() -> None:
    c = snapshot(constant_effect(-1234, 0x4000, effect_id=3))
    assert c == {"type": ecodes.FF_CONSTANT, "id": 3, "direction": 0x4000, "replay": (0, 0), "trigger": (0, 0),
                 "level": -1234, "envelope": (0, 0, 0, 0)}  # fmt: skip
    cue = PeriodicEffect(50.0, 1.0, Waveform.TRIANGLE, duration_s=0.25, attack_s=0.01, fade_s=0.04)
    p = snapshot(periodic_effect(cue, 2.0, 0x8000))
    assert p == {"type": ecodes.FF_PERIODIC, "id": -1, "direction": 0x8000, "replay": (250, 0), "trigger": (0, 0),
                 "waveform": ecodes.FF_TRIANGLE, "period": 20, "magnitude": round(0.5 * 0x7FFF), "offset": 0,
                 "phase": 0, "envelope": (10, 0, 40, 0), "custom_len": 0}  # fmt: skip
    r = snapshot(rumble_effect(PeriodicEffect(100.0, 1.5), 3.0))
    assert r["type"] == ecodes.FF_RUMBLE and r["rumble"] == (0, round(0.5 * 0xFFFF)) and r["replay"] == (0, 0)
    assert snapshot(rumble_effect(PeriodicEffect(50.0, 3.0), 3.0))["rumble"] == (0xFFFF, 0)


def test_axes_and_buttons_from_events(fake: FakeInputDevice) -> None:
    dev = EvdevDevice(device=fake, clock=lambda: 12.5)
    first = dev.read()  # nothing pending: initial state from absinfo / active_keys
    assert first.t_s == 12.5
    assert first.axes == (pytest.approx(-1.0 + 2.0 * 32768 / 65535), pytest.approx(2.0 * 512 / 1023 - 1.0))
    assert first.buttons == (False, True)  # BTN_TRIGGER (288), BTN_THUMB (289), sorted by code
    fake.pending = [ev(ecodes.EV_ABS, ecodes.ABS_Y, 0), ev(ecodes.EV_KEY, ecodes.BTN_TRIGGER, 1),
                    ev(ecodes.EV_SYN, 0, 0)]  # fmt: skip
    reading = dev.read()
    assert reading.axes[1] == -1.0 and reading.buttons == (True, True) and reading.connected


def test_unplug_releases_and_reopens_the_same_path(fake: FakeInputDevice, caplog: pytest.LogCaptureFixture) -> None:
    t = [0.0]
    spare = FakeInputDevice()
    opened: list[str] = []

    def opener(path: str) -> FakeInputDevice:
        opened.append(path)
        if len(opened) == 1:
            raise OSError(errno.ENOENT, "not yet")
        return spare

    dev = EvdevDevice(device=fake, clock=lambda: t[0], opener=opener)
    fake.pending = [ev(ecodes.EV_KEY, ecodes.BTN_TRIGGER, 1)]
    assert dev.read().buttons[0]
    dev.play_effect(PeriodicEffect(100.0, 1.5))
    fake.unplugged = True
    with caplog.at_level(logging.WARNING, logger="haptics.evdev_device"):
        gone = dev.read()
    assert not gone.connected and gone.buttons == (False, False) and gone.axes == (0.0, 0.0)
    dev.command_force(1.0)  # no device: nothing, no error
    t[0] = 1.5
    assert not dev.read().connected  # first reopen attempt fails
    t[0] = 3.0
    back = dev.read()
    assert back.connected and opened == ["/dev/input/event7", "/dev/input/event7"]
    kinds = [(c[0], c[1]["type"] if c[0] == "upload" else c[3]) for c in spare.calls]
    # constant force uploaded and started again on the new fd, then the cue that was on resumes
    assert kinds[-4:] == [("upload", ecodes.FF_CONSTANT), ("write", 1), ("upload", ecodes.FF_PERIODIC), ("write", 1)]
    assert "unplugged" in caplog.text


def test_close_stops_and_erases_effects(fake: FakeInputDevice) -> None:
    dev = EvdevDevice(device=fake)
    dev.play_effect(PeriodicEffect(100.0, 1.0))
    fake.calls.clear()
    dev.close()
    dev.close()  # idempotent
    assert fake.calls == [("write", ecodes.EV_FF, 0, 0), ("erase", 0), ("write", ecodes.EV_FF, 1, 0), ("erase", 1),
                          ("close",)]  # fmt: skip


def test_rumble_only_device_message_and_fallback(caplog: pytest.LogCaptureFixture) -> None:
    fake = FakeInputDevice(ff_codes=(ecodes.FF_RUMBLE,))
    with caplog.at_level(logging.WARNING, logger="haptics.evdev_device"):
        dev = EvdevDevice(EvdevConfig(max_force_n=3.0), device=fake)
    assert dev.notice == ("input device 'Test FF Stick' has no constant-force effect: forces cannot be displayed; "
                          "cues fall back to rumble")  # fmt: skip
    assert caplog.records[-1].getMessage() == dev.notice
    fake.calls.clear()
    dev.command_force(1.0)
    dev.play_effect(PeriodicEffect(100.0, 3.0))
    assert fake.calls[0][0] == "upload" and fake.calls[0][1]["rumble"] == (0, 0xFFFF)
    assert fake.calls[1] == ("write", ecodes.EV_FF, 0, 1)
    none = EvdevDevice(device=FakeInputDevice(ff_codes=()))
    assert none.notice.endswith("no rumble either: no force and no cue can be felt")


def test_no_device_found_is_a_user_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import evdev

    monkeypatch.setattr(evdev, "list_devices", lambda *a: [])
    with pytest.raises(UserError, match="no force-feedback joystick found through evdev"):
        EvdevDevice()


@pytest.mark.parametrize(("field", "value"), [("max_force_n", -1.0), ("direction", 0x10000), ("gain", 2.0)])
def test_bad_config_names_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        EvdevConfig(**{field: value})
