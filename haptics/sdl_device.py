"""SDL2 backend (pysdl2 + pysdl2-dll, extra ``sdl``): joystick + SDL_Haptic.

- Axes and buttons of one joystick, selected by index or by a substring of its
  name; at start, :func:`wait_for_joystick` waits up to ``SdlConfig.wait_s``
  for it to be plugged in; hot-plug through ``SDL_JOYDEVICEADDED`` / ``SDL_JOYDEVICEREMOVED``
  (unplugged: :class:`~haptics.device.DeviceInput` with ``connected=False``,
  neutral axes, released buttons -- the deadman drops and the slave holds).
- Forces through SDL_Haptic: one ``SDL_HAPTIC_CONSTANT`` effect of infinite
  length, created and started once, then updated in place (only when its
  16-bit level changes); one periodic effect for the cues, likewise created
  once and updated in place.
- A joystick without force feedback gets one clear log line (also in
  :attr:`SdlDevice.notice`); if it can rumble, cues fall back to rumble (an
  100 Hz collision cue on the high-frequency motor, 50 Hz alerts on the low one,
  so they stay distinguishable).

Direction: SDL directions say where a force comes *from*. A force that pushes
the stick forward (the operator's push, + here) comes from the south, which is
cartesian ``(0, 1, 0)`` (:attr:`SdlConfig.force_direction`). Check once per
device model that a positive test force pushes the stick forward; flip
``invert_force`` if not.

Safety: a crashed process closes its device file; the Linux input core then
erases the effects that file uploaded, so an infinite effect cannot outlive us.

Import is lazy: nothing here loads SDL until a device is opened. One
:class:`SdlDevice` per process: :meth:`SdlDevice.read` drains SDL's event queue
(hot-plug events included), which a second instance would then never see.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from haptics.device import DeviceCapabilities, DeviceInput, PeriodicEffect, Waveform, clip_force, to_level
from teleop.core.errors import ConfigError, UserError

log = logging.getLogger(__name__)

#: SDL's periodic "SQUARE" was dropped in SDL2; these are the waveforms it has.
_WAVEFORM_NAMES = {
    Waveform.SINE: "SDL_HAPTIC_SINE",
    Waveform.TRIANGLE: "SDL_HAPTIC_TRIANGLE",
    Waveform.SAWTOOTH_UP: "SDL_HAPTIC_SAWTOOTHUP",
    Waveform.SAWTOOTH_DOWN: "SDL_HAPTIC_SAWTOOTHDOWN",
}
#: cues at or above this frequency go to the high-frequency rumble motor
RUMBLE_HIGH_MOTOR_HZ = 60.0
_RUMBLE_DURATION_MS = 1000


def load_sdl() -> ModuleType:
    """Import pysdl2 quietly (with pysdl2-dll's runtime if installed)."""
    try:
        with warnings.catch_warnings():
            # pysdl2 announces which binaries it uses; that is not a problem.
            warnings.simplefilter("ignore", UserWarning)
            try:
                import sdl2dll  # noqa: F401  (sets PYSDL2_DLL_PATH)
            except ImportError:
                pass
            import sdl2
    except ImportError as exc:
        raise UserError(
            f"the SDL device needs pysdl2 ({exc}); install the extra: pip install 'fracture-teleop[sdl]'"
        ) from None
    return sdl2


def _ms(seconds: float, limit: int) -> int:
    return int(min(limit, max(0, round(seconds * 1000.0))))


def constant_effect(sdl: ModuleType, level: int, direction: tuple[int, int, int]) -> Any:
    """The ``SDL_HapticEffect`` for a constant force of signed ``level`` (+-32767)."""
    eff = sdl.SDL_HapticEffect()
    eff.type = sdl.SDL_HAPTIC_CONSTANT
    c = eff.constant
    c.type = sdl.SDL_HAPTIC_CONSTANT
    c.direction.type = sdl.SDL_HAPTIC_CARTESIAN
    for i, v in enumerate(direction):
        c.direction.dir[i] = v
    c.length = sdl.SDL_HAPTIC_INFINITY
    c.delay = 0
    c.button = 0
    c.interval = 0
    c.level = max(-0x7FFF, min(0x7FFF, int(level)))
    c.attack_length = c.attack_level = c.fade_length = c.fade_level = 0
    return eff


def periodic_effect(sdl: ModuleType, effect: PeriodicEffect, max_force_n: float, direction: tuple[int, int, int]) -> Any:
    """The ``SDL_HapticEffect`` for ``effect`` (SDL periods are whole milliseconds)."""
    eff = sdl.SDL_HapticEffect()
    kind = getattr(sdl, _WAVEFORM_NAMES[effect.waveform])
    eff.type = kind
    p = eff.periodic
    p.type = kind
    p.direction.type = sdl.SDL_HAPTIC_CARTESIAN
    for i, v in enumerate(direction):
        p.direction.dir[i] = v
    p.length = sdl.SDL_HAPTIC_INFINITY if math.isinf(effect.duration_s) else _ms(effect.duration_s, 0x7FFFFFFF)
    p.delay = 0
    p.button = 0
    p.interval = 0
    p.period = max(1, _ms(effect.period_s, 0xFFFF))
    p.magnitude = abs(to_level(effect.magnitude_n, max_force_n))
    p.offset = 0
    p.phase = 0
    p.attack_length = _ms(effect.attack_s, 0xFFFF)
    p.attack_level = 0
    p.fade_length = _ms(effect.fade_s, 0xFFFF)
    p.fade_level = 0
    return eff


def rumble_strengths(effect: PeriodicEffect | None, max_force_n: float) -> tuple[int, int]:
    """``(low_frequency_motor, high_frequency_motor)`` intensities 0..0xFFFF for a cue."""
    if effect is None or max_force_n <= 0.0:
        return 0, 0
    strength = int(round(min(1.0, effect.magnitude_n / max_force_n) * 0xFFFF))
    if effect.frequency_hz >= RUMBLE_HIGH_MOTOR_HZ:
        return 0, strength
    return strength, 0


@dataclass(frozen=True, slots=True)
class SdlConfig:
    """Parameters of the SDL backend.

    Parameters
    ----------
    joystick
        Device index, or a (case-insensitive) substring of the joystick's name.
    max_force_n
        The device's peak force, N (datasheet; SDL does not report it).
    update_rate_hz
        Rate at which effect updates reach the motors (USB HID: typically 500).
    force_direction
        SDL cartesian direction a positive (push) force comes from.
    invert_force
        Flip the force sign (set once per device model, see module docstring).
    gain_percent, autocenter_percent
        Device gain and autocentre spring (None: leave the device's setting).
    require_present
        Raise if the joystick is not there at start (after ``wait_s``); False
        starts without it (reads ``connected=False``) and picks it up on hot-plug.
    wait_s
        How long to wait at start for the joystick to be plugged in, s
        (0: look once; ``math.inf``: until it appears or Ctrl-C).
    """

    joystick: int | str = 0
    max_force_n: float = 3.0
    update_rate_hz: float = 500.0
    force_direction: tuple[int, int, int] = (0, 1, 0)
    invert_force: bool = False
    gain_percent: int | None = 100
    autocenter_percent: int | None = None
    require_present: bool = True
    wait_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.wait_s >= 0.0:
            raise ConfigError(f"wait_s must be >= 0 s (inf: wait until plugged in), got {self.wait_s}")
        if isinstance(self.joystick, int) and self.joystick < 0:
            raise ConfigError(f"joystick index must be >= 0, got {self.joystick}")
        if not (0.0 < self.max_force_n <= 100.0):
            raise ConfigError(f"max_force_n must be in (0, 100] N, got {self.max_force_n}")
        if not (1.0 <= self.update_rate_hz <= 10000.0):
            raise ConfigError(f"update_rate_hz must be in [1, 10000] Hz, got {self.update_rate_hz}")
        if len(self.force_direction) != 3 or not any(self.force_direction):
            raise ConfigError(f"force_direction must be a non-zero (x, y, z) triple, got {self.force_direction}")
        for name in ("gain_percent", "autocenter_percent"):
            value = getattr(self, name)
            if value is not None and not (0 <= value <= 100):
                raise ConfigError(f"{name} must be in [0, 100] % or None, got {value}")


class SdlHapticOutput:
    """The SDL_Haptic side of one device: one constant and one periodic effect.

    Every SDL call goes through ``sdl`` (the pysdl2 module, or a test double
    exposing the same names), so tests see exactly the structures and calls.
    """

    def __init__(self, sdl: ModuleType | Any, haptic: Any, config: SdlConfig) -> None:
        self._sdl = sdl
        self._haptic = haptic
        self._config = config
        supported = int(sdl.SDL_HapticQuery(haptic))
        self.supported = supported
        self.has_constant = bool(supported & sdl.SDL_HAPTIC_CONSTANT)
        self.has_periodic = bool(supported & sdl.SDL_HAPTIC_SINE)
        if config.gain_percent is not None and supported & sdl.SDL_HAPTIC_GAIN:
            sdl.SDL_HapticSetGain(haptic, config.gain_percent)
        if config.autocenter_percent is not None and supported & sdl.SDL_HAPTIC_AUTOCENTER:
            sdl.SDL_HapticSetAutocenter(haptic, config.autocenter_percent)
        self._constant: Any = None
        self._constant_id = -1
        self._level = 0
        if self.has_constant:
            self._constant = constant_effect(sdl, 0, config.force_direction)
            self._constant_id = int(sdl.SDL_HapticNewEffect(haptic, ctypes.byref(self._constant)))
            if self._constant_id < 0:
                log.warning("SDL could not create the constant-force effect: %s", _error(sdl))
                self.has_constant = False
            else:
                sdl.SDL_HapticRunEffect(haptic, self._constant_id, 1)
        self._periodic: Any = None
        self._periodic_id = -1
        self._periodic_type = -1
        self._playing = False

    def set_force(self, force_n: float) -> None:
        if not self.has_constant:
            return
        sign = -1.0 if self._config.invert_force else 1.0
        level = to_level(sign * force_n, self._config.max_force_n)
        if level == self._level:
            return  # nothing changed at the device's resolution: spare the USB link
        self._constant.constant.level = level
        self._sdl.SDL_HapticUpdateEffect(self._haptic, self._constant_id, ctypes.byref(self._constant))
        self._level = level

    def play(self, effect: PeriodicEffect) -> None:
        if not self.has_periodic:
            return
        sdl = self._sdl
        new = periodic_effect(sdl, effect, self._config.max_force_n, self._config.force_direction)
        if self._periodic_id >= 0 and new.type != self._periodic_type:
            # SDL cannot change an effect's type in place: replace it (rare: waveform change).
            sdl.SDL_HapticDestroyEffect(self._haptic, self._periodic_id)
            self._periodic_id, self._playing = -1, False
        self._periodic = new
        if self._periodic_id < 0:
            self._periodic_id = int(sdl.SDL_HapticNewEffect(self._haptic, ctypes.byref(self._periodic)))
            self._periodic_type = new.type
            if self._periodic_id < 0:
                log.warning("SDL could not create the periodic effect: %s", _error(sdl))
                self.has_periodic = False
                return
        else:
            sdl.SDL_HapticUpdateEffect(self._haptic, self._periodic_id, ctypes.byref(self._periodic))
        if not self._playing:
            sdl.SDL_HapticRunEffect(self._haptic, self._periodic_id, 1)
            self._playing = True

    def stop(self) -> None:
        if self._playing:
            self._sdl.SDL_HapticStopEffect(self._haptic, self._periodic_id)
            self._playing = False

    def close(self) -> None:
        sdl = self._sdl
        if self.has_constant and self._constant_id >= 0:
            self._constant.constant.level = 0
            sdl.SDL_HapticUpdateEffect(self._haptic, self._constant_id, ctypes.byref(self._constant))
        sdl.SDL_HapticStopAll(self._haptic)
        for effect_id in (self._constant_id, self._periodic_id):
            if effect_id >= 0:
                sdl.SDL_HapticDestroyEffect(self._haptic, effect_id)
        self._constant_id = self._periodic_id = -1
        self._playing = False
        sdl.SDL_HapticClose(self._haptic)


def _error(sdl: Any) -> str:
    err = sdl.SDL_GetError()
    return err.decode(errors="replace") if isinstance(err, bytes) else str(err)


def _name(sdl: ModuleType, index: int) -> str:
    raw = sdl.SDL_JoystickNameForIndex(index)
    return raw.decode(errors="replace") if raw else f"joystick {index}"


def find_joystick(sdl: ModuleType | Any, want: int | str) -> int | None:
    """Index of the joystick ``want`` (an index, or a case-insensitive name substring), None if absent."""
    n = int(sdl.SDL_NumJoysticks())
    if isinstance(want, int):
        return want if want < n else None
    for i in range(n):
        if want.lower() in _name(sdl, i).lower():
            return i
    return None


#: what the operator reads while the master waits for a device
WAITING_MESSAGE = "waiting for a force-feedback joystick (plug one in; Ctrl-C to stop)"
#: longest a single SDL wait blocks, s: bounds how late Ctrl-C (checked between C calls) is acted on
WAIT_SLICE_S = 0.05


def wait_for_joystick(
    sdl: ModuleType | Any,
    want: int | str,
    timeout_s: float,
    *,
    clock: Callable[[], float] = time.monotonic,
    on_wait: Callable[[str], None] | None = None,
) -> int | None:
    """Block until the joystick ``want`` is plugged in; its index, or None after ``timeout_s``.

    Driven by SDL's ``SDL_JOYDEVICEADDED`` events (``SDL_WaitEventTimeout`` in
    slices of :data:`WAIT_SLICE_S`, so Ctrl-C's KeyboardInterrupt is raised
    within one slice). The joystick subsystem must be initialised. Other events
    are discarded: nothing else reads SDL's queue before a device is open.

    Parameters
    ----------
    sdl
        The pysdl2 module (or a double with the same names).
    want
        Device index, or a case-insensitive substring of its name.
    timeout_s
        How long to wait, s (0: look once; ``math.inf``: until plugged in).
    clock
        Monotonic time source, s.
    on_wait
        Called once with :data:`WAITING_MESSAGE` (or its time-limited form)
        if the joystick is not there at the first look.

    Raises
    ------
    KeyboardInterrupt
        SDL reported ``SDL_QUIT`` (its own SIGINT/SIGTERM handler, installed
        when Python left the signal at its default).
    """
    if timeout_s < 0.0 or math.isnan(timeout_s):
        raise ConfigError(f"joystick wait must be >= 0 s, got {timeout_s}")
    index = find_joystick(sdl, want)
    if index is not None or timeout_s == 0.0:
        return index
    if on_wait is not None:
        limit = "" if math.isinf(timeout_s) else f" up to {timeout_s:g} s"
        on_wait(WAITING_MESSAGE.replace("waiting", "waiting" + limit, 1))
    deadline = clock() + timeout_s
    ev = sdl.SDL_Event()
    while True:
        remaining = deadline - clock()
        if remaining <= 0.0:
            return find_joystick(sdl, want)
        if sdl.SDL_WaitEventTimeout(ctypes.byref(ev), max(1, _ms(min(remaining, WAIT_SLICE_S), 1000))):
            if ev.type == sdl.SDL_QUIT:
                raise KeyboardInterrupt
            if ev.type != sdl.SDL_JOYDEVICEADDED:
                continue
        # an added device, or a quiet slice: look again (cheap, and robust to a missed event)
        index = find_joystick(sdl, want)
        if index is not None:
            # Drain what is left, SDL's poll sentinel included: with it still queued, the
            # device's first SDL_PollEvent would not pump and its first reading would be stale.
            while sdl.SDL_PollEvent(ctypes.byref(ev)):
                pass
            return index


class SdlDevice:
    """A joystick (with or without force feedback) through SDL2."""

    _SUBSYSTEMS = ("SDL_INIT_JOYSTICK", "SDL_INIT_HAPTIC")

    def __init__(
        self,
        config: SdlConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_wait: Callable[[str], None] | None = None,
    ) -> None:
        """Open the joystick, waiting up to ``config.wait_s`` for it to be plugged in.

        ``on_wait`` receives the one "waiting for a joystick" line (default: a
        log warning). Ctrl-C while waiting raises KeyboardInterrupt at once,
        with SDL shut down again.
        """
        self.config = config or SdlConfig()
        self._clock = clock
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # we never open a window
        sdl = self._sdl = load_sdl()
        sdl.SDL_SetHint(sdl.SDL_HINT_JOYSTICK_ALLOW_BACKGROUND_EVENTS, b"1")
        flags = sdl.SDL_INIT_JOYSTICK | sdl.SDL_INIT_HAPTIC
        if sdl.SDL_InitSubSystem(flags) != 0:
            raise UserError(f"SDL could not start its joystick/haptic subsystems: {_error(sdl)}")
        self._flags = flags
        self._event = sdl.SDL_Event()
        self._joy: Any = None
        self._instance = -1
        self._haptic: SdlHapticOutput | None = None
        self._rumble = False
        self._rumble_effect: PeriodicEffect | None = None
        self._rumble_sent_s = -math.inf
        self._name = ""
        self._n_axes = 0
        self._n_buttons = 0
        self._closed = False
        self._wanted_effect: PeriodicEffect | None = None  # replayed after a hot-plug
        #: the one-line explanation of what this joystick cannot display ("" if all is well)
        self.notice = ""
        try:
            index = wait_for_joystick(
                sdl, self.config.joystick, self.config.wait_s, clock=clock,
                on_wait=on_wait or (lambda msg: log.warning("%s", msg)),
            )
        except BaseException:  # Ctrl-C while waiting: leave SDL as we found it
            self._quit()
            raise
        if index is None:
            if self.config.require_present:
                self._quit()
                raise UserError(self._not_found(self.config.wait_s))
            log.warning("%s; waiting for it to be plugged in", self._not_found())
        else:
            try:
                self._open(index)
            except BaseException:
                self._drop()
                self._quit()
                raise

    # -- discovery -------------------------------------------------------------
    def _find(self) -> int | None:
        return find_joystick(self._sdl, self.config.joystick)

    def _not_found(self, waited_s: float = 0.0) -> str:
        sdl = self._sdl
        names = [_name(sdl, i) for i in range(sdl.SDL_NumJoysticks())]
        seen = ", ".join(repr(n) for n in names) if names else "none"
        within = f" within {waited_s:g} s" if waited_s > 0.0 else ""
        return f"no joystick {self.config.joystick!r} found{within} (SDL sees: {seen})"

    def _open(self, index: int) -> None:
        sdl = self._sdl
        joy = sdl.SDL_JoystickOpen(index)
        if not joy:
            raise UserError(f"SDL could not open joystick {index}: {_error(sdl)}")
        self._joy = joy
        self._instance = int(sdl.SDL_JoystickInstanceID(joy))
        raw = sdl.SDL_JoystickName(joy)
        self._name = raw.decode(errors="replace") if raw else f"joystick {index}"
        self._n_axes = int(sdl.SDL_JoystickNumAxes(joy))
        self._n_buttons = int(sdl.SDL_JoystickNumButtons(joy))
        self._rumble = bool(sdl.SDL_JoystickHasRumble(joy))
        self._haptic = None
        if sdl.SDL_JoystickIsHaptic(joy) == 1:
            haptic = sdl.SDL_HapticOpenFromJoystick(joy)
            if haptic:
                self._haptic = SdlHapticOutput(sdl, haptic, self.config)
        self.notice = self._describe()
        if self.notice:
            log.warning("%s", self.notice)
        if self._wanted_effect is not None:
            self.play_effect(self._wanted_effect)  # a cue that was on when the stick was unplugged

    def _describe(self) -> str:
        h = self._haptic
        if h is not None and h.has_constant and h.has_periodic:
            return ""
        if h is not None and h.has_constant:
            return f"joystick '{self._name}': no periodic effects; cues use {'rumble' if self._rumble else 'nothing'}"
        fallback = "cues fall back to rumble" if self._rumble else "no rumble either: no force and no cue can be felt"
        return f"joystick '{self._name}' has no force feedback: forces cannot be displayed; {fallback}"

    def _drop(self) -> None:
        if self._haptic is not None:
            self._haptic.close()
            self._haptic = None
        if self._joy:
            self._sdl.SDL_JoystickClose(self._joy)
        self._joy = None
        self._instance = -1
        self._rumble_effect = None

    # -- HapticDevice ------------------------------------------------------------
    def read(self) -> DeviceInput:
        sdl, ev = self._sdl, self._event
        t = self._clock()
        while sdl.SDL_PollEvent(ctypes.byref(ev)):
            if ev.type == sdl.SDL_JOYDEVICEREMOVED and ev.jdevice.which == self._instance:
                log.warning("joystick '%s' unplugged: deadman released", self._name)
                self._drop()
            elif ev.type == sdl.SDL_JOYDEVICEADDED and self._joy is None:
                index = self._find()
                if index is not None:
                    self._open(index)
                    log.warning("joystick '%s' plugged in", self._name)
        if self._joy is None or self._closed:
            return DeviceInput(t, (0.0,) * self._n_axes, (False,) * self._n_buttons, connected=False)
        joy = self._joy
        axes = tuple(max(-1.0, sdl.SDL_JoystickGetAxis(joy, i) / 32767.0) for i in range(self._n_axes))
        buttons = tuple(bool(sdl.SDL_JoystickGetButton(joy, i)) for i in range(self._n_buttons))
        if self._rumble_effect is not None and t - self._rumble_sent_s > 0.5 * _RUMBLE_DURATION_MS / 1000.0:
            self._send_rumble(self._rumble_effect, t)  # rumble times out by itself: refresh it
        return DeviceInput(t, axes, buttons, connected=True)

    def command_force(self, force_n: float) -> None:
        if self._haptic is not None and not self._closed:
            self._haptic.set_force(clip_force(force_n, self.config.max_force_n))

    def play_effect(self, effect: PeriodicEffect) -> None:
        if self._closed:
            return
        self._wanted_effect = effect
        if self._joy is None:
            return
        if self._haptic is not None and self._haptic.has_periodic:
            self._haptic.play(effect)
        elif self._rumble:
            self._send_rumble(effect, self._clock())

    def stop_effect(self) -> None:
        self._wanted_effect = None
        if self._haptic is not None:
            self._haptic.stop()
        if self._rumble_effect is not None and self._joy:
            self._sdl.SDL_JoystickRumble(self._joy, 0, 0, 0)
        self._rumble_effect = None

    def _send_rumble(self, effect: PeriodicEffect, t: float) -> None:
        low, high = rumble_strengths(effect, self.config.max_force_n)
        self._sdl.SDL_JoystickRumble(self._joy, low, high, _RUMBLE_DURATION_MS)
        self._rumble_effect, self._rumble_sent_s = effect, t

    def capabilities(self) -> DeviceCapabilities:
        h = self._haptic
        return DeviceCapabilities(
            name=self._name or str(self.config.joystick),
            max_force_n=self.config.max_force_n,
            update_rate_hz=self.config.update_rate_hz,
            has_constant_force=bool(h is not None and h.has_constant),
            has_periodic=bool(h is not None and h.has_periodic),
            has_rumble=self._rumble,
            n_axes=self._n_axes,
            n_buttons=self._n_buttons,
        )

    @property
    def connected(self) -> bool:
        return self._joy is not None

    def close(self) -> None:
        if self._closed:
            return
        self.stop_effect()
        self._drop()
        self._closed = True
        self._quit()

    def _quit(self) -> None:
        self._sdl.SDL_QuitSubSystem(self._flags)
