"""A scripted operator at the master: a profile of :mod:`haptics.operator_profiles` as force commands.

An operator sees what a person at the master would see — the slave's
:class:`~teleop.protocol.messages.Feedback` (position, velocity, force), its
:class:`~teleop.protocol.messages.SafetyStatus` and the collision cue — and produces
the master's command: a force along +x, the deadman and the acknowledge. The
lockstep session (``fracture-teleop simulate``) and the real-time slave's
in-process operator (``fracture-teleop slave --operator``) both run it.

The motion follows the paper's protocol (Sec. 3.3): enable at contact, wait
for the slave to be ready, pull the distal fragment ``pull_m`` away (−x) at
the nominal speed, pause, then push toward the proximal fragment as the
profile intends (the distance to the bone it knows is the pull, or the gap it
was told when the run starts away from contact: ``pull_m = 0``, ``gap_m``).
A person controls speed, not force: the operator tracks the profile's speed
with a PI law on the velocity it *sees* (feedback delayed by a human reaction
time), starting from the force the admittance needs for that speed
(``D_d · v``, the "feel" a trained operator has); profiles that do not insist
push with that force alone. The collision cue is reacted to ``reaction_s``
after it arrived.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from haptics.operator_profiles import (
    enable_when_ready,
    Perceived,
    ProfileParams,
    ProfileState,
    command,
    make_profile,
)
from teleop.core.errors import ConfigError, UserError
from teleop.core.frozen import fast_init
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus

__all__ = ["OperatorAction", "ScriptedOperator", "ScriptedParams", "make_operator"]


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class OperatorAction:
    force_cmd_n: float
    deadman: bool
    acknowledge: bool = False


@dataclass(frozen=True, slots=True)
class ScriptedParams:
    """The protocol and the operator's "body" (SI units)."""

    speed_mps: float
    damping_n_s_per_m: float  #: the admittance's D_d: the operator's learned feel
    gap_m: float | None = None  #: the run starts this far from contact (no pull); None: the paper protocol
    seed: int = 0
    enable_at_s: float = 0.05
    wait_ready_s: float = 0.6  #: after enabling, before moving (detector warm-up)
    pull_m: float = 0.004
    pause_s: float = 0.0  #: dwell between pull and push (the rig protocol has none)
    reaction_s: float = 0.15  #: human reaction time on the feedback and the cue
    max_force_n: float = 25.0  #: full stick: the master maps it to 25 N (D_d·12 mm/s + tissue)
    kp_ratio: float = 0.3  #: PI gains relative to D_d: Kp = kp_ratio·D_d
    ki_per_s: float = 2.0  #: Ki = ki_per_s·D_d
    #: enable the way a person at the console does: press the deadman one reaction time after the slave
    #: shows it is ready (DISABLED, awaiting PRESS); on REPRESS (pressed too early) let go and press again;
    #: once the slave has followed, never re-press by itself. False: press at ``enable_at_s`` whatever the
    #: slave shows (the lockstep session, whose rig is ready at once).
    enable_when_ready: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and 0.0 < self.speed_mps <= 0.05):
            raise UserError(f"speed_mm_s = {self.speed_mps * 1e3:g} mm/s: must be > 0 and <= 50")
        if self.gap_m is not None and not (math.isfinite(self.gap_m) and 0.0 <= self.gap_m <= 0.05):
            raise UserError(f"gap_mm = {self.gap_m * 1e3:g} mm: must be 0 … 50")

    @property
    def known_gap_m(self) -> float:
        """The distance from the push's start to the bone, as the operator knows it."""
        return self.gap_m if self.gap_m is not None else self.pull_m

    @property
    def pull_distance_m(self) -> float:
        return 0.0 if self.gap_m is not None else self.pull_m


