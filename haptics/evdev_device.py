"""Linux evdev backend (python-evdev, extra ``evdev``).

- Axes (``EV_ABS``, normalised with each axis's ``absinfo`` range) and buttons
  (``EV_KEY``) from the event stream, read without blocking.
- ``FF_CONSTANT`` for the force and ``FF_PERIODIC`` for the cues: each effect is
  uploaded once (the kernel assigns its id), started once, and afterwards
  re-uploaded *with the same id*, which the kernel treats as an in-place update
  of the playing effect. Levels are only re-uploaded when they change.
- Devices with only ``FF_RUMBLE`` get the cues as rumble (100 Hz collision on
  the weak/high-frequency motor, 50 Hz alerts on the strong one); devices with
  no force feedback at all get one clear log line.
- ``ENODEV`` on read means the device was unplugged: ``connected=False``
  (deadman released); the backend reopens the same path once it reappears.

Direction: Linux encodes where a force comes from, 0x0000 = from the top
(pushes toward the operator), 0x8000 = from the bottom, pushing the stick
forward: the default for a positive (push) force. Verify once per device model
and flip ``invert_force`` if needed.

A crashed process closes its fd; the kernel erases the effects it uploaded.
"""

from __future__ import annotations

import errno
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from haptics.device import DeviceCapabilities, DeviceInput, PeriodicEffect, Waveform, clip_force, to_level
from teleop.core.errors import UserError
from teleop.core.validation import check_number

log = logging.getLogger(__name__)

RUMBLE_HIGH_MOTOR_HZ = 60.0
_REOPEN_PERIOD_S = 1.0


def load_evdev() -> tuple[ModuleType, ModuleType]:
    """``(evdev.ecodes, evdev.ff)``, imported lazily."""
    try:
        from evdev import ecodes, ff
    except ImportError as exc:
        raise UserError(
            f"the evdev device needs python-evdev ({exc}); install the extra: pip install 'fracture-teleop[evdev]'"
        ) from None
    return ecodes, ff


def _ms(seconds: float) -> int:
    """Replay length in ms; 0 means "until stopped" for the kernel."""
    if math.isinf(seconds):
        return 0
    return int(min(0xFFFF, max(1, round(seconds * 1000.0))))


def constant_effect(level: int, direction: int, effect_id: int = -1) -> Any:
    """The ``ff.Effect`` for a constant force of signed ``level`` (+-32767)."""
    ecodes, ff = load_evdev()
    body = ff.EffectType(ff_constant_effect=ff.Constant(max(-0x7FFF, min(0x7FFF, int(level))), ff.Envelope(0, 0, 0, 0)))
    return ff.Effect(ecodes.FF_CONSTANT, effect_id, direction, ff.Trigger(0, 0), ff.Replay(0, 0), body)


_WAVEFORMS = {
    Waveform.SINE: "FF_SINE",
    Waveform.TRIANGLE: "FF_TRIANGLE",
    Waveform.SAWTOOTH_UP: "FF_SAW_UP",
    Waveform.SAWTOOTH_DOWN: "FF_SAW_DOWN",
}


def periodic_effect(effect: PeriodicEffect, max_force_n: float, direction: int, effect_id: int = -1) -> Any:
    """The ``ff.Effect`` (``FF_PERIODIC``) for ``effect``; the kernel's period unit is 1 ms."""
    ecodes, ff = load_evdev()
    envelope = ff.Envelope(_ms(effect.attack_s) if effect.attack_s > 0 else 0, 0,
                           _ms(effect.fade_s) if effect.fade_s > 0 else 0, 0)  # fmt: skip
    periodic = ff.Periodic(
        waveform=getattr(ecodes, _WAVEFORMS[effect.waveform]),
        period=max(1, int(round(effect.period_s * 1000.0))),
        magnitude=abs(to_level(effect.magnitude_n, max_force_n)),
        offset=0,
        phase=0,
        envelope=envelope,
        custom_len=0,
    )
    body = ff.EffectType(ff_periodic_effect=periodic)
    return ff.Effect(ecodes.FF_PERIODIC, effect_id, direction, ff.Trigger(0, 0), ff.Replay(_ms(effect.duration_s), 0), body)


def rumble_effect(effect: PeriodicEffect | None, max_force_n: float, effect_id: int = -1) -> Any:
    """``FF_RUMBLE`` for a cue: strong (low-frequency) or weak (high-frequency) motor."""
    ecodes, ff = load_evdev()
    strength = 0
    if effect is not None and max_force_n > 0.0:
        strength = int(round(min(1.0, effect.magnitude_n / max_force_n) * 0xFFFF))
    high = effect is not None and effect.frequency_hz >= RUMBLE_HIGH_MOTOR_HZ
    body = ff.EffectType(ff_rumble_effect=ff.Rumble(strong_magnitude=0 if high else strength,
                                                     weak_magnitude=strength if high else 0))  # fmt: skip
    length = 0 if effect is None else _ms(effect.duration_s)
    return ff.Effect(ecodes.FF_RUMBLE, effect_id, 0, ff.Trigger(0, 0), ff.Replay(length, 0), body)


