"""Configuration of the slave: admittance, estimator, limits, clamp, watchdogs.

Every value is SI with its unit in the name; every dataclass is frozen and
validated in ``__post_init__`` so a bad value is refused at start-up with a
:class:`~teleop.core.errors.ConfigError` that names the field and its unit. Files
(``--config FILE``) are TOML or JSON with one table per section, e.g.::

    control_rate_hz = 1000
    [admittance]
    damping_n_s_per_m = 1500
    [limits]
    max_decel_mps2 = 1.0

Whether a configuration is inside the *proven* stable region is a separate,
heavier check: :func:`teleop.slave.stability.require_stable`.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

__all__ = [
    "AdmittanceParams",
    "ClampParams",
    "EstimatorParams",
    "LimitParams",
    "SlaveConfig",
    "WatchdogParams",
    "load_config",
]


@dataclass(frozen=True, slots=True)
class AdmittanceParams:
    """The virtual dynamics the axis follows (docs/stability.md).

    ``M_d·dv/dt + D_d·v + K_d·(x − x_ref) = F_cmd − F_load`` with
    ``F_load = −(Fz − F_tare)``: the force the environment opposes to motion
    along +x, measured relative to the tare taken when the operator starts
    a motion.
    """

    mass_kg: float = 3.0  #: M_d, virtual mass
    damping_n_s_per_m: float = 2000.0  #: D_d, virtual damping: 9 mm/s ↔ 18 N of command
    stiffness_n_per_m: float = 0.0  #: K_d, optional virtual spring to the tare position

    def __post_init__(self) -> None:
        check_number(self, "mass_kg", "kg", lo=0.0, lo_open=True)
        check_number(self, "damping_n_s_per_m", "N·s/m", lo=0.0, lo_open=True)
        check_number(self, "stiffness_n_per_m", "N/m", lo=0.0)


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Kalman force estimator (constant-rate model, docs/stability.md).

    The state is (Fz, dFz/dt); the model is a random walk of the force rate
    (white force jerk with spectral density ``jerk_psd``). Between samples the
    controller uses the prediction extrapolated to the current time.
    """

    noise_n: float = 0.01  #: σ of the sensor's white noise (Nano-17 class: ~1/160 N resolution)
    jerk_psd_n2_s3: float = 2.0e3  #: q: spectral density of d²F/dt², (N/s²)²/Hz
    extrapolate: bool = True  #: predict to "now" (compensates sample hold and latency)

    def __post_init__(self) -> None:
        check_number(self, "noise_n", "N", lo=0.0, lo_open=True)
        check_number(self, "jerk_psd_n2_s3", "N²/s³", lo=0.0, lo_open=True)
        if not isinstance(self.extrapolate, bool):
            raise ConfigError(f"extrapolate = {self.extrapolate!r}: must be true or false")


@dataclass(frozen=True, slots=True)
class LimitParams:
    """Motion and force limits enforced on every setpoint."""

    max_speed_mps: float = 0.012  #: |v| limit (the paper's speeds are 1–9 mm/s)
    max_accel_mps2: float = 0.2  #: rate limit while |v| grows
    max_decel_mps2: float = 0.5  #: rate limit while |v| falls: clamp, HOLD and stops use it (≤ the drive's ramp)
    pos_min_m: float = -0.03  #: soft limit, drive encoder frame
    pos_max_m: float = 0.03
    pos_limit_tolerance_m: float = 0.0005  #: beyond a soft limit by this → POSITION_LIMIT fault
    force_limit_n: float = 30.0  #: |Fz| above this → HOLD, motion that relieves it allowed
    force_limit_hysteresis_n: float = 2.0  #: |Fz| must fall this far below the limit to clear
    drive_force_limit_n: float = 80.0  #: motor force limit sent to the drive with each command

    def __post_init__(self) -> None:
        check_number(self, "max_speed_mps", "m/s", lo=0.0, lo_open=True, hi=1.0)
        check_number(self, "max_accel_mps2", "m/s²", lo=0.0, lo_open=True)
        check_number(self, "max_decel_mps2", "m/s²", lo=0.0, lo_open=True)
        check_number(self, "pos_min_m", "m")
        check_number(self, "pos_max_m", "m")
        check_number(self, "pos_limit_tolerance_m", "m", lo=0.0)
        check_number(self, "force_limit_n", "N", lo=0.0, lo_open=True)
        check_number(self, "force_limit_hysteresis_n", "N", lo=0.0)
        check_number(self, "drive_force_limit_n", "N", lo=0.0, lo_open=True)
        if self.pos_max_m <= self.pos_min_m:
            raise ConfigError(
                f"pos_max_m = {self.pos_max_m} m: must be greater than pos_min_m = {self.pos_min_m} m"
            )
        if self.max_decel_mps2 < self.max_accel_mps2:
            raise ConfigError(
                f"max_decel_mps2 = {self.max_decel_mps2} m/s²: must be >= max_accel_mps2 = "
                f"{self.max_accel_mps2} m/s² (a stop may never be slower than a start)"
            )
        if self.force_limit_hysteresis_n >= self.force_limit_n:
            raise ConfigError(
                f"force_limit_hysteresis_n = {self.force_limit_hysteresis_n} N: must be below "
                f"force_limit_n = {self.force_limit_n} N"
            )

    @property
    def stop_time_s(self) -> float:
        """Longest stop from the speed limit at the deceleration limit."""
        return self.max_speed_mps / self.max_decel_mps2


