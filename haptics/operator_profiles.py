"""One family of operator profiles: what a (simulated) operator intends to do with the axis.

A profile is the operator's *intent* over the push toward the proximal
fragment: the velocity it wants the distal fragment to move at (+ toward the
bone), as a pure function of its state, the time (passed in) and what the
operator can know at run time — how far it has pushed since the push began
(seen on the master's display, or its own dead reckoning of its intent) and
the moment it reacted to the collision cue. The distance to the bone is a
parameter (``gap_m``: the operator pulled the fragment 4 mm from contact, or
was told the gap), never read from a simulator. Nothing here opens a socket,
reads a clock or imports the simulated rig, so the real-time master and slave
use it as the lockstep session does.

Executors turn the intent into what a device sends:

- :class:`haptics.scripted_operator.ScriptedOperator` (lockstep ``simulate``,
  ``slave --operator``): the paper protocol (enable, pull, push) with a PI
  law on the velocity the operator sees — the force command;
- :class:`haptics.virtual_operator.VirtualOperatorDevice` (``master
  --operator``, ``demo --operator``): a hand on a joystick — the deflection.

The profiles (:data:`PROFILES`; ``speed_mps`` is each one's nominal speed):

- ``steady``: ramps to the nominal speed and holds it; stops when it reacts to
  the collision cue.
- ``hurried``: ramps three times faster, insists (its speed error winds up
  against an obstacle; on a stick it pushes 1.5x harder and grips twice as
  stiff) and keeps pushing ``overrun_s`` after it has reacted to the cue.
- ``cautious``: on the cue retracts ``retract_m``, waits for the slave to re-arm
  and approaches again; stops at the second cue.
- ``irregular``: bursts at 0.4-1.6x the speed for 0.8-2 s, separated by pauses of
  0.2-1.5 s (Fig. 12 style), drawn from the seed.
- ``tremor``: ``steady`` plus a 9 Hz tremor of ``tremor_amplitude_m`` (position).
- ``restart``: pushes until it is 0.05-0.5 mm (drawn from the seed) before the
  bone, pauses ``pause_s``, then pushes on.
- ``tissue``: stops, restarts and retractions that never reach the bone: the
  forward motion ends ``tissue_margin_m`` short of it.
"""

from __future__ import annotations

import bisect
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from teleop.core.errors import ConfigError
from teleop.core.frozen import fast_init
from teleop.core.validation import check_number
from teleop.protocol.messages import Awaiting, SafetyState

if TYPE_CHECKING:  # numpy only where a plan is drawn: the CLI builds its parsers from this registry
    import numpy as np

__all__ = [
    "PROFILES",
    "enable_when_ready",
    "Intent",
    "OperatorProfile",
    "Perceived",
    "ProfileParams",
    "ProfilePlan",
    "ProfileSpec",
    "ProfileState",
    "command",
    "command_trace",
    "make_profile",
    "profile_names",
    "time_to_travel",
]


@dataclass(frozen=True, slots=True)
class ProfileSpec:
    """A profile's name, description and the operator "body" that goes with it."""

    name: str
    description: str
    ramp_factor: float = 1.0  #: ramp time = ``ramp_s / ramp_factor``
    insists: bool = True  #: corrects its speed error (winds up against an obstacle)
    stick_gain: float = 1.0  #: on a joystick: deflection per unit of intended speed, relative
    grip_factor: float = 1.0  #: on a joystick: hand stiffness, relative
    overrun_s: float = 0.0  #: keeps pushing this long after reacting to the collision cue


#: the registry: every command's ``--operator`` choices are its keys
PROFILES: dict[str, ProfileSpec] = {
    s.name: s
    for s in (
        ProfileSpec("steady", "ramps to the nominal speed and holds it; stops on the collision cue"),
        ProfileSpec("hurried", "ramps 3x faster, insists, keeps pushing 0.4 s after the collision cue",
                    ramp_factor=3.0, stick_gain=1.5, grip_factor=2.0, overrun_s=0.4),
        ProfileSpec("cautious", "retracts on the collision cue, waits for the re-arm, approaches again"),
        ProfileSpec("irregular", "bursts at 0.4-1.6x the speed separated by 0.2-1.5 s pauses"),
        ProfileSpec("tremor", "steady push with a 9 Hz tremor"),
        ProfileSpec("restart", "pauses 0.05-0.5 mm before the bone, then pushes on"),
        ProfileSpec("tissue", "stops, restarts and retractions that never reach the bone"),
    )
}


