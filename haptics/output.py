"""Renderer output -> device calls.

:func:`render_to_device` sends the constant force every render step (backends
skip a USB transfer when the quantised level has not changed) and starts, updates
or stops the periodic effect only when the wanted vibration changes, so a
steady cue costs nothing per step.
"""

from __future__ import annotations

from dataclasses import dataclass

from haptics.device import HapticDevice, PeriodicEffect
from haptics.renderer import RenderOutput


@dataclass(frozen=True, slots=True)
class AppliedEffects:
    """What the device is currently displaying (as far as we told it)."""

    effect: PeriodicEffect | None = None


def render_to_device(device: HapticDevice, output: RenderOutput, applied: AppliedEffects) -> AppliedEffects:
    """Display ``output`` on ``device``; returns the new :class:`AppliedEffects`."""
    device.command_force(output.force_n)
    if output.effect != applied.effect:
        if output.effect is None:
            device.stop_effect()
        else:
            device.play_effect(output.effect)
    return AppliedEffects(effect=output.effect)


class DeviceWriter:
    """Stateful wrapper: ``writer.write(output)`` every render step."""

    def __init__(self, device: HapticDevice) -> None:
        self.device = device
        self.applied = AppliedEffects()

    def write(self, output: RenderOutput) -> None:
        self.applied = render_to_device(self.device, output, self.applied)

    def release(self) -> None:
        """Zero the force and stop the effect (before closing, or on shutdown)."""
        self.device.command_force(0.0)
        if self.applied.effect is not None:
            self.device.stop_effect()
        self.applied = AppliedEffects()
