"""Scripted operators for the lockstep session.

An operator sees what a person at the master would see — the slave's
:class:`~teleop.protocol.messages.Feedback` (position, velocity, force), its
:class:`~teleop.protocol.messages.SafetyStatus` and the collision cue — and produces
the master's command: a force along +x, the deadman and the acknowledge.

The motion follows the paper's protocol (Sec. 3.3): enable at contact, wait
for the slave to be ready, pull the distal fragment ``pull_m`` away (−x) at
the experiment's speed, pause, then push it back toward the proximal fragment
at the same speed. A person controls speed, not force: each operator tracks
its target speed with a PI law on the velocity it *sees* (feedback delayed by
a human reaction time), starting from the force the admittance needs for that
speed (``D_d · v``, the "feel" a trained operator has).

- ``hurried``: keeps pushing after contact, the way a hurried operator would —
  the PI integral winds up to the operator's maximum force and stays there.
- ``steady``: pushes with the constant force ``D_d · v`` and never corrects.
- ``cautious``: like ``hurried`` until the collision cue, then retracts
  ``retract_m`` (which releases the clamp), pauses and pushes again — the
  re-armed detector must catch the second approach.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from teleop.core.errors import UserError
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus

__all__ = ["OPERATORS", "OperatorAction", "OperatorProfile", "ScriptedOperator", "make_operator"]


@dataclass(frozen=True, slots=True)
class OperatorAction:
    force_cmd_n: float
    deadman: bool
    acknowledge: bool = False


@dataclass(frozen=True, slots=True)
class OperatorProfile:
    """The protocol and the operator's "body" (user-facing units converted here)."""

    speed_mps: float
    damping_n_s_per_m: float  #: the admittance's D_d: the operator's learned feel
    enable_at_s: float = 0.05
    wait_ready_s: float = 0.6  #: after enabling, before moving (detector warm-up)
    pull_m: float = 0.004
    pause_s: float = 0.0  #: dwell between pull and push (the rig protocol has none)
    reaction_s: float = 0.15  #: human reaction time on the feedback
    max_force_n: float = 25.0  #: full stick: the master maps it to 25 N (D_d·12 mm/s + tissue)
    kp_ratio: float = 0.3  #: PI gains relative to D_d: Kp = kp_ratio·D_d
    ki_per_s: float = 2.0  #: Ki = ki_per_s·D_d
    retract_m: float = 0.003  #: cautious: retract this far after the cue

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and 0.0 < self.speed_mps <= 0.05):
            raise UserError(f"speed_mm_s = {self.speed_mps * 1e3:g} mm/s: must be > 0 and <= 50")


