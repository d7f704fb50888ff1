"""Disturbances a real reduction bench has, each a seeded, switchable component.

The ideal rig (:mod:`sim_plant.rig` with :meth:`Disturbances.none`) reproduces
the paper's equations; the *realistic* rig (:meth:`Disturbances.realistic`,
the default of :func:`sim_plant.experiments.rig_params_for`) adds what the
paper's bench cannot avoid. Every component is a frozen, validated dataclass
with an ``enabled`` switch; its physics is a pure function here, stepped by
:func:`sim_plant.rig.rig_step` (random numbers are counter-based, a pure
function of the seed and an index, so a run is deterministic for its seed
whatever the partition of the steps). Sources and guesses: docs/sim_plant.md,
"Disturbances".

=================  ==========================================================
component          physics
=================  ==========================================================
``sensor_noise``   Nano-17 + DAQ noise spectrum: white (to the 50 Hz Nyquist
                   of the paper's 100 Hz, no digital filter) plus flicker
                   (1/f, three first-order poles) of the gauge amplifiers
``thermal``        zero drift with temperature: residual warm-up of the
                   electronics (exponential) and the room's slow trend
``lead_screw``     transmission of the linear axis: periodic lead error per
                   screw revolution, motor step/cogging error, backlash (play
                   whose flank follows the load: visible only while the guide
                   friction outweighs the tissue tension)
``stick_slip``     the muscle strips slide over the edge of the proximal
                   fixture: capstan friction ``μ θ T`` with a static
                   coefficient drawn per stick event (heterogeneous tissue
                   surface), a massless slider (Jenkins element) in series
                   with a bone-side strip segment
``vibration``      frame mode excited by the drive's force (the sensor sees
                   the payload's base acceleration) and the Nano-17 cable's
                   bending stiffness
=================  ==========================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_plant.random_streams import normal, uniform
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

#: counter-based random streams (distinct from sim_plant.sensor's 1-4)
STREAM_FLICKER = 11
STREAM_STICK = 12
STREAM_PHASE = 13
STREAM_WHITE = 14


def _check_bool(obj: object, name: str) -> None:
    if not isinstance(getattr(obj, name), bool):
        raise ConfigError(f"{type(obj).__name__}.{name} = {getattr(obj, name)!r}: must be a bool")


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Noise spectrum of the Nano-17 and its DAQ at the paper's settings.

    Parameters
    ----------
    enabled : bool
    white_std_n : float
        Standard deviation of the white part per sample (N). It is flat to
        the Nyquist frequency: the paper's LabVIEW acquisition sampled at
        100 Hz with no digital filter documented (``SensorParams.lowpass_hz``
        models one when set).
    flicker_std_n : float
        Standard deviation of the 1/f part (N), shared equally by the poles.
    flicker_tau_s : tuple of float
        Time constants of the first-order poles that approximate 1/f
        between about 1/(2π·max τ) and 1/(2π·min τ).
    count_n : float
        Fz change of one ADC count (the datasheet's 1/160 N resolution).
    gauge_weights : tuple of float
        Relative Fz weights of the gauge channels in the calibration matrix.
        Fz = Σ c_j·count_j with c_j = count_n·w_j/√n: each channel is
        quantised on its own (with its share of the white noise), and the
        unequal weights put Fz on a dense set of values, not on one
        1/160 N lattice; the quantisation noise equals one 1/160 N lattice's
        (q²/12 · mean w²).
    """

    enabled: bool = True
    white_std_n: float = 0.004
    flicker_std_n: float = 0.002
    flicker_tau_s: tuple[float, ...] = (0.1, 1.0, 10.0)
    count_n: float = 1.0 / 160.0
    gauge_weights: tuple[float, ...] = (1.00, 0.93, 1.07, 0.97, 1.04, 0.99)

    def __post_init__(self) -> None:
        _check_bool(self, "enabled")
        check_number(self, "white_std_n", "N", lo=0.0, hi=1.0)
        check_number(self, "count_n", "N", lo=0.0, hi=1.0)
        weights = tuple(self.gauge_weights)
        if not 1 <= len(weights) <= 16 or not all(
                isinstance(w, (int, float)) and math.isfinite(w) and 0.1 <= w <= 10.0 for w in weights):
            raise ConfigError(f"SensorNoise.gauge_weights = {weights!r}: needs 1 … 16 weights in 0.1 … 10")
        object.__setattr__(self, "gauge_weights", tuple(float(w) for w in weights))
        check_number(self, "flicker_std_n", "N", lo=0.0, hi=1.0)
        taus = tuple(self.flicker_tau_s)
        if not 1 <= len(taus) <= 8 or not all(isinstance(t, (int, float)) and math.isfinite(t) and t > 0 for t in taus):
            raise ConfigError(f"SensorNoise.flicker_tau_s = {taus!r} s: needs 1 … 8 positive time constants")
        object.__setattr__(self, "flicker_tau_s", tuple(float(t) for t in taus))


