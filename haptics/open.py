"""Open a device by name: the master node's one entry point to the backends (:mod:`haptics.backends`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from haptics.backends import BACKENDS, DeviceOptions, backend
from haptics.device import HapticDevice

if TYPE_CHECKING:
    from haptics.evdev_device import EvdevConfig
    from haptics.sdl_device import SdlConfig
    from haptics.virtual_operator import VirtualOperatorConfig

__all__ = ["DEVICE_KINDS", "DeviceOptions", "open_device"]

#: the registered backends' names (:data:`haptics.backends.BACKENDS`)
DEVICE_KINDS = tuple(BACKENDS)


def open_device(
    kind: str,
    *,
    config: SdlConfig | EvdevConfig | VirtualOperatorConfig | DeviceOptions | None = None,
    clock: Callable[[], float] = time.monotonic,
    on_wait: Callable[[str], None] | None = None,
) -> HapticDevice:
    """Open the backend called ``kind`` (``"sdl"``, ``"evdev"``, ``"virtual"``: :data:`DEVICE_KINDS`).

    ``config`` is the backend's configuration (:class:`~haptics.sdl_device.SdlConfig`,
    :class:`~haptics.evdev_device.EvdevConfig` or
    :class:`~haptics.virtual_operator.VirtualOperatorConfig`), or backend-neutral
    :class:`~haptics.backends.DeviceOptions` (what the command line gives;
    its ``wait_s`` applies to every backend); None uses its defaults. Backends
    import their libraries only here, so a master that uses the virtual
    operator never needs SDL or evdev.

    ``on_wait`` gets one "waiting for ..." line when the device is not there
    yet and the options allow waiting (SDL waits for its hot-plug event, evdev
    looks again every 0.25 s); the virtual operator never waits.

    Raises
    ------
    UserError
        An unknown ``kind``, a missing library, no such device (after the wait).
    """
    return backend(kind).open(config, clock=clock, on_wait=on_wait)
