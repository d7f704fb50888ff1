"""ATI Nano-17 model (Fz): bias, drift, noise, quantisation, clipping, loss.

The random parts are *counter-based*: the noise of sample k is a pure
function of (seed, k), so a run is reproducible whatever the partition of
:func:`sim_plant.rig.rig_step` calls, and no random-generator state has to be
carried in the rig state.
"""

from __future__ import annotations

import math

from plant.interface import SensorFlag
from sim_plant.params import SensorParams
from sim_plant.random_streams import normal, uniform

_STREAM_NOISE = 1
_STREAM_DRIFT = 2
_STREAM_DROP = 3
_STREAM_BIAS = 4


def sensor_bias_n(sp: SensorParams, seed: int) -> float:
    """Residual offset after taring (N), fixed for a run."""
    return sp.bias_std_n * normal(seed, _STREAM_BIAS, 0)


def drift_increment_n(sp: SensorParams, seed: int, k: int) -> float:
    """Drift change between sample k−1 and k: a slow ramp plus a random walk (N)."""
    dt = 1.0 / sp.rate_hz
    return sp.drift_rate_n_per_s * dt + sp.drift_walk_n_per_sqrt_s * math.sqrt(dt) * normal(seed, _STREAM_DRIFT, k)


def dropped(sp: SensorParams, seed: int, k: int) -> bool:
    return sp.drop_probability > 0.0 and uniform(seed, _STREAM_DROP, k) < sp.drop_probability


def measure(sp: SensorParams, seed: int, k: int, true_force_n: float, bias_n: float, drift_n: float
            ) -> tuple[float, SensorFlag]:
    """The reading of sample k for a true Fz: noise, quantisation, clipping."""
    y = true_force_n + bias_n + drift_n
    if sp.noise_std_n > 0.0:
        y += sp.noise_std_n * normal(seed, _STREAM_NOISE, k)
    if sp.resolution_n > 0.0:
        y = round(y / sp.resolution_n) * sp.resolution_n
    if y >= sp.range_n:
        return sp.range_n, SensorFlag.SATURATED
    if y <= -sp.range_n:
        return -sp.range_n, SensorFlag.SATURATED
    return y, SensorFlag.NONE
