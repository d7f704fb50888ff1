"""Stick deflection and buttons -> the operator's command (pure).

The mapping, for the normalised deflection ``d`` of the chosen axis (sign fixed
so that "push" is positive)::

    u = 0                                   if |d| <= deadband
    u = (|d| - deadband) / (1 - deadband)   otherwise (no step at the edge)
    shaped = (1 - expo) * u + expo * u**3   (expo 0: linear, 1: cubic)
    force_cmd_n = sign(d) * shaped * max_force_cmd_n     (only while deadman held)

``deadman`` is the enable button's state; released, the command is 0 N and the
slave holds. ``acknowledge`` is the acknowledge button, passed only while the
deadman is held and, by default, the stick is inside the deadband: releasing a
collision clamp while still pushing would drive the fragment straight back
into contact. ``reset`` is the reset button (:func:`map_reset`), passed only
while the deadman is *released*: it asks the slave to leave FAULT once the
fault's condition is gone (docs/safety.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from haptics.device import DeviceInput
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number


@dataclass(frozen=True, slots=True)
class CommandMapping:
    """How the device's axes and buttons become an operator command.

    Parameters
    ----------
    axis_index
        Which device axis is the reduction axis.
    axis_invert
        Flip the axis so that the operator's push reads positive (True for the
        Y axis of most joysticks, where forward is negative).
    deadband
        Fraction of full deflection that commands nothing, ``[0, 0.5)``.
    expo
        Cubic share of the curve, ``[0, 1]``: fine control near the centre.
    max_force_cmd_n
        Commanded force at full deflection, N.
    deadman_button, acknowledge_button
        Button indices of the enable (deadman) and acknowledge buttons.
    reset_button
        Button index of the FAULT reset request; None: no reset button (a
        FAULT then needs a restart of the slave).
    acknowledge_requires_neutral
        Pass ``acknowledge`` only while the stick is in the deadband.
    stick_half_travel_m
        Handle travel from centre to full deflection, m: turns the normalised
        axis into a position for velocity, energy and the virtual wall.
    """

    axis_index: int = 1
    axis_invert: bool = True
    deadband: float = 0.05
    expo: float = 0.3
    max_force_cmd_n: float = 20.0
    deadman_button: int = 0
    acknowledge_button: int = 1
    reset_button: int | None = 2
    acknowledge_requires_neutral: bool = True
    stick_half_travel_m: float = 0.03

    def __post_init__(self) -> None:
        check_number(self, "axis_index", "(index)", lo=0, integer=True)
        check_number(self, "deadband", "(fraction of full deflection)", lo=0.0, hi=0.5, hi_open=True)
        check_number(self, "expo", "(cubic share)", lo=0.0, hi=1.0)
        check_number(self, "max_force_cmd_n", "N", lo=0.0, lo_open=True, hi=200.0)
        check_number(self, "deadman_button", "(button index)", lo=0, integer=True)
        check_number(self, "acknowledge_button", "(button index)", lo=0, integer=True)
        if self.deadman_button == self.acknowledge_button:
            raise ConfigError(
                f"deadman_button and acknowledge_button must differ, both are {self.deadman_button}"
            )
        if self.reset_button is not None:
            check_number(self, "reset_button", "(button index, or None)", lo=0, integer=True)
            if self.reset_button in (self.deadman_button, self.acknowledge_button):
                raise ConfigError(
                    f"reset_button = {self.reset_button}: must differ from deadman_button "
                    f"({self.deadman_button}) and acknowledge_button ({self.acknowledge_button})"
                )
        check_number(self, "stick_half_travel_m", "m", lo=0.001, hi=0.5)


def deflection(device: DeviceInput, mapping: CommandMapping) -> float:
    """The reduction-axis deflection in ``[-1, 1]``, push positive (0 if absent)."""
    if not device.connected or mapping.axis_index >= len(device.axes):
        return 0.0
    d = device.axes[mapping.axis_index]
    if not math.isfinite(d):
        return 0.0
    d = max(-1.0, min(1.0, d))
    return -d if mapping.axis_invert else d


def button(device: DeviceInput, index: int) -> bool:
    return device.connected and index < len(device.buttons) and bool(device.buttons[index])


def shaped_command(d: float, mapping: CommandMapping) -> float:
    """Commanded force (N) for deflection ``d``, ignoring the deadman."""
    magnitude = abs(d)
    if magnitude <= mapping.deadband:
        return 0.0
    u = min(1.0, (magnitude - mapping.deadband) / (1.0 - mapping.deadband))
    shaped = (1.0 - mapping.expo) * u + mapping.expo * u**3
    return math.copysign(shaped * mapping.max_force_cmd_n, d)


def map_command(device: DeviceInput, mapping: CommandMapping) -> tuple[float, bool, bool]:
    """``(force_cmd_n, deadman, acknowledge)`` for one device reading."""
    deadman = button(device, mapping.deadman_button)
    d = deflection(device, mapping)
    force_cmd_n = shaped_command(d, mapping) if deadman else 0.0
    ack = deadman and button(device, mapping.acknowledge_button)
    if ack and mapping.acknowledge_requires_neutral and abs(d) > mapping.deadband:
        ack = False
    return force_cmd_n, deadman, ack


def map_reset(device: DeviceInput, mapping: CommandMapping) -> bool:
    """The FAULT reset request: the reset button, only while the deadman is released."""
    if mapping.reset_button is None:
        return False
    return button(device, mapping.reset_button) and not button(device, mapping.deadman_button)
