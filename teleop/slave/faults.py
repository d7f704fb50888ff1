"""The faults the supervisor knows, and how it reacts to each (docs/safety.md).

Two reactions:

- ``HOLD``: recoverable. Decelerate at the deceleration limit and hold
  position; motion is allowed only where the row says so (``relief``). It
  clears only when its condition is gone **and** the operator presses the
  deadman again (a fresh press: a fault never clears into motion on its own).
- ``FAULT``: unrecoverable. Decelerate, hold, then disable the drive; only an
  explicit :meth:`teleop.slave.core.SlaveCore.reset` leaves it.

``relief`` says which motion stays allowed while the fault is active:
``"none"``; ``"away"`` (only −x, away from the proximal fragment); ``"relieve"``
(only along the measured force, which lowers its magnitude); ``"inward"``
(only back inside the soft limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = ["FAULTS", "Fault", "FaultSpec", "Reaction"]


class Reaction(Enum):
    HOLD = "HOLD"
    FAULT = "FAULT"


class Fault(str, Enum):
    """Names published in :class:`teleop.protocol.messages.SafetyStatus.faults`."""

    HEARTBEAT_LOST = "HEARTBEAT_LOST"
    COMMAND_LOST = "COMMAND_LOST"
    COMMAND_INVALID = "COMMAND_INVALID"
    DEADMAN_RELEASED = "DEADMAN_RELEASED"
    FORCE_STALE = "FORCE_STALE"
    FORCE_INVALID = "FORCE_INVALID"
    FORCE_OUT_OF_ORDER = "FORCE_OUT_OF_ORDER"
    FORCE_SATURATED = "FORCE_SATURATED"
    FORCE_LIMIT = "FORCE_LIMIT"
    POSITION_LIMIT = "POSITION_LIMIT"
    DRIVE_LIMIT = "DRIVE_LIMIT"
    AXIS_STATE_INVALID = "AXIS_STATE_INVALID"
    PLANT_LINK_LOST = "PLANT_LINK_LOST"
    PLANT_FAULT = "PLANT_FAULT"
    DETECTOR_ERROR = "DETECTOR_ERROR"
    CLOCK_ERROR = "CLOCK_ERROR"
    RIG_LINK_DELAYED = "RIG_LINK_DELAYED"
    DRIVE_MISMATCH = "DRIVE_MISMATCH"
    COMMANDER_LOST = "COMMANDER_LOST"


@dataclass(frozen=True, slots=True)
class FaultSpec:
    reaction: Reaction
    relief: str  #: "none" | "away" | "relieve" | "inward"
    latched: bool  #: an event (stays until the operator re-enables) vs a condition (tracked live)
    detection: str


FAULTS: dict[Fault, FaultSpec] = {
    Fault.HEARTBEAT_LOST: FaultSpec(Reaction.HOLD, "none", False,
                                    "no master Heartbeat received for heartbeat_timeout_s (50 ms)"),
    Fault.COMMAND_LOST: FaultSpec(Reaction.HOLD, "none", False,
                                  "no OperatorCommand received for command_timeout_s (50 ms)"),
    Fault.COMMAND_INVALID: FaultSpec(Reaction.HOLD, "none", True, "OperatorCommand force not finite"),
    Fault.DEADMAN_RELEASED: FaultSpec(Reaction.HOLD, "none", False, "OperatorCommand.deadman false"),
    Fault.FORCE_STALE: FaultSpec(Reaction.HOLD, "none", False,
                                 "no usable force sample for stale_sensor_periods (3) sensor periods"),
    Fault.FORCE_INVALID: FaultSpec(Reaction.HOLD, "none", True,
                                   "sample force NaN/inf or flagged INVALID by the sensor"),
    Fault.FORCE_OUT_OF_ORDER: FaultSpec(Reaction.HOLD, "none", True,
                                        "sample time stamp or sequence number not increasing"),
    Fault.FORCE_SATURATED: FaultSpec(Reaction.HOLD, "relieve", False, "sample flagged SATURATED"),
    Fault.FORCE_LIMIT: FaultSpec(Reaction.HOLD, "relieve", False,
                                 "|Fz| > force_limit_n; clears below force_limit_n − hysteresis"),
    Fault.POSITION_LIMIT: FaultSpec(Reaction.HOLD, "inward", False,
                                    "measured position beyond a soft limit by pos_limit_tolerance_m"),
    Fault.DRIVE_LIMIT: FaultSpec(Reaction.HOLD, "none", False,
                                 "drive reports FORCE_LIMIT, POSITION_LIMIT or COMMAND_TIMEOUT"),
    Fault.AXIS_STATE_INVALID: FaultSpec(Reaction.FAULT, "none", True,
                                        "axis position/velocity not finite, or time stamp not increasing"),
    Fault.PLANT_LINK_LOST: FaultSpec(Reaction.FAULT, "none", False,
                                     "no AxisState received for axis_state_timeout_s (50 ms)"),
    Fault.PLANT_FAULT: FaultSpec(Reaction.FAULT, "none", True,
                                 "drive reports ESTOP, FOLLOWING_ERROR, COMMAND_REFUSED or INTERNAL"),
    Fault.DETECTOR_ERROR: FaultSpec(Reaction.FAULT, "none", True,
                                    "the collision detector raised (e.g. InvalidSampleError)"),
    Fault.CLOCK_ERROR: FaultSpec(Reaction.FAULT, "none", True, "step time not increasing"),
    Fault.RIG_LINK_DELAYED: FaultSpec(Reaction.HOLD, "none", False,
                                      "the rig acknowledges commands (RIG_AXIS_STATE.command_seq) more than "
                                      "rig_ack_timeout_s (40 ms) after they were sent, for rig_ack_sustain_s (20 ms)"),
    Fault.DRIVE_MISMATCH: FaultSpec(Reaction.FAULT, "none", True,
                                    "the drive's mode or velocity agrees with none of this slave's commands of the "
                                    "last 0.25 s, for drive_mismatch_s (0.1 s): another commander, or none"),
    Fault.COMMANDER_LOST: FaultSpec(Reaction.FAULT, "none", True,
                                    "the rig reports another source commanding the drive (RIG_STATUS.commander_*)"),
}
