"""The one device interface every master-side backend presents.

A backend (SDL2, evdev, the virtual operator) reads the operator's stick and
buttons and displays forces and effects. The renderer never talks to a backend
directly: :func:`haptics.output.render_to_device` turns the renderer's output
into the calls declared here.

Conventions
-----------
- ``axes`` are normalised to ``[-1, 1]`` in the backend's native orientation
  (SDL / evdev report "stick forward" as negative Y on most joysticks); the
  renderer's :class:`haptics.mapping.CommandMapping` picks the axis and its sign.
- ``command_force(force_n)``: a force on the stick along the reduction axis,
  newtons, **positive pushes the stick toward the operator's "push" direction**
  (the direction that commands +x at the slave). Each backend converts it to its
  device's direction convention and clips it at ``max_force_n``.
- ``play_effect`` starts (or updates in place) the single periodic effect a
  backend keeps; ``stop_effect`` stops it. Backends create their effects once
  and update them in place, so calling these at the render rate is cheap and
  never exhausts the device's effect slots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from teleop.core.validation import check_number

if TYPE_CHECKING:
    from teleop.protocol.messages import SafetyStatus


@dataclass(frozen=True, slots=True)
class DeviceInput:
    """One reading of the operator's device.

    ``t_s`` is the master's clock at the reading. ``connected`` is False while a
    hot-pluggable device is unplugged; its axes then read 0 and its buttons
    released, which releases the deadman (the slave holds).
    """

    t_s: float
    axes: tuple[float, ...]
    buttons: tuple[bool, ...]
    connected: bool = True


@dataclass(frozen=True, slots=True)
class DeviceCapabilities:
    """What a device can display.

    ``max_force_n`` is the largest force the device can render on the stick (from
    the datasheet or configuration: neither SDL nor evdev reports it).
    ``update_rate_hz`` is the rate at which effect updates reach the motors.
    """

    name: str
    max_force_n: float
    update_rate_hz: float
    has_constant_force: bool
    has_periodic: bool
    has_rumble: bool
    n_axes: int
    n_buttons: int


class Waveform(Enum):
    """Periodic waveforms every force-feedback API here supports."""

    SINE = "sine"
    TRIANGLE = "triangle"
    SAWTOOTH_UP = "sawtooth_up"
    SAWTOOTH_DOWN = "sawtooth_down"


@dataclass(frozen=True, slots=True)
class PeriodicEffect:
    """A vibration on the stick, device independent.

    Parameters
    ----------
    frequency_hz
        Vibration frequency.
    magnitude_n
        Peak force of the vibration (clipped by the backend at its max force).
    waveform
        Wave shape.
    duration_s
        How long it plays once started; ``math.inf`` until stopped.
    attack_s, fade_s
        Envelope ramps at the start and the end (devices that support them).
    """

    frequency_hz: float
    magnitude_n: float
    waveform: Waveform = Waveform.SINE
    duration_s: float = math.inf
    attack_s: float = 0.0
    fade_s: float = 0.0

    def __post_init__(self) -> None:
        check_number(self, "frequency_hz", "Hz", lo=0.0, lo_open=True, hi=1000.0)
        check_number(self, "magnitude_n", "N", lo=0.0)
        check_number(self, "duration_s", "s (inf = until stopped)", lo=0.0, lo_open=True, allow_inf=True)
        for name in ("attack_s", "fade_s"):
            check_number(self, name, "s", lo=0.0, hi=30.0)

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz


@runtime_checkable
class HapticDevice(Protocol):
    """The operator's force-feedback device (real or virtual)."""

    def read(self) -> DeviceInput:
        """Latest axes and buttons; never blocks. Also services hot-plug."""
        ...

    def command_force(self, force_n: float) -> None:
        """Display a constant force on the stick (N, + = push direction)."""
        ...

    def play_effect(self, effect: PeriodicEffect) -> None:
        """Start the periodic effect, or update it in place if one is playing."""
        ...

    def stop_effect(self) -> None:
        """Stop the periodic effect (no-op if none plays)."""
        ...

    def capabilities(self) -> DeviceCapabilities: ...

    def close(self) -> None:
        """Zero the force, stop effects and release the device (idempotent)."""
        ...


@runtime_checkable
class ConsoleWatcher(Protocol):
    """A device whose operator also reads the slave's status (the virtual operator)."""

    def see_status(self, status: SafetyStatus) -> None:
        """The newest :class:`~teleop.protocol.messages.SafetyStatus` from the slave."""
        ...


def clip_force(force_n: float, max_force_n: float) -> float:
    """Saturate at the device's max force; NaN becomes 0 (never display garbage)."""
    if not math.isfinite(force_n):
        return 0.0 if math.isnan(force_n) else math.copysign(max_force_n, force_n)
    return max(-max_force_n, min(max_force_n, force_n))


def to_level(force_n: float, max_force_n: float, full_scale: int = 0x7FFF) -> int:
    """A force as a signed device level, ``max_force_n`` -> ``full_scale``."""
    if max_force_n <= 0.0:
        return 0
    return int(round(clip_force(force_n, max_force_n) / max_force_n * full_scale))
