"""Soft tissue: n three-element viscoelastic strips in parallel (paper Eq. 1).

Each strip is a spring ``ks`` in series with a Kelvin element (spring ``kk``
parallel to a dashpot ``eta``). With the Kelvin elongation ``s`` as state and
the strip elongation ``e`` as input::

    ds/dt = (ks·(e − s) − kk·s) / eta          F = ks·(e − s)

which is Eq. 1 after eliminating the intermediate node (with ks = kk = K_t,
L = −Δe). A strip is slack and carries no force when ``e < s``; the model is
linear while every strip is taut (all of the paper's protocol).

The elongation of strip i is ``e_i = e_offset_i − pos`` (pulling the distal
fragment away, −x, stretches the tissue). The rig (``sim_plant.rig``) advances the
state with :func:`step_coefficients`, *exactly* for an elongation that varies linearly
over the step (first-order hold), so a constant-speed motion reproduces Eq. 2 to rounding error.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_plant.params import TissueParams


@dataclass(frozen=True, slots=True)
class TissueSpecimen:
    """The strips realised from :class:`TissueParams` and a seed (per-strip constants)."""

    k_series: tuple[float, ...]  #: N/m
    k_kelvin: tuple[float, ...]  #: N/m
    eta: tuple[float, ...]  #: N·s/m
    e_offset: tuple[float, ...]  #: elongation at pos = start (m)
    s0: tuple[float, ...]  #: Kelvin elongation at equilibrium at the start (m)
    k_slow: tuple[float, ...] = ()  #: long-term relaxation arm per strip (N/m; empty: none)
    tau_slow_s: float = 15.0

    @property
    def n(self) -> int:
        return len(self.k_series)

    def as_params(self) -> dict[str, Any]:
        """python-control ``params`` dict for :func:`updfcn` / :func:`outfcn`."""
        return {"k_series": np.array(self.k_series), "k_kelvin": np.array(self.k_kelvin),
                "eta": np.array(self.eta), "e_offset": np.array(self.e_offset)}


def make_specimen(params: TissueParams, seed: int, start_pos_m: float = 0.0) -> TissueSpecimen:
    """Draw the strips of one specimen and put them at rest at ``start_pos_m``.

    The strips share one adjusting screw, so they all have the same
    elongation at the start; it is chosen so that the total tension at rest
    equals ``initial_tension_n * n_strips`` (paper: F_start = 0.8 n_t N).
    """
    rng = np.random.default_rng([int(seed), 0x7155])
    n = params.n_strips
    cv = params.variability_cv
    sigma = math.sqrt(math.log1p(cv * cv))
    # One factor per strip for both springs and the dashpot: a thicker strip
    # is stiffer and more viscous alike (keeps its time constant).
    factor = np.exp(rng.normal(-0.5 * sigma * sigma, sigma, size=n)) if cv > 0 else np.ones(n)
    cycles = np.array(params.prior_cycles if params.prior_cycles else (0,) * n, dtype=float)
    factor = factor * (1.0 - params.softening_per_cycle) ** cycles
    ks = params.k_series_n_per_m * factor
    kk = params.k_kelvin_n_per_m * factor
    eta = params.eta_n_s_per_m * factor
    k_static = ks * kk / (ks + kk)
    total = params.initial_tension_n * n
    e_common = total / float(np.sum(k_static))
    force = k_static * e_common
    s0 = force / kk
    e_offset = np.full(n, e_common) + start_pos_m  # e = e_offset − pos
    k_slow = tuple(map(float, params.slow_stiffness_n_per_m * factor)) if params.slow_stiffness_n_per_m > 0 else ()
    return TissueSpecimen(tuple(map(float, ks)), tuple(map(float, kk)), tuple(map(float, eta)),
                          tuple(map(float, e_offset)), tuple(map(float, s0)), k_slow, float(params.slow_tau_s))


def slow_arm_step(force_n: float, k: float, tau_s: float, de_m: float, h_s: float) -> float:
    """Maxwell arm (spring ``k`` + dashpot ``k·τ``), exact for an elongation ramp ``de`` over ``h``."""
    a = math.exp(-h_s / tau_s)
    return force_n * a + k * de_m / h_s * tau_s * (1.0 - a)


@functools.lru_cache(maxsize=4096)
def step_coefficients(ks: float, kk: float, eta: float, h: float) -> tuple[float, float, float]:
    """Exact first-order-hold update ``s' = phi·s + c0·e0 + c1·(e1 − e0)`` over ``h`` seconds."""
    a = (ks + kk) / eta
    b = ks / eta
    one_minus_phi = -math.expm1(-a * h)
    phi = 1.0 - one_minus_phi
    c0 = b * one_minus_phi / a
    # ∫0^h τ e^{−a(h−τ)} dτ / h, written to avoid cancellation for small a·h
    ah = a * h
    if ah < 1e-3:
        ramp = h * (0.5 - ah / 6.0 + ah * ah / 24.0)
    else:
        ramp = (h / a - one_minus_phi / (a * a)) / h
    c1 = b * ramp
    return phi, c0, c1


# python-control convention ---------------------------------------------------


def updfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    """dx/dt of the strips; ``x`` = Kelvin elongations (m), ``u = [pos_m]``."""
    ks, kk, eta, e_off = params["k_series"], params["k_kelvin"], params["eta"], params["e_offset"]
    e = e_off - float(np.asarray(u).reshape(-1)[0])
    return (ks * (e - x) - kk * x) / eta


def outfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    """Total tissue tension (N), the + part of the sensor's Fz."""
    ks, e_off = params["k_series"], params["e_offset"]
    e = e_off - float(np.asarray(u).reshape(-1)[0])
    return np.array([float(np.sum(np.maximum(ks * (e - x), 0.0)))])


def eq2_force(t_s: NDArray[np.float64] | float, f0_n: float, k_t: float, eta_t: float, v_mps: float
              ) -> NDArray[np.float64] | float:
    """Paper Eq. 2: force of a rested three-element tissue shortened at constant speed."""
    return f0_n - k_t * v_mps * t_s / 2.0 - eta_t * v_mps / 4.0 * (-np.expm1(-2.0 * k_t / eta_t * t_s))