#: ``ClampParams.approach_envelope`` choices
APPROACH_ENVELOPES = ("by-detector", "slope-ratio", "motion-aware")


@dataclass(frozen=True, slots=True)
class ClampParams:
    """The collision clamp (issue 5 item 3)."""

    clamp_speed_mps: float = 0.0  #: v_clamp: max speed toward +x while clamped (seating creep)
    release_retract_m: float = 0.002  #: retract this far from the clamp position to release
    unarmed_speed_mps: float = 0.0  #: max speed toward +x while the detector warms up
    #: Approach envelope (docs/safety.md, "keeping the detector valid"): the slope ratio cannot
    #: tell a collision from a speed-up, so toward +x the speed may not exceed
    #: max(onset_speed_mps, approach_speed_ratio × the lowest speed of the detector's span).
    onset_speed_mps: float = 0.001  #: approach onset speed: the paper's slowest, where A is calibrated
    approach_speed_ratio: float = 3.0  #: max speed-up within one detector span (a+b samples)
    #: Which onset applies: "by-detector" (default) — ``motion_onset_speed_mps`` for a detector that
    #: reads the drive's motion (``needs_motion``: it relates force to travel, a speed-up is no
    #: stiffness change), ``onset_speed_mps`` for the force-only ones (the slope ratio);
    #: "slope-ratio" — ``onset_speed_mps`` whatever the detector; "motion-aware" — always the lifted one.
    approach_envelope: str = "by-detector"
    #: approach onset speed for the motion-aware detectors (docs/safety.md: the evidence for 5 mm/s)
    motion_onset_speed_mps: float = 0.005

    def __post_init__(self) -> None:
        check_number(self, "clamp_speed_mps", "m/s", lo=0.0, hi=0.002)
        check_number(self, "release_retract_m", "m", lo=0.0, lo_open=True, hi=0.05)
        check_number(self, "unarmed_speed_mps", "m/s", lo=0.0, hi=0.002)
        check_number(self, "onset_speed_mps", "m/s", lo=0.0, lo_open=True, hi=0.005)
        check_number(self, "approach_speed_ratio", "(ratio)", lo=1.0, hi=5.0)
        check_number(self, "motion_onset_speed_mps", "m/s", lo=0.0, lo_open=True, hi=0.012)
        if self.approach_envelope not in APPROACH_ENVELOPES:
            raise ConfigError(f"approach_envelope = {self.approach_envelope!r}: must be one of "
                              f"{', '.join(repr(e) for e in APPROACH_ENVELOPES)}")

    def onset_for(self, needs_motion: bool) -> float:
        """The approach onset speed (m/s) for a detector that does (not) read the drive's motion."""
        if self.approach_envelope == "motion-aware" or (self.approach_envelope == "by-detector" and needs_motion):
            return self.motion_onset_speed_mps
        return self.onset_speed_mps


