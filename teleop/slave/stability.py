"""Stability proof of the slave's interaction loop, with python-control.

The loop (docs/stability.md)::

    v_sp ─► drive (x_ref = ∫v_sp, PID + velocity feed-forward) ─► carriage ─► x
      ▲                                                                      │
      │                                             environment E(s): F = E·x │
      │                                                                      ▼
    admittance (1 kHz) ◄─ Kalman predictor (1 kHz) ◄─ latency ◄─ sensor sample (100 Hz)

is multirate: sensor samples every ``T_s``, controller every ``T = T_s/N``.
It is made exactly LTI by *lifting* it over one sensor period: the plant is
discretised at ``T`` with a zero-order hold (``control.sample_system``), and
the ``N`` control periods between two samples — prediction with the
extrapolation horizon of each period, the measurement update in the period
the (delayed) sample arrives, the admittance recursion exactly as
:class:`teleop.slave.admittance.Admittance` runs it — are composed into one
map ``X[n+1] = Φ X[n] + Γ y[n]`` where ``y[n]`` is the force sample. Breaking
the loop at that sample gives the open loop ``L(z)`` at the sensor rate, whose
gain and phase margins ``control.stability_margins`` computes. Closed-loop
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
from typing import TYPE_CHECKING, Any

import numpy as np

from teleop.errors import ConfigError
from teleop.slave.admittance import discrete_coefficients
from teleop.slave.config import SlaveConfig

if TYPE_CHECKING:
    import control

__all__ = [
    "DriveModel",
    "Environment",
    "StabilityCase",
    "StabilityReport",
    "check_stability",
    "environments",
    "lifted_loop",
    "passivity",
    "plant_model",
    "require_stable",
]

#: required margins (issue 5)
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 45.0


@dataclass(frozen=True, slots=True)
class DriveModel:
    """Linear model of the axis drive: position PID with velocity feed-forward on ``x_ref = ∫v_sp``.

    Matches ``sim_plant.axis.servo_force`` (gains from ``AxisParams.gains()``)
    and its first-order velocity-estimate filter.
    """

    mass_kg: float
    viscous_n_s_per_m: float
    kp_n_per_m: float
    kd_n_s_per_m: float
    ki_n_per_m_s: float
    vel_filter_hz: float
    servo_period_s: float

    @classmethod
    def from_axis_params(cls, ap: Any) -> DriveModel:
        """From ``sim_plant.params.AxisParams`` (or anything with the same fields)."""
        kp, kd, ki = ap.gains()
        return cls(ap.mass_kg, ap.viscous_n_s_per_m, kp, kd, ki, ap.vel_filter_hz, 1.0 / ap.servo_rate_hz)


@dataclass(frozen=True, slots=True)
class Environment:
    """Linear environment: parallel three-element chains (spring ``ks`` in series with ``kk ∥ eta``).

    Each chain ``(ks, kk, eta)`` pushes back with ``F = ks·(x − d)``,
    ``eta·dd/dt = ks·(x − d) − kk·d`` (tissue strips of Eq. 1, bone contact of
    Eq. 4). An empty tuple is free motion.
    """

    name: str
    chains: tuple[tuple[float, float, float], ...] = ()

    @property
    def stiffness_n_per_m(self) -> float:
        """Instantaneous stiffness (sum of the series springs)."""
        return sum(c[0] for c in self.chains)


def plant_model(drive: DriveModel, env: Environment) -> control.StateSpace:
    """Continuous plant: velocity setpoint (m/s) → force the environment opposes (N).

    States ``[x_ref, ∫e, x, v, v_est, d_1 … d_m]``.
    """
    import control

    m, c = drive.mass_kg, drive.viscous_n_s_per_m
    kp, kd, ki = drive.kp_n_per_m, drive.kd_n_s_per_m, drive.ki_n_per_m_s
    wf = 2.0 * math.pi * drive.vel_filter_hz
    nc = len(env.chains)
    n = 5 + nc
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((1, n))
    XR, IE, X, V, VE = 0, 1, 2, 3, 4
    B[XR, 0] = 1.0
    A[IE, XR], A[IE, X] = 1.0, -1.0
    A[X, V] = 1.0
    # m·dv/dt = kp(xr − x) + kd(v_sp − v_est) + ki·∫e − c·v − Σ ks(x − d)
    A[V, XR], A[V, X], A[V, IE], A[V, VE], A[V, V] = kp / m, -kp / m, ki / m, -kd / m, -c / m
    B[V, 0] = kd / m
    A[VE, V], A[VE, VE] = wf, -wf
    for i, (ks, kk, eta) in enumerate(env.chains):
        D = 5 + i
        A[V, X] -= ks / m
        A[V, D] += ks / m
        A[D, X] = ks / eta
        A[D, D] = -(ks + kk) / eta
        C[0, X] += ks
        C[0, D] -= ks
    plant = control.ss(A, B, C, np.zeros((1, 1)))
    # the drive samples at its servo rate: about half a servo tick of extra input delay
    num, den = control.pade(0.5 * drive.servo_period_s, 2)
    return control.series(control.ss(control.tf(num, den)), plant)


def _lift(config: SlaveConfig, plant_d: control.StateSpace, delay_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compose the N control periods of one sensor period into (Φ, Γ, C)."""
    from teleop.slave.estimator import steady_state_gain

    T = config.control_period_s
    Ts = config.sensor_period_s
    N = config.substeps
    Ap, Bp, Cp = (np.asarray(plant_d.A), np.asarray(plant_d.B), np.asarray(plant_d.C))
    npl = Ap.shape[0]
    alpha, beta = discrete_coefficients(config.admittance, T)
    kd_virtual = config.admittance.stiffness_n_per_m
    K = steady_state_gain(config.estimator, Ts)
    Fs = np.array([[1.0, Ts], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Mu = (np.eye(2) - np.outer(K, H)) @ Fs
    # augmented state [x_p, v, f, r, (x_a if K_d > 0), u]; with K_d = 0 the displacement x_a
    # feeds nothing and is left out (it would add an uncontrollable pole at z = 1)
    iv, i_f, i_r = npl, npl + 1, npl + 2
    ia = npl + 3 if kd_virtual > 0.0 else -1
    n = npl + (5 if kd_virtual > 0.0 else 4)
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
        # v = α·v + β·(−(f + h·r) − K_d·x_a);  x_a += T·v;  x_p = A_p x_p + B_p v
        V = np.eye(n)
        V[iv, :] = 0.0
        V[iv, iv] = alpha
        V[iv, i_f] = -beta
        V[iv, i_r] = -beta * horizon
        S = V @ S
        if ia >= 0:
            S[iv, :] -= beta * kd_virtual * S[ia, :]  # uses x_a[k-1] (row of S before the update)
            Xa = np.eye(n)
            Xa[ia, iv] = T
            S = Xa @ S
        P = np.eye(n)
        P[:npl, :npl] = Ap
        P[:npl, iv:iv + 1] = Bp
        S = P @ S
        total = S @ total
    Phi = total[: n - 1, : n - 1]
    Gam = total[: n - 1, n - 1 : n]
    Cl = np.zeros((1, n - 1))
    Cl[0, :npl] = Cp
    return Phi, Gam, Cl


def lifted_loop(config: SlaveConfig, drive: DriveModel, env: Environment, latency_s: float) -> control.StateSpace:
    """Open loop ``L(z)`` at the sensor period, broken at the force sample (negative-feedback convention)."""
    import control

    T = config.control_period_s
    d = int(math.ceil(latency_s / T - 1e-9))
    if d >= config.substeps:
        raise ConfigError(
            f"sensor_latency_max_s = {latency_s} s: the proof covers latencies below one sensor period "
            f"({config.sensor_period_s} s)"
        )
    plant_d = control.sample_system(plant_model(drive, env), T, method="zoh")
    Phi, Gam, Cl = _lift(config, plant_d, d)
    # closed loop is y[n] = C X[n] fed back with a + sign inside Φ (the admittance's −F_load):
    # that is negative feedback of L = −C (zI − Φ)⁻¹ Γ.
    return control.ss(Phi, -Gam, Cl, np.zeros((1, 1)), config.sensor_period_s)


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
    def worst_phase_margin_deg(self) -> float:
        return min(c.phase_margin_deg for c in self.cases)

    def to_json_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else round(x, 4)

        return {
            "ok": self.ok,
            "reason": self.reason,
            "k_max_n_per_m": num(self.k_max_n_per_m),
            "stiffness_margin": self.stiffness_margin,
            "worst_gain_margin_db": num(self.worst_gain_margin_db),
            "worst_phase_margin_deg": num(self.worst_phase_margin_deg),
            "passivity_min_re": self.passivity_min_re,
            "cases": [
                {
                    "environment": c.environment,
                    "stiffness_n_per_m": c.stiffness_n_per_m,
                    "latency_s": c.latency_s,
                    "gain_margin_db": num(c.gain_margin_db),
                    "phase_margin_deg": num(c.phase_margin_deg),
                    "spectral_radius": round(c.spectral_radius, 6),
                    "ok": c.ok,
                }
                for c in self.cases
            ],
        }


def _tissue_chains(n_strips: int, ks: float, kk: float, eta: float, scale: float) -> tuple[tuple[float, float, float], ...]:
    return ((n_strips * ks * scale, n_strips * kk * scale, n_strips * eta * scale),)


def environments(
    k_max_n_per_m: float,
    stiffness_margin: float = 2.0,
    tissue: tuple[float, float, float] = (300.0, 300.0, 300.0),
    max_strips: int = 6,
    tissue_scale: float = 1.25,
    contact_relaxation_s: float = 0.02,
    n_contact: int = 10,
) -> list[Environment]:
    """The swept environments: free, tissue (1 … max_strips strips, ±tissue_scale), contact up to the margin.

    Contact chains follow the rig's derivation (K_m1 = K_m2 = k, η = 2·k·τ),
    always in parallel with the stiffest tissue.
    """
    ks, kk, eta = tissue
    envs = [Environment("free")]
    for n in sorted({1, max_strips}):
        for s in (1.0 / tissue_scale, tissue_scale):
            envs.append(Environment(f"tissue {n} strips x{s:.2f}", _tissue_chains(n, ks, kk, eta, s)))
    stiff_tissue = _tissue_chains(max_strips, ks, kk, eta, tissue_scale)
    for k in np.geomspace(1e3, k_max_n_per_m * stiffness_margin, n_contact):
        k = float(k)
        envs.append(Environment(f"contact {k:.0f} N/m", stiff_tissue + ((k, k, 2.0 * k * contact_relaxation_s),)))
    return envs


def passivity(config: SlaveConfig, n_freq: int = 400) -> tuple[float, float]:
    """Min over frequency of Re Y of the discrete admittance (as run) and of the continuous Y(s)."""
    from teleop.slave.admittance import admittance_tf

    T = config.control_period_s
    alpha, beta = discrete_coefficients(config.admittance, T)
    k = config.admittance.stiffness_n_per_m
    theta = np.linspace(1e-4, math.pi, n_freq)
    zinv = np.exp(-1j * theta)
    # v = α z⁻¹ v + β(u − k x_a z⁻¹), x_a = z⁻¹ x_a + T v  →  x_a = T v / (1 − z⁻¹)
    y_d = beta / (1.0 - alpha * zinv + beta * k * T * zinv / (1.0 - zinv))
    w = theta / T
    y_c = admittance_tf(config.admittance)(1j * w)
    return float(np.min(y_d.real)), float(np.min(np.real(y_c)))


def closed_loop_spectral_radius(L: control.StateSpace, free: bool = False) -> float:
    """Spectral radius of the closed loop (negative feedback of ``L``).

    In free motion nothing feeds the position back: the axis position is a
    pure integrator of the velocity setpoint (one eigenvalue at z = 1, the
    rigid-body mode). That one mode is set aside; every other must be inside
    the unit circle.
    """
    A = np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C)
    mags = np.sort(np.abs(np.linalg.eigvals(A)))
    if free and mags.size and abs(mags[-1] - 1.0) < 1e-9:
        mags = mags[:-1]
    return float(mags[-1]) if mags.size else 0.0


def frequency_response(L: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """L(e^{jωT}) of a SISO discrete state-space model, by one eigendecomposition (fast, exact)."""
    A, B, C, D = (np.asarray(m) for m in (L.A, L.B, L.C, L.D))
    lam, V = np.linalg.eig(A)
    cb = (C @ V).ravel() * np.linalg.solve(V, B).ravel()
    z = np.exp(1j * omega * L.dt)
    return (cb[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + D[0, 0]


def _margins(L: control.StateSpace, n_freq: int = 300) -> tuple[float, float]:
    """(gain margin dB, phase margin °) over *all* crossovers of ``L`` up to the Nyquist frequency.

    Computed by python-control on the frequency response (``control.frd`` on a
    dense logarithmic grid, ``stability_margins(..., returnall=True)``): its
    polynomial method reports spurious crossovers near ω = 0 for this
    high-order loop with an integrator (the test suite cross-checks the
    margins against the closed-loop eigenvalues of the scaled loop). A phase
    crossover with |L| > 1 would be a gain-*reduction* margin; the reported
    margin is the smaller of the increase and the reduction that destabilise.
    """
    import control

    w_nyq = math.pi / L.dt
    omega = np.geomspace(w_nyq * 1e-6, w_nyq * (1.0 - 1e-6), n_freq)
    resp = frequency_response(L, omega)
    gms, pms, _sms, _wpcs, _wgcs, _wms = control.stability_margins(
        control.frd(resp, omega, dt=L.dt), returnall=True
    )
    gm_db = math.inf
    for gm in np.atleast_1d(gms):
        if np.isfinite(gm) and gm > 0.0:
            gm_db = min(gm_db, abs(20.0 * math.log10(gm)))
    pm_deg = math.inf
    for pm in np.atleast_1d(pms):
        if np.isfinite(pm):
            pm_deg = min(pm_deg, float(pm))
    return gm_db, pm_deg


def check_stability(
    config: SlaveConfig,
    drive: DriveModel | None = None,
    k_max_n_per_m: float | None = None,
    stiffness_margin: float = 2.0,
    envs: list[Environment] | None = None,
) -> StabilityReport:
    """Margins of every swept environment at latencies 0, nominal and maximum.

    ``drive`` and ``k_max_n_per_m`` default to the simulated rig's
    (``sim_plant``): its axis and its highest contact stiffness.
    """
    import warnings

    if drive is None:
        from sim_plant.params import AxisParams

        drive = DriveModel.from_axis_params(AxisParams())
    if k_max_n_per_m is None:
        k_max_n_per_m = rig_max_contact_stiffness()
    if envs is None:
        envs = environments(k_max_n_per_m, stiffness_margin)
    latencies = sorted({0.0, config.sensor_latency_s, config.sensor_latency_max_s})
    cases = []
    reasons = []
    for env in envs:
        for lat in latencies:
            L = lifted_loop(config, drive, env, lat)
            rho = closed_loop_spectral_radius(L, free=not env.chains)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # python-control warns when there is no crossover
                gm_db, pm_deg = _margins(L)
            ok = rho < 1.0 and gm_db >= MIN_GAIN_MARGIN_DB and pm_deg >= MIN_PHASE_MARGIN_DEG
            cases.append(StabilityCase(env.name, env.stiffness_n_per_m, lat, gm_db, pm_deg, rho, ok))
            if not ok and len(reasons) < 3:
                reasons.append(
                    f"{env.name} at latency {lat * 1e3:.1f} ms: gain margin {gm_db:.1f} dB, phase margin "
                    f"{pm_deg:.1f}°, closed-loop spectral radius {rho:.4f} (need ≥ {MIN_GAIN_MARGIN_DB} dB, "
                    f"≥ {MIN_PHASE_MARGIN_DEG}°, < 1)"
                )
    p_d, p_c = passivity(config)
    if p_d < 0.0:
        reasons.append(f"admittance not passive: min Re Y = {p_d:.3g} m/(N·s)")
    ok = not reasons
    return StabilityReport(tuple(cases), p_d, p_c, ok, "; ".join(reasons), k_max_n_per_m, stiffness_margin)


def rig_max_contact_stiffness() -> float:
    """The simulated rig's highest contact stiffness over the paper's factor ranges (N/m)."""
    try:
        from sim_plant.lti import max_contact_stiffness_n_per_m

        return float(max_contact_stiffness_n_per_m())
    except ImportError:
        from sim_plant.contact import contact_stiffness_n_per_m

        return max(contact_stiffness_n_per_m(a, ang) for a in (12, 24, 36, 48) for ang in (30, 50, 70, 90))


_CACHE: dict[Any, StabilityReport] = {}


def require_stable(config: SlaveConfig, drive: DriveModel | None = None, k_max_n_per_m: float | None = None
                   ) -> StabilityReport:
    """:func:`check_stability`, refusing (ConfigError with the reason) a configuration outside the proven region."""
    key = (config, drive, k_max_n_per_m)
    report = _CACHE.get(key)
    if report is None:
        report = check_stability(config, drive, k_max_n_per_m)
        _CACHE[key] = report
    if not report.ok:
        raise ConfigError(f"configuration outside the proven stable region: {report.reason}")
    return report
