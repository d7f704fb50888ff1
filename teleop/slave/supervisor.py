"""The supervisor's state machine and HOLD relief, as pure functions (docs/safety.md).

:func:`next_state` decides the transition of one control period from the live
fault conditions, the latched fault events, the deadman edge and whether the
clamp is latched; :func:`hold_bounds` says which motion a set of active
faults still allows. :class:`teleop.slave.core.SlaveCore` calls both every
period; they hold no state of their own.
"""

from __future__ import annotations

import math

from teleop.protocol.messages import SafetyState
from teleop.slave.config import LimitParams
from teleop.slave.faults import FAULTS, Fault, Reaction

__all__ = ["hold_bounds", "next_state"]

_INF = math.inf
# Enum members as module constants: on Python 3.11 each ``SafetyState.HOLD`` read goes through
# EnumType's __getattr__ hook, and this runs every control period (issue 14)
_STATE_DISABLED, _STATE_FOLLOWING, _STATE_COLLISION_CLAMPED, _STATE_HOLD, _STATE_FAULT = (
    SafetyState.DISABLED, SafetyState.FOLLOWING, SafetyState.COLLISION_CLAMPED, SafetyState.HOLD, SafetyState.FAULT)
_REACT_FAULT = Reaction.FAULT
_DEADMAN_ONLY = frozenset({Fault.DEADMAN_RELEASED})


def next_state(
    state: SafetyState,
    conditions: set[Fault],
    latched: set[Fault],
    fresh_press: bool,
    clamp_engaged: bool,
    telemetry_ready: bool,
) -> tuple[SafetyState, str]:
    """The state after this period and what happened (``""``, ``"fault"``, ``"hold"``, ``"enabled"``, ``"resumed"``).

    - Any FAULT-class event (latched) → FAULT; a FAULT-class *condition*
      (e.g. no rig telemetry yet) → FAULT too, except while DISABLED, where
      it only refuses the enable (nothing can move).
    - FAULT is left only by an explicit reset (not here).
    ``fresh_press``: the deadman was released *and* pressed again, both seen
    after every condition had cleared (the caller tracks that; a deadman held
    through a stall, or released while the cause lasted, is no press).

    - DISABLED → FOLLOWING / COLLISION_CLAMPED on a fresh deadman press with
      no fault at all and telemetry present.
    - FOLLOWING / COLLISION_CLAMPED → HOLD on any fault (deadman released included).
    - HOLD → FOLLOWING / COLLISION_CLAMPED on a fresh deadman press once every
      condition is gone ("resumed": the caller clears the latched events).
    """
    live = latched if state == _STATE_DISABLED else (conditions | latched)
    if live and any(FAULTS[f].reaction is _REACT_FAULT for f in live):
        return _STATE_FAULT, ("fault" if state != _STATE_FAULT else "")
    if state == _STATE_FAULT:
        return _STATE_FAULT, ""
    moving = _STATE_COLLISION_CLAMPED if clamp_engaged else _STATE_FOLLOWING
    if state == _STATE_DISABLED:
        if fresh_press and not conditions and not latched and telemetry_ready:
            return moving, "enabled"
        return _STATE_DISABLED, ""
    if state in (_STATE_FOLLOWING, _STATE_COLLISION_CLAMPED):
        if conditions or latched:
            return _STATE_HOLD, "hold"
        return moving, ""
    if fresh_press and not (conditions - _DEADMAN_ONLY):
        return moving, "resumed"
    return _STATE_HOLD, ""


def hold_bounds(active: set[Fault], force_n: float, pos_m: float, limits: LimitParams) -> tuple[float, float]:
    """(lower, upper) velocity bounds in HOLD: the intersection of what every active fault allows.

    ``relief`` of each fault (``teleop.slave.faults``): ``none`` stops
    everything; ``away`` allows only −x; ``relieve`` only along the measured
    force (which lowers its magnitude: −x in compression); ``inward`` only
    back inside the soft limits. Motion toward the bone (+x) is allowed only
    where a relief says so (tension, or below ``pos_min_m``): with no active
    fault — HOLD waiting for a fresh deadman press — only −x may move.
    """
    lower, upper = -_INF, _INF
    plus_x_relief = False  # an active fault whose relief is +x (tension, or back inside from below pos_min)
    for f in active:
        relief = FAULTS[f].relief
        if relief == "none":
            return 0.0, 0.0
        if relief == "away":
            upper = 0.0
        elif relief == "relieve":
            if force_n < 0.0:
                upper = 0.0
            else:
                lower = 0.0
                plus_x_relief = True
        elif relief == "inward":
            if pos_m > limits.pos_max_m:
                upper = 0.0
            elif pos_m < limits.pos_min_m:
                lower = 0.0
                plus_x_relief = True
    if not plus_x_relief:
        # HOLD never moves toward the bone on its own account: with no fault left it is
        # "waiting for a fresh deadman press", and only the way away (−x) stays open
        upper = min(upper, 0.0)
    return lower, upper
