"""The master's force renderer: a pure ``step(state, inputs, t_s) -> (state, output)``.

Run it at the render rate (1 kHz) with whatever arrived from the slave since the
last step. One step:

1. maps the stick and buttons to the :class:`~teleop.protocol.messages.OperatorCommand`
   (:mod:`haptics.mapping`);
2. scales the slave's reduction force to the device (``force_scale`` device-N
   per slave-N, minus ``feedback_bias_n``), holds it between slave updates and
   smooths it with two first-order stages of ``smoothing_tau_s`` -- feedback at
   100-1000 Hz becomes a continuous force at the render rate with no content in
   the cue band;
3. fades the force in over ``fade_in_s`` when the deadman is pressed, out over
   ``fade_out_s`` when it is released, and out over ``stale_fade_s`` when the
   feedback goes stale (a stale force is a lie);
4. adds the virtual wall while the slave is collision-clamped: it appears where
   the stick is, resists any further push and ratchets back as the operator backs
   off (:func:`haptics.cues.wall_edge`);
5. runs the passivity observer/controller (:mod:`haptics.passivity`) on the
   slave force, adds the wall and saturates at the device's max force;
6. picks the cue (:mod:`haptics.cues`) and the vibration to play.

Force sign: + pushes the stick toward the operator's push direction (+x at the
slave). The slave's ``force_n`` is the environment's force on the fragment along
+x, so bone contact (``force_n`` < 0) pushes the stick back and tissue tension
(+) pulls it forward: the operator feels what the fragment feels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from haptics import passivity as pc
from haptics.cues import CueConfig, CueKind, cue_effect, wall_edge, wall_force
from haptics.device import DeviceCapabilities, DeviceInput, PeriodicEffect, clip_force
from haptics.mapping import CommandMapping, deflection, map_command, map_reset
from teleop.core.errors import ConfigError
from teleop.protocol.messages import Awaiting, CollisionEvent, Feedback, OperatorCommand, SafetyState, SafetyStatus
from teleop.core.validation import check_number

#: longest step the filters integrate; a longer gap (a paused process) is not
#: extrapolated over
_MAX_DT_S = 0.05


@dataclass(frozen=True, slots=True)
class RendererConfig:
    """Renderer parameters (SI units; see module docstring for the pipeline).

    Use :meth:`for_device` to take ``device_max_force_n`` from the device.
    """

    device_max_force_n: float = 3.0
    force_scale: float = 0.1
    feedback_bias_n: float = 0.0
    smoothing_tau_s: float = 0.008
    fade_in_s: float = 0.5
    fade_out_s: float = 0.05
    feedback_timeout_s: float = 0.1
    stale_fade_s: float = 0.2
    mapping: CommandMapping = field(default_factory=CommandMapping)
    passivity: pc.PassivityConfig = field(default_factory=pc.PassivityConfig)
    cues: CueConfig = field(default_factory=CueConfig)

    def __post_init__(self) -> None:
        check_number(self, "device_max_force_n", "N", lo=0.0, lo_open=True, hi=100.0)
        check_number(self, "force_scale", "(device N per slave N)", lo=0.0, hi=10.0)
        check_number(self, "feedback_bias_n", "N")
        check_number(self, "smoothing_tau_s", "s", lo=0.0005, hi=0.2)
        for name in ("fade_in_s", "fade_out_s", "stale_fade_s"):
            check_number(self, name, "s", lo=0.001, hi=10.0)
        check_number(self, "feedback_timeout_s", "s", lo=0.005, hi=5.0)
        # The cue must sit clearly above the force band to be unmistakable.
        if self.cues.lowest_frequency_hz < 2.0 * self.force_band_hz:
            raise ConfigError(
                f"cue frequencies must be >= 2x the force band ({2.0 * self.force_band_hz:.1f} Hz for "
                f"smoothing_tau_s={self.smoothing_tau_s} s), got {self.cues.lowest_frequency_hz} Hz"
            )

    @property
    def force_band_hz(self) -> float:
        """Corner frequency of one smoothing stage, Hz."""
        return 1.0 / (2.0 * math.pi * self.smoothing_tau_s)

    @classmethod
    def for_device(cls, caps: DeviceCapabilities, **overrides: object) -> RendererConfig:
        """A configuration for ``caps``'s max force (``overrides`` win)."""
        values: dict[str, Any] = {"device_max_force_n": caps.max_force_n}
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True, slots=True)
class RenderInputs:
    """What arrived since the previous step (None / empty: nothing new)."""

    device: DeviceInput
    feedback: Feedback | None = None
    collision: CollisionEvent | None = None
    status: SafetyStatus | None = None