@dataclass(frozen=True, slots=True)
class ThermalDrift:
    """Zero drift of the strain gauges with temperature (Fz, N).

    ``drift(t) = coeff · ΔT(t)`` with ``ΔT`` the electronics' remaining
    warm-up ``warmup_k · (e^(−t_on/τ) − e^(−(t_on+t)/τ))`` plus the room's
    trend ``ambient_rate · t``.
    """

    enabled: bool = True
    coeff_n_per_k: float = 0.01
    warmup_k: float = 2.0
    warmup_tau_s: float = 900.0
    time_since_power_on_s: float = 1800.0
    ambient_rate_k_per_s: float = 1.0 / 3600.0

    def __post_init__(self) -> None:
        _check_bool(self, "enabled")
        check_number(self, "coeff_n_per_k", "N/K", lo=-10.0, hi=10.0)
        check_number(self, "warmup_k", "K", lo=-50.0, hi=50.0)
        check_number(self, "warmup_tau_s", "s", lo=1.0, hi=1e6)
        check_number(self, "time_since_power_on_s", "s", lo=0.0, hi=1e7)
        check_number(self, "ambient_rate_k_per_s", "K/s", lo=-0.1, hi=0.1)


@dataclass(frozen=True, slots=True)
class LeadScrew:
    """Ball-screw transmission between the drive's encoder and the carriage.

    Parameters
    ----------
    lead_m : float
        Screw lead (carriage travel per revolution).
    periodic_error_m : float
        Amplitude of the lead error within one revolution (sinusoid).
    step_error_m : float
        Amplitude of the motor's position error at its electrical period
        (4 full steps; cogging / microstep non-linearity).
    steps_per_rev : int
        Full steps per revolution.
    backlash_m : float
        Axial play of the nut.
    """

    enabled: bool = True
    lead_m: float = 2.0e-3
    periodic_error_m: float = 4.0e-6
    step_error_m: float = 0.5e-6
    steps_per_rev: int = 200
    backlash_m: float = 20.0e-6

    def __post_init__(self) -> None:
        _check_bool(self, "enabled")
        check_number(self, "lead_m", "m", lo=1e-4, hi=0.1)
        check_number(self, "periodic_error_m", "m", lo=0.0, hi=1e-3)
        check_number(self, "step_error_m", "m", lo=0.0, hi=1e-3)
        check_number(self, "steps_per_rev", "steps", lo=4, hi=100_000, integer=True)
        check_number(self, "backlash_m", "m", lo=0.0, hi=1e-3)


