"""The operator-device backends, registered once.

Every place that names a backend reads :data:`BACKENDS`: :func:`haptics.open.open_device`,
the ``--device`` choices of ``master``, ``demo``, ``train`` and ``haptics-probe``, the
``backend`` key of a device map (:mod:`haptics.device_map`) and the backend table of
docs/haptics.md (``tests/haptics/test_backends.py`` checks each of these against the
registry). A new backend is one :class:`DeviceBackend` entry here: its typed config
builder, its opener, its availability check and a row in the docs.

This module imports no backend: each entry imports its library inside its functions,
so ``fracture-teleop --help`` and a master that uses the virtual operator never load
SDL or evdev.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Generic, TypeVar

from teleop.core.errors import UserError

if TYPE_CHECKING:
    from haptics.device import HapticDevice
    from haptics.evdev_device import EvdevConfig
    from haptics.sdl_device import SdlConfig
    from haptics.virtual_operator import VirtualOperatorConfig

__all__ = ["BACKENDS", "DeviceBackend", "DeviceOptions", "backend", "joystick_backends"]

Clock = Callable[[], float]
OnWait = Callable[[str], None]
ConfigT = TypeVar("ConfigT")

#: how often a backend without hot-plug events looks for its device again while waiting, s
POLL_PERIOD_S = 0.25


@dataclass(frozen=True, slots=True)
class DeviceOptions:
    """What the command line and a device map say about the device, for any backend.

    None keeps the backend's own default. A backend reads only the options
    that apply to it (:attr:`DeviceBackend.options`); the CLI refuses the
    others by name.

    Parameters
    ----------
    joystick
        SDL joystick index or name substring.
    path
        evdev device node (``/dev/input/eventN``); None: the first with force feedback.
    max_force_n
        The device's peak force, N (datasheet).
    wait_s
        How long to wait for the device to be plugged in, s (0: fail at once; inf: until it appears).
    profile, seed
        The virtual operator's intent profile (haptics.operator_profiles) and random seed.
    speed_mm_s, gap_mm
        The virtual operator's nominal speed (None: its standard push) and the distance to the bone
        it knows of.
    """

    joystick: int | str | None = None
    path: str | None = None
    max_force_n: float | None = None
    wait_s: float = 0.0
    profile: str = "steady"
    seed: int = 0
    speed_mm_s: float | None = None
    gap_mm: float = 4.0


@dataclass(frozen=True, slots=True)
class DeviceBackend(Generic[ConfigT]):
    """One backend: how to configure it, open it, and whether it can run here.

    Attributes
    ----------
    name
        The ``--device`` value and the device map's ``backend``.
    description
        One line for ``--help`` and the docs.
    joystick
        A physical device: it has a device map (axis, buttons, force scale;
        ``haptics-probe`` finds and calibrates it). The virtual operator has none.
    options
        The :class:`DeviceOptions` fields it reads.
    configure
        Its config from backend-neutral options (typed: the backend's own config class).
    opener
        Open it with that config (None: the backend's defaults), a clock and the wait callback.
    unavailable
        None when it can run here, else one line saying why (a missing library, another OS).
    polls
        It has no hot-plug event: :func:`haptics.open.open_device` looks again every
        :data:`POLL_PERIOD_S` until ``wait_s`` has passed.
    """

    name: str
    description: str
    joystick: bool
    options: tuple[str, ...]
    config_class: Callable[[], type[ConfigT]]
    configure: Callable[[DeviceOptions], ConfigT]
    opener: Callable[[ConfigT | None, Clock, OnWait | None], HapticDevice]
    unavailable: Callable[[], str | None]
    polls: bool = False

    def open(self, config: object = None, *, clock: Clock = time.monotonic, on_wait: OnWait | None = None,
             wait_s: float = 0.0) -> HapticDevice:
        """Open the device.

        ``config`` is the backend's own config class, or :class:`DeviceOptions`
        (then :attr:`configure` builds it and its ``wait_s`` applies), or None
        (the backend's defaults). A polling backend retries for ``wait_s``,
        telling ``on_wait`` once.
        """
        if isinstance(config, DeviceOptions):
            wait_s = config.wait_s
            config = self.configure(config)
        cls = self.config_class()
        if config is not None and not isinstance(config, cls):
            raise TypeError(f"device {self.name!r} takes a {cls.__name__}, not a {type(config).__name__}")
        typed: ConfigT | None = config
        if not self.polls or wait_s <= 0.0 or self.unavailable() is not None:
            return self.opener(typed, clock, on_wait)
        deadline = time.monotonic() + wait_s
        said = False
        while True:
            try:
                return self.opener(typed, clock, on_wait)
            except UserError as exc:
                if time.monotonic() >= deadline:
                    raise UserError(f"{exc} (waited {wait_s:g} s)") from None
                if not said and on_wait is not None:
                    on_wait(f"waiting up to {wait_s:g} s for the {self.name} device ({exc}); Ctrl-C stops")
                    said = True
                time.sleep(POLL_PERIOD_S)


# --------------------------------------------------------------------------- SDL2


def _sdl_class() -> type[SdlConfig]:
    from haptics.sdl_device import SdlConfig

    return SdlConfig


def _sdl_configure(o: DeviceOptions) -> SdlConfig:
    config = _sdl_class()(wait_s=o.wait_s)
    if o.joystick is not None:
        config = replace(config, joystick=o.joystick)
    if o.max_force_n is not None:
        config = replace(config, max_force_n=o.max_force_n)
    return config


def _sdl_open(config: SdlConfig | None, clock: Clock, on_wait: OnWait | None) -> HapticDevice:
    from haptics.sdl_device import SdlDevice

    return SdlDevice(config, clock=clock, on_wait=on_wait)


def _sdl_unavailable() -> str | None:
    from haptics.sdl_device import load_sdl

    try:
        load_sdl()
    except UserError as exc:
        return str(exc)
    return None


# --------------------------------------------------------------------------- evdev


def _evdev_class() -> type[EvdevConfig]:
    from haptics.evdev_device import EvdevConfig

    return EvdevConfig


def _evdev_configure(o: DeviceOptions) -> EvdevConfig:
    config = _evdev_class()(path=o.path)
    return config if o.max_force_n is None else replace(config, max_force_n=o.max_force_n)


def _evdev_open(config: EvdevConfig | None, clock: Clock, on_wait: OnWait | None) -> HapticDevice:
    from haptics.evdev_device import EvdevDevice

    return EvdevDevice(config, clock=clock)


def _evdev_unavailable() -> str | None:
    if not sys.platform.startswith("linux"):
        return f"the evdev device is Linux's input API (this is {sys.platform})"
    from haptics.evdev_device import load_evdev

    try:
        load_evdev()
    except UserError as exc:
        return str(exc)
    return None


# --------------------------------------------------------------------------- virtual operator


def _virtual_class() -> type[VirtualOperatorConfig]:
    from haptics.virtual_operator import VirtualOperatorConfig

    return VirtualOperatorConfig


def _virtual_configure(o: DeviceOptions) -> VirtualOperatorConfig:
    from haptics.virtual_operator import virtual_operator_config

    return virtual_operator_config(o.profile, o.seed, o.speed_mm_s, o.gap_mm)


def _virtual_open(config: VirtualOperatorConfig | None, clock: Clock, on_wait: OnWait | None) -> HapticDevice:
    from haptics.virtual_operator import VirtualOperatorDevice

    return VirtualOperatorDevice(config, clock=clock)


def _always() -> str | None:
    return None


_SDL: DeviceBackend[SdlConfig] = DeviceBackend(
    "sdl", "a force-feedback joystick through SDL2 (pysdl2; the [sdl] extra); waits for hot-plug",
    True, ("joystick", "max_force_n", "wait_s"), _sdl_class, _sdl_configure, _sdl_open, _sdl_unavailable)
_EVDEV: DeviceBackend[EvdevConfig] = DeviceBackend(
    "evdev", "a force-feedback joystick through Linux evdev (python-evdev; the [evdev] extra)",
    True, ("path", "max_force_n", "wait_s"), _evdev_class, _evdev_configure, _evdev_open, _evdev_unavailable, polls=True)
_VIRTUAL: DeviceBackend[VirtualOperatorConfig] = DeviceBackend(
    "virtual", "a simulated operator's hand on a simulated stick (intent profile, reaction time, tremor)",
    False, ("profile", "seed", "speed_mm_s", "gap_mm"), _virtual_class, _virtual_configure, _virtual_open, _always)

AnyBackend = DeviceBackend["SdlConfig"] | DeviceBackend["EvdevConfig"] | DeviceBackend["VirtualOperatorConfig"]

#: every backend, by name (the order of ``--device`` choices and of the docs)
BACKENDS: dict[str, AnyBackend] = {
    b.name: b for b in (_SDL, _EVDEV, _VIRTUAL)
}


def joystick_backends() -> tuple[str, ...]:
    """The physical devices' names (a device map's ``backend``, ``haptics-probe --device``)."""
    return tuple(name for name, b in BACKENDS.items() if b.joystick)


def backend(name: str) -> AnyBackend:
    """The backend called ``name``; an unknown name is a UserError listing the known ones."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise UserError(f"unknown device {name!r}: choose one of {', '.join(BACKENDS)}") from None
