"""Time-domain passivity observer and controller at the device port (pure).

After Hannaford & Ryu, "Time-domain passivity control of haptic interfaces",
IEEE Trans. Robotics and Automation 18(1), 2002. Everything behind the stick --
renderer, zenoh link with its delay, slave, tissue -- is one port that receives
the stick's motion and returns a force. It is passive if the energy flowing
*into* it never goes negative::

    E(n) = E(n-1) - F(n-1) * (x(n) - x(n-1))

``F(n-1)`` is the force the device actually displayed during the last period
(zero-order hold, + pushes the stick toward +x) and ``x`` the stick position, so
``-F dx`` is the work the stick did on the port. Using the measured displacement
instead of ``F v dT`` keeps the observer exact for a held force without a
velocity filter.

The controller: before displaying a new force ``F`` the observer predicts the
energy after the coming period, ``E + (-F) v dT`` with ``v`` the filtered stick
velocity. If that would go negative it adds the variable damping
``alpha = -E_pred / (v**2 dT)`` (capped at ``max_damping_n_s_m``) so that the
port dissipates exactly what it was about to generate. The damping only acts
while the stick moves, so a steady force is still displayed unchanged, and it
never reverses the displayed force (it can at most cancel it: zero force
transfers no energy), so the controller never pushes the hand in a direction
no environment force did.

The stored energy is capped (``energy_cap_j``): energy the operator put in long
ago must not license a large burst of active behaviour later. Capping only ever
under-counts, so passivity is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop.errors import ConfigError


@dataclass(frozen=True, slots=True)
class PassivityConfig:
    """Parameters of the passivity observer / controller.

    Parameters
    ----------
    enabled
        Run the controller (the observer always runs, for diagnostics).
    max_damping_n_s_m
        Largest damping the controller may add, N s/m (device limit).
    energy_cap_j
        Upper bound of the observer's stored energy, J.
    velocity_tau_s
        Time constant of the stick-velocity filter used by the controller, s.
    min_speed_mps
        Below this speed the controller does not act (``alpha`` would blow up
        on quantisation noise).
    """

    enabled: bool = True
    max_damping_n_s_m: float = 200.0
    energy_cap_j: float = 0.05
    velocity_tau_s: float = 0.003
    min_speed_mps: float = 1e-4

    def __post_init__(self) -> None:
        if not (self.max_damping_n_s_m > 0.0 and math.isfinite(self.max_damping_n_s_m)):
            raise ConfigError(f"max_damping_n_s_m must be > 0 N s/m, got {self.max_damping_n_s_m}")
        if not (0.0 <= self.energy_cap_j <= 10.0):
            raise ConfigError(f"energy_cap_j must be in [0, 10] J, got {self.energy_cap_j}")
        if not (0.0 < self.velocity_tau_s <= 0.1):
            raise ConfigError(f"velocity_tau_s must be in (0, 0.1] s, got {self.velocity_tau_s}")
        if not (0.0 < self.min_speed_mps <= 0.01):
            raise ConfigError(f"min_speed_mps must be in (0, 0.01] m/s, got {self.min_speed_mps}")


@dataclass(frozen=True, slots=True)
class PassivityState:
    """Observer state. ``energy_j`` is the energy that has flowed into the port."""

    energy_j: float = 0.0
    last_pos_m: float = math.nan
    last_force_n: float = 0.0
    vel_mps: float = 0.0
    dissipated_j: float = 0.0  #: total energy removed by the controller (diagnostic)


def observe(state: PassivityState, pos_m: float, dt_s: float, config: PassivityConfig) -> PassivityState:
    """Account for the last period's work and update the velocity estimate."""
    if math.isnan(state.last_pos_m) or dt_s <= 0.0:
        return PassivityState(state.energy_j, pos_m, state.last_force_n, 0.0, state.dissipated_j)
    dx = pos_m - state.last_pos_m
    energy = min(state.energy_j - state.last_force_n * dx, config.energy_cap_j)
    a = 1.0 - math.exp(-dt_s / config.velocity_tau_s)
    vel = state.vel_mps + a * (dx / dt_s - state.vel_mps)
    return PassivityState(energy, pos_m, state.last_force_n, vel, state.dissipated_j)


def control(
    state: PassivityState, force_n: float, dt_s: float, config: PassivityConfig
) -> tuple[float, float]:
    """``(damping_force_n, alpha_n_s_m)`` to add to ``force_n`` this period."""
    v = state.vel_mps
    if not config.enabled or dt_s <= 0.0 or abs(v) < config.min_speed_mps:
        return 0.0, 0.0
    predicted = state.energy_j - force_n * v * dt_s
    if predicted >= 0.0:
        return 0.0, 0.0
    alpha = min(-predicted / (v * v * dt_s), config.max_damping_n_s_m)
    damping = -alpha * v
    # Never reverse the displayed force: zero force already stops the energy
    # flow, and a reversed force would push the hand where no environment did.
    if abs(damping) > abs(force_n):
        damping = -force_n
        alpha = abs(force_n / v)
    return damping, alpha


def commit(state: PassivityState, displayed_force_n: float, damping_force_n: float, dt_s: float) -> PassivityState:
    """Remember the force actually displayed (after saturation) for the next period."""
    dissipated = state.dissipated_j + max(0.0, -damping_force_n * state.vel_mps * dt_s)
    return PassivityState(state.energy_j, state.last_pos_m, displayed_force_n, state.vel_mps, dissipated)