@dataclass(frozen=True, slots=True)
class StickSlip:
    """Muscle strips sliding over the edge of the proximal fixture (capstan friction).

    The strips leave the distal fragment, bend by ``wrap_angle_rad`` over
    the fixture's edge and run to the adjusting screw. The edge holds the
    strip (stick) until the tension difference across it exceeds
    ``μ_s θ T``; it then slips (an undamped slider drops the difference by
    ``2 (μ_s − μ_k) θ T``) and sticks again. μ_s is drawn per stick event
    (``μ_k`` + a log-normal excess of mean ``mu_static − mu_kinetic`` and CV
    ``mu_static_cv``: the tissue surface is not uniform). The strip segment between fragment and edge has
    ``segment_stiffness_ratio`` × the strips' summed series stiffness.
    """

    enabled: bool = True
    wrap_angle_rad: float = 0.05
    mu_static: float = 0.073
    mu_kinetic: float = 0.07
    mu_static_cv: float = 1.0
    segment_stiffness_ratio: float = 4.0

    def __post_init__(self) -> None:
        _check_bool(self, "enabled")
        check_number(self, "wrap_angle_rad", "rad", lo=0.0, hi=math.pi)
        check_number(self, "mu_static", "(coefficient)", lo=0.0, hi=2.0)
        check_number(self, "mu_kinetic", "(coefficient)", lo=0.0, hi=2.0)
        if self.mu_kinetic > self.mu_static:
            raise ConfigError(f"StickSlip.mu_kinetic = {self.mu_kinetic:g}: must be <= mu_static ({self.mu_static:g})")
        check_number(self, "mu_static_cv", "(fraction)", lo=0.0, hi=2.0)
        check_number(self, "segment_stiffness_ratio", "(ratio)", lo=0.1, hi=1e4)


@dataclass(frozen=True, slots=True)
class FrameVibration:
    """Frame mode under the axis and the force sensor's cable.

    The drive's motor force reacts on the frame (modal mass ``frame_mass_kg``,
    ``frame_hz``, damping ratio ``frame_damping``); the sensor measures the
    payload's inertia on the moving base, ``−m_payload · ÿ_frame``. The
    Nano-17's cable bends with the carriage: ``+cable_stiffness · (x − x_start)``
    in Fz (it resists the motion away from where it was laid).
    """

    enabled: bool = True
    frame_hz: float = 45.0
    frame_damping: float = 0.03
    frame_mass_kg: float = 8.0
    cable_stiffness_n_per_m: float = 2.0

    def __post_init__(self) -> None:
        _check_bool(self, "enabled")
        check_number(self, "frame_hz", "Hz", lo=1.0, hi=2000.0)
        check_number(self, "frame_damping", "(ratio)", lo=1e-4, hi=2.0)
        check_number(self, "frame_mass_kg", "kg", lo=0.01, hi=1e4)
        check_number(self, "cable_stiffness_n_per_m", "N/m", lo=0.0, hi=1e4)


_KINDS: dict[str, type] = {"sensor_noise": SensorNoise, "thermal": ThermalDrift, "lead_screw": LeadScrew,
                           "stick_slip": StickSlip, "vibration": FrameVibration}


@dataclass(frozen=True, slots=True)
class Disturbances:
    """All disturbance components of a rig (each with its own ``enabled``)."""

    sensor_noise: SensorNoise = field(default_factory=lambda: SensorNoise(enabled=False))
    thermal: ThermalDrift = field(default_factory=lambda: ThermalDrift(enabled=False))
    lead_screw: LeadScrew = field(default_factory=lambda: LeadScrew(enabled=False))
    stick_slip: StickSlip = field(default_factory=lambda: StickSlip(enabled=False))
    vibration: FrameVibration = field(default_factory=lambda: FrameVibration(enabled=False))

    def __post_init__(self) -> None:
        for name, kind in _KINDS.items():
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"Disturbances.{name}: must be a {kind.__name__}")

    @classmethod
    def none(cls) -> Disturbances:
        """The ideal rig: every component off."""
        return cls()

    @classmethod
    def realistic(cls) -> Disturbances:
        """The realistic rig: every component on with its documented defaults, except stick-slip.

        Stick-slip stays off (switch it on with ``StickSlip()``): at a wrap of
        0.05 rad it already leaves KR_opt interference peaks of 50–80 at
        9 mm/s, which the paper's Table 5 (after optimisation) rules out for
        its bench (docs/sim_plant.md, "Disturbances").
        """
        return cls(SensorNoise(), ThermalDrift(), LeadScrew(), StickSlip(enabled=False), FrameVibration())

    @classmethod
    def all_on(cls) -> Disturbances:
        """Every component on, stick-slip included."""
        return cls(SensorNoise(), ThermalDrift(), LeadScrew(), StickSlip(), FrameVibration())

    @property
    def any_enabled(self) -> bool:
        return any(getattr(self, n).enabled for n in _KINDS)

    @property
    def enabled_names(self) -> tuple[str, ...]:
        return tuple(n for n in _KINDS if getattr(self, n).enabled)

    def without(self, *names: str) -> Disturbances:
        """The same components with ``names`` switched off (ablation)."""
        return self._switch(names, False)

    def only(self, *names: str) -> Disturbances:
        """Only ``names`` left on (of those that were on)."""
        return self._switch(tuple(n for n in _KINDS if n not in names), False)

    def with_on(self, *names: str) -> Disturbances:
        """The same components with ``names`` switched on too."""
        return self._switch(names, True)

    def _switch(self, names: tuple[str, ...], on: bool) -> Disturbances:
        changes: dict[str, Any] = {}
        for n in names:
            if n not in _KINDS:
                raise ConfigError(f"disturbance {n!r}: expected one of {', '.join(_KINDS)}")
            changes[n] = replace(getattr(self, n), enabled=on)
        return replace(self, **changes)

    def to_json_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for n in _KINDS:
            obj = getattr(self, n)
            out[n] = {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v) for f in fields(obj)}
        return out


