"""Stick deflection and buttons -> OperatorCommand fields."""

from __future__ import annotations

import pytest

from haptics.device import DeviceInput
from haptics.mapping import CommandMapping, map_command, shaped_command
from teleop.core.errors import ConfigError

M = CommandMapping(axis_index=1, axis_invert=True, deadband=0.1, expo=0.0, max_force_cmd_n=20.0)


def reading(axis: float, deadman: bool = True, ack: bool = False, connected: bool = True) -> DeviceInput:
    return DeviceInput(0.0, (0.0, axis), (deadman, ack), connected)


def test_forward_push_on_inverted_y_commands_positive_force() -> None:
    force, deadman, ack = map_command(reading(-1.0), M)
    assert (force, deadman, ack) == (20.0, True, False)
    assert map_command(reading(0.55), M)[0] == pytest.approx(-10.0)  # (0.55-0.1)/0.9 = 0.5


def test_deadband_and_no_step_at_its_edge() -> None:
    assert map_command(reading(-0.1), M)[0] == 0.0
    assert map_command(reading(-0.1001), M)[0] == pytest.approx(20.0 * 0.0001 / 0.9, rel=1e-6)


def test_expo_curve_is_monotonic_and_hits_full_scale() -> None:
    m = CommandMapping(deadband=0.05, expo=0.7, max_force_cmd_n=15.0)
    values = [shaped_command(d / 100.0, m) for d in range(0, 101)]
    assert all(b >= a for a, b in zip(values, values[1:], strict=False))
    assert values[-1] == pytest.approx(15.0)
    assert shaped_command(0.5, m) < 0.5 * 15.0  # finer control near centre than linear


def test_deadman_released_commands_nothing() -> None:
    assert map_command(reading(-1.0, deadman=False, ack=True), M) == (0.0, False, False)


def test_acknowledge_only_with_deadman_and_neutral_stick() -> None:
    assert map_command(reading(0.0, ack=True), M)[2] is True
    assert map_command(reading(-0.5, ack=True), M)[2] is False  # still pushing: refused
    relaxed = CommandMapping(axis_index=1, axis_invert=True, acknowledge_requires_neutral=False)
    assert map_command(reading(-0.5, ack=True), relaxed)[2] is True


def test_unplugged_or_missing_axis_is_neutral_and_released() -> None:
    assert map_command(reading(-1.0, connected=False), M) == (0.0, False, False)
    assert map_command(DeviceInput(0.0, (0.3,), (True,)), M) == (0.0, True, False)
    assert map_command(DeviceInput(0.0, (0.0, float("nan")), (True, False)), M)[0] == 0.0


@pytest.mark.parametrize(
    ("field", "value"),
    [("deadband", 0.6), ("expo", 1.5), ("max_force_cmd_n", 0.0), ("stick_half_travel_m", 0.0), ("acknowledge_button", 0)],
)
def test_bad_mapping_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field.split("_button")[0]):
        CommandMapping(**{field: value})