class ScriptedOperator:
    """Base: the protocol phases and the PI speed tracking."""

    name = "base"

    def __init__(self, profile: OperatorProfile) -> None:
        self.p = profile
        self.phase = "idle"
        self._phase_t = 0.0
        self._start_pos = math.nan
        self._integ = 0.0
        self._fb: deque[Feedback] = deque()
        self._seen: Feedback | None = None
        self.state = SafetyState.DISABLED
        self.cue_t_s = math.nan
        self._ack = False

    # what the person perceives -------------------------------------------
    def observe(self, t_s: float, feedback: Feedback | None, status: SafetyStatus | None,
                events: tuple[CollisionEvent, ...]) -> None:
        if feedback is not None:
            self._fb.append(feedback)
        while self._fb and self._fb[0].t_s <= t_s - self.p.reaction_s:
            self._seen = self._fb.popleft()
        if status is not None:
            self.state = status.state
        if events and math.isnan(self.cue_t_s):
            self.cue_t_s = t_s
            self.on_cue(t_s)

    def on_cue(self, t_s: float) -> None:
        """The collision cue reached the operator's hand."""

    # what the person does --------------------------------------------------
    def _goto(self, phase: str, t_s: float) -> None:
        self.phase = phase
        self._phase_t = t_s
        self._integ = 0.0

    def _track(self, target_mps: float, dt: float) -> float:
        p = self.p
        seen_v = self._seen.vel_mps if self._seen is not None and math.isfinite(self._seen.vel_mps) else 0.0
        err = target_mps - seen_v
        ff = p.damping_n_s_per_m * target_mps
        kp = p.kp_ratio * p.damping_n_s_per_m
        ki = p.ki_per_s * p.damping_n_s_per_m
        u = ff + kp * err + self._integ
        if abs(u) < p.max_force_n or u * err < 0.0:  # anti-windup: the arm is at its limit
            self._integ += ki * err * dt
        return max(-p.max_force_n, min(p.max_force_n, ff + kp * err + self._integ))

    def seen_pos(self) -> float:
        return self._seen.pos_m if self._seen is not None else math.nan

    def act(self, t_s: float, dt: float) -> OperatorAction:
        p = self.p
        if t_s < p.enable_at_s:
            return OperatorAction(0.0, False)
        if self.phase == "idle":
            self._goto("wait", t_s)
        pos = self.seen_pos()
        if self.phase == "wait":
            if t_s - self._phase_t >= p.wait_ready_s and math.isfinite(pos):
                self._start_pos = pos
                self._goto("pull", t_s)
            return OperatorAction(0.0, True)
        if self.phase == "pull":
            if pos <= self._start_pos - p.pull_m:
                self._goto("pause", t_s)
                return OperatorAction(0.0, True)
            return OperatorAction(self._track(-p.speed_mps, dt), True)
        if self.phase == "pause":
            if t_s - self._phase_t >= p.pause_s:
                self._goto("push", t_s)
            return OperatorAction(0.0, True)
        return self.act_push(t_s, dt)

    def act_push(self, t_s: float, dt: float) -> OperatorAction:
        return OperatorAction(self._track(self.p.speed_mps, dt), True)


class HurriedOperator(ScriptedOperator):
    name = "hurried"


class SteadyOperator(ScriptedOperator):
    name = "steady"

    def act_push(self, t_s: float, dt: float) -> OperatorAction:
        return OperatorAction(self.p.damping_n_s_per_m * self.p.speed_mps, True)


class CautiousOperator(ScriptedOperator):
    name = "cautious"

    def __init__(self, profile: OperatorProfile) -> None:
        super().__init__(profile)
        self._cue_pos = math.nan
        self.approaches = 0

    def on_cue(self, t_s: float) -> None:
        if self.phase == "push":
            self._goto("retract", t_s)

    def observe(self, t_s: float, feedback: Feedback | None, status: SafetyStatus | None,
                events: tuple[CollisionEvent, ...]) -> None:
        super().observe(t_s, feedback, status, events)
        if events and self.phase == "push2":
            self.phase = "hold"  # second contact: stop and let go of the stick

    def act_push(self, t_s: float, dt: float) -> OperatorAction:
        p = self.p
        pos = self.seen_pos()
        if self.phase == "retract":
            if math.isnan(self._cue_pos):
                self._cue_pos = pos
            if pos <= self._cue_pos - p.retract_m:
                self._goto("pause2", t_s)
                return OperatorAction(0.0, True)
            return OperatorAction(self._track(-p.speed_mps, dt), True)
        if self.phase == "pause2":
            if t_s - self._phase_t >= p.pause_s + 0.5:  # wait for the detector to re-arm
                self._goto("push2", t_s)
            return OperatorAction(0.0, True)
        if self.phase == "hold":
            return OperatorAction(0.0, True)
        return OperatorAction(self._track(p.speed_mps, dt), True)


OPERATORS: dict[str, type[ScriptedOperator]] = {
    "hurried": HurriedOperator,
    "steady": SteadyOperator,
    "cautious": CautiousOperator,
}


def make_operator(name: str, profile: OperatorProfile) -> ScriptedOperator:
    try:
        cls = OPERATORS[name]
    except KeyError:
        raise UserError(f"unknown operator {name!r}: expected one of {', '.join(OPERATORS)}") from None
    return cls(profile)