@dataclass(frozen=True, slots=True)
class EvdevConfig:
    """Parameters of the evdev backend.

    Parameters
    ----------
    path
        ``/dev/input/eventN``; None picks the first device with force feedback.
    max_force_n, update_rate_hz
        The device's peak force (N) and effect update rate (Hz), from its datasheet.
    direction
        Linux direction word of a positive (push) force (see module docstring).
    invert_force
        Flip the force sign.
    gain, autocenter
        ``FF_GAIN`` / ``FF_AUTOCENTER`` as fractions (None: leave as is).
    axis_codes, button_codes
        Which ``ABS_*`` / ``BTN_*`` codes become ``axes`` / ``buttons``, in order
        (None: all the device has, sorted by code).
    """

    path: str | None = None
    max_force_n: float = 3.0
    update_rate_hz: float = 500.0
    direction: int = 0x8000
    invert_force: bool = False
    gain: float | None = 1.0
    autocenter: float | None = None
    axis_codes: tuple[int, ...] | None = None
    button_codes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        check_number(self, "max_force_n", "N", lo=0.0, lo_open=True, hi=100.0)
        check_number(self, "update_rate_hz", "Hz", lo=1.0, hi=10000.0)
        check_number(self, "direction", "(16-bit Linux direction word)", lo=0, hi=0xFFFF, integer=True)
        for name in ("gain", "autocenter"):
            if getattr(self, name) is not None:  # None: leave the device's setting as is
                check_number(self, name, "(fraction)", lo=0.0, hi=1.0)


def _open_path(path: str) -> Any:
    from evdev import InputDevice

    return InputDevice(path)


def find_ff_device() -> str:
    """Path of the first input device that can play force-feedback effects."""
    ecodes, _ff = load_evdev()
    from evdev import InputDevice, list_devices

    paths = list_devices()
    for path in paths:
        dev = InputDevice(path)
        try:
            if ecodes.EV_FF in dev.capabilities(absinfo=False):
                return path
        finally:
            dev.close()
    seen = f"{len(paths)} input device(s), none with force feedback" if paths else "no readable /dev/input/event*"
    raise UserError(f"no force-feedback joystick found through evdev ({seen})")


