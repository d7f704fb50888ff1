"""The linear axis and its drive: command checks, trajectory generator, servo law.

What a real servo drive does, reduced to pure functions stepped by
:mod:`sim_plant.rig` at the drive's servo rate:

- **Command check** (:func:`check_command`): a setpoint or limit outside the
  drive's own limits is refused, never clipped into something else.
- **Trajectory generator** (:func:`velocity_profile_step`,
  :func:`position_profile_step`, :func:`stop_profile_step`): the setpoint is
  reached with the velocity ramped at the acceleration limit; position moves
  are trapezoidal; a stop (command timeout, following error, travel limit)
  ramps down at the deceleration limit and then holds the position.
- **Servo law** (:func:`servo_force`): PID on the encoder position with
  velocity feed-forward through the derivative term and acceleration
  feed-forward (nominal mass × reference acceleration), force limited with
  conditional anti-windup.

The carriage mechanics are in :func:`updfcn` (python-control convention) for
``control.nlsys``; the lockstep simulator integrates the same equation with
Karnopp stick-slip friction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.interface import AxisCommand, AxisMode
from sim_plant.params import AxisParams

# module constants: on Python 3.11 each enum member read (``AxisMode.VELOCITY``) goes through
# EnumType's __getattr__ hook, and every command of every period is checked (issue 14)
_DISABLED, _POSITION, _VELOCITY = AxisMode.DISABLED, AxisMode.POSITION, AxisMode.VELOCITY


def check_command(cmd: AxisCommand, ap: AxisParams) -> str | None:
    """Why the drive refuses ``cmd``, or None when it accepts it."""
    mode = cmd.mode
    if type(mode) is not AxisMode:  # checked once per command: the common case skips the enum call
        try:
            mode = AxisMode(mode)
        except ValueError:
            return f"mode {cmd.mode!r} unknown"
    if mode == _DISABLED:
        return None
    sp, vl, fl = cmd.setpoint, cmd.vel_limit_mps, cmd.force_limit_n
    if not (isinstance(sp, (int, float)) and math.isfinite(sp) and isinstance(vl, (int, float)) and math.isfinite(vl)
            and isinstance(fl, (int, float)) and math.isfinite(fl)):
        return "non-finite setpoint or limit"
    if not 0.0 < cmd.vel_limit_mps <= ap.max_vel_mps:
        return f"vel_limit_mps {cmd.vel_limit_mps:g} m/s outside (0, {ap.max_vel_mps:g}]"
    if not 0.0 < cmd.force_limit_n <= ap.motor_force_limit_n:
        return f"force_limit_n {cmd.force_limit_n:g} N outside (0, {ap.motor_force_limit_n:g}]"
    if mode == _VELOCITY and abs(cmd.setpoint) > ap.max_vel_mps:
        return f"velocity setpoint {cmd.setpoint:g} m/s beyond ±{ap.max_vel_mps:g}"
    if mode == _POSITION and not ap.travel_min_m <= cmd.setpoint <= ap.travel_max_m:
        return f"position setpoint {cmd.setpoint:g} m outside travel [{ap.travel_min_m:g}, {ap.travel_max_m:g}]"
    return None


def _ramp(v: float, target: float, dv: float) -> float:
    if v < target:
        return min(v + dv, target)
    return max(v - dv, target)


def velocity_profile_step(x_ref: float, v_ref: float, target_v: float, ap: AxisParams, period: float
                          ) -> tuple[float, float, bool]:
    """Ramp toward ``target_v``; brake before the travel limits. Returns (x_ref, v_ref, at_limit)."""
    at_limit = False
    dec = ap.decel_limit_mps2
    if v_ref > 0.0 and x_ref + v_ref * v_ref / (2.0 * dec) + v_ref * period >= ap.travel_max_m:
        target_v = min(target_v, 0.0)
        at_limit = True
    elif v_ref < 0.0 and x_ref - v_ref * v_ref / (2.0 * dec) + v_ref * period <= ap.travel_min_m:
        target_v = max(target_v, 0.0)
        at_limit = True
    if x_ref >= ap.travel_max_m and target_v > 0.0:
        target_v, at_limit = 0.0, True
    if x_ref <= ap.travel_min_m and target_v < 0.0:
        target_v, at_limit = 0.0, True
    a = dec if at_limit else ap.accel_limit_mps2
    v_new = _ramp(v_ref, target_v, a * period)
    if math.isinf(a):  # ideal generator: the velocity steps at the start of the tick
        x_new = x_ref + v_new * period
    else:
        x_new = x_ref + 0.5 * (v_ref + v_new) * period
    x_new = min(max(x_new, ap.travel_min_m), ap.travel_max_m)
    return x_new, v_new, at_limit


def position_profile_step(x_ref: float, v_ref: float, target_x: float, vel_limit: float, ap: AxisParams,
                          period: float) -> tuple[float, float]:
    """One tick of a trapezoidal move toward ``target_x`` (velocity ≤ ``vel_limit``)."""
    a = ap.accel_limit_mps2
    d = target_x - x_ref
    if abs(d) <= abs(v_ref) * period * 0.5 + 1e-12 and abs(v_ref) <= 2.0 * a * period + 1e-12:
        return target_x, 0.0
    if math.isinf(a):
        v_des = math.copysign(min(vel_limit, abs(d) / period), d)
    else:
        # braking distance from the *next* velocity, so the ramp never overshoots
        v_des = math.copysign(max(0.0, min(vel_limit, math.sqrt(2.0 * a * abs(d)) - a * period * 0.5)), d)
    v_new = v_des if math.isinf(a) else _ramp(v_ref, v_des, a * period)
    x_new = x_ref + 0.5 * (v_ref + v_new) * period
    if (target_x - x_new) * d <= 0.0:  # would pass the target within this tick
        return target_x, 0.0
    return x_new, v_new


def stop_profile_step(x_ref: float, v_ref: float, ap: AxisParams, period: float) -> tuple[float, float]:
    """Decelerate at the drive's decel limit, then hold."""
    v_new = _ramp(v_ref, 0.0, ap.decel_limit_mps2 * period)
    return x_ref + 0.5 * (v_ref + v_new) * period, v_new


