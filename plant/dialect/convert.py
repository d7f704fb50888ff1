"""Conversions between dialect messages and :mod:`plant.interface` values.

The only place where wire fields meet in-process types: every node (the
hardware link, the simulated rig's server, tlog readers) converts here.

Time: ``t_s`` seconds <-> ``time_usec`` integer microseconds (rounded; the
wire cannot carry negative times). Floats travel as float32 and come back as
the shortest decimal with the same float32 value (0.05 stays 0.05).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from plant.commander import lease_or_timeout
from plant.dialect import load
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, SensorFlag

_U32 = 0xFFFFFFFF

#: channels of a sample that carries only Fz (the paper's rig)
FZ_ONLY = 4  # RIG_FT_CHANNEL_FZ


class ConversionError(ValueError):
    """A message decoded but holds values the interface types cannot represent."""


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """RIG_SENSOR_CONFIG: the force sensor's range, resolution and rate."""

    sample_rate_hz: float
    fz_range_n: float
    fz_resolution_n: float
    model: str = ""
    fxy_range_n: float = 0.0
    torque_range_nm: float = 0.0
    filter_cutoff_hz: float = 0.0
    channels: int = FZ_ONLY
    sensor_id: int = 0


@dataclass(frozen=True, slots=True)
class AxisConfig:
    """RIG_AXIS_CONFIG: the drive's limits; commands outside them are refused."""

    pos_min_m: float
    pos_max_m: float
    vel_max_mps: float
    accel_max_mps2: float
    force_max_n: float
    command_timeout_s: float
    state_rate_hz: float
    axis: int = 0
    vel_ramp_mps2: float = 0.0  #: the drive's velocity ramp (0: not reported)
    #: the commander lease (dialect version 2; 0: not reported, the lease is the command timeout)
    commander_lease_s: float = 0.0

    @property
    def lease_s(self) -> float:
        """The lease the rig applies: its reported lease, else its command timeout (plant.commander)."""
        return lease_or_timeout(self.commander_lease_s, self.command_timeout_s)


@dataclass(frozen=True, slots=True)
class RigStatus:
    """RIG_STATUS: faults, command counters and link-security counters of the rig."""

    t_s: float
    faults: DriveFault
    commands_accepted: int
    commands_refused: int
    command_timeouts: int
    last_refused_seq: int
    sig_unsigned_dropped: int
    sig_bad_dropped: int
    sig_replay_dropped: int
    rx_errors: int
    signing: bool
    #: commands refused because another source commands the drive (one commander at a time)
    commands_refused_busy: int = 0
    #: the commanding source: its session_id and MAVLink address; commander_system 0 = the drive is free
    commander_session: int = 0
    commander_system: int = 0
    commander_component: int = 0
    #: commands missing by sequence number (gaps per sender), MAVLink 2 extension field
    commands_lost: int = 0
    #: time since the commander's last command, rig clock (dialect version 2; 0 when free or not reported)
    commander_idle_s: float = 0.0

    @property
    def commanded(self) -> bool:
        """True while a source commands the drive."""
        return self.commander_system != 0


def usec(t_s: float) -> int:
    """Seconds -> wire microseconds (uint64)."""
    if not math.isfinite(t_s) or t_s < 0.0:
        raise ConversionError(f"time {t_s!r} s cannot go on the wire (needs a finite t_s >= 0)")
    return round(t_s * 1e6)


_F32 = struct.Struct("<f")


def _f(x: float) -> float:
    """A float32 off the wire as the shortest decimal that is the same float32.

    Without this, 0.05 sent as a limit comes back as 0.0500000007 and a drive
    comparing in double precision refuses a command at exactly its limit.
    """
    x = float(x)
    if not math.isfinite(x):
        return x
    packed = _F32.pack(x)
    for digits in (7, 8):
        y = float(f"{x:.{digits}g}")
        if _F32.pack(y) == packed:
            return y
    return x


def _ms16(t_s: float) -> int:
    """Seconds -> a uint16 of milliseconds, saturating (NaN: 0)."""
    return min(0xFFFF, max(0, round(t_s * 1e3))) if math.isfinite(t_s) else (0xFFFF if t_s > 0 else 0)


def _u32(value: int) -> int:
    return int(value) & _U32


def _mode(raw: int) -> AxisMode:
    try:
        return AxisMode(raw)
    except ValueError:
        raise ConversionError(f"unknown axis mode {raw}") from None