class EvdevDevice:
    """A Linux input device with force feedback.

    Parameters
    ----------
    config
        Backend parameters.
    device
        An open ``evdev.InputDevice`` (or a test double with the same methods);
        None opens ``config.path`` (or the first force-feedback device).
    clock
        Returns seconds (default ``time.monotonic``).
    opener
        Reopens a path after hot-unplug (default ``evdev.InputDevice``).
    """

    def __init__(
        self,
        config: EvdevConfig | None = None,
        device: Any = None,
        clock: Callable[[], float] = time.monotonic,
        opener: Callable[[str], Any] = _open_path,
    ) -> None:
        self.config = config or EvdevConfig()
        self._ecodes, self._ff = load_evdev()
        self._clock = clock
        self._opener = opener
        if device is None:
            path = self.config.path or find_ff_device()
            try:
                device = opener(path)
            except OSError as exc:
                raise UserError(f"cannot open {path}: {exc.strerror or exc}") from None
        self._path = str(getattr(device, "path", self.config.path or ""))
        self._dev: Any = None
        self._closed = False
        self._last_reopen_s = -math.inf
        self._wanted_effect: PeriodicEffect | None = None  # replayed after a hot-plug
        self.notice = ""
        self._attach(device)

    # -- set-up -------------------------------------------------------------------
    def _attach(self, dev: Any) -> None:
        e = self._ecodes
        self._dev = dev
        self._name = str(getattr(dev, "name", self._path))
        caps = dev.capabilities(absinfo=False)
        ff_codes = set(caps.get(e.EV_FF, ()))
        abs_codes = sorted(caps.get(e.EV_ABS, ()))
        key_codes = sorted(caps.get(e.EV_KEY, ()))
        self._axis_codes = tuple(self.config.axis_codes) if self.config.axis_codes is not None else tuple(abs_codes)
        self._button_codes = tuple(self.config.button_codes) if self.config.button_codes is not None else tuple(key_codes)
        self._ranges: dict[int, tuple[int, int]] = {}
        self._axes = [0.0] * len(self._axis_codes)
        for i, code in enumerate(self._axis_codes):
            info = dev.absinfo(code)
            self._ranges[code] = (int(info.min), int(info.max))
            self._axes[i] = self._normalise(code, int(info.value))
        active = set(dev.active_keys())
        self._buttons = [code in active for code in self._button_codes]
        self.has_constant = e.FF_CONSTANT in ff_codes
        self.has_periodic = e.FF_PERIODIC in ff_codes and e.FF_SINE in ff_codes
        self.has_rumble = e.FF_RUMBLE in ff_codes
        if self.config.gain is not None and e.FF_GAIN in ff_codes:
            dev.write(e.EV_FF, e.FF_GAIN, int(round(self.config.gain * 0xFFFF)))
        if self.config.autocenter is not None and e.FF_AUTOCENTER in ff_codes:
            dev.write(e.EV_FF, e.FF_AUTOCENTER, int(round(self.config.autocenter * 0xFFFF)))
        self._constant: Any = None
        self._level = 0
        if self.has_constant:
            self._constant = constant_effect(0, self.config.direction)
            dev.upload_effect(self._constant)  # writes the kernel's id back into the struct
            dev.write(e.EV_FF, self._constant.id, 1)
        self._periodic: Any = None
        self._playing = False
        if not self.has_constant:
            fallback = "cues fall back to rumble" if self.has_rumble else "no rumble either: no force and no cue can be felt"
            self.notice = f"input device '{self._name}' has no constant-force effect: forces cannot be displayed; {fallback}"
            log.warning("%s", self.notice)

    def _normalise(self, code: int, value: int) -> float:
        lo, hi = self._ranges[code]
        if hi <= lo:
            return 0.0
        return max(-1.0, min(1.0, 2.0 * (value - lo) / (hi - lo) - 1.0))

    # -- HapticDevice ------------------------------------------------------------
    def read(self) -> DeviceInput:
        t = self._clock()
        if self._dev is None and not self._closed:
            self._try_reopen(t)
        if self._dev is None:
            return DeviceInput(t, (0.0,) * len(self._axis_codes), (False,) * len(self._button_codes), connected=False)
        e = self._ecodes
        try:
            for event in self._dev.read():
                if event.type == e.EV_ABS and event.code in self._ranges:
                    self._axes[self._axis_codes.index(event.code)] = self._normalise(event.code, event.value)
                elif event.type == e.EV_KEY and event.code in self._button_codes:
                    self._buttons[self._button_codes.index(event.code)] = event.value != 0
        except BlockingIOError:
            pass  # nothing new
        except OSError as exc:
            if exc.errno != errno.ENODEV:
                raise
            log.warning("input device '%s' unplugged: deadman released", self._name)
            self._dev = None
            self._last_reopen_s = t
            return self.read()
        return DeviceInput(t, tuple(self._axes), tuple(self._buttons), connected=True)

    def _try_reopen(self, t: float) -> None:
        if not self._path or t - self._last_reopen_s < _REOPEN_PERIOD_S:
            return
        self._last_reopen_s = t
        try:
            dev = self._opener(self._path)
        except OSError:
            return
        self._attach(dev)
        log.warning("input device '%s' plugged in again", self._name)
        if self._wanted_effect is not None:
            self.play_effect(self._wanted_effect)  # a cue that was on when it was unplugged

    def command_force(self, force_n: float) -> None:
        if self._dev is None or not self.has_constant:
            return
        sign = -1.0 if self.config.invert_force else 1.0
        level = to_level(sign * clip_force(force_n, self.config.max_force_n), self.config.max_force_n)
        if level == self._level:
            return
        self._constant.u.ff_constant_effect.level = level
        self._upload(self._constant)
        self._level = level

    def play_effect(self, effect: PeriodicEffect) -> None:
        if self._closed:
            return
        self._wanted_effect = effect
        if self._dev is None:
            return
        if self.has_periodic:
            new = periodic_effect(effect, self.config.max_force_n, self.config.direction)
        elif self.has_rumble:
            new = rumble_effect(effect, self.config.max_force_n)
        else:
            return
        new.id = self._periodic.id if self._periodic is not None else -1
        self._periodic = new
        self._upload(new)  # id -1: a new slot; otherwise an update in place
        if not self._playing:
            self._dev.write(self._ecodes.EV_FF, new.id, 1)
            self._playing = True

    def stop_effect(self) -> None:
        self._wanted_effect = None
        if self._dev is not None and self._playing:
            self._dev.write(self._ecodes.EV_FF, self._periodic.id, 0)
        self._playing = False

    def _upload(self, effect: Any) -> None:
        try:
            self._dev.upload_effect(effect)
        except OSError as exc:
            if exc.errno != errno.ENODEV:
                raise
            self._dev = None  # read() reports the unplug

    def capabilities(self) -> DeviceCapabilities:
        return DeviceCapabilities(
            name=self._name,
            max_force_n=self.config.max_force_n,
            update_rate_hz=self.config.update_rate_hz,
            has_constant_force=self.has_constant,
            has_periodic=self.has_periodic,
            has_rumble=self.has_rumble,
            n_axes=len(self._axis_codes),
            n_buttons=len(self._button_codes),
        )

    @property
    def connected(self) -> bool:
        return self._dev is not None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        dev = self._dev
        self._dev = None
        if dev is None:
            return
        e = self._ecodes
        try:
            for eff in (self._constant, self._periodic):
                if eff is not None and eff.id >= 0:
                    dev.write(e.EV_FF, eff.id, 0)
                    dev.erase_effect(eff.id)
        except OSError:
            pass  # unplugged meanwhile: the kernel has dropped the effects
        finally:
            dev.close()
