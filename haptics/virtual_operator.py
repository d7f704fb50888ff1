"""A simulated hand on a simulated force-feedback joystick.

It drives the demo, training sessions and tests, and presents the same
:class:`~haptics.device.HapticDevice` interface as a real stick.

Model
-----
The handle (tip position ``x``, m, + = push) is held by the hand, modelled as a
spring-damper pulling toward the position the operator *intends*, ``x_d``::

    m x'' = k_hand (x_d - x) - b x' - k_stick x + F_device + F_tremor

``k_stick`` is the stick's centring spring, ``F_device`` the force the renderer
displays (constant force plus the periodic cue), ``F_tremor`` physiological
tremor (8-12 Hz). The rendered force therefore *deflects* the stick: a
contact force pushing back lowers the operator's command, as with a real hand.
The end stops are inelastic at +-``half_travel_m``.

Intent: one of the operator profiles of :mod:`haptics.operator_profiles` (the
family ``simulate``, ``slave --operator`` and ``master --operator`` share). The
profile's intended velocity, as a fraction of its nominal speed ``speed_mps``,
is the deflection as a fraction of ``push_deflection`` (times the profile's
``stick_gain``: a hurried hand pushes 1.5x harder, and grips twice as stiff).
The hand sees no position: the distance pushed, which ``restart`` and
``tissue`` need, is the profile's own dead reckoning of its intent, and the
distance to the bone it knows is ``gap_m``.

Cue reaction: any vibration played on the stick is noticed; after a reaction
time (``reaction_time_s`` +- ``reaction_sd_s``, drawn per cue from the seeded
generator) the operator reacts: to the collision cue as its profile says
(most stop; ``hurried`` pushes on for its overrun; ``cautious`` retracts and
approaches again), to an alert by relaxing (``x_d`` -> 0 with
``relax_tau_s``) until no cue has been felt for ``cue_memory_s``. A vibration
near ``collision_frequency_hz`` is classified as the collision cue, anything
else as an alert; both are logged with their times
(:attr:`VirtualOperatorDevice.perceived`).

Everything random is drawn once from ``seed`` into a :class:`OperatorPlan`, so
:func:`step` is a pure function of (state, inputs, time).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any
from dataclasses import dataclass, replace

import numpy as np

from haptics.device import DeviceCapabilities, DeviceInput, PeriodicEffect, clip_force
from haptics.operator_profiles import (
    enable_when_ready,
    PROFILES as PROFILE_REGISTRY,
)
from haptics.operator_profiles import (
    OperatorProfile,
    Perceived,
    ProfileParams,
    ProfileState,
    command,
    make_profile,
    profile_names,
)
from teleop.core.errors import ConfigError
from teleop.protocol.messages import Awaiting, SafetyState, SafetyStatus
from teleop.core.validation import check_number

PROFILES = profile_names()

#: integration substep: RK4 on the ~6 Hz hand mode is exact to < 1 um at 1 ms
_SUBSTEP_S = 0.001
_MAX_GAP_S = 0.5
_N_REACTIONS = 256


@dataclass(frozen=True, slots=True)
class VirtualOperatorConfig:
    """The simulated operator and stick (SI units; fractions are of full deflection)."""

    profile: str = "steady"
    push_deflection: float = 0.6  #: the intended deflection at the profile's nominal speed
    speed_mps: float = 0.003  #: the profile's nominal speed (≈ what ``push_deflection`` gives on the slave)
    gap_m: float = 0.004  #: the distance to the bone the operator knows of (restart, tissue)
    ramp_s: float = 1.0
    start_s: float = 0.5  #: intent starts this long after the first read
    enable_at_s: float = 0.2  #: deadman pressed (None-like: use math.inf to never press)
    release_at_s: float = math.inf  #: deadman released
    hand_mass_kg: float = 0.3
    hand_damping_n_s_m: float = 8.0
    hand_stiffness_n_m: float = 300.0
    stick_stiffness_n_m: float = 100.0
    half_travel_m: float = 0.03
    max_force_n: float = 3.0
    tremor_amplitude_n: float = 0.05
    tremor_band_hz: tuple[float, float] = (8.0, 12.0)
    reaction_time_s: float = 0.2
    reaction_sd_s: float = 0.03
    react_to_cues: bool = True
    relax_tau_s: float = 0.08
    cue_memory_s: float = 1.2
    collision_frequency_hz: float = 100.0
    acknowledge_after_s: float = math.inf  #: press acknowledge this long after relaxing on a collision cue
    acknowledge_hold_s: float = 0.3
    #: the FAULT reset request: release the deadman and press reset this long after the start
    #: (inf: never), for ``reset_hold_s``; the deadman comes back ``reset_hold_s`` later
    reset_at_s: float = math.inf
    reset_hold_s: float = 0.2
    #: enable as a person at the console does: press the deadman only once the slave shows it
    #: is ready and waiting for the press (DISABLED, awaiting PRESS or REPRESS; a REPRESS means
    #: the press came too early, so let go and press again), ``reaction_time_s`` after seeing it.
    #: Only until the slave has first followed: after that the operator never re-presses by
    #: itself, so a stall or fault shows what the slave does, not what a helpful operator would.
    #: False: hold the deadman from ``enable_at_s`` whatever the slave shows (pure model runs).
    enable_when_ready: bool = False
    axis_index: int = 1
    axis_invert: bool = True  #: mimic a joystick: pushing forward reads negative
    seed: int = 0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ConfigError(f"profile must be one of {', '.join(PROFILES)}, got {self.profile!r}")
        check_number(self, "push_deflection", "(fraction of full deflection)", lo=0.0, hi=1.0)
        positive = (
            ("ramp_s", "s"), ("hand_mass_kg", "kg"), ("hand_damping_n_s_m", "N s/m"),
            ("hand_stiffness_n_m", "N/m"), ("half_travel_m", "m"), ("max_force_n", "N"),
            ("relax_tau_s", "s"), ("cue_memory_s", "s"), ("collision_frequency_hz", "Hz"),
            ("acknowledge_hold_s", "s"),
        )  # fmt: skip
        for name, unit in positive:
            check_number(self, name, unit, lo=0.0, lo_open=True)
        nonneg = (
            ("stick_stiffness_n_m", "N/m"), ("tremor_amplitude_n", "N"), ("reaction_sd_s", "s"),
            ("start_s", "s"),
        )  # fmt: skip
        for name, unit in nonneg:
            check_number(self, name, unit, lo=0.0)
        lo, hi = self.tremor_band_hz
        if not (0.0 < lo <= hi <= 50.0):
            raise ConfigError(f"tremor_band_hz must be 0 < low <= high <= 50 Hz, got {self.tremor_band_hz}")
        check_number(self, "reaction_time_s", "s", lo=0.05, hi=2.0)
        if self.enable_at_s < 0.0 or self.release_at_s < self.enable_at_s:
            raise ConfigError("enable_at_s must be >= 0 s and release_at_s >= enable_at_s")
        check_number(self, "acknowledge_after_s", "s (inf: never)", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "reset_at_s", "s (inf: never)", lo=0.0, allow_inf=True)
        check_number(self, "reset_hold_s", "s", lo=0.0, lo_open=True, hi=10.0)
        if self.axis_index not in (0, 1):
            raise ConfigError(f"axis_index must be 0 or 1 (the stick has two axes), got {self.axis_index}")
        check_number(self, "seed", "(integer)", lo=0, integer=True)
        check_number(self, "speed_mps", "m/s", lo=0.0, lo_open=True, hi=0.05)
        check_number(self, "gap_m", "m", lo=0.0, hi=0.1)


@dataclass(frozen=True, slots=True)
class OperatorPlan:
    """Everything random about one session, drawn once from the seed."""

    tremor_hz: float
    tremor_phase: float
    reaction_times_s: tuple[float, ...]
    #: the intent: the registry's profile with this operator's parameters and plan
    profile: OperatorProfile


def make_plan(config: VirtualOperatorConfig, duration_s: float = 3600.0) -> OperatorPlan:
    rng = np.random.default_rng(config.seed)
    lo, hi = config.tremor_band_hz
    tremor_hz = float(rng.uniform(lo, hi))
    phase = float(rng.uniform(0.0, 2.0 * math.pi))
    reactions = rng.normal(config.reaction_time_s, config.reaction_sd_s, _N_REACTIONS)
    # A human cannot react faster than ~0.1 s; the tail is capped at 2.5x the mean.
    reactions = np.clip(reactions, 0.1, 2.5 * config.reaction_time_s)
    profile = make_profile(config.profile, ProfileParams(speed_mps=config.speed_mps, gap_m=config.gap_m,
                                                         seed=config.seed, ramp_s=config.ramp_s))
    return OperatorPlan(tremor_hz, phase, tuple(float(r) for r in reactions), profile)


@dataclass(frozen=True, slots=True)
class OperatorInputs:
    """What the device displays to the hand."""

    force_n: float = 0.0
    effect: PeriodicEffect | None = None
    #: the slave's newest safety state and what it awaits, as the console shows them (None: nothing new)
    slave_state: SafetyState | None = None
    slave_awaiting: Awaiting | None = None


@dataclass(frozen=True, slots=True)
class OperatorState:
    t_s: float = math.nan  #: time of the state (NaN before the first step)
    t0_s: float = math.nan  #: session start (first step)
    pos_m: float = 0.0
    vel_mps: float = 0.0
    target_m: float = 0.0  #: the hand's (filtered) intended position
    cue_first_s: float = math.nan  #: current cue episode began
    cue_last_s: float = math.nan  #: last time a vibration was felt
    cue_kind: str = ""
    react_at_s: float = math.nan
    n_cues: int = 0
    effect_since_s: float = math.nan  #: the effect now playing started
    intent: ProfileState = ProfileState()  #: the profile's state (from the intent's start)
    collision_reacted_s: float = math.nan  #: the operator reacted to the first collision cue
    press_at_s: float = math.nan  #: enable_when_ready: the deadman is held from this time (NaN: not yet)
    slave_followed: bool = False  #: enable_when_ready: the slave has been seen FOLLOWING


def hand_updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, float]) -> np.ndarray:
    """Hand + stick dynamics, python-control convention.

    ``x = [pos_m, vel_mps]``, ``u = [hand_target_m, device_force_n]``; ``params``
    holds ``mass``, ``damping``, ``k_hand``, ``k_stick`` (SI). End stops are not
    part of this linear model.
    """
    pos, vel = float(x[0]), float(x[1])
    acc = (
        params["k_hand"] * (float(u[0]) - pos) - params["damping"] * vel - params["k_stick"] * pos + float(u[1])
    ) / params["mass"]
    return np.array([vel, acc])


def hand_outfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, float]) -> np.ndarray:
    """Output: the stick tip position, m."""
    return np.array([x[0]])


def hand_params(config: VirtualOperatorConfig) -> dict[str, float]:
    stiff = PROFILE_REGISTRY[config.profile].grip_factor
    return {
        "mass": config.hand_mass_kg,
        "damping": config.hand_damping_n_s_m * math.sqrt(stiff),
        "k_hand": config.hand_stiffness_n_m * stiff,
        "k_stick": config.stick_stiffness_n_m,
    }


def _rk4(pos: float, vel: float, target: float, force: float, h: float, p: dict[str, float]) -> tuple[float, float]:
    """One RK4 step of the hand-stick model with the inputs held (4th order: no drift at 1 ms)."""
    k, b, m = p["k_hand"] + p["k_stick"], p["damping"], p["mass"]
    drive = p["k_hand"] * target + force

    def acc(x: float, v: float) -> float:
        return (drive - k * x - b * v) / m

    a1 = acc(pos, vel)
    x2, v2 = pos + 0.5 * h * vel, vel + 0.5 * h * a1
    a2 = acc(x2, v2)
    x3, v3 = pos + 0.5 * h * v2, vel + 0.5 * h * a2
    a3 = acc(x3, v3)
    x4, v4 = pos + h * v3, vel + h * a3
    a4 = acc(x4, v4)
    return (
        pos + h / 6.0 * (vel + 2.0 * v2 + 2.0 * v3 + v4),
        vel + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
    )


def _intent_fraction(config: VirtualOperatorConfig, plan: OperatorPlan, state: OperatorState,
                     t_rel: float) -> tuple[ProfileState, float]:
    """The profile's state and the wanted deflection (fraction) ``t_rel`` after the intent starts."""
    if t_rel < 0.0:
        return state.intent, 0.0
    intent_state, intent = command(plan.profile, state.intent, t_rel, Perceived(
        math.nan, state.collision_reacted_s - state.t0_s - config.start_s))
    gain = config.push_deflection * plan.profile.spec.stick_gain / config.speed_mps
    return intent_state, max(-1.0, min(1.0, gain * intent.vel_mps))