@dataclass(frozen=True, slots=True)
class WatchdogParams:
    """Time-outs of the supervisor (docs/safety.md, fault table)."""

    heartbeat_timeout_s: float = 0.05  #: master heartbeat missing → HOLD
    command_timeout_s: float = 0.05  #: no operator command → HOLD
    stale_sensor_periods: float = 3.0  #: no force sample for this many sensor periods → HOLD
    axis_state_timeout_s: float = 0.05  #: no drive telemetry → plant link lost (FAULT)
    standstill_speed_mps: float = 1e-4  #: |v| below this counts as stopped
    fault_disable_after_s: float = 0.2  #: FAULT: hold this long after standstill, then disable
    #: the rig acknowledges commands later than this (RIG_AXIS_STATE.command_seq) …
    rig_ack_timeout_s: float = 0.04
    rig_ack_sustain_s: float = 0.02  #: … for this long → RIG_LINK_DELAYED (HOLD)
    drive_mismatch_s: float = 0.1  #: the drive disagrees with every recent command this long → DRIVE_MISMATCH

    def __post_init__(self) -> None:
        check_number(self, "heartbeat_timeout_s", "s", lo=0.0, lo_open=True, hi=1.0)
        check_number(self, "command_timeout_s", "s", lo=0.0, lo_open=True, hi=1.0)
        check_number(self, "stale_sensor_periods", "sensor periods", lo=1.0, hi=10.0)
        check_number(self, "axis_state_timeout_s", "s", lo=0.0, lo_open=True, hi=1.0)
        check_number(self, "standstill_speed_mps", "m/s", lo=0.0, lo_open=True)
        check_number(self, "fault_disable_after_s", "s", lo=0.0)
        check_number(self, "rig_ack_timeout_s", "s", lo=0.002, hi=0.5)
        check_number(self, "rig_ack_sustain_s", "s", lo=0.0, hi=0.5)
        check_number(self, "drive_mismatch_s", "s", lo=0.01, hi=1.0)


