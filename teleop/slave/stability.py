"""Stability proof of the slave's interaction loop, on numpy and scipy alone.

The running slave refuses a configuration outside the proven region
(:func:`require_stable`), so this module is part of the real-time runtime: it
imports numpy and scipy only — no python-control, which imports matplotlib —
and computes exactly (the plant and the lifted loop as matrices, margins on
the exact frequency response). The same proof built with python-control
(``control.interconnect``, ``control.sample_system``,
``control.stability_margins``) lives in the studies layer,
:mod:`teleop.studies.stability`, with the design chart; the test suite holds
the two equal.

The loop (docs/stability.md)::

    v_sp ─► drive (x_ref = ∫v_sp, PID + velocity feed-forward) ─► carriage ─► x
      ▲                                                                      │
      │                                             environment E(s): F = E·x │
      │                                                                      ▼
    admittance (1 kHz) ◄─ Kalman predictor (1 kHz) ◄─ latency ◄─ sensor sample (100 Hz)

is multirate: sensor samples every ``T_s``, controller every ``T = T_s/N``.
It is made exactly LTI by *lifting* it over one sensor period: the plant is
discretised at ``T`` with a zero-order hold (``scipy.signal.cont2discrete``), and
the ``N`` control periods between two samples — prediction with the
extrapolation horizon of each period, the measurement update in the period
the (delayed) sample arrives, the admittance recursion exactly as
:class:`teleop.slave.admittance.Admittance` runs it — are composed into one
map ``X[n+1] = Φ X[n] + Γ y[n]`` where ``y[n]`` is the force sample. Breaking
the loop at that sample gives the open loop ``L(z)`` at the sensor rate, whose
gain and phase margins are found at every crossover of its exact frequency response
(bracketed on a grid, refined with ``scipy.optimize.brentq``). Closed-loop
stability is checked directly as well (spectral radius of ``Φ + Γ C``).

Environments swept: free motion (no contact, tissue only or nothing), the
tissue of the paper's specimens, and bone contact up to the rig's highest
contact stiffness times ``stiffness_margin`` (default 2). The gain margin is
the factor by which the *measured force* may be mis-scaled (sensor
calibration) before instability; the stiffness margin covers the
environment itself, whose stiffness also acts on the carriage mechanics.

Neglected, with their size (docs/stability.md): Coulomb friction (dissipative),
the payload's inertial force in the reading (m_p·ω² ≈ 1 % of the contact
stiffness at crossover), the drive's 2 kHz sampling (modelled as a half-tick
input delay), the admittance's limiters (sector-bounded saturations that only
reduce the loop gain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from plant.description import REFERENCE_RIG, DriveModel, EnvironmentBound, RigDescription, three_element_coefficients
from teleop.core.errors import ConfigError, StabilityError
from teleop.core.jsonable import finite_or_none
from teleop.slave.admittance import discrete_coefficients
from teleop.slave.config import SlaveConfig

if TYPE_CHECKING:
    from teleop.slave.control_law import LinearLaw

__all__ = [
    "Contact",
    "Environment",
    "Strips",
    "StabilityCase",
    "StabilityReport",
    "StateSpaceModel",
    "check_stability",
    "closed_loop_spectral_radius",
    "frequency_response",
    "margins",
    "sample_zoh",
    "sampled_plant",
    "describe_case",
    "law_problems",
    "environments",
    "lifted_loop",
    "passivity",
    "plant_model",
    "prove",
    "require_stable",
]

#: required margins (issue 5)
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 45.0


@dataclass(frozen=True, slots=True)
class Strips:
    """``n`` tissue strips in parallel, each a spring in series with a Kelvin element (Eq. 1)."""

    n: int
    k_series_n_per_m: float
    k_kelvin_n_per_m: float
    eta_n_s_per_m: float


@dataclass(frozen=True, slots=True)
class Contact:
    """A closed bone contact (Eq. 4): the same three-element model."""

    k_elastic_n_per_m: float
    k_kelvin_n_per_m: float
    eta_n_s_per_m: float


@dataclass(frozen=True, slots=True)
class Environment:
    """A linear environment: tissue (Eq. 1) and/or a closed bone contact (Eq. 4), in parallel.

    ``None`` parts are absent; both ``None`` is free motion.
    """

    name: str
    tissue: Strips | None = None
    contact: Contact | None = None
    tissue_scale: float = 1.0  #: stiffness and viscosity scale of the tissue (specimen spread)

    @property
    def stiffness_n_per_m(self) -> float:
        """Instantaneous stiffness (sum of the series springs)."""
        k = 0.0
        if self.tissue is not None:
            k += self.tissue.n * self.tissue.k_series_n_per_m * self.tissue_scale
        if self.contact is not None:
            k += self.contact.k_elastic_n_per_m
        return k

    @property
    def is_free(self) -> bool:
        """Free motion: nothing to push against, nothing measured."""
        return self.tissue is None and self.contact is None

    def fz_coefficients(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(num, den) of ΔFz/Δx (N/m, negative DC gain; highest power first), or None in free motion."""
        parts: list[tuple[np.ndarray, np.ndarray]] = []
        if self.tissue is not None:
            t = self.tissue
            num, den = three_element_coefficients(t.k_series_n_per_m, t.k_kelvin_n_per_m, t.eta_n_s_per_m)
            parts.append((np.asarray(num) * (t.n * self.tissue_scale), np.asarray(den, dtype=float)))
        if self.contact is not None:
            c = self.contact
            num, den = three_element_coefficients(c.k_elastic_n_per_m, c.k_kelvin_n_per_m, c.eta_n_s_per_m)
            parts.append((np.asarray(num, dtype=float), np.asarray(den, dtype=float)))
        if not parts:
            return None
        num_t, den_t = parts[0]
        for n2, d2 in parts[1:]:  # sum of transfer functions, as control.TransferFunction.__add__ forms it
            num_t, den_t = np.polyadd(np.polymul(num_t, d2), np.polymul(n2, den_t)), np.polymul(den_t, d2)
        return num_t, den_t


