"""The slave's configuration against what the rig says of itself (RIG_AXIS_CONFIG, RIG_SENSOR_CONFIG).

``fracture-teleop slave`` calls :func:`check_config_against_rig` once the rig
has answered and before the first command that could enable the drive: a
configuration the drive would refuse or could not follow is a one-line
:class:`~teleop.core.errors.ConfigError` (exit 2), never a run that ends in
PLANT_FAULT. The lockstep session checks the same limits against the
simulated rig's parameters (:func:`teleop.studies.lockstep.check_config_for_rig`).
"""

from __future__ import annotations

from plant.description import RigDescription, axis_mismatch
from plant.dialect.convert import AxisConfig, SensorConfig
from teleop.core.errors import ConfigError
from teleop.slave.config import SlaveConfig

__all__ = ["check_config_against_rig"]


def check_config_against_rig(config: SlaveConfig, axis: AxisConfig, sensor: SensorConfig | None = None,
                              rig: RigDescription | None = None) -> None:
    """Refuse ``config`` if the rig's drive (or sensor) cannot carry it out, or ``rig`` (the description
    the stability proof used) if its axis is not the one this rig reports.

    Raises
    ------
    ConfigError
        Naming the slave's setting, its value and the rig's limit (field of
        RIG_AXIS_CONFIG / RIG_SENSOR_CONFIG it came from).
    """
    lim = config.limits
    problems: list[str] = []
    if lim.max_speed_mps > axis.vel_max_mps:
        problems.append(f"limits.max_speed_mps {lim.max_speed_mps:g} m/s vs rig max {axis.vel_max_mps:g} m/s "
                        "(RIG_AXIS_CONFIG.vel_max_mps)")
    if lim.drive_force_limit_n > axis.force_max_n:
        problems.append(f"limits.drive_force_limit_n {lim.drive_force_limit_n:g} N vs rig max {axis.force_max_n:g} N "
                        "(RIG_AXIS_CONFIG.force_max_n)")
    if lim.pos_min_m < axis.pos_min_m or lim.pos_max_m > axis.pos_max_m:
        problems.append(f"limits.pos_min_m/pos_max_m [{lim.pos_min_m:g}, {lim.pos_max_m:g}] m outside the rig's travel "
                        f"[{axis.pos_min_m:g}, {axis.pos_max_m:g}] m (RIG_AXIS_CONFIG.pos_min_m/pos_max_m)")
    if axis.vel_ramp_mps2 > 0.0 and lim.max_decel_mps2 > axis.vel_ramp_mps2 * (1.0 + 1e-6):
        problems.append(f"limits.max_decel_mps2 {lim.max_decel_mps2:g} m/s² vs the drive's velocity ramp "
                        f"{axis.vel_ramp_mps2:g} m/s² (RIG_AXIS_CONFIG.vel_ramp_mps2): a faster stop would not be followed")
    if axis.state_rate_hz > 0.0 and 2.0 / axis.state_rate_hz > config.watchdog.axis_state_timeout_s:
        problems.append(f"watchdog.axis_state_timeout_s {config.watchdog.axis_state_timeout_s:g} s vs the rig's axis "
                        f"state every {1e3 / axis.state_rate_hz:g} ms (RIG_AXIS_CONFIG.state_rate_hz): needs two per timeout")
    if sensor is not None and abs(config.sensor_rate_hz - sensor.sample_rate_hz) > 1e-6 * sensor.sample_rate_hz:
        problems.append(f"sensor_rate_hz {config.sensor_rate_hz:g} Hz vs the rig's sensor at {sensor.sample_rate_hz:g} Hz "
                        "(RIG_SENSOR_CONFIG.sample_rate_hz)")
    if rig is not None:
        problems += [f"rig description {rig.name!r}: {p}" for p in axis_mismatch(
            rig, axis.pos_min_m, axis.pos_max_m, axis.vel_max_mps, axis.force_max_n)]
    if problems:
        raise ConfigError("configuration refused by the rig's limits: " + "; ".join(problems))
