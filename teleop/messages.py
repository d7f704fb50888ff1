"""Master <-> slave messages: defined here once, used by every node.

Every message carries ``t_s`` (sender's clock, seconds) and ``seq`` (per-sender,
per-message-type counter) so receivers can measure one-way latency, jitter and
loss. The wire encoding (with :data:`SCHEMA_VERSION`) is defined beside these
types; no other module re-declares them.

Sign conventions are those of :mod:`plant.interface` (+x toward the proximal
fragment; ``force_n`` is the sensor's Fz).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

#: Bumped on any incompatible change of a message layout.
SCHEMA_VERSION = 1


class SafetyState(IntEnum):
    """The slave supervisor's state (see docs/safety.md)."""

    DISABLED = 0  #: axis not servoed by the slave; no motion possible
    FOLLOWING = 1  #: admittance control follows the operator's command
    COLLISION_CLAMPED = 2  #: bone contact detected: motion toward the proximal fragment clamped
    HOLD = 3  #: a recoverable fault: decelerate within limits and hold position
    FAULT = 4  #: an unrecoverable fault: hold, then disable; needs a reset


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """The master's command to the slave, sent at the master's loop rate.

    ``force_cmd_n``: the operator's commanded force along +x (the admittance
    controller's input). ``deadman``: the enable button is held; released means
    the slave must hold. ``acknowledge``: an explicit operator action that
    releases a collision clamp.
    """

    t_s: float
    seq: int
    force_cmd_n: float
    deadman: bool
    acknowledge: bool = False


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Liveness of a node; the slave's watchdog acts on the master's."""

    t_s: float
    seq: int
    node_id: str


@dataclass(frozen=True, slots=True)
class Feedback:
    """The slave's state for force rendering, sent at the slave's feedback rate."""

    t_s: float
    seq: int
    force_n: float  #: measured reduction force (sensor Fz), latest estimate
    pos_m: float
    vel_mps: float
    kr_opt: float
    state: SafetyState


@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """Published once when the detector fires (drives the master's collision cue)."""

    t_s: float
    seq: int
    kr_opt: float
    force_n: float
    pos_m: float


@dataclass(frozen=True, slots=True)
class SafetyStatus:
    """Published on every supervisor state change and periodically."""

    t_s: float
    seq: int
    state: SafetyState
    faults: tuple[str, ...] = ()  #: names of the active faults (docs/safety.md)
    detail: str = ""