@dataclass(frozen=True, slots=True, eq=False)
class StateSpaceModel:
    """A SISO linear model ``x' = A x + B u, y = C x + D u``: continuous (``dt = 0``) or sampled every ``dt`` s.

    The plain matrices python-control's ``StateSpace`` holds (``control.ss(m.A, m.B, m.C, m.D, m.dt or 0)``
    converts one), without importing python-control.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0

    @property
    def nstates(self) -> int:
        return int(self.A.shape[0])


def _series(first: StateSpaceModel, then: StateSpaceModel) -> StateSpaceModel:
    """``then ∘ first`` (the input enters ``first``), continuous SISO; states ``[x_then, x_first]``."""
    n1, n2 = then.nstates, first.nstates
    A = np.block([[then.A, then.B @ first.C], [np.zeros((n2, n1)), first.A]])
    B = np.vstack([then.B @ first.D, first.B])
    C = np.hstack([then.C, then.D @ first.C])
    return StateSpaceModel(A, B, C, then.D @ first.D)


def _tf_to_ss(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray) -> StateSpaceModel:
    from scipy.signal import tf2ss

    A, B, C, D = tf2ss(num, den)
    return StateSpaceModel(np.atleast_2d(A), np.atleast_2d(B).reshape(-1, 1), np.atleast_2d(C).reshape(1, -1),
                           np.atleast_2d(D).reshape(1, 1))


def pade_delay(delay_s: float) -> tuple[list[float], list[float]]:
    """(num, den) of the second-order Padé approximant of ``exp(−s·delay_s)`` (as ``control.pade(T, 2)``)."""
    t = delay_s
    return [t * t / 12.0, -t / 2.0, 1.0], [t * t / 12.0, t / 2.0, 1.0]


def plant_model(drive: DriveModel, env: Environment) -> StateSpaceModel:
    """Continuous plant: velocity setpoint (m/s) → force the environment opposes, −ΔFz (N).

    The drive is :meth:`plant.description.DriveModel.velocity_servo` (PID with
    velocity feed-forward on ``x_ref = ∫v_ref``, velocity filter, carriage);
    the environment's force acts back on the carriage (``f_ext = ΔFz``) and
    is what the sensor measures. The drive samples at its servo rate: about
    half a servo tick of extra input delay (a second-order Padé approximant).
    """
    a, bm, c, _d = drive.velocity_servo()
    b_v, b_f = bm[:, 0:1], bm[:, 1:2]
    c_pos = c[0:1, :]  # pos has no feed-through from either input
    coeffs = env.fz_coefficients()
    if coeffs is None:
        plant = StateSpaceModel(a, b_v, np.zeros_like(c_pos), np.zeros((1, 1)))  # nothing to measure but zero
    else:
        e = _tf_to_ss(*coeffs)
        ne = e.nstates
        # f_ext = C_e x_e + D_e pos fed back into the carriage; pos = c_pos x_s drives the environment
        A = np.block([[a + b_f @ e.D @ c_pos, b_f @ e.C], [e.B @ c_pos, e.A]])
        B = np.vstack([b_v, np.zeros((ne, 1))])
        C = np.hstack([e.D @ c_pos, e.C])
        plant = StateSpaceModel(A, B, -C, np.zeros((1, 1)))  # measured load = −ΔFz
    return _series(_tf_to_ss(*pade_delay(0.5 / drive.servo_rate_hz)), plant)


def sample_zoh(model: StateSpaceModel, period_s: float) -> StateSpaceModel:
    """``model`` sampled with a zero-order hold every ``period_s`` (``scipy.signal.cont2discrete``)."""
    from scipy.signal import cont2discrete

    Ad, Bd, Cd, Dd, _ = cont2discrete((model.A, model.B, model.C, model.D), period_s, method="zoh")
    return StateSpaceModel(np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd), period_s)


def _law_matrices(config: SlaveConfig, law: LinearLaw | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the law as run: ``law``, or the built-in admittance of ``config``."""
    from teleop.slave.control_law import builtin_law

    if law is None:
        law = builtin_law(config.admittance, config.control_period_s)
    return law.matrices()