def _is_collision(effect: PeriodicEffect, config: VirtualOperatorConfig) -> bool:
    return abs(effect.frequency_hz - config.collision_frequency_hz) <= 0.25 * config.collision_frequency_hz


def _watch_console(
    s: OperatorState, inputs: OperatorInputs, t_s: float, config: VirtualOperatorConfig, plan: OperatorPlan
) -> OperatorState:
    """Start-up enabling by what the console shows (:attr:`VirtualOperatorConfig.enable_when_ready`)."""
    if s.slave_followed or inputs.slave_state is None:
        return s
    awaiting = inputs.slave_awaiting if inputs.slave_awaiting is not None else Awaiting.NOTHING
    press_at_s, followed = enable_when_ready(s.press_at_s, False, inputs.slave_state, awaiting, t_s,
                                             plan.reaction_times_s[0])
    if followed:
        return replace(s, slave_followed=True)
    unchanged = press_at_s == s.press_at_s or (math.isnan(press_at_s) and math.isnan(s.press_at_s))
    return s if unchanged else replace(s, press_at_s=press_at_s)


def step(
    state: OperatorState, inputs: OperatorInputs, t_s: float, config: VirtualOperatorConfig, plan: OperatorPlan
) -> tuple[OperatorState, DeviceInput]:
    """Advance the hand and stick to ``t_s`` under ``inputs``; return the stick reading."""
    if math.isnan(state.t_s):
        state = replace(state, t_s=t_s, t0_s=t_s)
    t_rel = t_s - state.t0_s

    # -- perception of cues -----------------------------------------------------
    effect = inputs.effect
    s = state
    if effect is not None and effect.magnitude_n > 0.0:
        new_episode = math.isnan(s.cue_last_s) or t_s - s.cue_last_s > config.cue_memory_s
        kind = "collision" if _is_collision(effect, config) else "alert"
        if new_episode:
            reaction = plan.reaction_times_s[s.n_cues % len(plan.reaction_times_s)]
            s = replace(s, cue_first_s=t_s, react_at_s=t_s + reaction, n_cues=s.n_cues + 1, cue_kind=kind)
        elif kind == "collision" and s.cue_kind != "collision":
            s = replace(s, cue_kind=kind)  # an alert episode turned into a collision
        s = replace(s, cue_last_s=t_s)
    cue_present = not math.isnan(s.cue_last_s) and t_s - s.cue_last_s <= config.cue_memory_s
    reacting = config.react_to_cues and cue_present and t_s >= s.react_at_s
    if reacting and s.cue_kind == "collision" and math.isnan(s.collision_reacted_s):
        s = replace(s, collision_reacted_s=s.react_at_s)  # from now on the profile says what to do

    # -- intent -> hand target ----------------------------------------------------
    intent_state, wanted = _intent_fraction(config, plan, s, t_rel - config.start_s)
    s = replace(s, intent=intent_state)
    if reacting and s.cue_kind != "collision":
        wanted = 0.0  # an alert: let go until it has passed
    wanted_m = wanted * config.half_travel_m
    params = hand_params(config)
    # A long gap (a paused process) is not integrated in full: the hand settles
    # within a fraction of a second, and a million substeps would stall the caller.
    dt_total = min(max(0.0, t_s - s.t_s), _MAX_GAP_S)
    n = max(1, math.ceil(dt_total / _SUBSTEP_S - 1e-6)) if dt_total > 0.0 else 0  # 1e-6: float noise in dt
    h = dt_total / n if n else 0.0
    pos, vel, target = s.pos_m, s.vel_mps, s.target_m
    f_dev = clip_force(inputs.force_n, config.max_force_n)
    amp = config.tremor_amplitude_n  # physiological (the tremor profile's 9 Hz is in its intent)
    w_tremor = 2.0 * math.pi * plan.tremor_hz
    relax = 1.0 - math.exp(-h / config.relax_tau_s) if n else 0.0
    effect_t0 = s.effect_since_s if not math.isnan(s.effect_since_s) else s.t_s
    for i in range(n):
        t_sub = s.t_s + i * h  # forcing held over the substep from its start
        target += relax * (wanted_m - target)
        f = f_dev + amp * math.sin(w_tremor * (t_sub - state.t0_s) + plan.tremor_phase)
        if effect is not None:
            mag = min(effect.magnitude_n, config.max_force_n)
            f += mag * math.sin(2.0 * math.pi * effect.frequency_hz * (t_sub - effect_t0))
        pos, vel = _rk4(pos, vel, target, f, h, params)
        if abs(pos) >= config.half_travel_m:
            pos = math.copysign(config.half_travel_m, pos)
            if vel * pos > 0.0:
                vel = 0.0

    # -- buttons ----------------------------------------------------------------
    # The deadman stays pressed from enable_at_s to release_at_s whatever happens to the
    # process (a stall included): only the profile lets go of it.
    deadman = config.enable_at_s <= t_rel < config.release_at_s
    if config.enable_when_ready:
        s = _watch_console(s, inputs, t_s, config, plan)
        deadman = deadman and not math.isnan(s.press_at_s) and t_s >= s.press_at_s
    since_reset = t_rel - config.reset_at_s
    reset = 0.0 <= since_reset < config.reset_hold_s
    if 0.0 <= since_reset < 2.0 * config.reset_hold_s:
        deadman = False  # a reset request is made with the deadman released
    ack = False
    if reacting and s.cue_kind == "collision" and math.isfinite(config.acknowledge_after_s):
        since = t_s - s.react_at_s - config.acknowledge_after_s
        ack = 0.0 <= since < config.acknowledge_hold_s

    new = replace(s, t_s=t_s, pos_m=pos, vel_mps=vel, target_m=target)
    d = pos / config.half_travel_m
    axis = -d if config.axis_invert else d
    axes = (0.0, axis) if config.axis_index == 1 else (axis, 0.0)
    return new, DeviceInput(t_s=t_s, axes=axes, buttons=(deadman, ack, reset), connected=True)