def profile_names() -> tuple[str, ...]:
    """The registry's keys, in order (CLI choices)."""
    return tuple(PROFILES)


@dataclass(frozen=True, slots=True)
class ProfileParams:
    """What a profile is told (SI units)."""

    speed_mps: float = 0.002  #: nominal speed
    gap_m: float = 0.004  #: distance from the push's start to the bone, as the operator knows it
    seed: int = 0
    ramp_s: float = 0.3  #: time to reach the nominal speed (``ramp_factor`` shortens it)
    pause_s: float = 1.0  #: restart: the pause before the bone
    #: restart: the pause begins this far before the bone (NaN: drawn from the seed in 0.05-0.5 mm)
    pause_before_m: float = math.nan
    tremor_hz: float = 9.0
    tremor_amplitude_m: float = 0.05e-3
    retract_m: float = 0.003  #: cautious: retract this far after the cue
    rearm_wait_s: float = 0.5  #: cautious: wait after the retraction before approaching again
    tissue_margin_m: float = 0.001  #: tissue: forward motion ends this far before the bone
    lookahead_s: float = 0.2  #: tissue: how far ahead the operator anticipates its own motion

    def __post_init__(self) -> None:
        check_number(self, "speed_mps", "m/s", lo=0.0, lo_open=True, hi=0.05)
        check_number(self, "gap_m", "m", lo=0.0, hi=0.1)
        check_number(self, "seed", "(integer)", lo=0, integer=True)
        check_number(self, "ramp_s", "s", lo=0.0, lo_open=True, hi=10.0)
        check_number(self, "pause_s", "s", lo=0.0, hi=60.0)
        if not math.isnan(self.pause_before_m):
            check_number(self, "pause_before_m", "m", lo=0.05e-3, hi=0.5e-3)
        check_number(self, "tremor_hz", "Hz", lo=1.0, hi=30.0)
        check_number(self, "tremor_amplitude_m", "m", lo=0.0, hi=1e-3)
        check_number(self, "retract_m", "m", lo=0.0, lo_open=True, hi=0.02)
        check_number(self, "rearm_wait_s", "s", lo=0.0, hi=10.0)
        check_number(self, "tissue_margin_m", "m", lo=0.0, lo_open=True, hi=0.05)
        check_number(self, "lookahead_s", "s", lo=0.0, hi=2.0)


@dataclass(frozen=True, slots=True)
class ProfilePlan:
    """Everything random about one run of a profile, drawn once from the seed."""

    #: (start_s, speed fraction) steps of the intent after the push began (irregular, tissue)
    schedule: tuple[tuple[float, float], ...] = ()
    pause_before_m: float = math.nan  #: restart


@dataclass(frozen=True, slots=True)
class OperatorProfile:
    """A profile from the registry with its parameters and plan (build with :func:`make_profile`)."""

    spec: ProfileSpec
    params: ProfileParams
    plan: ProfilePlan

    @property
    def name(self) -> str:
        return self.spec.name


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class Perceived:
    """What the operator knows at this moment."""

    #: distance pushed toward the bone since the push began, as seen (NaN: not seen; the
    #: profile then uses its own dead reckoning of its intent)
    travelled_m: float = math.nan
    #: when the operator reacted to the (first) collision cue (NaN: not yet)
    cue_reacted_s: float = math.nan


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class ProfileState:
    t_s: float = math.nan  #: time of the last command (NaN: the push has not begun)
    t0_s: float = math.nan  #: the push began
    planned_m: float = 0.0  #: dead reckoning: the integral of the intended velocity since the push began
    phase: str = "push"
    phase_t_s: float = math.nan
    anchor_m: float = math.nan  #: cautious: where the retraction began
    cues: int = 0  #: collision cues reacted to


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class Intent:
    vel_mps: float  #: intended velocity, + toward the bone
    insists: bool  #: correct speed errors (a PI that winds up) rather than feed forward only
    phase: str


def _seed(name: str, seed: int) -> int:
    return zlib.crc32(f"{name}:{seed}".encode())


