"""The shared numeric field check of configuration dataclasses."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from teleop.core.errors import ConfigError, UserError
from teleop.core.validation import check_number


@dataclass(frozen=True, slots=True)
class Probe:
    """A frozen, slotted dataclass like the project's configurations."""

    speed_mps: Any = 0.001


def check(value: Any, **bounds: Any) -> Probe:
    probe = Probe(value)
    check_number(probe, "speed_mps", "m/s", **bounds)
    return probe


@pytest.mark.parametrize("value", [True, False, np.bool_(True), "0.1", None, [0.1], 1j])
def test_non_numbers_and_bools_are_refused(value) -> None:
    with pytest.raises(ConfigError, match=r"^Probe\.speed_mps = .* m/s: must be a number$"):
        check(value)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, np.float64("nan")])
def test_nan_and_inf_refused_by_default(value) -> None:
    with pytest.raises(ConfigError, match="must be a finite number"):
        check(value)


def test_allow_inf_accepts_inf_but_never_nan() -> None:
    assert check(math.inf, lo=0.0, lo_open=True, allow_inf=True).speed_mps == math.inf
    with pytest.raises(ConfigError, match="must not be NaN"):
        check(math.nan, allow_inf=True)
    with pytest.raises(ConfigError, match="must be >= 0"):  # bounds still apply to inf
        check(-math.inf, lo=0.0, allow_inf=True)


@pytest.mark.parametrize(
    "value, bounds, ok",
    [
        (0.0, {"lo": 0.0}, True),
        (0.0, {"lo": 0.0, "lo_open": True}, False),
        (-1e-12, {"lo": 0.0}, False),
        (1e-12, {"lo": 0.0, "lo_open": True}, True),
        (1.0, {"hi": 1.0}, True),
        (1.0, {"hi": 1.0, "hi_open": True}, False),
        (1.0 + 1e-12, {"hi": 1.0}, False),
        (0.999, {"hi": 1.0, "hi_open": True}, True),
        (-5.0, {}, True),
    ],
)
def test_open_and_closed_bounds(value, bounds, ok) -> None:
    if ok:
        assert check(value, **bounds).speed_mps == value
    else:
        with pytest.raises(ConfigError):
            check(value, **bounds)


def test_message_names_field_value_unit_and_bound() -> None:
    with pytest.raises(ConfigError) as err:
        check(0.0, lo=0.0, lo_open=True, hi=0.002)
    assert str(err.value) == "Probe.speed_mps = 0 m/s: must be > 0 (range (0, 0.002] m/s)"
    with pytest.raises(ConfigError) as err:
        check(0.0025, hi=0.002, hi_open=True)
    assert str(err.value) == "Probe.speed_mps = 0.0025 m/s: must be < 0.002"
    assert "\n" not in str(err.value)
    # a ConfigError is a UserError (one line, exit 2) and a ValueError
    assert isinstance(err.value, UserError) and isinstance(err.value, ValueError)


def test_values_are_shown_exactly() -> None:
    # a value just past a bound must not print as the bound itself
    with pytest.raises(ConfigError, match=r"= 0\.0020000001 m/s: must be <= 0\.002"):
        check(0.0020000001, hi=0.002)


def test_float_coercion_is_stored_on_the_frozen_instance() -> None:
    probe = check(3)
    assert probe.speed_mps == 3.0 and type(probe.speed_mps) is float
    probe = check(np.float32(0.5))
    assert type(probe.speed_mps) is float
    assert check_number(Probe(2), "speed_mps", "m/s") == 2.0


def test_integer_coercion() -> None:
    probe = Probe(np.int64(7))
    assert check_number(probe, "speed_mps", "samples", lo=2, integer=True) == 7
    assert type(probe.speed_mps) is int
    for bad in (5.0, 2.5, True, "5"):
        with pytest.raises(ConfigError, match=r"samples: must be an integer$"):
            check_number(Probe(bad), "speed_mps", "samples", integer=True)
    with pytest.raises(ConfigError, match=r"^Probe\.speed_mps = 1 samples: must be >= 2$"):
        check_number(Probe(1), "speed_mps", "samples", lo=2, integer=True)


def test_empty_unit_leaves_no_double_space() -> None:
    with pytest.raises(ConfigError) as err:
        check_number(Probe(-1), "speed_mps", "", lo=0)
    assert str(err.value) == "Probe.speed_mps = -1: must be >= 0"