#: what the master's default mapping and the slave's default admittance make of a deflection
_DEFAULT_DAMPING_N_S_PER_M = 2000.0


def push_deflection_for(speed_mps: float, config: VirtualOperatorConfig | None = None,
                        damping_n_s_per_m: float = _DEFAULT_DAMPING_N_S_PER_M, mapping: Any = None) -> float:
    """The intended deflection whose settled stick gives ``speed_mps`` through the mapping and admittance.

    The hand settles at ``k_hand / (k_hand + k_stick)`` of its intent; the master's
    mapping (deadband, expo, full-scale force) turns that into a force, the
    slave's admittance ``D_d`` into a speed. Tissue forces are not known to the
    hand, so this is the operator's "feel", not an exact speed.
    """
    from haptics.mapping import CommandMapping

    m = mapping or CommandMapping()
    cfg = config or VirtualOperatorConfig()
    shaped = min(1.0, damping_n_s_per_m * speed_mps / m.max_force_cmd_n)
    lo, hi = 0.0, 1.0
    for _ in range(50):  # (1 - e) u + e u^3 is increasing: bisection
        u = 0.5 * (lo + hi)
        if (1.0 - m.expo) * u + m.expo * u**3 < shaped:
            lo = u
        else:
            hi = u
    settled = m.deadband + 0.5 * (lo + hi) * (1.0 - m.deadband)
    p = hand_params(replace(cfg, profile="steady"))
    return min(1.0, settled * (p["k_hand"] + p["k_stick"]) / p["k_hand"])