def _schedule(rng: np.random.Generator, bursts: tuple[float, float], burst_s: tuple[float, float],
              pause_s: tuple[float, float], retract: float, horizon_s: float = 600.0) -> tuple[tuple[float, float], ...]:
    out: list[tuple[float, float]] = []
    t = 0.0
    while t < horizon_s:
        out.append((t, float(rng.uniform(*bursts))))
        t += float(rng.uniform(*burst_s))
        if retract > 0.0 and rng.uniform() < retract:
            out.append((t, -float(rng.uniform(0.4, 1.0))))
            t += float(rng.uniform(0.3, 1.0))
        out.append((t, 0.0))
        t += float(rng.uniform(*pause_s))
    return tuple(out)


def make_profile(name: str, params: ProfileParams | None = None) -> OperatorProfile:
    """The registry's profile ``name`` with ``params`` (ConfigError naming the choices if unknown)."""
    try:
        spec = PROFILES[name]
    except KeyError:
        raise ConfigError(f"operator profile {name!r}: expected one of {', '.join(PROFILES)}") from None
    import numpy as np

    p = params or ProfileParams()
    rng = np.random.default_rng(_seed(name, p.seed))
    plan = ProfilePlan()
    if name == "irregular":
        plan = ProfilePlan(schedule=_schedule(rng, (0.4, 1.6), (0.8, 2.0), (0.2, 1.5), retract=0.0))
    elif name == "tissue":
        plan = ProfilePlan(schedule=_schedule(rng, (0.4, 1.2), (0.3, 1.5), (0.2, 1.5), retract=0.4))
    elif name == "restart":
        before = p.pause_before_m if not math.isnan(p.pause_before_m) else float(rng.uniform(0.05e-3, 0.5e-3))
        plan = ProfilePlan(pause_before_m=before)
    return OperatorProfile(spec, p, plan)


def _level(schedule: tuple[tuple[float, float], ...], tau: float) -> float:
    i = bisect.bisect_right(schedule, (tau, math.inf)) - 1
    return schedule[i][1] if i >= 0 else 0.0


def command(profile: OperatorProfile, state: ProfileState, t_s: float,
            seen: Perceived = Perceived()) -> tuple[ProfileState, Intent]:
    """The intent at ``t_s`` (the push begins at the first call); pure.

    Parameters
    ----------
    profile
        From :func:`make_profile`.
    state
        The previous state (``ProfileState()`` before the push).
    t_s
        Time, s (any origin; increasing).
    seen
        What the operator knows now: the distance travelled since the push began
        (NaN: dead reckoning) and when it reacted to the collision cue.
    """
    spec, p, plan = profile.spec, profile.params, profile.plan
    s = state
    if math.isnan(s.t0_s):
        s = replace(s, t_s=t_s, t0_s=t_s, phase_t_s=t_s)
    tau = t_s - s.t0_s
    travelled = seen.travelled_m if math.isfinite(seen.travelled_m) else s.planned_m
    v = p.speed_mps
    ramp = min(1.0, tau / (p.ramp_s / spec.ramp_factor))
    cue = math.isfinite(seen.cue_reacted_s) and t_s >= seen.cue_reacted_s
    phase = s.phase
    vel = 0.0

    if spec.name == "cautious":
        if phase == "push" and cue:
            phase, s = "retract", replace(s, phase_t_s=t_s, anchor_m=travelled, cues=1)
        if phase == "retract" and travelled <= s.anchor_m - p.retract_m:
            phase, s = "rearm", replace(s, phase_t_s=t_s)
        if phase == "rearm" and t_s - s.phase_t_s >= p.rearm_wait_s:
            phase, s = "push2", replace(s, phase_t_s=t_s)
        if phase == "push2" and cue and seen.cue_reacted_s > s.phase_t_s:
            phase = "stopped"  # the second contact's cue
        vel = {"push": v * ramp, "retract": -v, "rearm": 0.0, "push2": v, "stopped": 0.0}[phase]
    elif cue and t_s >= seen.cue_reacted_s + spec.overrun_s:
        phase, vel = "stopped", 0.0
        if spec.name == "tremor":
            vel = _tremor(p, tau)  # a resting hand still trembles
    elif spec.name == "irregular":
        vel = v * _level(plan.schedule, tau)
        phase = "push" if vel > 0.0 else "pause"
    elif spec.name == "tissue":
        level = _level(plan.schedule, tau)
        ahead = max(travelled, s.planned_m) + max(0.0, v * level) * p.lookahead_s
        if level > 0.0 and ahead >= p.gap_m - p.tissue_margin_m:
            level = -0.5  # close enough: back off, whatever the plan said
        if level < 0.0 and min(travelled, s.planned_m) <= -p.gap_m:
            level = 0.0  # and never further back than the gap again
        vel = v * level
        phase = "push" if level > 0 else ("retract" if level < 0 else "pause")
    elif spec.name == "restart":
        if phase == "push" and travelled >= p.gap_m - plan.pause_before_m:
            phase, s = "pause", replace(s, phase_t_s=t_s)
        if phase == "pause" and t_s - s.phase_t_s >= p.pause_s:
            phase, s = "push_on", replace(s, phase_t_s=t_s)
        vel = {"push": v * ramp, "pause": 0.0, "push_on": v}[phase]
    else:  # steady, hurried, tremor
        vel = v * ramp
        if spec.name == "tremor":
            vel += _tremor(p, tau)

    dt = max(0.0, t_s - s.t_s)
    # the constructor, not dataclasses.replace: this runs every control period of a session (issue 14)
    s = ProfileState(t_s, s.t0_s, s.planned_m + vel * dt, phase, s.phase_t_s, s.anchor_m, s.cues)
    return s, Intent(vel, spec.insists, phase)