class ScriptedOperator:
    """The protocol phases (``idle``, ``wait``, ``pull``, ``pause``, ``push``) and the PI speed tracking.

    During ``push`` the profile decides (:attr:`intent_phase` says what it does).
    """

    def __init__(self, profile_name: str, params: ScriptedParams) -> None:
        self.p = params
        try:
            self.profile = make_profile(profile_name, ProfileParams(
                speed_mps=params.speed_mps, gap_m=params.known_gap_m, seed=params.seed))
        except ConfigError as exc:
            raise UserError(str(exc)) from None
        self.name = profile_name
        self.phase = "idle"
        self.intent_phase = ""
        self._phase_t = 0.0
        self._start_pos = math.nan
        self._push_pos = math.nan
        self._integ = 0.0
        self._fb: deque[Feedback] = deque()
        self._seen: Feedback | None = None
        self._pstate = ProfileState()
        self.state = SafetyState.DISABLED
        self.press_at_s = math.nan  #: enable_when_ready: the deadman is held from this time (NaN: not yet)
        self.followed = False  #: enable_when_ready: the slave has been seen FOLLOWING
        self.cue_t_s = math.nan  #: the first collision cue arrived
        self.cues_s: list[float] = []  #: every collision cue's arrival

    # what the person perceives -------------------------------------------
    def observe(self, t_s: float, feedback: Feedback | None, status: SafetyStatus | None,
                events: tuple[CollisionEvent, ...]) -> None:
        if feedback is not None:
            self._fb.append(feedback)
        while self._fb and self._fb[0].t_s <= t_s - self.p.reaction_s:
            self._seen = self._fb.popleft()
        if status is not None:
            self.state = status.state
            if self.p.enable_when_ready:
                self._watch_console(t_s, status)
        if events:
            self.cues_s.append(t_s)
            if math.isnan(self.cue_t_s):
                self.cue_t_s = t_s

    def _watch_console(self, t_s: float, status: SafetyStatus) -> None:
        self.press_at_s, self.followed = enable_when_ready(self.press_at_s, self.followed, status.state,
                                                           status.awaiting, t_s, self.p.reaction_s)

    def _deadman_held(self, t_s: float) -> bool:
        if not self.p.enable_when_ready:
            return t_s >= self.p.enable_at_s
        if self.followed:
            return True
        return not math.isnan(self.press_at_s) and t_s >= self.press_at_s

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
        if not self._deadman_held(t_s):
            if self.phase == "wait":
                self.phase = "idle"  # let go before moving: the wait starts again with the next press
            return OperatorAction(0.0, False)
        if self.phase == "idle":
            self._goto("wait", t_s)
        pos = self.seen_pos()
        if self.phase == "wait":
            if t_s - self._phase_t >= p.wait_ready_s and math.isfinite(pos):
                self._start_pos = pos
                self._goto("pull" if p.pull_distance_m > 0.0 else "pause", t_s)
            return OperatorAction(0.0, True)
        if self.phase == "pull":
            if pos <= self._start_pos - p.pull_distance_m:
                self._goto("pause", t_s)
                return OperatorAction(0.0, True)
            return OperatorAction(self._track(-p.speed_mps, dt), True)
        if self.phase == "pause":
            if t_s - self._phase_t >= p.pause_s:
                self._goto("push", t_s)
                self._push_pos = pos
            return OperatorAction(0.0, True)
        return self._act_push(t_s, dt)

    def _act_push(self, t_s: float, dt: float) -> OperatorAction:
        pos = self.seen_pos()
        travelled = pos - self._push_pos if math.isfinite(pos) and math.isfinite(self._push_pos) else math.nan
        # the profile's cue: the newest cue it has not acted on yet (cautious reacts to two)
        reacted = math.nan
        if self.cues_s:
            after = [c for c in self.cues_s if c + self.p.reaction_s > self._pstate.phase_t_s] \
                if self._pstate.phase == "push2" else self.cues_s
            if after:
                reacted = after[0] + self.p.reaction_s
        self._pstate, intent = command(self.profile, self._pstate, t_s, Perceived(travelled, reacted))
        if intent.phase != self.intent_phase:
            self._integ = 0.0  # a new movement: the arm does not carry the last one's effort over
        self.intent_phase = intent.phase
        if intent.insists:
            return OperatorAction(self._track(intent.vel_mps, dt), True)
        f = self.p.damping_n_s_per_m * intent.vel_mps
        return OperatorAction(max(-self.p.max_force_n, min(self.p.max_force_n, f)), True)


def make_operator(name: str, params: ScriptedParams) -> ScriptedOperator:
    """A scripted operator running the registry's profile ``name`` (UserError naming the choices if unknown)."""
    return ScriptedOperator(name, params)