@dataclass(frozen=True, slots=True)
class RenderOutput:
    """One step's result. ``force_n`` and ``effect`` go to the device."""

    command: OperatorCommand
    force_n: float  #: total constant force for the device, N, saturated
    effect: PeriodicEffect | None  #: vibration to play now (None: stop)
    cue: CueKind
    feedback_force_n: float  #: rendered slave force part (scaled, smoothed, faded), N
    wall_force_n: float  #: virtual wall part, N
    passivity_force_n: float  #: damping added by the passivity controller, N
    energy_j: float  #: passivity observer's energy of the slave-force port (>= 0: passive)
    link_ok: bool
    slave_state: SafetyState | None
    #: what the slave waits for (its newest SafetyStatus), e.g. a deadman release and press
    slave_awaiting: Awaiting = Awaiting.NOTHING


@dataclass(frozen=True, slots=True)
class RendererState:
    seq: int = 0
    first_t_s: float = math.nan
    last_t_s: float = math.nan
    enable_gain: float = 0.0
    link_gain: float = 0.0
    target_n: float = 0.0
    stage1_n: float = 0.0
    stage2_n: float = 0.0
    last_feedback_rx_s: float = math.nan
    last_feedback_id: tuple[int, float] = (-1, math.nan)  #: (seq, t_s) of the newest feedback used
    last_event_id: tuple[int, float] = (-1, math.nan)  #: (seq, t_s) of the newest collision event used
    slave_t_s: float = -math.inf  #: slave clock of the newest state we hold
    slave_state: SafetyState | None = None
    slave_awaiting: Awaiting = Awaiting.NOTHING
    ever_linked: bool = False
    collision_since_s: float = math.nan
    clamp_seen: bool = False
    wall_edge_m: float = math.nan  #: push-positive stick position of the virtual wall
    cue: CueKind = CueKind.NONE
    cue_since_s: float = math.nan
    passivity: pc.PassivityState = field(default_factory=pc.PassivityState)


def initial_state() -> RendererState:
    return RendererState()


def _ramp(value: float, up: bool, dt_s: float, up_s: float, down_s: float) -> float:
    if up:
        return min(1.0, value + dt_s / up_s)
    return max(0.0, value - dt_s / down_s)