def virtual_operator_config(profile: str, seed: int = 0, speed_mm_s: float | None = None,
                            gap_mm: float = 4.0) -> VirtualOperatorConfig:
    """The virtual operator of ``master --operator PROFILE [--speed-mm-s V] [--gap-mm MM]`` (UserError if bad)."""
    from teleop.core.errors import UserError

    if speed_mm_s is not None and not (0.1 <= speed_mm_s <= 20.0):  # also NaN
        raise UserError(f"--speed-mm-s {speed_mm_s}: must be 0.1 … 20 mm/s")
    if not (0.0 <= gap_mm <= 50.0):
        raise UserError(f"--gap-mm {gap_mm}: must be 0 … 50 mm")
    try:
        # a command line's operator faces a real slave: it enables when the console shows the slave
        # ready (a fixed-time press can come before the slave's rig telemetry, and is then rightly
        # ignored until a release and a new press)
        base = VirtualOperatorConfig(profile=profile, seed=seed, gap_m=gap_mm * 1e-3, enable_when_ready=True)
        if speed_mm_s is None:
            return base
        speed = speed_mm_s * 1e-3
        return replace(base, speed_mps=speed, push_deflection=push_deflection_for(speed, base))
    except ConfigError as exc:
        raise UserError(str(exc)) from None