def servo_force(x_ref: float, v_ref: float, x_meas: float, v_est: float, integ: float,
                gains: tuple[float, float, float], force_limit: float, period: float, ff_force: float = 0.0
                ) -> tuple[float, float, bool]:
    """PID force plus acceleration feed-forward ``ff_force`` (N), with saturation.

    Returns (force N, new integral m·s, saturated).
    """
    kp, kd, ki = gains
    e = x_ref - x_meas
    f = kp * e + kd * (v_ref - v_est) + ki * integ + ff_force
    if f > force_limit:
        return force_limit, integ, True
    if f < -force_limit:
        return -force_limit, integ, True
    return f, integ + e * period, False


# python-control convention ---------------------------------------------------


def updfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    """Carriage mechanics: ``x = [pos_m, vel_mps]``, ``u = [motor_force_n, external_force_n]``.

    Coulomb friction is smoothed over ``params['v_smooth']`` (m/s) so ODE
    solvers can integrate it; the lockstep simulator uses exact stick-slip.
    """
    pos, vel = float(x[0]), float(x[1])
    fm, fe = float(u[0]), float(u[1])
    fr = params["coulomb"] * math.tanh(vel / params["v_smooth"]) + params["viscous"] * vel
    return np.array([vel, (fm + fe - fr) / params["mass"]])


def outfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    return np.array([float(x[0]), float(x[1])])


def as_params(ap: AxisParams, v_smooth_mps: float = 1e-4) -> dict[str, Any]:
    return {"mass": ap.mass_kg, "coulomb": ap.coulomb_n, "viscous": ap.viscous_n_s_per_m, "v_smooth": v_smooth_mps}