def _lift(config: SlaveConfig, plant_d: StateSpaceModel, delay_steps: int, law: LinearLaw | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compose the N control periods of one sensor period into (Φ, Γ, C).

    Per control period, with the Kalman state ``(f, r)`` (the estimate of
    ``F_load`` and its rate) and the law ``(A_c, B_c, C_c, D_c)``::

        u   = −(f + h·r)                     (F_cmd = 0 in the incremental loop)
        v   = C_c x_c + D_c u                (the velocity setpoint, unlimited)
        x_c = A_c x_c + B_c u
        x_p = A_p x_p + B_p v

    The built-in admittance is the law ``A_c = C_c = α``, ``B_c = D_c = β``
    (and a second state ``x_a`` with ``K_d > 0``; with ``K_d = 0`` it feeds
    nothing and is left out: it would add an uncontrollable pole at z = 1).
    """
    from teleop.slave.estimator import steady_state_gain

    T = config.control_period_s
    Ts = config.sensor_period_s
    N = config.substeps
    Ap, Bp, Cp = (np.asarray(plant_d.A), np.asarray(plant_d.B), np.asarray(plant_d.C))
    npl = Ap.shape[0]
    Ac, Bc, Cc, Dc = _law_matrices(config, law)
    nc = Ac.shape[0]
    K = steady_state_gain(config.estimator, Ts)
    Fs = np.array([[1.0, Ts], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Mu = (np.eye(2) - np.outer(K, H)) @ Fs
    # augmented state [x_p, x_c, f, r, u]
    ic = slice(npl, npl + nc)
    i_f, i_r = npl + nc, npl + nc + 1
    n = npl + nc + 3
    iu = n - 1
    total = np.eye(n)
    for j in range(N):
        S = np.eye(n)
        if j == delay_steps:
            U = np.eye(n)
            U[i_f:i_r + 1, i_f:i_r + 1] = Mu
            U[i_f:i_r + 1, iu] = K
            S = U @ S
        horizon = ((j - delay_steps) if j >= delay_steps else (j - delay_steps + N)) * T + config.sensor_latency_s
        horizon = min(horizon, config.force_stale_s)
        if not config.estimator.extrapolate:
            horizon = 0.0
        g = np.zeros((1, n))
        g[0, i_f] = -1.0
        g[0, i_r] = -horizon
        xc_row = np.zeros((nc, n))
        xc_row[:, ic] = Ac
        xc_row += Bc @ g
        v_row = np.zeros((1, n))
        v_row[:, ic] = Cc
        v_row += Dc @ g
        V = np.eye(n)
        V[ic, :] = xc_row
        V[:npl, :] = 0.0
        V[:npl, :npl] = Ap
        V[:npl, :] += Bp @ v_row
        S = V @ S
        total = S @ total
    Phi = total[: n - 1, : n - 1]
    Gam = total[: n - 1, n - 1 : n]
    Cl = np.zeros((1, n - 1))
    Cl[0, :npl] = Cp
    return Phi, Gam, Cl


def lifted_loop(config: SlaveConfig, drive: DriveModel, env: Environment, latency_s: float, law: LinearLaw | None = None
                ) -> StateSpaceModel:
    """Open loop ``L(z)`` at the sensor period, broken at the force sample (negative-feedback convention).

    ``law``: a user's :class:`~teleop.slave.control_law.LinearLaw` in place of
    the built-in admittance of ``config``.
    """
    T = config.control_period_s
    plant_d = sampled_plant(drive, env, T)
    Phi, Gam, Cl = _lift(config, plant_d, delay_steps(config, latency_s), law)
    # closed loop is y[n] = C X[n] fed back with a + sign inside Φ (the admittance's −F_load):
    # that is negative feedback of L = −C (zI − Φ)⁻¹ Γ.
    return StateSpaceModel(Phi, -Gam, Cl, np.zeros((1, 1)), config.sensor_period_s)


def delay_steps(config: SlaveConfig, latency_s: float) -> int:
    """Control periods the sample's latency spans (ConfigError at one sensor period or more)."""
    d = int(math.ceil(latency_s / config.control_period_s - 1e-9))
    if d >= config.substeps:
        raise ConfigError(
            f"sensor_latency_max_s = {latency_s} s: the proof covers latencies below one sensor period "
            f"({config.sensor_period_s} s)"
        )
    return d


_PLANTS: dict[tuple[Any, ...], StateSpaceModel] = {}


def sampled_plant(drive: DriveModel, env: Environment, period_s: float) -> StateSpaceModel:
    """``plant_model`` sampled with a ZOH at ``period_s``, memoised (the design chart reuses it)."""
    try:
        key: tuple[Any, ...] | None = (drive, env, period_s)
        hash(key)
    except TypeError:
        key = None
    if key is not None and key in _PLANTS:
        return _PLANTS[key]
    plant_d = sample_zoh(plant_model(drive, env), period_s)
    if key is not None:
        if len(_PLANTS) > 256:
            _PLANTS.clear()
        _PLANTS[key] = plant_d
    return plant_d


@dataclass(frozen=True, slots=True)
class StabilityCase:
    environment: str
    stiffness_n_per_m: float
    latency_s: float
    gain_margin_db: float  #: inf when the phase never crosses −180°
    phase_margin_deg: float  #: inf when |L| never reaches 1
    spectral_radius: float  #: of the closed loop; < 1 is stable
    ok: bool


@dataclass(frozen=True, slots=True)
class StabilityReport:
    cases: tuple[StabilityCase, ...]
    passivity_min_re: float  #: min over frequency of Re Y(e^{jωT}) of the discrete admittance
    passivity_min_re_continuous: float
    ok: bool
    reason: str = ""
    k_max_n_per_m: float = math.nan
    stiffness_margin: float = 2.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def worst_gain_margin_db(self) -> float:
        return min(c.gain_margin_db for c in self.cases)

    @property
    def worst_case(self) -> StabilityCase:
        """The case closest to (or furthest beyond) the requirements: failing cases first, then the
        smallest of gain margin / 6 dB and phase margin / 45°."""
        def key(c: StabilityCase) -> tuple[bool, float, float]:
            return (c.ok, min(c.gain_margin_db / MIN_GAIN_MARGIN_DB, c.phase_margin_deg / MIN_PHASE_MARGIN_DEG),
                    -c.spectral_radius)

        return min(self.cases, key=key)

    @property
    def worst_phase_margin_deg(self) -> float:
        return min(c.phase_margin_deg for c in self.cases)

    def to_json_dict(self) -> dict[str, Any]:
        def case(c: StabilityCase) -> dict[str, Any]:
            return {
                "environment": c.environment,
                "stiffness_n_per_m": c.stiffness_n_per_m,
                "latency_s": c.latency_s,
                "gain_margin_db": finite_or_none(c.gain_margin_db, 4),
                "phase_margin_deg": finite_or_none(c.phase_margin_deg, 4),
                "spectral_radius": round(c.spectral_radius, 6),
                "ok": c.ok,
            }

        worst = self.worst_case
        return {
            "ok": self.ok,
            "reason": self.reason,
            "k_max_n_per_m": finite_or_none(self.k_max_n_per_m, 4),
            "stiffness_margin": self.stiffness_margin,
            "worst_gain_margin_db": finite_or_none(self.worst_gain_margin_db, 4),
            "worst_phase_margin_deg": finite_or_none(self.worst_phase_margin_deg, 4),
            "worst_case": case(worst),
            "passivity_min_re": self.passivity_min_re,
            "passivity_min_re_continuous": (self.passivity_min_re_continuous
                                            if math.isfinite(self.passivity_min_re_continuous) else None),
            "passive": self.passivity_min_re >= 0.0,
            "required": {"gain_margin_db": MIN_GAIN_MARGIN_DB, "phase_margin_deg": MIN_PHASE_MARGIN_DEG,
                         "spectral_radius_below": 1.0},
            **self.meta,
            "cases": [case(c) for c in self.cases],
        }


def environments(
    k_max_n_per_m: float,
    stiffness_margin: float = 2.0,
    max_strips: int | None = None,
    tissue_scale: float = 1.25,
    contact_relaxation_s: float | None = None,
    n_contact: int = 10,
    bound: EnvironmentBound = REFERENCE_RIG.environment,
) -> list[Environment]:
    """The swept environments, from the rig's :class:`~plant.description.EnvironmentBound`.

    Free motion; tissue of 1 and ``max_strips`` strips (default the bound's)
    at ``1/tissue_scale`` and ``tissue_scale`` times the bound's strip; bone
    contact from 1 kN/m up to ``stiffness_margin`` × ``k_max_n_per_m``
    (K_m1 = K_m2 = k, η = 2·k·τ as ``sim_plant.contact.contact_from_geometry``
    derives them), in parallel with the stiffest tissue.
    """
    strips = bound.tissue_max_strips if max_strips is None else max_strips
    tau = bound.contact_relaxation_s if contact_relaxation_s is None else contact_relaxation_s

    def tissue(n: int) -> Strips:
        return Strips(n, bound.tissue_k_series_n_per_m, bound.tissue_k_kelvin_n_per_m, bound.tissue_eta_n_s_per_m)

    envs = [Environment("free")]
    for n in sorted({1, strips}):
        for s in (1.0 / tissue_scale, tissue_scale):
            envs.append(Environment(f"tissue {n} strips x{s:.2f}", tissue(n), None, s))
    stiff = tissue(strips)
    for k in np.geomspace(1e3, k_max_n_per_m * stiffness_margin, n_contact):
        k = float(k)
        envs.append(Environment(f"contact {k:.0f} N/m", stiff, Contact(k, k, 2.0 * k * tau), tissue_scale))
    return envs


def passivity(config: SlaveConfig, n_freq: int = 400, law: LinearLaw | None = None) -> tuple[float, float]:
    """Min over frequency of Re Y of the discrete admittance (as run) and of the continuous Y(s).

    With a user ``law``: min Re Y(e^{jωT}) of its frequency response over
    ``(0, π/T]``, and NaN for the continuous value (there is none).
    """
    T = config.control_period_s
    if law is not None:
        theta_l = np.linspace(1e-4, math.pi, n_freq)
        y_l = (frequency_response(StateSpaceModel(*law.matrices(), dt=law.period_s), theta_l / T)
               if law.n_states else np.full(n_freq, law.d))
        return float(np.min(y_l.real)), math.nan
    alpha, beta = discrete_coefficients(config.admittance, T)
    k = config.admittance.stiffness_n_per_m
    theta = np.linspace(1e-4, math.pi, n_freq)
    zinv = np.exp(-1j * theta)
    # v = α z⁻¹ v + β(u − k x_a z⁻¹), x_a = z⁻¹ x_a + T v  →  x_a = T v / (1 − z⁻¹)
    y_d = beta / (1.0 - alpha * zinv + beta * k * T * zinv / (1.0 - zinv))
    jw = 1j * theta / T
    adm = config.admittance
    y_c = jw / (adm.mass_kg * jw * jw + adm.damping_n_s_per_m * jw + adm.stiffness_n_per_m)  # Y(s), admittance_tf
    return float(np.min(y_d.real)), float(np.min(np.real(y_c)))


def closed_loop_spectral_radius(L: StateSpaceModel, free: bool = False) -> float:
    """Spectral radius of the closed loop (negative feedback of ``L``).

    In free motion nothing feeds the position back: the axis position is a
    pure integrator of the velocity setpoint (one eigenvalue at z = 1, the
    rigid-body mode). That one mode is set aside; every other must be inside
    the unit circle.

    The same holds in contact for a law that integrates the commanded
    velocity itself — the built-in admittance with ``K_d > 0`` (its ``x_a``):
    it and the drive's reference ``x_ref = ∫v`` integrate the same velocity,
    so their offset is a conserved quantity, one *simple* eigenvalue at
    exactly z = 1 (a family of equilibria, nothing grows). One simple
    eigenvalue at 1 (within 1e-9, no other within 1e-6) is therefore set
    aside in every environment; a repeated one (a Jordan chain, which grows)
    is not.
    """
    A = np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C)
    mags = np.sort(np.abs(np.linalg.eigvals(A)))
    lam = np.linalg.eigvals(A)
    near = np.abs(lam - 1.0)
    if np.sum(near < 1e-9) == 1 and np.sum(near < 1e-6) == 1:
        mags = np.sort(np.abs(np.delete(lam, int(np.argmin(near)))))
    elif free and mags.size and abs(mags[-1] - 1.0) < 1e-9:
        mags = mags[:-1]
    return float(mags[-1]) if mags.size else 0.0


