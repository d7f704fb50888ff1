"""Open a device by name: the master node's one entry point to the backends."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from haptics.device import HapticDevice
from teleop.core.errors import UserError

DEVICE_KINDS = ("sdl", "evdev", "virtual")


def open_device(
    kind: str,
    *,
    config: Any = None,
    clock: Callable[[], float] = time.monotonic,
    on_wait: Callable[[str], None] | None = None,
) -> HapticDevice:
    """Open a ``"sdl"``, ``"evdev"`` or ``"virtual"`` device.

    ``config`` is the backend's configuration (:class:`~haptics.sdl_device.SdlConfig`,
    :class:`~haptics.evdev_device.EvdevConfig` or
    :class:`~haptics.virtual_operator.VirtualOperatorConfig`); None uses its
    defaults. Backends import their libraries only here, so a master that uses
    the virtual operator never needs SDL or evdev.

    ``on_wait`` gets the one "waiting for a force-feedback joystick" line when
    the SDL backend waits for hot-plug (``SdlConfig.wait_s`` > 0) because no
    joystick is there yet; other backends never wait.
    """
    if kind == "virtual":
        from haptics.virtual_operator import VirtualOperatorDevice

        return VirtualOperatorDevice(config, clock=clock)
    if kind == "sdl":
        from haptics.sdl_device import SdlDevice

        return SdlDevice(config, clock=clock, on_wait=on_wait)
    if kind == "evdev":
        from haptics.evdev_device import EvdevDevice

        return EvdevDevice(config, clock=clock)
    raise UserError(f"unknown device {kind!r}: choose one of {', '.join(DEVICE_KINDS)}")