@dataclass(frozen=True, slots=True)
class SlaveConfig:
    """Everything the slave core needs; SI units throughout."""

    control_rate_hz: float = 1000.0
    sensor_rate_hz: float = 100.0  #: nominal force-sensor rate (the paper's Nano-17 at 100 Hz)
    sensor_latency_s: float = 0.002  #: nominal sensor→slave transport latency (for prediction)
    sensor_latency_max_s: float = 0.005  #: the stability proof covers latencies up to this
    neutral_band_n: float = 0.05  #: |F_cmd| at or below this: operator neutral → stop and hold
    feedback_rate_hz: float = 500.0
    status_rate_hz: float = 10.0
    hold_mode: str = "position"  #: at standstill hold in drive POSITION mode ("position") or VELOCITY 0
    admittance: AdmittanceParams = field(default_factory=AdmittanceParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    limits: LimitParams = field(default_factory=LimitParams)
    clamp: ClampParams = field(default_factory=ClampParams)
    watchdog: WatchdogParams = field(default_factory=WatchdogParams)
    #: the collision detector, a registry key (detection.keys.KEYS; "default": the production detector)
    detector: str = "default"
    #: its threshold in the detector's score units; None: the registry's default for the detector and sensor
    detector_threshold: float | None = None
    #: force-sensor noise σ including quantisation (N), from the datasheet or a bias check; the
    #: model-based detectors scale their tests with it (Nano-17-like sensor: about 5 mN)
    sensor_noise_n: float = 0.005

    def __post_init__(self) -> None:
        check_number(self, "control_rate_hz", "Hz", lo=50.0, hi=20000.0)
        check_number(self, "sensor_rate_hz", "Hz", lo=10.0, hi=20000.0)
        check_number(self, "sensor_latency_s", "s", lo=0.0, hi=0.1)
        check_number(self, "sensor_latency_max_s", "s", lo=0.0, hi=0.1)
        check_number(self, "neutral_band_n", "N", lo=0.0)
        check_number(self, "feedback_rate_hz", "Hz", lo=0.0, lo_open=True)
        check_number(self, "status_rate_hz", "Hz", lo=0.0, lo_open=True)
        if self.hold_mode not in ("position", "velocity"):
            raise ConfigError(f"hold_mode = {self.hold_mode!r}: must be 'position' or 'velocity'")
        ratio = self.control_rate_hz / self.sensor_rate_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(
                f"sensor_rate_hz = {self.sensor_rate_hz} Hz: control_rate_hz = "
                f"{self.control_rate_hz} Hz must be an integer multiple of it (the stability "
                "proof lifts the multirate loop over whole sensor periods)"
            )
        if self.sensor_latency_s > self.sensor_latency_max_s:
            raise ConfigError(
                f"sensor_latency_s = {self.sensor_latency_s} s: must not exceed "
                f"sensor_latency_max_s = {self.sensor_latency_max_s} s"
            )
        for name, cls in (("admittance", AdmittanceParams), ("estimator", EstimatorParams),
                          ("limits", LimitParams), ("clamp", ClampParams),
                          ("watchdog", WatchdogParams)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"{name}: must be a {cls.__name__}")
        from detection.keys import KEYS

        if not isinstance(self.detector, str) or self.detector not in KEYS:
            raise ConfigError(f"detector = {self.detector!r}: must be a registry key, one of {', '.join(KEYS)}")
        if self.detector_threshold is not None:
            check_number(self, "detector_threshold", "(score units)")
        check_number(self, "sensor_noise_n", "N", lo=0.0, lo_open=True, hi=1.0)
        for name in ("heartbeat_timeout_s", "command_timeout_s"):
            # the watchdog reacts in the last period inside the timeout: it needs at least two
            if getattr(self.watchdog, name) < 2.0 / self.control_rate_hz:
                raise ConfigError(
                    f"{name} = {getattr(self.watchdog, name)} s: must be at least two control "
                    f"periods ({2.0 / self.control_rate_hz} s at {self.control_rate_hz} Hz)"
                )
        if self.clamp.clamp_speed_mps > self.limits.max_speed_mps:
            raise ConfigError(
                f"clamp_speed_mps = {self.clamp.clamp_speed_mps} m/s: must not exceed "
                f"max_speed_mps = {self.limits.max_speed_mps} m/s"
            )

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def sensor_period_s(self) -> float:
        return 1.0 / self.sensor_rate_hz

    @property
    def substeps(self) -> int:
        """Control periods per sensor period."""
        return int(round(self.control_rate_hz / self.sensor_rate_hz))

    @property
    def force_stale_s(self) -> float:
        """Age of the newest force sample beyond which force is stale."""
        return self.watchdog.stale_sensor_periods * self.sensor_period_s

    def to_json_dict(self) -> dict[str, Any]:
        """The configuration as plain JSON values (units in the key names)."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: dict[str, Any], *, source: str = "config") -> SlaveConfig:
        """Build from nested mappings (a parsed TOML/JSON file); unknown keys are refused."""
        sections: dict[str, type[Any]] = {
            "admittance": AdmittanceParams,
            "estimator": EstimatorParams,
            "limits": LimitParams,
            "clamp": ClampParams,
            "watchdog": WatchdogParams,
        }
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: must be a table of settings")
        top = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in top:
                raise ConfigError(f"{source}: unknown setting {_one_line(repr(key), 40)} (known: {', '.join(sorted(top))})")
            if key in sections:
                section = sections[key]
                if not isinstance(value, dict):
                    raise ConfigError(f"{source}: [{key}] must be a table")
                known = {f.name for f in fields(section)}
                for sub in value:
                    if sub not in known:
                        raise ConfigError(
                            f"{source}: unknown setting {key}.{_one_line(sub, 40)} (known: {', '.join(sorted(known))})"
                        )
                try:
                    kwargs[key] = section(**value)
                except ConfigError as exc:
                    # the file says "limits.max_decel_mps2", not "LimitParams.max_decel_mps2"
                    msg = _one_line(str(exc).removeprefix(f"{section.__name__}."), 300)
                    raise ConfigError(f"{source}: {key}.{msg}") from None
                except (TypeError, ValueError, OverflowError, RecursionError) as exc:
                    # a value of a type no check foresaw: still one line naming the section, never a traceback
                    raise ConfigError(f"{source}: [{key}]: {type(exc).__name__}: {_one_line(str(exc))}") from None
            else:
                kwargs[key] = value
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {_one_line(str(exc).removeprefix(f'{cls.__name__}.'), 300)}") from None
        except (TypeError, ValueError, OverflowError, RecursionError) as exc:
            raise ConfigError(f"{source}: {type(exc).__name__}: {_one_line(str(exc))}") from None


def load_config(path: str | Path) -> SlaveConfig:
    """Read a TOML (``.toml``) or JSON file into a validated :class:`SlaveConfig`."""
    p = Path(path)
    kind = "JSON" if p.suffix.lower() == ".json" else "TOML"
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the configuration: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start:exc.start + 1]!r})") from None
    try:
        data = json.loads(text) if kind == "JSON" else tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{p}: not valid {kind}: nested too deeply") from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:  # also integers of > 4300 digits
        raise ConfigError(f"{p}: not valid {kind}: {_one_line(str(exc))}") from None
    return SlaveConfig.from_mapping(data, source=str(p))


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"