def _response(L: StateSpaceModel) -> Any:
    """``ω ↦ L(e^{jωT})`` of a SISO discrete model, from one eigendecomposition (fast, exact)."""
    A, B, C, D = (np.asarray(m) for m in (L.A, L.B, L.C, L.D))
    lam, V = np.linalg.eig(A)
    cb = (C @ V).ravel() * np.linalg.solve(V, B).ravel()
    d = complex(D[0, 0])

    def response(omega: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.asarray(omega, dtype=float) * L.dt)
        return np.asarray((cb[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + d)

    return response


def frequency_response(L: StateSpaceModel, omega: np.ndarray) -> np.ndarray:
    """L(e^{jωT}) of a SISO discrete state-space model, by one eigendecomposition (fast, exact)."""
    return np.asarray(_response(L)(np.atleast_1d(omega)))


def margins(L: StateSpaceModel, n_freq: int = 300) -> tuple[float, float]:
    """(gain margin dB, phase margin °) over *all* crossovers of ``L`` up to the Nyquist frequency.

    Every crossover is bracketed on a dense logarithmic grid and then found
    on the exact frequency response (``scipy.optimize.brentq``): a phase
    crossover where ``L`` meets the negative real axis, a gain crossover
    where ``|L| = 1``. That is the rule of ``control.stability_margins(...,
    returnall=True)`` on frequency data, whose polynomial method reports
    spurious crossovers near ω = 0 for this high-order loop with an
    integrator; :mod:`teleop.studies.stability` computes the margins that way
    and the test suite holds the two equal. A phase crossover with |L| > 1
    is a gain-*reduction* margin; the reported margin is the smaller of the
    increase and the reduction that destabilise.
    """
    from scipy.optimize import brentq

    response = _response(L)

    def at(w: float) -> complex:
        return complex(response(np.array([w]))[0])

    w_nyq = math.pi / L.dt
    omega = np.geomspace(w_nyq * 1e-6, w_nyq * (1.0 - 1e-6), n_freq)
    resp = response(omega)
    gm_db = math.inf
    arg = np.angle(-resp)
    for i in np.where(np.diff(np.sign(arg)))[0]:
        if resp[i].real > 0.0:
            continue  # the positive real axis: the angle of −L jumps by 2π there, no crossover
        w180 = brentq(lambda w: float(np.angle(-at(w))), omega[i], omega[i + 1])
        mag = abs(at(w180))
        if mag > 0.0 and math.isfinite(mag):
            gm_db = min(gm_db, abs(20.0 * math.log10(1.0 / mag)))
    pm_deg = math.inf
    mod = np.abs(resp) - 1.0
    for i in np.where(np.diff(np.sign(mod)))[0]:
        wc = brentq(lambda w: abs(at(w)) - 1.0, omega[i], omega[i + 1])
        pm = float(np.remainder(np.angle(at(wc), deg=True), 360.0) - 180.0)
        pm_deg = min(pm_deg, pm)
    return gm_db, pm_deg


def check_stability(
    config: SlaveConfig,
    rig: RigDescription = REFERENCE_RIG,
    k_max_n_per_m: float | None = None,
    stiffness_margin: float = 2.0,
    envs: list[Environment] | None = None,
    law: LinearLaw | None = None,
    latencies_s: Sequence[float] | None = None,
) -> StabilityReport:
    """Margins of every swept environment at latencies 0, nominal and maximum.

    ``rig``: the rig's own description (its drive and the stiffest contact it
    can meet, ``environment.contact_stiffness_max_n_per_m``; ``k_max_n_per_m``
    overrides that bound). ``law``: a user's control law in place of the
    built-in admittance (its own checks — decay, conditioning, passivity — are
    part of the proof). ``latencies_s``: prove at these sensor latencies
    instead (each below one sensor period).
    """
    if k_max_n_per_m is None:
        k_max_n_per_m = rig.environment.contact_stiffness_max_n_per_m
    if envs is None:
        envs = environments(k_max_n_per_m, stiffness_margin, bound=rig.environment)
    if latencies_s is None:
        latencies = sorted({0.0, config.sensor_latency_s, config.sensor_latency_max_s})
    else:
        latencies = sorted({float(x) for x in latencies_s})
    cases: list[StabilityCase] = []
    reasons: list[str] = list(law_problems(law)) if law is not None else []
    for env in envs:
        for lat in latencies:
            L = lifted_loop(config, rig.drive, env, lat, law)
            rho = closed_loop_spectral_radius(L, free=env.is_free)
            gm_db, pm_deg = margins(L)
            ok = rho < 1.0 and gm_db >= MIN_GAIN_MARGIN_DB and pm_deg >= MIN_PHASE_MARGIN_DEG
            cases.append(StabilityCase(env.name, env.stiffness_n_per_m, lat, gm_db, pm_deg, rho, ok))
    failing = [c for c in cases if not c.ok]
    if failing:
        # the worst failing case first (largest spectral radius, then smallest margins), then how many
        worst = min(failing, key=lambda c: (-c.spectral_radius, min(c.gain_margin_db / MIN_GAIN_MARGIN_DB,
                                                                    c.phase_margin_deg / MIN_PHASE_MARGIN_DEG)))
        reasons.append(
            f"{describe_case(worst)} (need ≥ {MIN_GAIN_MARGIN_DB} dB, ≥ {MIN_PHASE_MARGIN_DEG}°, < 1)"
            + (f"; {len(failing)} of {len(cases)} cases fail" if len(failing) > 1 else "")
        )
    p_d, p_c = passivity(config, law=law)
    if p_d < 0.0:
        reasons.append(f"{'law' if law is not None else 'admittance'} not passive: min Re Y(e^jωT) = {p_d:.3g} m/(N·s)")
    ok = not reasons
    meta = {
        "law": law.to_json_dict() if law is not None else {
            "name": "built-in admittance", **{k: v for k, v in config.to_json_dict()["admittance"].items()}},
        "latencies_s": latencies,
        "stiffness_source": f"rig description {rig.name!r} (environment.contact_stiffness_max_n_per_m)",
        "rig": rig.to_json_dict(),
    }
    return StabilityReport(tuple(cases), p_d, p_c, ok, "; ".join(reasons), k_max_n_per_m, stiffness_margin, meta)


def describe_case(c: StabilityCase) -> str:
    """One line: environment, latency, margins, spectral radius."""
    return (f"{c.environment} at latency {c.latency_s * 1e3:.1f} ms: gain margin {c.gain_margin_db:.1f} dB, "
            f"phase margin {c.phase_margin_deg:.1f}°, closed-loop spectral radius {c.spectral_radius:.4f}")


def law_problems(law: LinearLaw) -> list[str]:
    """What refuses a user's law before any environment is looked at (module doc of control_law)."""
    problems = list(law.problems)
    if law.n_states:
        A = law.matrices()[0]
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        if not rho < 1.0:
            problems.append(f"law {law.name}: its own dynamics do not decay (spectral radius of A = {rho:.6g} ≥ 1): "
                            "with the operator neutral the axis would not come to a stop")
    return problems


_CACHE: dict[str, StabilityReport] = {}


def _cache_key(config: SlaveConfig, rig: RigDescription, k_max: float | None, law: LinearLaw | None = None,
               latencies_s: Sequence[float] | None = None) -> str:
    import hashlib
    import json

    if k_max is None:
        k_max = rig.environment.contact_stiffness_max_n_per_m
    blob = json.dumps({"v": 4, "config": config.to_json_dict(), "rig": rig.to_json_dict(), "k_max": k_max,
                       "law": law.to_json_dict() if law is not None else None,
                       "latencies_s": sorted(float(x) for x in latencies_s) if latencies_s is not None else None},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _cache_dir() -> Any:
    import os
    from pathlib import Path

    if os.environ.get("FRACTURE_TELEOP_NO_CACHE"):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fracture-teleop"


def _from_json(d: dict[str, Any]) -> StabilityReport:
    def f(x: Any) -> float:
        return math.inf if x is None else float(x)

    cases = tuple(
        StabilityCase(c["environment"], c["stiffness_n_per_m"], c["latency_s"], f(c["gain_margin_db"]),
                      f(c["phase_margin_deg"]), c["spectral_radius"], c["ok"])
        for c in d["cases"]
    )
    meta: dict[str, Any] = {k: d[k] for k in ("law", "latencies_s", "stiffness_source", "rig") if k in d}
    p_c = d.get("passivity_min_re_continuous")
    return StabilityReport(cases, d["passivity_min_re"], math.nan if p_c is None else float(p_c), d["ok"],
                           d["reason"], f(d["k_max_n_per_m"]), d["stiffness_margin"], meta)


def prove(config: SlaveConfig, rig: RigDescription = REFERENCE_RIG, k_max_n_per_m: float | None = None,
          law: LinearLaw | None = None,
          latencies_s: Sequence[float] | None = None, file_cache: bool = True) -> StabilityReport:
    """:func:`check_stability`, memoised: in memory (this process) and, with ``file_cache``, in
    ``$XDG_CACHE_HOME/fracture-teleop/``, keyed by a hash of everything the proof depends on
    (configuration, law, rig description, maximum stiffness, latencies; ``FRACTURE_TELEOP_NO_CACHE=1`` turns the
    file cache off)."""
    import json
    import os

    key = _cache_key(config, rig, k_max_n_per_m, law, latencies_s)
    report = _CACHE.get(key)
    cache = _cache_dir() if file_cache else None
    path = cache / f"stability-{key}.json" if cache is not None else None
    if report is None and path is not None and path.is_file():
        try:
            report = _from_json(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError, KeyError, TypeError):
            report = None
    if report is None:
        report = check_stability(config, rig, k_max_n_per_m, law=law, latencies_s=latencies_s)
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                # written beside and renamed into place: processes sharing the cache never read half a file
                part = path.with_name(f".{path.name}.{os.getpid()}")
                part.write_text(json.dumps(report.to_json_dict()), encoding="utf-8")
                os.replace(part, path)
            except OSError:
                pass  # a cache only
    _CACHE[key] = report
    return report


def require_stable(config: SlaveConfig, rig: RigDescription = REFERENCE_RIG, k_max_n_per_m: float | None = None,
                   law: LinearLaw | None = None) -> StabilityReport:
    """:func:`check_stability` (memoised, :func:`prove`), refusing a configuration or ``law`` outside the
    proven region.

    The refusal is a :class:`~teleop.core.errors.StabilityError` (a ConfigError,
    exit status 3) whose one line names the failing case. The proof takes
    a second or two; its result is kept in memory and in
    ``$XDG_CACHE_HOME/fracture-teleop/`` (set ``FRACTURE_TELEOP_NO_CACHE=1``
    to always recompute).
    """
    report = prove(config, rig, k_max_n_per_m, law)
    if not report.ok:
        what = f"control law {law.name}" if law is not None else "configuration"
        raise StabilityError(f"{what} outside the proven stable region: {report.reason}")
    return report


def case_score(c: StabilityCase) -> float:
    """``min(gain margin / 6 dB, phase margin / 45°)``, 0 when the closed loop is unstable: ≥ 1 is proven."""
    if not c.spectral_radius < 1.0:
        return 0.0
    return max(0.0, min(c.gain_margin_db / MIN_GAIN_MARGIN_DB, c.phase_margin_deg / MIN_PHASE_MARGIN_DEG))
