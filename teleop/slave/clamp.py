"""The collision clamp: latch on detection, release on a deliberate operator action.

When the detector fires the clamp latches at the measured position. While
latched, the velocity setpoint toward the proximal fragment (+x) is bounded by
``clamp_speed_mps`` (0 by default); motion away is unrestricted. It releases
only when

- the axis has been retracted ``release_retract_m`` below the latch position, or
- the operator gives an explicit acknowledge (a rising edge of
  ``OperatorCommand.acknowledge``) while not pushing toward +x.

On release the detector is reset (re-armed); until it has seen enough samples
to decide again (``ready``) the supervisor bounds +x motion by
``unarmed_speed_mps`` (0 by default): the detector is never blind while the
axis approaches the bone.
"""

from __future__ import annotations

from dataclasses import dataclass

from teleop.slave.config import ClampParams

__all__ = ["ClampLatch", "CollisionClamp"]


@dataclass(frozen=True, slots=True)
class ClampLatch:
    """Where and why the clamp engaged."""

    t_s: float
    pos_m: float
    force_n: float
    kr_opt: float


class CollisionClamp:
    """Latch state of the clamp (pure logic, time and positions passed in)."""

    __slots__ = ("params", "latch", "released_by")

    def __init__(self, params: ClampParams) -> None:
        self.params = params
        self.latch: ClampLatch | None = None
        self.released_by = ""

    @property
    def engaged(self) -> bool:
        return self.latch is not None

    def engage(self, t_s: float, pos_m: float, force_n: float, kr_opt: float) -> bool:
        """Latch (if not already latched); True if this call engaged it."""
        if self.latch is not None:
            return False
        self.latch = ClampLatch(t_s, pos_m, force_n, kr_opt)
        self.released_by = ""
        return True

    def upper_bound_mps(self) -> float:
        """Bound on the velocity toward +x while engaged (``inf`` when released)."""
        return self.params.clamp_speed_mps if self.latch is not None else float("inf")

    def should_release(self, pos_m: float, acknowledge_edge: bool, pushing: bool) -> str:
        """Reason to release now ("retract" / "acknowledge"), or "" to stay latched."""
        if self.latch is None:
            return ""
        if pos_m <= self.latch.pos_m - self.params.release_retract_m:
            return "retract"
        if acknowledge_edge and not pushing:
            return "acknowledge"
        return ""

    def release(self, reason: str) -> None:
        self.latch = None
        self.released_by = reason
