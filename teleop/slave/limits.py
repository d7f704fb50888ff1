"""Shaping of the velocity setpoint: bounds, soft limits and rate limits.

Every setpoint the slave sends passes through :func:`shape_velocity`, in this
order:

1. **bounds** ``[lower, upper]`` from the supervisor (clamp: ``upper = v_clamp``;
   HOLD: both 0 or only the relieving direction), the speed limit, and the
   soft-limit braking curves ``|v| ≤ sqrt(2·a_b·distance)`` with
   ``a_b = SOFT_LIMIT_BRAKE_FRACTION · max_decel`` so the axis can always stop
   before a soft limit;
2. **rate limits**: ``|v|`` may grow by at most ``max_accel·T`` per period and
   shrink by at most ``max_decel·T`` — a stop is never more abrupt than the
   drive is specified to follow, and never slower than the deceleration limit
   allows (the clamp and HOLD use the full ``max_decel``). The decrease uses
   the time actually elapsed since the previous setpoint (``elapsed_s``, at
   least one period): a real-time loop that ran late still stops within
   ``max_decel`` in *time*, not only per step.

The function is pure; the slave stores its result as the new setpoint.
"""

from __future__ import annotations

import math

from teleop.slave.config import LimitParams

__all__ = ["SOFT_LIMIT_BRAKE_FRACTION", "rate_limit", "shape_velocity", "velocity_bounds"]

#: share of the deceleration limit the soft-limit braking curve plans with (the
#: rest absorbs discretisation and the drive's lag)
SOFT_LIMIT_BRAKE_FRACTION = 0.5


def velocity_bounds(pos_m: float, upper_mps: float, lower_mps: float, limits: LimitParams) -> tuple[float, float]:
    """Combine supervisor bounds, the speed limit and the soft-limit braking curves."""
    brake = 2.0 * SOFT_LIMIT_BRAKE_FRACTION * limits.max_decel_mps2
    hi = min(upper_mps, limits.max_speed_mps, math.sqrt(brake * max(0.0, limits.pos_max_m - pos_m)))
    lo = max(lower_mps, -limits.max_speed_mps, -math.sqrt(brake * max(0.0, pos_m - limits.pos_min_m)))
    if lo > hi:  # contradictory bounds (outside a limit *and* told not to move back): stop
        return 0.0, 0.0
    return lo, hi


def rate_limit(target_mps: float, previous_mps: float, limits: LimitParams, period_s: float,
               elapsed_s: float | None = None) -> float:
    """Move from ``previous_mps`` toward ``target_mps`` within the acceleration/deceleration limits.

    ``elapsed_s``: time since the previous setpoint (None: one period); only
    the decrease uses it (never less than one period), so a late step stops
    as fast in time as an on-time one while a speed-up stays per period.
    """
    up = limits.max_accel_mps2 * period_s
    down = limits.max_decel_mps2 * (period_s if elapsed_s is None else max(period_s, elapsed_s))
    v = previous_mps
    if v > 0.0:
        hi = v + up
        lo = v - down if v - down >= 0.0 else max(v - down, -up)
    elif v < 0.0:
        lo = v - up
        hi = v + down if v + down <= 0.0 else min(v + down, up)
    else:
        lo, hi = -up, up
    return min(max(target_mps, lo), hi)


def shape_velocity(
    free_mps: float,
    previous_mps: float,
    pos_m: float,
    upper_mps: float,
    lower_mps: float,
    limits: LimitParams,
    period_s: float,
    elapsed_s: float | None = None,
) -> float:
    """The setpoint for this period: bounds first, then rate limits (see module doc)."""
    lo, hi = velocity_bounds(pos_m, upper_mps, lower_mps, limits)
    target = min(max(free_mps, lo), hi)
    return rate_limit(target, previous_mps, limits, period_s, elapsed_s)
