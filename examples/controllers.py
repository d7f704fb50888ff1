"""Example control laws for ``--controller examples/controllers.py:NAME`` (docs/tutorial_control.md).

Each ``NAME(period_s)`` returns a discrete-time SISO ``control.StateSpace``
(``dt = period_s``) from the force error ``F_cmd − F_load`` (N) to the
velocity setpoint (m/s). The slave runs it in place of the built-in
admittance; every safety stage after it is unchanged, and it must pass the
stability proof (``fracture-teleop stability --controller …``) first.
"""

from __future__ import annotations

import math

import control

#: the built-in admittance's defaults (teleop.slave.config.AdmittanceParams)
MASS_KG = 3.0
DAMPING_N_S_PER_M = 2000.0


def admittance(period_s: float, mass_kg: float = MASS_KG, damping_n_s_per_m: float = DAMPING_N_S_PER_M
               ) -> control.StateSpace:
    """The mass-damper admittance, discretised exactly (ZOH), written as the slave runs it.

    ``α = e^(−D·T/M)``, ``β = (1 − α)/D``; ``x[k+1] = α x + β u``,
    ``y = α x + β u`` (the output is this period's new velocity).
    """
    alpha = math.exp(-damping_n_s_per_m * period_s / mass_kg)
    beta = (1.0 - alpha) / damping_n_s_per_m
    return control.ss([[alpha]], [[beta]], [[alpha]], [[beta]], period_s)


def builtin_equivalent(period_s: float) -> control.StateSpace:
    """Identical to the built-in admittance with the default M_d, D_d: same results to the last digit."""
    return admittance(period_s)


def underdamped(period_s: float) -> control.StateSpace:
    """Far too little damping (D = 200 N·s/m, a tenth of the default): the proof refuses it."""
    return admittance(period_s, damping_n_s_per_m=200.0)


def delayed_damper(period_s: float) -> control.StateSpace:
    """A law without direct feed-through (D = 0): the admittance's output one period later.

    Conditioned against windup by the deadbeat observer (docs/stability.md).
    """
    alpha = math.exp(-DAMPING_N_S_PER_M * period_s / MASS_KG)
    beta = (1.0 - alpha) / DAMPING_N_S_PER_M
    return control.ss([[alpha]], [[beta]], [[1.0]], [[0.0]], period_s)


def dual_damping(period_s: float, steady_n_s_per_m: float = DAMPING_N_S_PER_M,
                 contact_n_s_per_m: float = 4000.0, blend_s: float = 0.1) -> control.StateSpace:
    """Your own law, an example: the operator's steady feel of 2000 N·s/m, twice the damping at contact rates.

    Two branches in parallel, each written like the built-in recursion (the
    output is the branch's new value, so D ≠ 0 and the Hanus conditioning
    applies): a mass-damper with the *contact* damping, and a first-order
    lag (time constant ``blend_s``) that adds the rest of the steady-state
    admittance. Each branch is passive, so the sum is; at the contact
    crossover (tens of Hz) the loop gain is about halved — more gain margin
    than the built-in law, for the same feel in steady motion.
    """
    a1 = math.exp(-contact_n_s_per_m * period_s / MASS_KG)
    b1 = (1.0 - a1) / contact_n_s_per_m
    a2 = math.exp(-period_s / blend_s)
    b2 = (1.0 - a2) * (1.0 / steady_n_s_per_m - 1.0 / contact_n_s_per_m)
    return control.ss([[a1, 0.0], [0.0, a2]], [[b1], [b2]], [[a1, a2]], [[b1 + b2]], period_s)
