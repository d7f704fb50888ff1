"""Time-domain passivity observer and controller at the device port (pure).

After Hannaford & Ryu, "Time-domain passivity control of haptic interfaces",
IEEE Trans. Robotics and Automation 18(1), 2002. Everything behind the stick --
renderer, zenoh link with its delay, slave, tissue -- is one port that receives
the stick's motion and returns a force. It is passive if the energy flowing
*into* it never goes negative.

Observer::

    E(n) = E(n-1) - F(n-1) * (x(n) - x(n-1))

``F(n-1)`` is the force the device actually displayed during the last period
(zero-order hold, + pushes the stick toward +x) and ``x`` the stick position, so
``-F dx`` is the work the stick did on the port. Using the measured displacement
instead of ``F v dT`` keeps the observer exact for a held force.

Controller: before displaying ``F`` the observer predicts the port's output in
the coming period, ``F v dT`` (``v``: filtered stick velocity). If that exceeds
the stored energy ``E``, the force is scaled by the largest gain that keeps the
prediction non-negative, ``g = E / (F v dT)``. This is Hannaford & Ryu's variable
damping ``alpha = (1 - g) F / v`` (>= 0, acting against the motion), written as a
gain so that it

- can at most cancel the force, never reverse it (zero force transfers no
  energy; a reversed one would push the hand where no environment did);
- comes back gradually: ``g`` may rise by at most ``dT / recovery_s`` per period,
  while it may fall at once. A gain that snapped back every period would chop
  the force into a buzz in the very band the cues use. When the requested force
  changes sign (free motion meets a contact), it is a new force and starts at
  full gain, so the onset of contact is felt crisply.

The damping acts only while the stick moves (``|v| >= min_speed_mps``), so a
steady force is displayed unchanged. The stored energy is capped
(``energy_cap_j``): energy put in long ago must not license a burst of active
behaviour later; capping only under-counts, so passivity is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop.core.validation import check_number


@dataclass(frozen=True, slots=True)
class PassivityConfig:
    """Parameters of the passivity observer / controller.

    Parameters
    ----------
    enabled
        Run the controller (the observer always runs, for diagnostics).
    recovery_s
        Time for the force gain to recover from 0 to 1 once passivity allows, s.
    energy_cap_j
        Upper bound of the observer's stored energy, J.
    velocity_tau_s
        Time constant of the stick-velocity filter used by the controller, s.
    min_speed_mps
        Below this speed the controller does not act (quantisation noise).
    """

    enabled: bool = True
    recovery_s: float = 0.05
    energy_cap_j: float = 0.05
    velocity_tau_s: float = 0.003
    min_speed_mps: float = 1e-4

    def __post_init__(self) -> None:
        check_number(self, "recovery_s", "s", lo=0.0, lo_open=True, hi=5.0)
        check_number(self, "energy_cap_j", "J", lo=0.0, hi=10.0)
        check_number(self, "velocity_tau_s", "s", lo=0.0, lo_open=True, hi=0.1)
        check_number(self, "min_speed_mps", "m/s", lo=0.0, lo_open=True, hi=0.01)


@dataclass(frozen=True, slots=True)
class PassivityState:
    """Observer/controller state. ``energy_j`` is the energy that has flowed into the port."""

    energy_j: float = 0.0
    last_pos_m: float = math.nan
    last_force_n: float = 0.0
    vel_mps: float = 0.0
    gain: float = 1.0  #: the controller's force gain in [0, 1]
    last_request_n: float = 0.0  #: the force requested last period (before the gain)
    dissipated_j: float = 0.0  #: total energy removed by the controller (diagnostic)


def observe(state: PassivityState, pos_m: float, dt_s: float, config: PassivityConfig) -> PassivityState:
    """Account for the last period's work and update the velocity estimate."""
    if math.isnan(state.last_pos_m) or dt_s <= 0.0:
        return PassivityState(state.energy_j, pos_m, state.last_force_n, 0.0, state.gain, state.last_request_n,
                              state.dissipated_j)
    dx = pos_m - state.last_pos_m
    energy = min(state.energy_j - state.last_force_n * dx, config.energy_cap_j)
    a = 1.0 - math.exp(-dt_s / config.velocity_tau_s)
    vel = state.vel_mps + a * (dx / dt_s - state.vel_mps)
    return PassivityState(energy, pos_m, state.last_force_n, vel, state.gain, state.last_request_n, state.dissipated_j)


def control(state: PassivityState, force_n: float, dt_s: float, config: PassivityConfig) -> tuple[float, float]:
    """``(damping_force_n, gain)``: add the first to ``force_n``; keep the second in the state."""
    if not config.enabled or dt_s <= 0.0:
        return 0.0, 1.0
    v = state.vel_mps
    output = force_n * v * dt_s  # energy the port is about to give the hand
    needed = 1.0
    if abs(v) >= config.min_speed_mps and output > 0.0:
        needed = min(1.0, max(0.0, state.energy_j / output))
    base = 1.0 if force_n * state.last_request_n < 0.0 else state.gain
    gain = min(needed, base + dt_s / config.recovery_s)
    return (gain - 1.0) * force_n, gain


def commit(
    state: PassivityState, requested_n: float, displayed_n: float, gain: float, dt_s: float
) -> PassivityState:
    """Remember what was requested, what was displayed (after saturation) and the gain."""
    damping = displayed_n - requested_n
    dissipated = state.dissipated_j + max(0.0, -damping * state.vel_mps * dt_s)
    return PassivityState(state.energy_j, state.last_pos_m, displayed_n, state.vel_mps, gain, requested_n, dissipated)
