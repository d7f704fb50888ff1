"""Helpers shared by the sim_plant tests."""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest

from plant.interface import AxisCommand, AxisMode
from sim_plant.params import AxisParams, ContactParams, RigParams, SensorParams, TissueParams

_seq = itertools.count(1)


def vel_cmd(t: float, v: float, vel_limit: float = 0.04, force_limit: float = 100.0) -> AxisCommand:
    return AxisCommand(t, AxisMode.VELOCITY, v, vel_limit, force_limit, next(_seq))


def pos_cmd(t: float, x: float, vel_limit: float = 0.005, force_limit: float = 100.0) -> AxisCommand:
    return AxisCommand(t, AxisMode.POSITION, x, vel_limit, force_limit, next(_seq))


def ideal_params(n_strips: int = 1, gap_m: float = 0.002, sensor_rate_hz: float = 100.0) -> RigParams:
    """Kinematic axis, noise-free sensor, identical strips: the paper's idealised bench."""
    return RigParams(
        tissue=TissueParams(n_strips=n_strips, variability_cv=0.0),
        contact=ContactParams(contact_pos_m=gap_m, k_elastic_n_per_m=5.0e4, k_kelvin_n_per_m=5.0e4,
                              eta_n_s_per_m=2.0e3),
        axis=AxisParams(kinematic=True, accel_limit_mps2=float("inf"), encoder_resolution_m=0.0),
        sensor=replace(SensorParams(range_n=1e6), rate_hz=sensor_rate_hz).ideal(),
    )


@pytest.fixture
def ideal() -> RigParams:
    return ideal_params()
