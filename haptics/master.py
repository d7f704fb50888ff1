"""The master's haptic side in one object: read the device, render, display.

The master node calls :meth:`MasterHaptics.step` once per render period (1 kHz)
with whatever arrived from the slave since the previous call, publishes the
returned ``output.command`` and keeps the output for its logs. Everything
stateful lives in the pure :func:`haptics.renderer.step`; this class only joins
it to a :class:`~haptics.device.HapticDevice`.
"""

from __future__ import annotations

from haptics.device import ConsoleWatcher, DeviceCapabilities, DeviceInput, HapticDevice
from haptics.output import DeviceWriter
from haptics.renderer import Renderer, RendererConfig, RenderOutput
from teleop.core.errors import UserError
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyStatus


class MasterHaptics:
    """Device + renderer + device writer.

    Parameters
    ----------
    device
        An open device (:func:`haptics.open.open_device`).
    config
        Renderer configuration; None takes the defaults with the device's max force.
    """

    def __init__(self, device: HapticDevice, config: RendererConfig | None = None) -> None:
        self.device = device
        self.capabilities: DeviceCapabilities = device.capabilities()
        self.renderer = Renderer(config or RendererConfig.for_device(self.capabilities))
        self.writer = DeviceWriter(device)
        self.last_input: DeviceInput | None = None  #: the device's reading of the last step
        _check_mapping(self.capabilities, self.renderer.config)

    def step(
        self,
        t_s: float,
        feedback: Feedback | None = None,
        collision: CollisionEvent | None = None,
        status: SafetyStatus | None = None,
    ) -> RenderOutput:
        """One render period at master time ``t_s``.

        ``feedback`` is the newest :class:`Feedback` received since the last
        call (older ones are superseded), ``collision`` any
        :class:`CollisionEvent` received since then, ``status`` the newest
        :class:`SafetyStatus`. The cue for a collision is commanded to the
        device within this call.
        """
        if status is not None and isinstance(self.device, ConsoleWatcher):
            self.device.see_status(status)
        reading = self.last_input = self.device.read()
        output = self.renderer.step(reading, t_s, feedback=feedback, collision=collision, status=status)
        self.writer.write(output)
        return output

    def close(self) -> None:
        """Zero the force, stop the cue and close the device."""
        try:
            self.writer.release()
        finally:
            self.device.close()


def reset_available(caps: DeviceCapabilities, config: RendererConfig) -> bool:
    """Whether the device has the mapping's reset button (a device still unplugged reports 0: assume so)."""
    b = config.mapping.reset_button
    return b is not None and (not caps.n_buttons or b < caps.n_buttons)


def _check_mapping(caps: DeviceCapabilities, config: RendererConfig) -> None:
    """Refuse a mapping the device cannot satisfy (a device still unplugged reports 0 and is let through)."""
    m = config.mapping
    if caps.n_axes and m.axis_index >= caps.n_axes:
        raise UserError(
            f"device '{caps.name}' has {caps.n_axes} axis/axes; the mapping's axis_index={m.axis_index} needs "
            f"{m.axis_index + 1}"
        )
    # the reset button is optional: without it a FAULT needs a restart of the slave (the node says so)
    needed = max(m.deadman_button, m.acknowledge_button)
    if caps.n_buttons and needed >= caps.n_buttons:
        raise UserError(
            f"device '{caps.name}' has {caps.n_buttons} button(s); deadman_button={m.deadman_button} and "
            f"acknowledge_button={m.acknowledge_button} need {needed + 1}"
        )
