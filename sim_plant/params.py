"""Configuration of the simulated rig: frozen, validated, SI units in the names.

Every default is derived in ``docs/sim_plant.md`` (source or calibration for
each). The four sub-configurations map one-to-one on the physical parts of the
paper's bench (Sec. 3.1): soft-tissue strips, the bone-on-bone contact with its
K-wire fixation, the linear axis with its drive, and the ATI Nano-17 sensor.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from plant.description import DriveModel
from sim_plant.disturbances import Disturbances
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

#: mass of one muscle strip in the paper's bench (Sec. 3.1: 6 ± 0.2 g)
STRIP_MASS_KG = 0.006
#: initial tension per strip (Sec. 3.3: F_start = 0.8 n_t N)
STRIP_TENSION_N = 0.8


@dataclass(frozen=True, slots=True)
class TissueParams:
    """Soft tissue: ``n_strips`` three-element strips (Eq. 1) in parallel.

    Each strip is a spring ``k_series_n_per_m`` (the paper's K_t2) in series
    with a Kelvin element (spring ``k_kelvin_n_per_m`` = K_t1 parallel to the
    dashpot ``eta_n_s_per_m`` = η_t). The paper sets K_t1 = K_t2.

    Parameters
    ----------
    n_strips : int
        Number of 6 g muscle strips (tissue mass / 6 g).
    k_series_n_per_m, k_kelvin_n_per_m, eta_n_s_per_m : float
        Nominal per-strip constants (N/m, N/m, N·s/m).
    initial_tension_n : float
        Tension per strip at the start position (N), set by the adjusting
        screw; the total is ``initial_tension_n * n_strips``.
    variability_cv : float
        Coefficient of variation of each strip's stiffness and viscosity,
        drawn per strip from the seed (log-normal, dimensionless).
    softening_per_cycle : float
        Fractional stiffness/viscosity loss per earlier stretch cycle (creep
        and softening with repeated stretching, paper Sec. 4.1), 0 … 0.5.
    prior_cycles : tuple of int
        Earlier stretch cycles per strip (empty: none). Its length must be
        ``n_strips`` when given.
    slow_stiffness_n_per_m, slow_tau_s : float
        Optional long-term relaxation of muscle beyond Eq. 1: a Maxwell arm
        (spring in series with a dashpot of time constant ``slow_tau_s``) in
        parallel with each strip. 0 (default) is the paper's Eq. 1; the
        realistic rig uses it (docs/sim_plant.md: soft tissue relaxes over
        many time scales, quasi-linear viscoelasticity).
    """

    n_strips: int = 1
    k_series_n_per_m: float = 300.0
    k_kelvin_n_per_m: float = 300.0
    eta_n_s_per_m: float = 240.0
    initial_tension_n: float = STRIP_TENSION_N
    variability_cv: float = 0.08
    softening_per_cycle: float = 0.0
    prior_cycles: tuple[int, ...] = ()
    slow_stiffness_n_per_m: float = 0.0
    slow_tau_s: float = 15.0

    def __post_init__(self) -> None:
        check_number(self, "n_strips", "strips", lo=1, hi=64, integer=True)
        check_number(self, "slow_stiffness_n_per_m", "N/m", lo=0.0, hi=1e5)
        check_number(self, "slow_tau_s", "s", lo=0.01, hi=1e5)
        check_number(self, "k_series_n_per_m", "N/m", lo=0.0, lo_open=True)
        check_number(self, "k_kelvin_n_per_m", "N/m", lo=0.0, lo_open=True)
        check_number(self, "eta_n_s_per_m", "N·s/m", lo=0.0, lo_open=True)
        check_number(self, "initial_tension_n", "N", lo=0.0)
        check_number(self, "variability_cv", "(fraction)", lo=0.0, hi=0.5)
        check_number(self, "softening_per_cycle", "(fraction per cycle)", lo=0.0, hi=0.5)
        cycles = tuple(self.prior_cycles)
        if cycles and (len(cycles) != self.n_strips or any(
                isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in cycles)):
            raise ConfigError(
                f"TissueParams.prior_cycles = {cycles!r} cycles: needs one non-negative integer per strip "
                f"({self.n_strips})")
        object.__setattr__(self, "prior_cycles", cycles)

    @property
    def mass_kg(self) -> float:
        return self.n_strips * STRIP_MASS_KG

    @property
    def tau_s(self) -> float:
        """Relaxation time constant of Eq. 2, η/(K_t1 + K_t2) (s)."""
        return self.eta_n_s_per_m / (self.k_series_n_per_m + self.k_kelvin_n_per_m)


@dataclass(frozen=True, slots=True)
class ContactParams:
    """Unilateral bone-on-bone contact: three-element model of Eq. 4–5.

    The contact acts only while the gap is closed (``pos_m > contact_pos_m``).
    ``k_elastic_n_per_m`` is the instantaneous (series) stiffness K_m of the
    whole chain bone boss + K-wire fixations along x; ``k_kelvin_n_per_m``
    and ``eta_n_s_per_m`` form the Kelvin element (paper: equal springs).
    Use :func:`sim_plant.contact.contact_from_geometry` to derive them from
    the collision area and angle.
    """

    contact_pos_m: float = 0.0
    k_elastic_n_per_m: float = 6.0e4
    k_kelvin_n_per_m: float = 6.0e4
    eta_n_s_per_m: float = 2.4e3

    def __post_init__(self) -> None:
        check_number(self, "contact_pos_m", "m", lo=-1.0, hi=1.0)
        check_number(self, "k_elastic_n_per_m", "N/m", lo=0.0, lo_open=True, hi=1e9)
        check_number(self, "k_kelvin_n_per_m", "N/m", lo=0.0, lo_open=True, hi=1e9)
        check_number(self, "eta_n_s_per_m", "N·s/m", lo=0.0, lo_open=True, hi=1e9)

    @property
    def tau_s(self) -> float:
        """Relaxation time constant of Eq. 5, η_m/(K_m1 + K_m2) (s)."""
        return self.eta_n_s_per_m / (self.k_elastic_n_per_m + self.k_kelvin_n_per_m)


@dataclass(frozen=True, slots=True)
class AxisParams:
    """Linear axis (carriage + fixture + distal fragment) and its drive.

    The drive runs a discrete PID position loop with velocity feed-forward at
    ``servo_rate_hz`` behind a trajectory generator (velocity ramp at
    ``accel_limit_mps2``); gains follow from ``bandwidth_hz`` (triple pole).
    ``kinematic=True`` replaces the servo and mass by an ideal axis that
    follows the trajectory exactly (the paper's "uniform speed" assumption;
    used for the Eq. 2 / Eq. 5 agreement).
    """

    carriage_mass_kg: float = 1.0
    payload_mass_kg: float = 0.2  #: moving mass beyond the sensor (fixture + fragment)
    viscous_n_s_per_m: float = 10.0
    coulomb_n: float = 2.0
    static_friction_n: float = 2.5
    motor_force_limit_n: float = 150.0
    max_vel_mps: float = 0.05
    accel_limit_mps2: float = 0.5
    decel_limit_mps2: float = 1.0  #: stop ramp on timeout / limits
    encoder_resolution_m: float = 1.0e-8
    servo_rate_hz: float = 2000.0
    bandwidth_hz: float = 40.0
    vel_filter_hz: float = 150.0
    travel_min_m: float = -0.05
    travel_max_m: float = 0.05
    command_timeout_s: float = 0.1
    following_error_limit_m: float = 0.002
    brake_force_n: float = 100.0
    state_rate_hz: float = 1000.0
    contact_substeps: int = 4
    kinematic: bool = False

    def __post_init__(self) -> None:
        check_number(self, "carriage_mass_kg", "kg", lo=0.0, lo_open=True, hi=1e3)
        check_number(self, "payload_mass_kg", "kg", lo=0.0, hi=1e3)
        check_number(self, "viscous_n_s_per_m", "N·s/m", lo=0.0)
        check_number(self, "coulomb_n", "N", lo=0.0)
        check_number(self, "static_friction_n", "N", lo=0.0)
        if self.static_friction_n < self.coulomb_n:
            raise ConfigError(
                f"AxisParams.static_friction_n = {self.static_friction_n:g} N: must be >= coulomb_n "
                f"({self.coulomb_n:g} N)")
        check_number(self, "motor_force_limit_n", "N", lo=0.0, lo_open=True)
        check_number(self, "max_vel_mps", "m/s", lo=0.0, lo_open=True)
        check_number(self, "accel_limit_mps2", "m/s²", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "decel_limit_mps2", "m/s²", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "encoder_resolution_m", "m", lo=0.0, hi=1e-3)
        check_number(self, "servo_rate_hz", "Hz", lo=100.0, hi=100_000.0)
        check_number(self, "bandwidth_hz", "Hz", lo=0.1, hi=self.servo_rate_hz / 10.0)
        check_number(self, "vel_filter_hz", "Hz", lo=1.0, hi=self.servo_rate_hz)
        check_number(self, "travel_min_m", "m", lo=-10.0, hi=10.0)
        check_number(self, "travel_max_m", "m", lo=-10.0, hi=10.0)
        if self.travel_min_m >= self.travel_max_m:
            raise ConfigError(f"AxisParams.travel_min_m = {self.travel_min_m:g} m: must be < travel_max_m")
        check_number(self, "command_timeout_s", "s", lo=0.0, lo_open=True, hi=60.0)
        check_number(self, "following_error_limit_m", "m", lo=0.0, lo_open=True)
        check_number(self, "brake_force_n", "N", lo=0.0)
        check_number(self, "state_rate_hz", "Hz", lo=1.0, hi=self.servo_rate_hz)
        check_number(self, "contact_substeps", "(count)", lo=1, hi=64, integer=True)
        if not isinstance(self.kinematic, bool):
            raise ConfigError(f"AxisParams.kinematic = {self.kinematic!r}: must be a bool")

    @property
    def mass_kg(self) -> float:
        return self.carriage_mass_kg + self.payload_mass_kg

    def drive_model(self) -> DriveModel:
        """The drive's servo as a rig description names it (:class:`plant.description.DriveModel`)."""
        return DriveModel(mass_kg=self.mass_kg, viscous_n_s_per_m=self.viscous_n_s_per_m,
                          bandwidth_hz=self.bandwidth_hz, vel_filter_hz=self.vel_filter_hz,
                          servo_rate_hz=self.servo_rate_hz)

    @property
    def servo_period_s(self) -> float:
        return 1.0 / self.servo_rate_hz

    def gains(self) -> tuple[float, float, float]:
        """(kp N/m, kd N·s/m, ki N/(m·s)): PID placing a triple pole at the bandwidth."""
        return self.drive_model().gains()


@dataclass(frozen=True, slots=True)
class SensorParams:
    """ATI Nano-17 (SI-25-0.25 calibration) as used in the paper, Fz only."""

    range_n: float = 35.0
    resolution_n: float = 1.0 / 160.0
    noise_std_n: float = 0.003
    bias_std_n: float = 0.01
    drift_rate_n_per_s: float = 2.0e-4
    drift_walk_n_per_sqrt_s: float = 5.0e-4
    rate_hz: float = 100.0
    latency_s: float = 0.002
    drop_probability: float = 0.0
    lowpass_hz: float = 0.0  #: first-order anti-aliasing filter of the electronics; 0 = off

    def __post_init__(self) -> None:
        check_number(self, "range_n", "N", lo=0.0, lo_open=True)
        check_number(self, "resolution_n", "N", lo=0.0)
        check_number(self, "noise_std_n", "N", lo=0.0)
        check_number(self, "bias_std_n", "N", lo=0.0)
        check_number(self, "drift_rate_n_per_s", "N/s")
        check_number(self, "drift_walk_n_per_sqrt_s", "N/√s", lo=0.0)
        check_number(self, "rate_hz", "Hz", lo=1.0, hi=20_000.0)
        check_number(self, "latency_s", "s", lo=0.0, hi=10.0)
        check_number(self, "drop_probability", "(probability)", lo=0.0, hi=0.5)
        check_number(self, "lowpass_hz", "Hz", lo=0.0, hi=1e5)

    def ideal(self) -> SensorParams:
        """The same sensor without noise, bias, drift, quantisation, latency or loss."""
        return SensorParams(range_n=self.range_n, resolution_n=0.0, noise_std_n=0.0, bias_std_n=0.0,
                            drift_rate_n_per_s=0.0, drift_walk_n_per_sqrt_s=0.0, rate_hz=self.rate_hz,
                            latency_s=0.0, drop_probability=0.0, lowpass_hz=0.0)


@dataclass(frozen=True, slots=True)
class RigParams:
    """The whole simulated rig.

    ``disturbances`` (:class:`sim_plant.disturbances.Disturbances`) are all
    off by default (the ideal rig); :func:`sim_plant.experiments.rig_params_for`
    builds the realistic rig unless told ``rig="ideal"``.
    """

    tissue: TissueParams = field(default_factory=TissueParams)
    contact: ContactParams = field(default_factory=ContactParams)
    axis: AxisParams = field(default_factory=AxisParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    disturbances: Disturbances = field(default_factory=Disturbances)

    def __post_init__(self) -> None:
        for f, kind in (("tissue", TissueParams), ("contact", ContactParams), ("axis", AxisParams),
                        ("sensor", SensorParams), ("disturbances", Disturbances)):
            if not isinstance(getattr(self, f), kind):
                raise ConfigError(f"RigParams.{f}: must be a {kind.__name__}")
        if not self.axis.travel_min_m <= self.contact.contact_pos_m <= self.axis.travel_max_m:
            raise ConfigError(
                f"ContactParams.contact_pos_m = {self.contact.contact_pos_m:g} m: must lie inside the axis "
                f"travel [{self.axis.travel_min_m:g}, {self.axis.travel_max_m:g}] m")

    def to_json_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for part in ("tissue", "contact", "axis", "sensor"):
            obj = getattr(self, part)
            out[part] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        out["tissue"]["prior_cycles"] = list(self.tissue.prior_cycles)
        out["disturbances"] = self.disturbances.to_json_dict()
        return out

    @property
    def realism(self) -> str:
        """"ideal" when no disturbance is on, "realistic" when those of the realistic rig are, else "custom"."""
        names = self.disturbances.enabled_names
        if not names:
            return "ideal"
        return "realistic" if names == Disturbances.realistic().enabled_names else "custom"


@dataclass(frozen=True, slots=True)
class Calibration:
    """The fitted constants of one rig (realistic or ideal); fitted by :mod:`sim_plant.calibration`."""

    k_tissue_n_per_m: float  #: K_t1 = K_t2 per strip
    tau_tissue_s: float  #: η_t / (K_t1 + K_t2)
    softening_per_cycle: float
    kwire_free_length_m: tuple[float, float, float, float]  #: femur of table 1 … 4
    #: long-term relaxation arm per strip as a fraction of K_t, and its time constant: assumed, not fitted
    slow_stiffness_ratio: float = 0.0
    slow_tau_s: float = 15.0

    def __post_init__(self) -> None:
        check_number(self, "slow_stiffness_ratio", "(ratio)", lo=0.0, hi=10.0)
        check_number(self, "slow_tau_s", "s", lo=0.01, hi=1e5)
        check_number(self, "k_tissue_n_per_m", "N/m", lo=1.0, hi=1e5)
        check_number(self, "tau_tissue_s", "s", lo=0.01, hi=100.0)
        check_number(self, "softening_per_cycle", "(fraction per cycle)", lo=0.0, hi=0.5)
        lengths = tuple(float(v) for v in self.kwire_free_length_m)
        if len(lengths) != 4 or not all(1e-3 <= v <= 0.5 for v in lengths):
            raise ConfigError(f"Calibration.kwire_free_length_m = {lengths!r} m: needs 4 lengths in 0.001 … 0.5")
        object.__setattr__(self, "kwire_free_length_m", lengths)

    @property
    def eta_n_s_per_m(self) -> float:
        return 2.0 * self.k_tissue_n_per_m * self.tau_tissue_s

    def kwire(self, specimen: int) -> float:
        return self.kwire_free_length_m[specimen - 1]

    def to_json_dict(self) -> dict[str, Any]:
        return {"k_tissue_n_per_m": self.k_tissue_n_per_m, "tau_tissue_s": self.tau_tissue_s,
                "eta_tissue_n_s_per_m": self.eta_n_s_per_m, "softening_per_cycle": self.softening_per_cycle,
                "kwire_free_length_m": list(self.kwire_free_length_m),
                "slow_stiffness_ratio": self.slow_stiffness_ratio, "slow_tau_s": self.slow_tau_s}