#: names of the components, in order
COMPONENTS: tuple[str, ...] = tuple(_KINDS)


# sensor ---------------------------------------------------------------------


def flicker_coefficients(sn: SensorNoise, rate_hz: float) -> tuple[tuple[float, float], ...]:
    """Per pole (a, b): ``y_k = a·y_{k−1} + b·n_k`` with stationary std flicker_std/√poles."""
    sigma = sn.flicker_std_n / math.sqrt(len(sn.flicker_tau_s))
    out = []
    for tau in sn.flicker_tau_s:
        a = math.exp(-1.0 / (rate_hz * tau))
        out.append((a, sigma * math.sqrt(max(0.0, 1.0 - a * a))))
    return tuple(out)


def flicker_initial(sn: SensorNoise, seed: int) -> tuple[float, ...]:
    """Stationary start of the flicker poles (drawn from the seed)."""
    sigma = sn.flicker_std_n / math.sqrt(len(sn.flicker_tau_s))
    return tuple(sigma * normal(seed, STREAM_FLICKER, (1 << 40) + i) for i in range(len(sn.flicker_tau_s)))


def flicker_step(coeffs: tuple[tuple[float, float], ...], state: tuple[float, ...], seed: int, k: int
                 ) -> tuple[tuple[float, ...], float]:
    """Advance the flicker poles to sample ``k``; returns (state, noise N)."""
    new = tuple(a * y + b * normal(seed, STREAM_FLICKER, k * 8 + i) for i, ((a, b), y) in enumerate(zip(coeffs, state)))
    return new, sum(new)


def gauge_reading_n(sn: SensorNoise, seed: int, k: int, force_n: float) -> float:
    """Fz of sample k from the gauge channels: share + own white noise, quantised per channel (N)."""
    n = len(sn.gauge_weights)
    root = math.sqrt(n)
    sigma = sn.white_std_n / root
    share = force_n / n
    out = 0.0
    for j, w in enumerate(sn.gauge_weights):
        y = share + sigma * normal(seed, STREAM_WHITE, k * 16 + j)
        c = sn.count_n * w / root
        out += c * round(y / c) if c > 0.0 else y
    return out


def thermal_drift_n(td: ThermalDrift, t_s: float) -> float:
    """Zero drift at rig time ``t_s`` (N; 0 at t = 0)."""
    t0, tau = td.time_since_power_on_s, td.warmup_tau_s
    warm = td.warmup_k * (math.exp(-t0 / tau) - math.exp(-(t0 + t_s) / tau))
    return td.coeff_n_per_k * (warm + td.ambient_rate_k_per_s * t_s)


# axis transmission ----------------------------------------------------------


def screw_phases(seed: int) -> tuple[float, float]:
    """Phases (rad) of the lead error and of the step error (the screw's angle at the start)."""
    return 2.0 * math.pi * uniform(seed, STREAM_PHASE, 0), 2.0 * math.pi * uniform(seed, STREAM_PHASE, 1)


def transmission_error_m(ls: LeadScrew, phases: tuple[float, float], nut_m: float) -> float:
    """Carriage position minus nominal screw position, without the play (m)."""
    rev = 2.0 * math.pi * nut_m / ls.lead_m
    return (ls.periodic_error_m * math.sin(rev + phases[0])
            + ls.step_error_m * math.sin(rev * ls.steps_per_rev / 4.0 + phases[1]))