def _tremor(p: ProfileParams, tau: float) -> float:
    """Velocity of a ``tremor_amplitude_m`` sinusoid at ``tremor_hz`` (starts at zero position)."""
    w = 2.0 * math.pi * p.tremor_hz
    return p.tremor_amplitude_m * w * math.cos(w * tau)


def command_trace(profile: OperatorProfile, duration_s: float, dt_s: float = 0.001,
                  cue_reacted_s: float = math.nan,
                  travelled: Callable[[float, float], float] | None = None) -> dict[str, np.ndarray]:
    """The intent sampled every ``dt_s`` from t = 0 (dead reckoning unless ``travelled(t, planned)``)."""
    import numpy as np

    state = ProfileState()
    n = int(round(duration_s / dt_s))
    t = np.arange(1, n + 1) * dt_s
    vel = np.empty(n)
    pos = np.empty(n)
    phases: list[str] = []
    for i, ti in enumerate(t):
        seen = Perceived(travelled(float(ti), state.planned_m) if travelled else math.nan, cue_reacted_s)
        state, intent = command(profile, state, float(ti), seen)
        vel[i], pos[i] = intent.vel_mps, state.planned_m
        phases.append(intent.phase)
    return {"t_s": t, "vel_mps": vel, "pos_m": pos, "phase": np.array(phases)}


def time_to_travel(profile: OperatorProfile, distance_m: float, max_s: float = 120.0, dt_s: float = 0.01) -> float:
    """When the profile's own plan (dead reckoning, no cue) has pushed ``distance_m``; inf if never by ``max_s``."""
    state = ProfileState()
    t = 0.0
    while t < max_s:
        t += dt_s
        state, _ = command(profile, state, t)
        if state.planned_m >= distance_m:
            return t
    return math.inf


def enable_when_ready(press_at_s: float, followed: bool, state: SafetyState, awaiting: Awaiting, t_s: float,
                      reaction_s: float) -> tuple[float, bool]:
    """How a person at the console enables: ``(press_at_s, followed)`` after seeing the slave's status.

    The deadman is held from ``press_at_s`` (NaN: not yet). The person presses
    ``reaction_s`` after the slave shows it is ready (DISABLED, awaiting
    PRESS); on REPRESS (pressed before the slave was ready) lets go and
    presses again one reaction later; once the slave has been seen FOLLOWING
    (``followed``) never re-presses by itself. Shared by the virtual operator
    and the scripted operator of ``slave --operator``.
    """
    if followed:
        return press_at_s, True
    if state is SafetyState.FOLLOWING:
        return press_at_s, True
    if state is not SafetyState.DISABLED:
        return press_at_s, False
    if awaiting is Awaiting.PRESS and math.isnan(press_at_s):
        return t_s + reaction_s, False
    holding = not math.isnan(press_at_s) and t_s >= press_at_s
    if awaiting is Awaiting.REPRESS and (math.isnan(press_at_s) or holding):
        return t_s + reaction_s, False
    return press_at_s, False