class VirtualOperatorDevice:
    """The virtual operator as a :class:`~haptics.device.HapticDevice`.

    Parameters
    ----------
    config
        The operator and stick.
    clock
        Returns the current time in seconds; pass the simulation clock for
        lockstep runs (default: ``time.monotonic``).
    """

    def __init__(self, config: VirtualOperatorConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or VirtualOperatorConfig()
        self.plan = make_plan(self.config)
        self.state = OperatorState()
        self._clock = clock
        self._force_n = 0.0
        self._effect: PeriodicEffect | None = None
        self._status: SafetyStatus | None = None
        self._closed = False
        #: (time, "collision" | "alert") at each newly perceived cue episode
        self.perceived: list[tuple[float, str]] = []
        #: the force displayed now, N (after clipping)
        self.last_force_n = 0.0

    def read(self) -> DeviceInput:
        t = self._clock()
        before = (self.state.n_cues, self.state.cue_kind)
        st, self._status = self._status, None
        inputs = OperatorInputs(self._force_n, self._effect, st.state if st else None, st.awaiting if st else None)
        self.state, reading = step(self.state, inputs, t, self.config, self.plan)
        if (self.state.n_cues, self.state.cue_kind) != before:
            self.perceived.append((t, self.state.cue_kind))
        return reading

    def command_force(self, force_n: float) -> None:
        if not self._closed:
            self._force_n = clip_force(force_n, self.config.max_force_n)
            self.last_force_n = self._force_n

    def see_status(self, status: SafetyStatus) -> None:
        """The slave's newest status, as the operator reads it on the console (taken by the next read)."""
        self._status = status

    def play_effect(self, effect: PeriodicEffect) -> None:
        if self._closed:
            return
        if self._effect is None:
            self.state = replace(self.state, effect_since_s=self.state.t_s)
        self._effect = effect

    def stop_effect(self) -> None:
        self._effect = None
        self.state = replace(self.state, effect_since_s=math.nan)

    @property
    def effect(self) -> PeriodicEffect | None:
        return self._effect

    def capabilities(self) -> DeviceCapabilities:
        return DeviceCapabilities(
            name=f"virtual operator ({self.config.profile})",
            max_force_n=self.config.max_force_n,
            update_rate_hz=1000.0,
            has_constant_force=True,
            has_periodic=True,
            has_rumble=False,
            n_axes=2,
            n_buttons=3,
        )

    def close(self) -> None:
        self._force_n = self.last_force_n = 0.0
        self._effect = None
        self._closed = True