def step(
    state: RendererState, inputs: RenderInputs, t_s: float, config: RendererConfig
) -> tuple[RendererState, RenderOutput]:
    """Advance the renderer to ``t_s`` (master clock, seconds)."""
    dt = 0.0 if math.isnan(state.last_t_s) else min(max(0.0, t_s - state.last_t_s), _MAX_DT_S)

    # -- what the slave told us ------------------------------------------------
    target_n = state.target_n
    last_rx = state.last_feedback_rx_s
    slave_t, slave_state, ever = state.slave_t_s, state.slave_state, state.ever_linked
    awaiting = state.slave_awaiting
    fb = inputs.feedback
    fb_id = state.last_feedback_id
    if fb is not None and (fb.seq, fb.t_s) == fb_id:
        fb = None  # the same message handed in again is not news: it must not keep the link "alive"
    if fb is not None:
        fb_id = (fb.seq, fb.t_s)
    if fb is not None and math.isfinite(fb.force_n):
        target_n = config.force_scale * (fb.force_n - config.feedback_bias_n)
        last_rx, ever = t_s, True
        if fb.t_s >= slave_t:
            slave_t, slave_state = fb.t_s, fb.state
    st = inputs.status
    if st is not None and st.t_s >= slave_t:
        slave_t, slave_state, awaiting = st.t_s, st.state, st.awaiting
    if slave_state == SafetyState.FOLLOWING:  # a newer feedback says so: nothing awaited any more
        awaiting = Awaiting.NOTHING
    link_ok = not math.isnan(last_rx) and t_s - last_rx <= config.feedback_timeout_s

    # -- the operator's command -----------------------------------------------
    force_cmd_n, deadman, ack = map_command(inputs.device, config.mapping)
    reset = map_reset(inputs.device, config.mapping)

    # -- slave force, held, smoothed and faded ----------------------------------
    a = 1.0 - math.exp(-dt / config.smoothing_tau_s) if dt > 0.0 else 0.0
    stage1 = state.stage1_n + a * (target_n - state.stage1_n)
    stage2 = state.stage2_n + a * (stage1 - state.stage2_n)
    enable_gain = _ramp(state.enable_gain, deadman, dt, config.fade_in_s, config.fade_out_s)
    link_gain = _ramp(state.link_gain, link_ok, dt, config.fade_in_s, config.stale_fade_s)
    feedback_force = stage2 * enable_gain * link_gain

    # -- collision latch: event or clamp state, whichever comes first ----------
    clamped = link_ok and slave_state == SafetyState.COLLISION_CLAMPED
    since, clamp_seen = state.collision_since_s, state.clamp_seen
    ev = inputs.collision
    ev_id = state.last_event_id
    if ev is not None and (ev.seq, ev.t_s) == ev_id:
        ev = None  # an event is acted on once; a repeat must not restart the cue after a release
    if ev is not None:
        ev_id = (ev.seq, ev.t_s)
    if (ev is not None or clamped) and math.isnan(since):
        since, clamp_seen = t_s, False
    if clamped:
        clamp_seen = True
    if not math.isnan(since):
        in_grace = not clamp_seen and t_s - since <= config.cues.collision_event_grace_s
        if not (clamped or in_grace):
            since, clamp_seen = math.nan, False
    collision_active = not math.isnan(since)

    # -- cue selection (highest priority wins) --------------------------------
    first_t = t_s if math.isnan(state.first_t_s) else state.first_t_s
    # Before the first feedback could have arrived there is no link to have lost.
    expecting = ever or (deadman and t_s - first_t >= config.feedback_timeout_s)
    if not link_ok and expecting:
        cue = CueKind.LINK_LOST
    elif link_ok and slave_state == SafetyState.FAULT:
        cue = CueKind.FAULT
    elif collision_active:
        cue = CueKind.COLLISION
    elif link_ok and (
        (slave_state == SafetyState.HOLD and awaiting in (Awaiting.REPRESS, Awaiting.PRESS))
        or (slave_state == SafetyState.DISABLED and awaiting == Awaiting.REPRESS and deadman)
    ):
        # the cause has cleared; only a deadman release and press moves the axis again
        # (DISABLED: only while the operator holds the deadman, i.e. believes it enabled)
        cue = CueKind.REPRESS
    elif link_ok and slave_state == SafetyState.HOLD:
        cue = CueKind.HOLD
    else:
        cue = CueKind.NONE
    cue_since = state.cue_since_s if cue == state.cue else t_s
    elapsed = (t_s - since) if cue == CueKind.COLLISION else (t_s - cue_since)
    effect = cue_effect(cue, elapsed, config.device_max_force_n, config.cues)

    # -- virtual wall in the pushing direction while clamped -------------------
    half_travel = config.mapping.stick_half_travel_m
    push_pos_m = deflection(inputs.device, config.mapping) * half_travel
    wall = 0.0
    edge = math.nan
    if collision_active:
        # The wall stays put through a deadman release: letting go and
        # re-enabling must not move it forward.
        edge = wall_edge(state.wall_edge_m, push_pos_m, config.mapping.deadband * half_travel)
        if deadman:
            wall = wall_force(push_pos_m, edge, config.cues)

    # -- passivity observer / controller on the remote force, then the wall ----
    # The PO/PC watches the port through which the delayed, possibly active
    # slave force reaches the hand. The wall is a local spring computed from the
    # stick at the render rate: passive by itself (ratchet design; sampled-spring
    # leak K T / 2 = 0.75 N s/m is below any hand's damping, Colgate & Schenkel
    # 1997), so it is added after the controller instead of being scaled by it.
    remote = clip_force(feedback_force, config.device_max_force_n)
    pstate = pc.observe(state.passivity, push_pos_m, dt, config.passivity)
    damping, gain = pc.control(pstate, remote, dt, config.passivity)
    pstate = pc.commit(pstate, remote, remote + damping, gain, dt)
    force_out = clip_force(remote + damping + wall, config.device_max_force_n)

    command = OperatorCommand(t_s=t_s, seq=state.seq, force_cmd_n=force_cmd_n, deadman=deadman, acknowledge=ack,
                              reset=reset)
    new_state = RendererState(
        seq=state.seq + 1,
        first_t_s=first_t,
        last_t_s=t_s,
        enable_gain=enable_gain,
        link_gain=link_gain,
        target_n=target_n,
        stage1_n=stage1,
        stage2_n=stage2,
        last_feedback_rx_s=last_rx,
        last_feedback_id=fb_id,
        last_event_id=ev_id,
        slave_t_s=slave_t,
        slave_state=slave_state,
        slave_awaiting=awaiting,
        ever_linked=ever,
        collision_since_s=since,
        clamp_seen=clamp_seen,
        wall_edge_m=edge,
        cue=cue,
        cue_since_s=cue_since,
        passivity=pstate,
    )
    output = RenderOutput(
        command=command,
        force_n=force_out,
        effect=effect,
        cue=cue,
        feedback_force_n=feedback_force,
        wall_force_n=wall,
        passivity_force_n=damping,
        energy_j=pstate.energy_j,
        link_ok=link_ok,
        slave_state=slave_state,
        slave_awaiting=awaiting,
    )
    return new_state, output


class Renderer:
    """Thin stateful wrapper over :func:`step` (filterpy style)."""

    def __init__(self, config: RendererConfig | None = None) -> None:
        self.config = config or RendererConfig()
        self.state = initial_state()

    def step(
        self,
        device: DeviceInput,
        t_s: float,
        feedback: Feedback | None = None,
        collision: CollisionEvent | None = None,
        status: SafetyStatus | None = None,
    ) -> RenderOutput:
        self.state, out = step(self.state, RenderInputs(device, feedback, collision, status), t_s, self.config)
        return out

    def reset(self) -> None:
        self.state = initial_state()
