"""The rig interface: what the slave sends to and receives from a plant.

The real rig (:mod:`plant`, over MAVLink 2) and the simulated rig
(:mod:`sim_plant`) both produce and consume exactly these values, so the slave
cannot tell them apart. The MAVLink dialect (``plant/dialect/``) is the wire
form of the same values; conversions live beside the dialect, nowhere else.

Conventions (SI inside; mm, g and N/s only at user-facing edges)
-----------------------------------------------------------------
- ``pos_m``: axis position, metres, **positive toward the proximal fragment**
  (the reduction direction). Zero is the drive's encoder home.
- ``vel_mps``: axis velocity, m/s, same sign as ``pos_m``.
- ``force_n``: the sensor's Fz in newtons, the paper's convention: the net
  external force on the distal fragment along +x. Soft-tissue tension pulls the
  fragment toward the proximal one (+); bone-on-bone contact pushes it back
  (-). Pushing toward contact therefore makes ``force_n`` *fall*, slowly
  through tissue and steeply at contact; both window slopes of the detector
  are negative there and their ratio positive (paper Eq. 2, 5, 7).
- ``t_s``: seconds on the clock of whoever stamped the value (the sensor's or
  drive's clock for samples; the receiver's clock for receive times).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Protocol, runtime_checkable

from teleop.core.frozen import fast_init


class AxisMode(IntEnum):
    """Drive mode. DISABLED: power stage off (brake); the others are servoed."""

    DISABLED = 0
    VELOCITY = 1
    POSITION = 2


class DriveFault(IntFlag):
    """Fault bits reported by the axis drive (real or simulated)."""

    NONE = 0
    COMMAND_TIMEOUT = 1 << 0  #: no valid command within the timeout: decelerating / holding
    FORCE_LIMIT = 1 << 1  #: motor force saturated at its limit
    POSITION_LIMIT = 1 << 2  #: at a hard/soft travel limit
    FOLLOWING_ERROR = 1 << 3  #: servo cannot follow the setpoint
    COMMAND_REFUSED = 1 << 4  #: last command was outside the drive's limits
    ESTOP = 1 << 5  #: emergency stop input active
    INTERNAL = 1 << 6  #: drive-internal failure


class SensorFlag(IntFlag):
    """Validity bits of a force sample."""

    NONE = 0
    SATURATED = 1 << 0  #: at least one axis at the end of its range (value clipped)
    INVALID = 1 << 1  #: the sensor reports the value as not trustworthy
    GAP_BEFORE = 1 << 2  #: one or more samples before this one were lost


_UNUSABLE_FLAGS = int(SensorFlag.SATURATED | SensorFlag.INVALID)  # a plain int: IntFlag ops build members per call


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class ForceSample:
    """One force-sensor sample, stamped by the sensor's clock."""

    t_s: float
    force_n: float
    seq: int
    flags: SensorFlag = SensorFlag.NONE

    @property
    def saturated(self) -> bool:
        return bool(self.flags & SensorFlag.SATURATED)

    @property
    def usable(self) -> bool:
        """Finite, not saturated, not flagged invalid."""
        return math.isfinite(self.force_n) and not int(self.flags) & _UNUSABLE_FLAGS


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class AxisState:
    """Drive telemetry, stamped by the drive's clock.

    ``command_seq`` is the ``seq`` of the last command the drive accepted
    (uint32 on the wire; RIG_AXIS_STATE.command_seq), the acknowledgement the
    slave times its commands' round trip with; None where the source of the
    state has no such field (an in-process rig). It is bookkeeping, not the
    axis's physical state, and does not take part in comparisons.
    """

    t_s: float
    pos_m: float
    vel_mps: float
    drive_force_n: float
    mode: AxisMode
    faults: DriveFault = DriveFault.NONE
    command_seq: int | None = field(default=None, compare=False)


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class AxisCommand:
    """A setpoint for the drive.

    ``setpoint`` is a velocity (m/s) in VELOCITY mode and a position (m) in
    POSITION mode; ignored when DISABLED. The drive refuses (does not execute)
    a command whose setpoint exceeds its own limits and flags COMMAND_REFUSED.
    """

    t_s: float
    mode: AxisMode
    setpoint: float
    vel_limit_mps: float
    force_limit_n: float
    seq: int


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """How well telemetry from a plant arrives, as seen by the receiver."""

    force_rate_hz: float
    state_rate_hz: float
    last_force_rx_s: float  #: receiver clock; NaN before the first sample
    last_state_rx_s: float
    force_gaps: int  #: samples missing by sequence number
    errors: int  #: undecodable / rejected frames


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class Received:
    """A telemetry value with the receiver's clock at arrival."""

    rx_s: float
    value: ForceSample | AxisState


@runtime_checkable
class Plant(Protocol):
    """What the slave's I/O edge needs from a rig, real or simulated."""

    def send(self, command: AxisCommand) -> None: ...

    def poll(self) -> Iterator[Received]:
        """Yield every value received since the last call, oldest first; never blocks."""
        ...

    def health(self) -> LinkHealth: ...

    def close(self) -> None: ...
