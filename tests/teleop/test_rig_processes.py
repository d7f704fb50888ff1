"""The three-process runner's specification (the runs themselves: test_demo.py, test_train.py)."""

from __future__ import annotations

import pytest

from teleop.core.errors import ConfigError
from teleop.rig_processes import RigSessionSpec


def test_spec_names_the_field_and_unit() -> None:
    with pytest.raises(ConfigError, match="RigSessionSpec.duration_s.*s"):
        RigSessionSpec(duration_s=0.0)
    with pytest.raises(ConfigError, match="RigSessionSpec.gap_mm"):
        RigSessionSpec(duration_s=5.0, gap_mm=float("nan"))
    with pytest.raises(ConfigError, match="RigSessionSpec.device"):
        RigSessionSpec(duration_s=5.0, device="mouse")


def test_spec_argv_are_string_tuples() -> None:
    spec = RigSessionSpec(duration_s=5.0, rig_argv=["--scenario", "paper-4.5"], plant_argv=("--record", 1))
    assert spec.rig_argv == ("--scenario", "paper-4.5") and spec.plant_argv == ("--record", "1")
