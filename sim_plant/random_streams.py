"""Counter-based random numbers: the value of draw k is a pure function of (seed, stream, k).

A run of the simulated rig is reproducible whatever the partition of its step
calls, and no random-generator state is carried in the rig state. Each noise
source draws from its own ``stream`` number (:mod:`sim_plant.sensor`,
:mod:`sim_plant.disturbances`).
"""

from __future__ import annotations

import math

_MASK = (1 << 64) - 1


def _splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def uniform(seed: int, stream: int, k: int) -> float:
    """A uniform number in (0, 1) determined by (seed, stream, k)."""
    z = _splitmix64(_splitmix64(_splitmix64(seed & _MASK) ^ stream) ^ (k & _MASK))
    return ((z >> 11) + 0.5) * (1.0 / 9007199254740992.0)


def normal(seed: int, stream: int, k: int) -> float:
    """A standard normal number determined by (seed, stream, k) (Box–Muller)."""
    u1 = uniform(seed, stream, 2 * k)
    u2 = uniform(seed, stream, 2 * k + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
