"""The admittance law that turns force into axis velocity.

Continuous form (python-control's ``updfcn``/``outfcn`` convention, states
``(x_a, v)``, inputs ``(F_cmd, F_load)``, output ``v``)::

    M_d·dv/dt = F_cmd − F_load − D_d·v − K_d·x_a,      dx_a/dt = v

``x_a`` is the commanded displacement since the tare, ``F_load = −(Fz − F_tare)``
the force the environment opposes to motion along +x (bone contact makes it
grow; see docs/stability.md for the sign argument).

Discrete form, as the slave runs it every control period ``T`` (the spring
force is held over the period, the damper-mass part is exact)::

    v_free[k] = α·v[k−1] + β·(F_cmd[k] − F_load[k] − K_d·x_a[k−1])
    v[k]      = shape(v_free[k])          # limits, clamp, rate limits (teleop.slave.limits)
    x_a[k]    = x_a[k−1] + T·v[k]
    α = exp(−D_d·T/M_d),  β = (1 − α)/D_d

Writing ``v[k]`` back into the state is the anti-windup: the admittance never
integrates beyond what the axis was told to do. The stability proof uses
exactly this recursion (:func:`discrete_matrices`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from teleop.slave.config import AdmittanceParams

if TYPE_CHECKING:
    import control

__all__ = [
    "Admittance",
    "admittance_outfcn",
    "admittance_tf",
    "admittance_updfcn",
    "discrete_coefficients",
]


def discrete_coefficients(params: AdmittanceParams, period_s: float) -> tuple[float, float]:
    """``(α, β)`` of the discrete law at control period ``period_s``."""
    alpha = math.exp(-params.damping_n_s_per_m * period_s / params.mass_kg)
    beta = (1.0 - alpha) / params.damping_n_s_per_m
    return alpha, beta


def admittance_updfcn(t: float, x: Any, u: Any, params: dict[str, float]) -> list[float]:
    """dx/dt for states ``(x_a, v)`` and inputs ``(F_cmd, F_load)``; ``params`` as in AdmittanceParams."""
    m = params["mass_kg"]
    d = params["damping_n_s_per_m"]
    k = params.get("stiffness_n_per_m", 0.0)
    x_a, v = x[0], x[1]
    return [v, (u[0] - u[1] - d * v - k * x_a) / m]


def admittance_outfcn(t: float, x: Any, u: Any, params: dict[str, float]) -> list[float]:
    """Output: the velocity setpoint ``v``."""
    return [x[1]]


def admittance_tf(params: AdmittanceParams) -> control.TransferFunction:
    """Y(s) = v / (F_cmd − F_load) = s / (M_d s² + D_d s + K_d)."""
    import control

    return control.tf([1.0, 0.0], [params.mass_kg, params.damping_n_s_per_m, params.stiffness_n_per_m])


class Admittance:
    """The discrete law with its two states; limits are applied by the caller."""

    __slots__ = ("params", "period_s", "alpha", "beta", "k", "v", "x_a")

    def __init__(self, params: AdmittanceParams, period_s: float) -> None:
        self.params = params
        self.period_s = period_s
        self.alpha, self.beta = discrete_coefficients(params, period_s)
        self.k = params.stiffness_n_per_m
        self.v = 0.0
        self.x_a = 0.0

    def reset(self, v: float = 0.0) -> None:
        """New tare: displacement zero, velocity ``v`` (the current setpoint, bumpless)."""
        self.v = v
        self.x_a = 0.0

    def free_velocity(self, force_n: float) -> float:
        """``v_free`` for the net input force ``F_cmd − F_load``."""
        return self.alpha * self.v + self.beta * (force_n - self.k * self.x_a)

    def neutral_velocity(self) -> float:
        """``v_free`` while the operator is neutral: the velocity decays (the spring is not applied)."""
        return self.alpha * self.v

    def commit(self, v: float) -> None:
        """Store the velocity actually commanded (after shaping) and integrate it."""
        self.v = v
        self.x_a += self.period_s * v