def _text(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace")
    return raw.split("\0", 1)[0]


# --- encode -----------------------------------------------------------------


def axis_command_msg(
    cmd: AxisCommand, target_system: int = 0, target_component: int = 0, axis: int = 0, session_id: int = 0
) -> Any:
    mav = load()
    return mav.MAVLink_rig_axis_command_message(
        session_id=_u32(session_id),
        time_usec=usec(cmd.t_s),
        seq=_u32(cmd.seq),
        setpoint=cmd.setpoint,
        vel_limit_mps=cmd.vel_limit_mps,
        force_limit_n=cmd.force_limit_n,
        target_system=target_system,
        target_component=target_component,
        axis=axis,
        mode=int(cmd.mode),
    )


def axis_state_msg(state: AxisState, command_seq: int | None = None, axis: int = 0) -> Any:
    """RIG_AXIS_STATE; ``command_seq`` defaults to the state's own (0 if it has none)."""
    if command_seq is None:
        command_seq = state.command_seq if state.command_seq is not None else 0
    mav = load()
    return mav.MAVLink_rig_axis_state_message(
        time_usec=usec(state.t_s),
        pos_m=state.pos_m,
        vel_mps=state.vel_mps,
        drive_force_n=state.drive_force_n,
        faults=_u32(state.faults),
        command_seq=_u32(command_seq),
        axis=axis,
        mode=int(state.mode),
    )


def force_sample_msg(sample: ForceSample, sensor_id: int = 0) -> Any:
    mav = load()
    return mav.MAVLink_rig_force_sample_message(
        time_usec=usec(sample.t_s),
        seq=_u32(sample.seq),
        fz_n=sample.force_n,
        fx_n=0.0,
        fy_n=0.0,
        tx_nm=0.0,
        ty_nm=0.0,
        tz_nm=0.0,
        flags=int(sample.flags) & 0xFFFF,
        channels=FZ_ONLY,
        sensor_id=sensor_id,
    )


def sensor_config_msg(cfg: SensorConfig) -> Any:
    mav = load()
    return mav.MAVLink_rig_sensor_config_message(
        sample_rate_hz=cfg.sample_rate_hz,
        fz_range_n=cfg.fz_range_n,
        fz_resolution_n=cfg.fz_resolution_n,
        fxy_range_n=cfg.fxy_range_n,
        torque_range_nm=cfg.torque_range_nm,
        filter_cutoff_hz=cfg.filter_cutoff_hz,
        channels=cfg.channels,
        sensor_id=cfg.sensor_id,
        model=cfg.model.encode()[:24],
    )


def axis_config_msg(cfg: AxisConfig) -> Any:
    mav = load()
    return mav.MAVLink_rig_axis_config_message(
        pos_min_m=cfg.pos_min_m,
        pos_max_m=cfg.pos_max_m,
        vel_max_mps=cfg.vel_max_mps,
        accel_max_mps2=cfg.accel_max_mps2,
        force_max_n=cfg.force_max_n,
        state_rate_hz=cfg.state_rate_hz,
        command_timeout_ms=_ms16(cfg.command_timeout_s),
        axis=cfg.axis,
        vel_ramp_mps2=cfg.vel_ramp_mps2,
        commander_lease_ms=_ms16(cfg.commander_lease_s),
    )


def rig_status_msg(status: RigStatus) -> Any:
    mav = load()
    return mav.MAVLink_rig_status_message(
        time_usec=usec(status.t_s),
        faults=_u32(status.faults),
        commands_accepted=_u32(status.commands_accepted),
        commands_refused=_u32(status.commands_refused),
        command_timeouts=_u32(status.command_timeouts),
        last_refused_seq=_u32(status.last_refused_seq),
        sig_unsigned_dropped=_u32(status.sig_unsigned_dropped),
        sig_bad_dropped=_u32(status.sig_bad_dropped),
        sig_replay_dropped=_u32(status.sig_replay_dropped),
        rx_errors=_u32(status.rx_errors),
        signing=int(status.signing),
        commands_refused_busy=_u32(status.commands_refused_busy),
        commander_session=_u32(status.commander_session),
        commander_system=int(status.commander_system) & 0xFF,
        commander_component=int(status.commander_component) & 0xFF,
        commands_lost=_u32(status.commands_lost),
        commander_idle_ms=_ms16(status.commander_idle_s),
    )


def encode(value: ForceSample | AxisState | AxisCommand | SensorConfig | AxisConfig | RigStatus) -> Any:
    """Any interface value -> its dialect message (default addressing and axis 0)."""
    if isinstance(value, ForceSample):
        return force_sample_msg(value)
    if isinstance(value, AxisState):
        return axis_state_msg(value)
    if isinstance(value, AxisCommand):
        return axis_command_msg(value)
    if isinstance(value, SensorConfig):
        return sensor_config_msg(value)
    if isinstance(value, AxisConfig):
        return axis_config_msg(value)
    if isinstance(value, RigStatus):
        return rig_status_msg(value)
    raise TypeError(f"no dialect message for {type(value).__name__}")


# --- decode -----------------------------------------------------------------


def to_axis_command(msg: Any) -> AxisCommand:
    return AxisCommand(
        t_s=msg.time_usec * 1e-6,
        mode=_mode(msg.mode),
        setpoint=_f(msg.setpoint),
        vel_limit_mps=_f(msg.vel_limit_mps),
        force_limit_n=_f(msg.force_limit_n),
        seq=int(msg.seq),
    )


def to_axis_state(msg: Any) -> AxisState:
    return AxisState(
        t_s=msg.time_usec * 1e-6,
        pos_m=_f(msg.pos_m),
        vel_mps=_f(msg.vel_mps),
        drive_force_n=_f(msg.drive_force_n),
        mode=_mode(msg.mode),
        faults=DriveFault(msg.faults),
        command_seq=int(msg.command_seq),
    )


def to_force_sample(msg: Any) -> ForceSample:
    return ForceSample(
        t_s=msg.time_usec * 1e-6,
        force_n=_f(msg.fz_n) if msg.channels & FZ_ONLY else math.nan,
        seq=int(msg.seq),
        flags=SensorFlag(msg.flags),
    )


def to_sensor_config(msg: Any) -> SensorConfig:
    return SensorConfig(
        sample_rate_hz=_f(msg.sample_rate_hz),
        fz_range_n=_f(msg.fz_range_n),
        fz_resolution_n=_f(msg.fz_resolution_n),
        model=_text(msg.model),
        fxy_range_n=_f(msg.fxy_range_n),
        torque_range_nm=_f(msg.torque_range_nm),
        filter_cutoff_hz=_f(msg.filter_cutoff_hz),
        channels=int(msg.channels),
        sensor_id=int(msg.sensor_id),
    )


def to_axis_config(msg: Any) -> AxisConfig:
    return AxisConfig(
        pos_min_m=_f(msg.pos_min_m),
        pos_max_m=_f(msg.pos_max_m),
        vel_max_mps=_f(msg.vel_max_mps),
        accel_max_mps2=_f(msg.accel_max_mps2),
        force_max_n=_f(msg.force_max_n),
        command_timeout_s=msg.command_timeout_ms * 1e-3,
        state_rate_hz=_f(msg.state_rate_hz),
        axis=int(msg.axis),
        vel_ramp_mps2=_f(getattr(msg, "vel_ramp_mps2", 0.0)),
        commander_lease_s=int(getattr(msg, "commander_lease_ms", 0)) * 1e-3,
    )


def to_rig_status(msg: Any) -> RigStatus:
    return RigStatus(
        t_s=msg.time_usec * 1e-6,
        faults=DriveFault(msg.faults),
        commands_accepted=int(msg.commands_accepted),
        commands_refused=int(msg.commands_refused),
        command_timeouts=int(msg.command_timeouts),
        last_refused_seq=int(msg.last_refused_seq),
        sig_unsigned_dropped=int(msg.sig_unsigned_dropped),
        sig_bad_dropped=int(msg.sig_bad_dropped),
        sig_replay_dropped=int(msg.sig_replay_dropped),
        rx_errors=int(msg.rx_errors),
        signing=bool(msg.signing),
        # MAVLink 2 extension fields: a rig that predates them sends none, read as 0 (free, no count)
        commands_refused_busy=int(getattr(msg, "commands_refused_busy", 0)),
        commander_session=int(getattr(msg, "commander_session", 0)),
        commander_system=int(getattr(msg, "commander_system", 0)),
        commander_component=int(getattr(msg, "commander_component", 0)),
        commands_lost=int(getattr(msg, "commands_lost", 0)),
        commander_idle_s=int(getattr(msg, "commander_idle_ms", 0)) * 1e-3,
    )


_DECODERS: dict[str, Callable[[Any], ForceSample | AxisState | AxisCommand | SensorConfig | AxisConfig | RigStatus]] = {
    "RIG_AXIS_COMMAND": to_axis_command,
    "RIG_AXIS_STATE": to_axis_state,
    "RIG_FORCE_SAMPLE": to_force_sample,
    "RIG_SENSOR_CONFIG": to_sensor_config,
    "RIG_AXIS_CONFIG": to_axis_config,
    "RIG_STATUS": to_rig_status,
}


def decode(msg: Any) -> ForceSample | AxisState | AxisCommand | SensorConfig | AxisConfig | RigStatus | None:
    """A dialect message -> its interface value; ``None`` for other message types.

    Raises
    ------
    ConversionError
        The message holds a value the interface cannot represent (unknown mode).
    """
    decoder = _DECODERS.get(msg.get_type())
    return decoder(msg) if decoder is not None else None