def backlash_offset(ls: LeadScrew, offset_m: float, nut_step_m: float, load_n: float, friction_n: float,
                    k_contact_n_per_m: float, k_tissue_n_per_m: float) -> float:
    """New carriage-minus-nut offset inside the play ``[−β/2, β/2]``.

    ``load_n``: external force on the carriage toward +x (tissue tension −
    contact push). While it exceeds the guide friction the carriage is
    pressed onto the nut's flank on that side, moving (massless) only as far
    as the load stays above the friction against the stiffness that resists
    it (contact + tissue); otherwise friction holds the carriage and the nut
    crosses the play (a play operator on the nut position). So the play
    shows only where the friction outweighs the tissue (one 6 g strip) and
    when the contact force overtakes the tension.
    """
    half = 0.5 * ls.backlash_m
    o = offset_m - nut_step_m  # carriage held, nut moves
    if abs(load_n) > friction_n:
        target = half if load_n > 0.0 else -half
        room = (abs(load_n) - friction_n) / max(k_contact_n_per_m + k_tissue_n_per_m, 1e-9)
        o = min(o + room, target) if target > o else max(o - room, target)
    return half if o > half else (-half if o < -half else o)


# stick-slip ------------------------------------------------------------------


def stick_threshold_mu(ss: StickSlip, seed: int, event: int) -> float:
    """Static friction coefficient of stick event ``event``: μ_k + a log-normal excess (mean μ_s − μ_k)."""
    excess = ss.mu_static - ss.mu_kinetic
    cv = ss.mu_static_cv
    if cv <= 0.0 or excess <= 0.0:
        return ss.mu_static
    sigma = math.sqrt(math.log1p(cv * cv))
    return ss.mu_kinetic + excess * math.exp(sigma * normal(seed, STREAM_STICK, event) - 0.5 * sigma * sigma)


def slip_target_difference(ss: StickSlip, tension_n: float, sign: float, mu_static: float) -> float:
    """Tension difference across the edge right after a slip (undamped slider: overshoot to 2μ_k − μ_s)."""
    return sign * (2.0 * ss.mu_kinetic - mu_static) * ss.wrap_angle_rad * tension_n


# frame ------------------------------------------------------------------------


def frame_discrete(fv: FrameVibration, period_s: float) -> tuple[tuple[float, float, float, float],
                                                                   tuple[float, float]]:
    """Exact ZOH discretisation of the frame mode: (A 2×2 row-major, B) for x = [y, ẏ], u = force on frame."""
    from scipy.linalg import expm

    w = 2.0 * math.pi * fv.frame_hz
    z = fv.frame_damping
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
    b = np.array([[0.0], [1.0 / fv.frame_mass_kg]])
    m = np.zeros((3, 3))
    m[:2, :2] = a * period_s
    m[:2, 2:] = b * period_s
    e = expm(m)
    ad, bd = e[:2, :2], e[:2, 2]
    return (float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1])), (float(bd[0]), float(bd[1]))


def frame_acceleration(fv: FrameVibration, y: float, ydot: float, force_n: float) -> float:
    w = 2.0 * math.pi * fv.frame_hz
    return force_n / fv.frame_mass_kg - w * w * y - 2.0 * fv.frame_damping * w * ydot


def frame_updfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]
                 ) -> NDArray[np.float64]:
    """Frame mode, python-control convention: ``x = [y_m, ydot_mps]``, ``u = [force on frame N]``."""
    fv: FrameVibration = params["vibration"]
    y, yd = float(x[0]), float(x[1])
    return np.array([yd, frame_acceleration(fv, y, yd, float(np.asarray(u).reshape(-1)[0]))])


def frame_outfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]
                 ) -> NDArray[np.float64]:
    """The frame's contribution to Fz: ``−m_payload · ÿ`` (N)."""
    fv: FrameVibration = params["vibration"]
    return np.array([-params["payload_mass_kg"] * frame_acceleration(fv, float(x[0]), float(x[1]),
                                                                     float(np.asarray(u).reshape(-1)[0]))])
