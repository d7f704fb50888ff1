"""The slave core: admittance, estimator, detector, clamp and supervisor in one step.

:class:`SlaveCore` is deterministic and does no I/O: the caller passes the
time, the newest operator command and heartbeat, and the rig telemetry that
arrived since the last call; it returns the axis command to send and the
messages to publish. The lockstep session, the real-time ``slave`` process
and the zenoh node all drive this same object.

One control period, in order:

1. operator inputs (command, heartbeat, deadman/acknowledge edges);
2. telemetry, oldest first: each force sample is validated, fused by the
   Kalman estimator, run through the detector — a detection latches the clamp
   *in this period*, before the setpoint is computed — and checked against the
   force limit; axis states are validated and their drive faults mapped;
3. watchdogs (heartbeat, command, force and axis-state ages) and soft limits;
4. the state machine (docs/safety.md);
5. the setpoint: admittance → bounds (clamp, HOLD relief, warm-up) →
   soft limits → rate limits (:mod:`teleop.slave.limits`);
6. outputs: axis command, feedback (at ``feedback_rate_hz``), collision
   events, status (on change and at ``status_rate_hz``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, Received, SensorFlag
from teleop.core.frozen import fast_init
from teleop.protocol.messages import (
    Awaiting,
    CollisionEvent,
    Feedback,
    Heartbeat,
    OperatorCommand,
    SafetyState,
    SafetyStatus,
)
from teleop.slave.admittance import Admittance
from teleop.slave.clamp import CollisionClamp
from teleop.slave.config import SlaveConfig
from teleop.slave.drive_watch import DriveWatch, DriveWatchParams
from teleop.slave.estimator import ForceEstimator
from teleop.slave.faults import FAULTS, Fault, Reaction
from teleop.slave.limits import shape_velocity
from teleop.slave.supervisor import hold_bounds, next_state

if TYPE_CHECKING:
    from detection.contract import CollisionDetector
    from teleop.slave.control_law import LinearLaw

__all__ = ["SlaveCore", "SlaveOutput", "VelocityLaw", "detector_for"]

_INF = math.inf
# Enum members read once, as module constants: on Python 3.11 every read of ``SafetyState.HOLD``
# goes through EnumType's __getattr__ hook (0.3-1 µs), and one control period read dozens (issue 14).
_AWAIT_CLAMP_RELEASE = Awaiting.CLAMP_RELEASE
_AWAIT_CLEARING = Awaiting.CLEARING
_AWAIT_NOTHING = Awaiting.NOTHING
_AWAIT_PRESS = Awaiting.PRESS
_AWAIT_REPRESS = Awaiting.REPRESS
_AWAIT_RESET = Awaiting.RESET
_FAULT_AXIS_STATE_INVALID = Fault.AXIS_STATE_INVALID
_FAULT_CLOCK_ERROR = Fault.CLOCK_ERROR
_FAULT_COMMAND_INVALID = Fault.COMMAND_INVALID
_FAULT_COMMAND_LOST = Fault.COMMAND_LOST
_FAULT_DEADMAN_RELEASED = Fault.DEADMAN_RELEASED
_FAULT_DETECTOR_ERROR = Fault.DETECTOR_ERROR
_FAULT_DRIVE_LIMIT = Fault.DRIVE_LIMIT
_FAULT_DRIVE_MISMATCH = Fault.DRIVE_MISMATCH
_FAULT_FORCE_INVALID = Fault.FORCE_INVALID
_FAULT_FORCE_LIMIT = Fault.FORCE_LIMIT
_FAULT_FORCE_OUT_OF_ORDER = Fault.FORCE_OUT_OF_ORDER
_FAULT_FORCE_SATURATED = Fault.FORCE_SATURATED
_FAULT_FORCE_STALE = Fault.FORCE_STALE
_FAULT_HEARTBEAT_LOST = Fault.HEARTBEAT_LOST
_FAULT_PLANT_FAULT = Fault.PLANT_FAULT
_FAULT_PLANT_LINK_LOST = Fault.PLANT_LINK_LOST
_FAULT_POSITION_LIMIT = Fault.POSITION_LIMIT
_FAULT_RIG_LINK_DELAYED = Fault.RIG_LINK_DELAYED
_MODE_DISABLED = AxisMode.DISABLED
_MODE_POSITION = AxisMode.POSITION
_MODE_VELOCITY = AxisMode.VELOCITY
_REACT_FAULT = Reaction.FAULT
_STATE_COLLISION_CLAMPED = SafetyState.COLLISION_CLAMPED
_STATE_DISABLED = SafetyState.DISABLED
_STATE_FAULT = SafetyState.FAULT
_STATE_FOLLOWING = SafetyState.FOLLOWING
_STATE_HOLD = SafetyState.HOLD
_PLANT_FAULT_BITS = DriveFault.ESTOP | DriveFault.FOLLOWING_ERROR | DriveFault.COMMAND_REFUSED | DriveFault.INTERNAL
_DRIVE_LIMIT_BITS = DriveFault.FORCE_LIMIT | DriveFault.POSITION_LIMIT | DriveFault.COMMAND_TIMEOUT
_PLANT_FAULT_INT = int(_PLANT_FAULT_BITS)
_DRIVE_LIMIT_INT = int(_DRIVE_LIMIT_BITS)
_DRIVE_LIMIT_DISABLED_INT = int(DriveFault.FORCE_LIMIT | DriveFault.POSITION_LIMIT)
_BAD_SAMPLE_INT = int(SensorFlag.INVALID)
_SATURATED_INT = int(SensorFlag.SATURATED)
_STOPPED = frozenset((_STATE_HOLD, _STATE_FAULT, _STATE_DISABLED))


#: ``SlaveCore(detector=...)``: the detector named by ``config.detector``
FROM_CONFIG = "config"
#: the approach envelope's span in sensor periods: the paper detector's a + b (docs/safety.md)
_ENVELOPE_SPAN_SAMPLES = 45


def detector_for(config: SlaveConfig, key: str) -> CollisionDetector | None:
    """The registry detector ``key`` for this slave's sensor (None for ``none``).

    The sensor context is the configured rate and noise
    (``sensor_rate_hz``, ``sensor_noise_n``); the threshold is
    ``config.detector_threshold``, or the registry's default for the detector.
    """
    from detection.keys import NONE, resolve
    from teleop.core.errors import ConfigError

    try:
        name = resolve(key)
    except ValueError as exc:
        raise ConfigError(f"detector = {key!r}: {exc}") from None
    if name == NONE:
        return None
    from detection.contract import SensorContext
    from detection.registry import make

    ctx = SensorContext(sample_rate_hz=config.sensor_rate_hz, noise_sigma_n=config.sensor_noise_n)
    return make(name, ctx, config.detector_threshold)


class VelocityLaw(Protocol):
    """The admittance stage: force error → free velocity, conditioned on what was commanded."""

    def reset(self, v: float = 0.0) -> None: ...

    def free_velocity(self, force_n: float) -> float: ...

    def neutral_velocity(self) -> float: ...

    def commit(self, v: float) -> None: ...


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class SlaveOutput:
    """What one control period produced."""

    command: AxisCommand
    feedback: Feedback | None
    events: tuple[CollisionEvent, ...]
    status: SafetyStatus | None


class SlaveCore:
    """The slave's control and safety logic for one axis.

    Parameters
    ----------
    config
        A validated :class:`SlaveConfig`. Whether it lies in the proven
        stable region is checked by the caller with
        :func:`teleop.slave.stability.require_stable` (it needs the rig's model).
    detector
        ``"config"`` (default): the registry detector named by
        ``config.detector``; another registry key (``detection.keys.KEYS``;
        ``"none"`` as None); ``None``: no collision detection (contrast runs
        only — the status says so); or any
        :class:`detection.contract.CollisionDetector`. It is stepped with each
        validated force sample and the drive's latest state; its
        ``collision`` latches the clamp.
    law
        ``None`` (default): the built-in admittance (``config.admittance``);
        or a :class:`teleop.slave.control_law.LinearLaw` run in its place
        (``--controller``), conditioned on the commanded velocity. Every
        stage after it is unchanged. The caller proves it first
        (``require_stable(config, law=law)``).
    """

    def __init__(self, config: SlaveConfig, detector: str | CollisionDetector | None = FROM_CONFIG,
                 law: LinearLaw | None = None) -> None:
        self.config = config
        if isinstance(detector, str):
            self.detector: CollisionDetector | None = detector_for(
                config, config.detector if detector == FROM_CONFIG else detector)
        else:
            self.detector = detector
        self._T = config.control_period_s
        self._adm: VelocityLaw = Admittance(config.admittance, self._T)
        if law is not None:
            from teleop.core.errors import ConfigError
            from teleop.slave.control_law import ConditionedLaw

            if abs(law.period_s - self._T) > 1e-9 * self._T:
                raise ConfigError(f"{law.name}: dt = {law.period_s} s: must equal the control period {self._T} s")
            self._adm = ConditionedLaw(law)
        self._est = ForceEstimator(config.estimator)
        self.clamp = CollisionClamp(config.clamp)
        self._feedback_every = max(1, round(config.control_rate_hz / config.feedback_rate_hz))
        self._status_period_s = 1.0 / config.status_rate_hz
        # the approach envelope's span: the paper detector's two windows, a + b sample periods
        self._span_s = _ENVELOPE_SPAN_SAMPLES * config.sensor_period_s
        # the approach onset this detector needs (ClampParams.approach_envelope)
        self._onset_mps = config.clamp.onset_for(bool(getattr(self.detector, "needs_motion", False)))
        # read every period (config is frozen; its properties recompute)
        self._force_stale_s = config.force_stale_s
        wd, lim = config.watchdog, config.limits
        # a timeout bounds the reaction: the fault is raised in the last period that still meets it
        self._hb_timeout_s = wd.heartbeat_timeout_s - self._T
        self._cmd_timeout_s = wd.command_timeout_s - self._T
        self._axis_timeout_s = wd.axis_state_timeout_s
        self._pos_hi_m = lim.pos_max_m + lim.pos_limit_tolerance_m
        self._pos_lo_m = lim.pos_min_m - lim.pos_limit_tolerance_m
        self._sensor_latency_s = config.sensor_latency_s
        self.state = _STATE_DISABLED
        self._init_runtime()

    # ------------------------------------------------------------------ state

    def _init_runtime(self) -> None:
        self.t_s = -_INF
        self.armed = self.detector is None  # detector has enough history to decide
        self.score = 0.0  # the detector's newest score (its unit: the registry spec's score_unit)
        self.v_setpoint = 0.0
        self._setpoint_t = -_INF  # time of the previous setpoint (the stop ramp is in real time)
        self._clock_stuck = False  # this period's t did not advance (CLOCK_ERROR)
        self.tare_n = math.nan
        self.faults: set[Fault] = set()  # live conditions
        self.latched: set[Fault] = set()  # events, until re-enable/reset
        self.detections: list[CollisionEvent] = []
        self.clamp_applied_t_s = math.nan  # first period whose setpoint obeyed the latest clamp
        self.clamp_times: list[float] = []  # the same, one per detection
        self._clamp_pending = False
        self._step = 0
        self._cmd: OperatorCommand | None = None
        self._cmd_rx = -_INF
        self._hb_seq = -1
        self._hb_t = -_INF
        self._hb_rx = -_INF
        self._hb_node = ""
        # The operator's buttons as last seen in a fresh command. Staleness does not forget
        # them: a deadman held through a stall is still held, not a new press when commands return.
        self._deadman_seen: bool | None = None  # None: no command from this master yet
        self._ack_prev = False
        self._reset_prev = False
        # A deadman release seen after every cause of the current stop had cleared: the
        # first half of the "release and press" that alone leaves HOLD/DISABLED toward motion.
        self._release_seen = False
        # A latched event (a bad sample, a bad command, a drive fault ...) happened since the last
        # period's check: a momentary cause, so a release or press in the same period does not count
        # as made after it.
        self._latched_now = False
        self._cause: tuple[str, ...] = ()  # why the core is in its current (non-FOLLOWING) state
        self._cause_set: frozenset[Fault] = frozenset()
        self._force_rx = -_INF
        self._force_t = -_INF
        self._force_seq = -1
        self.force_n = math.nan  # newest usable sample
        self._axis: AxisState | None = None
        self._axis_rx = -_INF
        self._need_tare = True
        self._hold_pos: float | None = None
        self._standstill_since = math.nan
        self._vwin: deque[tuple[float, float]] = deque()
        self._seq_cmd = self._seq_fb = self._seq_ev = self._seq_st = 0
        self._last_status: tuple[SafetyState, frozenset[Fault], tuple[str, ...], Awaiting] | None = None
        self._last_status_t = -_INF
        self.detail = ""
        wd = self.config.watchdog
        # the rig's acknowledgements and the drive's agreement with our commands (RIG_LINK_DELAYED, DRIVE_MISMATCH)
        self.drive_watch = DriveWatch(DriveWatchParams(max_age_s=wd.rig_ack_timeout_s, sustain_s=wd.rig_ack_sustain_s,
                                                       mismatch_s=wd.drive_mismatch_s))

    def reset(self, t_s: float) -> bool:
        """Leave FAULT (an operator reset request, or a service action): back to DISABLED.

        Refused while a FAULT-class condition persists or the axis is still
        decelerating. Clears every latched fault. The operator then enables
        again with a deadman release and press. Returns True if the core is
        DISABLED afterwards.
        """
        live_fault = {f for f in self.faults if FAULTS[f].reaction is _REACT_FAULT}
        if live_fault:
            self.detail = f"reset refused: {', '.join(sorted(f.value for f in live_fault))} still active"
            return False
        if self.state not in _STOPPED or self.v_setpoint != 0.0:
            self.detail = f"reset refused: {self.state.name} with the axis moving" if self.v_setpoint else \
                f"reset refused in {self.state.name}"
            return False
        self.latched.clear()
        if self.state != _STATE_DISABLED:
            self._release_seen = False
        self._cause, self._cause_set = (), frozenset()
        self.state = _STATE_DISABLED
        self.v_setpoint = 0.0
        self._hold_pos = None
        if self.detector is not None:
            self._reset_detector()
        self.detail = "reset"
        return True

    def latch_fault(self, fault: Fault, detail: str) -> None:
        """Latch a fault found outside the core (the node: the rig reports another commander)."""
        if fault not in self.latched:
            self.detail = detail
        self._latch(fault)

    def _latch(self, fault: Fault) -> None:
        """Latch an event: it stays until the operator re-enables, and the release of that
        "release and press" must come after it (this period's does not)."""
        self.latched.add(fault)
        self._latched_now = True

    @property
    def active_faults(self) -> tuple[str, ...]:
        return tuple(sorted(f.value for f in self.faults | self.latched))

    @property
    def cause(self) -> str:
        """Why the core is in its state: the fault(s) that put it there and any raised since.

        ``COLLISION`` when clamped, ``NOT_ENABLED`` for DISABLED without a
        fault, ``""`` only in FOLLOWING. Kept until the state is left.
        """
        st = self.state
        if st == _STATE_FOLLOWING:
            return ""
        if st == _STATE_COLLISION_CLAMPED:
            return "COLLISION"
        if self._cause:
            return ", ".join(self._cause)
        return "NOT_ENABLED" if st == _STATE_DISABLED else st.name

    def _blocking(self) -> list[str]:
        """Live conditions that keep the current stop from being left (the deadman aside)."""
        names = sorted(f.value for f in self.faults if f is not _FAULT_DEADMAN_RELEASED)
        if self.state == _STATE_DISABLED and not self._telemetry_ready():
            names.append("no rig telemetry yet")
        return names

    def _is_blocked(self) -> bool:
        """``bool(self._blocking())``, cheaply (every period)."""
        faults = self.faults
        if faults and (len(faults) > 1 or _FAULT_DEADMAN_RELEASED not in faults):
            return True
        return self.state == _STATE_DISABLED and not self._telemetry_ready()

    @property
    def awaiting(self) -> Awaiting:
        """What the core waits for before it moves again (see :class:`teleop.protocol.messages.Awaiting`)."""
        st = self.state
        if st == _STATE_FOLLOWING:
            return _AWAIT_NOTHING
        if st == _STATE_COLLISION_CLAMPED:
            return _AWAIT_CLAMP_RELEASE
        if st == _STATE_FAULT:
            live = [f for f in self.faults if FAULTS[f].reaction is _REACT_FAULT]
            return _AWAIT_CLEARING if live else _AWAIT_RESET
        if self._is_blocked():
            return _AWAIT_CLEARING
        if st == _STATE_DISABLED and self.latched:
            return _AWAIT_RESET
        return _AWAIT_PRESS if self._release_seen else _AWAIT_REPRESS

    @property
    def clears(self) -> str:
        """What clears the current state, for a person (docs/safety.md, fault table)."""
        st = self.state
        what = self.awaiting
        verb = "enable" if st == _STATE_DISABLED else "resume"
        if what == _AWAIT_NOTHING:
            return ""
        if what == _AWAIT_CLAMP_RELEASE:
            return (f"retract {self.config.clamp.release_retract_m * 1e3:g} mm or acknowledge "
                    "(stick neutral) to release the clamp")
        if st == _STATE_FAULT:
            live = sorted(f.value for f in self.faults if FAULTS[f].reaction is _REACT_FAULT)
            then = "operator reset (master reset button, deadman released) or restart the slave"
            return f"wait for {', '.join(live)} to clear, then {then}" if live else then
        if what == _AWAIT_CLEARING:
            return f"wait for {', '.join(self._blocking())} to clear, then release and press the deadman to {verb}"
        if what == _AWAIT_RESET:
            return f"operator reset (master reset button) to clear {', '.join(self.active_faults)}"
        if what == _AWAIT_PRESS:
            return f"press the deadman to {verb}"
        return f"release and press the deadman to {verb}"

    @property
    def pos_m(self) -> float:
        return self._axis.pos_m if self._axis is not None else math.nan

    @property
    def force_estimate_n(self) -> float:
        horizon = (self.t_s - self._force_rx) + self._sensor_latency_s
        return self._est.predict(min(horizon, self._force_stale_s))

    # ------------------------------------------------------------------- step

    def step(
        self,
        t_s: float,
        operator: OperatorCommand | None,
        heartbeat: Heartbeat | None,
        telemetry: Iterable[Received],
    ) -> SlaveOutput:
        """Run one control period at time ``t_s`` (the slave's clock, seconds)."""
        cfg = self.config
        events: list[CollisionEvent] = []
        # a period whose clock did not advance (repeated or earlier t): the time it stands for is unknown
        self._clock_stuck = not t_s > self.t_s
        if self._clock_stuck:
            self._latch(_FAULT_CLOCK_ERROR)
        else:
            self.t_s = t_s
        t = self.t_s

        # 1. operator inputs: only a *newer* message counts (a re-passed or replayed one must not
        # feed the watchdog); a lower sequence number with a later sender time is a restarted master
        if heartbeat is not None and heartbeat.node_id != self._hb_node:
            if self._hb_node:
                self._new_master()
            self._hb_node = heartbeat.node_id
        if heartbeat is not None and (
            heartbeat.seq > self._hb_seq or (heartbeat.seq < self._hb_seq and heartbeat.t_s > self._hb_t)
        ):
            self._hb_seq = heartbeat.seq
            self._hb_t = heartbeat.t_s
            self._hb_rx = t
        cmd_arrived = False
        if operator is not None and (
            self._cmd is None
            or operator.seq > self._cmd.seq
            or (operator.seq < self._cmd.seq and operator.t_s > self._cmd.t_s)
        ):
            if math.isfinite(operator.force_cmd_n):
                self._cmd = operator
                self._cmd_rx = t
                cmd_arrived = True
            else:
                self._latch(_FAULT_COMMAND_INVALID)
        cmd = self._cmd
        # A timeout bounds the reaction: the fault is raised in the last control
        # period that still meets it, not in the first one after it has passed.
        cmd_fresh = cmd is not None and t - self._cmd_rx <= self._cmd_timeout_s
        deadman = cmd_fresh and cmd is not None and cmd.deadman
        ack = cmd_fresh and cmd is not None and cmd.acknowledge
        ack_edge = reset_edge = False
        if cmd_fresh and cmd is not None:
            # edges between fresh commands only: a button held through a stall makes none
            self._deadman_seen = cmd.deadman
            ack_edge = cmd.acknowledge and not self._ack_prev
            self._ack_prev = cmd.acknowledge
            reset_edge = cmd.reset and not self._reset_prev
            self._reset_prev = cmd.reset

        # 2. telemetry
        for rec in telemetry:
            value = rec.value
            if isinstance(value, ForceSample):
                self._on_force(rec.rx_s, value, events)
            elif isinstance(value, AxisState):
                self._on_axis(rec.rx_s, value)

        # 3. watchdogs and limits (set.add/discard bound once: eight conditions every period)
        faults = self.faults
        add, discard = faults.add, faults.discard
        (add if t - self._hb_rx > self._hb_timeout_s else discard)(_FAULT_HEARTBEAT_LOST)
        (discard if cmd_fresh else add)(_FAULT_COMMAND_LOST)
        (add if cmd_fresh and not deadman else discard)(_FAULT_DEADMAN_RELEASED)
        (add if t - self._force_rx > self._force_stale_s else discard)(_FAULT_FORCE_STALE)
        (add if t - self._axis_rx > self._axis_timeout_s else discard)(_FAULT_PLANT_LINK_LOST)
        axis = self._axis
        pos = axis.pos_m if axis is not None else math.nan
        if math.isfinite(pos):
            (add if pos > self._pos_hi_m or pos < self._pos_lo_m else discard)(_FAULT_POSITION_LIMIT)
        if axis is not None:
            bits = int(axis.faults)  # plain int arithmetic: IntFlag's & builds an enum member per call
            if bits & _PLANT_FAULT_INT:
                self._latch(_FAULT_PLANT_FAULT)
            drive_limit = bits & (_DRIVE_LIMIT_INT if self.state != _STATE_DISABLED else _DRIVE_LIMIT_DISABLED_INT)
            (add if drive_limit else discard)(_FAULT_DRIVE_LIMIT)
        delayed = self.drive_watch.link_delayed(t)
        if delayed and _FAULT_RIG_LINK_DELAYED not in faults:
            self.detail = self.drive_watch.detail
        (add if delayed else discard)(_FAULT_RIG_LINK_DELAYED)
        if self.drive_watch.mismatch(t):
            self.latch_fault(_FAULT_DRIVE_MISMATCH, self.drive_watch.detail)

        if reset_edge and self.state in (_STATE_FAULT, _STATE_DISABLED) and not deadman:
            # the operator's reset request from the master (docs/safety.md, "Leaving FAULT")
            self.reset(t)
        # the release half of "release and press": a command that *arrives* once every cause has
        # cleared (one sent before, still fresh, does not show the operator saw it clear)
        # an event latched since the last period's check (in this period, or between periods by the node)
        blocked = self._is_blocked() or self._latched_now
        self._latched_now = False
        if self.state in _STOPPED:
            if blocked:
                self._release_seen = False
            elif cmd_arrived and cmd is not None and not cmd.deadman:
                self._release_seen = True
        fresh_press = self._release_seen and deadman and not blocked

        active = faults | self.latched
        pushing = cmd_fresh and deadman and cmd is not None and cmd.force_cmd_n > cfg.neutral_band_n

        # clamp release: a deliberate operator action, then re-arm the detector
        if self.clamp.engaged and self.state != _STATE_DISABLED:
            reason = self.clamp.should_release(pos, ack_edge, pushing)
            if reason:
                self.clamp.release(reason)
                if self.detector is not None:
                    self._reset_detector()
                self.detail = f"clamp released by {reason}; detector re-armed"

        # 4. state machine
        prev_state = self.state
        self._transition(t, active, fresh_press)

        # 5. setpoint
        command = self._setpoint(t, cmd if cmd_fresh and deadman else None, active, prev_state)
        self.drive_watch.on_command(t, command)

        # 6. outputs
        self._step += 1
        feedback = None
        if self._step % self._feedback_every == 0:
            self._seq_fb += 1
            feedback = Feedback(
                t_s=t,
                seq=self._seq_fb,
                force_n=self.force_estimate_n,
                pos_m=pos,
                vel_mps=self._axis.vel_mps if self._axis is not None else math.nan,
                kr_opt=self.score,
                state=self.state,
            )
        status = None
        key = (self.state, frozenset(faults | self.latched), self._cause, self.awaiting)
        if key != self._last_status or t - self._last_status_t >= self._status_period_s:
            self._last_status = key
            self._last_status_t = t
            self._seq_st += 1
            status = SafetyStatus(t_s=t, seq=self._seq_st, state=self.state, faults=self.active_faults,
                                  detail=self._detail(), cause=self.cause, clears=self.clears, awaiting=key[3])
        return SlaveOutput(command, feedback, tuple(events), status)

    # ------------------------------------------------------------- telemetry

    def _on_force(self, rx_s: float, s: ForceSample, events: list[CollisionEvent]) -> None:
        cfg = self.config
        f = s.force_n
        flags = int(s.flags)
        if not math.isfinite(f) or flags & _BAD_SAMPLE_INT or not math.isfinite(s.t_s):
            self._latch(_FAULT_FORCE_INVALID)
            return
        if s.t_s <= self._force_t or s.seq <= self._force_seq:
            self._latch(_FAULT_FORCE_OUT_OF_ORDER)
            return
        self._force_t = s.t_s
        self._force_seq = s.seq
        self._force_rx = rx_s
        self.force_n = f
        lim = cfg.limits
        if abs(f) > lim.force_limit_n:
            self.faults.add(_FAULT_FORCE_LIMIT)
        elif abs(f) < lim.force_limit_n - lim.force_limit_hysteresis_n:
            self.faults.discard(_FAULT_FORCE_LIMIT)
        if flags & _SATURATED_INT:
            # a clipped value would bend both slopes: keep it out of the estimator and detector
            self.faults.add(_FAULT_FORCE_SATURATED)
            return
        self.faults.discard(_FAULT_FORCE_SATURATED)
        self._est.update(s.t_s, f)
        if self.detector is None:
            return
        try:
            # the drive's latest state: the motion-aware detectors relate force to travel
            r = self.detector.step(s, self._axis)
        except Exception as exc:  # noqa: BLE001 - any detector failure leaves the axis unguarded
            self._latch(_FAULT_DETECTOR_ERROR)
            self.detail = f"detector error: {type(exc).__name__}: {exc}"
            self._reset_detector()
            return
        self.score = float(r.score)
        self.armed = bool(r.ready)
        if not r.collision:
            return
        # (CollisionEvent.kr_opt carries the detector's score: the message field predates the registry)
        if self.clamp.engage(self.t_s, self.pos_m, f, self.score):
            self._seq_ev += 1
            ev = CollisionEvent(t_s=self.t_s, seq=self._seq_ev, kr_opt=self.score, force_n=f, pos_m=self.pos_m)
            events.append(ev)
            self.detections.append(ev)
            self._clamp_pending = True
            self.detail = f"collision: detector score {self.score:.3g} at {f:.2f} N"

    def _reset_detector(self) -> None:
        assert self.detector is not None
        self.detector.reset()
        self.armed = False

    def _on_axis(self, rx_s: float, a: AxisState) -> None:
        if not (math.isfinite(a.pos_m) and math.isfinite(a.vel_mps) and math.isfinite(a.t_s)):
            self._latch(_FAULT_AXIS_STATE_INVALID)
            return
        if self._axis is not None and a.t_s <= self._axis.t_s:
            return  # an older or repeated state: the newer one already counts
        self._axis = a
        self._axis_rx = rx_s
        self.drive_watch.on_state(self.t_s, a)

    # ---------------------------------------------------------- state machine

    def _telemetry_ready(self) -> bool:
        return self._axis is not None and math.isfinite(self.force_estimate_n)

    def _new_master(self) -> None:
        """A heartbeat from another node: a new master (a new claim). Forget the old one's state."""
        self._hb_seq, self._hb_t = -1, -_INF
        self._cmd, self._cmd_rx = None, -_INF
        self._deadman_seen = None
        self._ack_prev = self._reset_prev = False
        self._release_seen = False

    def _transition(self, t: float, active: set[Fault], fresh_press: bool) -> None:
        ready = self._telemetry_ready()
        old = self.state
        new, event = next_state(old, self.faults, self.latched, fresh_press, self.clamp.engaged, ready)
        if event == "fault":
            self._standstill_since = math.nan
        elif event in ("enabled", "resumed"):
            if event == "resumed":
                self.latched.clear()
            self._need_tare = True
            self.detail = event
        if new != old and new in _STOPPED:
            self._release_seen = False  # the release must come after the stop began
        if new in (_STATE_FOLLOWING, _STATE_COLLISION_CLAMPED):
            self._release_seen = False
            self._cause, self._cause_set = (), frozenset()
        elif new == _STATE_DISABLED:
            if new != old or active != self._cause_set:  # what refuses the enable now
                self._cause_set = frozenset(active)
                self._cause = tuple(sorted(f.value for f in active))
        else:
            if new != old:
                self._cause, self._cause_set = (), frozenset()
            if not active <= self._cause_set:  # the entry's faults, then any raised since, in order
                self._cause += tuple(sorted(f.value for f in active - self._cause_set))
                self._cause_set = self._cause_set | active
        self.state = new

    # --------------------------------------------------------------- setpoint

    def _bounds(self, active: set[Fault]) -> tuple[float, float]:
        """(lower, upper) velocity bounds from the state (before speed and soft limits)."""
        st = self.state
        if st in (_STATE_DISABLED, _STATE_FAULT):
            return 0.0, 0.0
        lower, upper = -_INF, _INF
        if st == _STATE_HOLD:
            lower, upper = hold_bounds(active, self.force_n, self.pos_m, self.config.limits)
        if self.clamp.engaged:
            upper = min(upper, self.clamp.upper_bound_mps())
        if not self.armed:
            upper = min(upper, self.config.clamp.unarmed_speed_mps)
        if self.detector is not None:
            upper = min(upper, self._approach_cap())
        return lower, upper

    def _approach_cap(self) -> float:
        """Speed bound toward +x that keeps the slope-ratio detector valid.

        The detector compares the force slope of its newest window with the one
        before it; at constant tissue stiffness that ratio is the ratio of the
        speeds. So the speed may grow at most ``approach_speed_ratio``-fold over
        the detector's span, and an approach from rest (or from a reversal)
        starts at ``onset_speed_mps``, where even the stiffest tissue's slope
        is below threshold × A. A collision still multiplies the slope by the
        bone/tissue stiffness ratio (> 10): the detector keeps its meaning.
        A detector that reads the drive's motion (the production default)
        relates force to travel, so a speed-up is no stiffness change: its
        approach starts at ``motion_onset_speed_mps`` (5 mm/s) instead
        (``ClampParams.approach_envelope``; docs/safety.md has the evidence).
        """
        window = self._vwin
        min_v = window[0][1] if window else 0.0
        cc = self.config.clamp
        return max(self._onset_mps, cc.approach_speed_ratio * min_v)

    def _track_speed(self, t: float, v: float) -> None:
        """Sliding minimum of the setpoint over the detector's span (monotonic deque)."""
        window = self._vwin
        v = max(v, 0.0)
        while window and window[-1][1] >= v:
            window.pop()
        window.append((t, v))
        horizon = t - self._span_s
        while window[0][0] < horizon:
            window.popleft()

    def _setpoint(self, t: float, cmd: OperatorCommand | None, active: set[Fault], prev_state: SafetyState) -> AxisCommand:
        cfg = self.config
        lim = cfg.limits
        pos = self.pos_m
        self._seq_cmd += 1
        if self.state == _STATE_DISABLED:
            self.v_setpoint = 0.0
            self._hold_pos = None
            return AxisCommand(t, _MODE_DISABLED, 0.0, lim.max_speed_mps, lim.drive_force_limit_n, self._seq_cmd)

        lower, upper = self._bounds(active)
        adm = self._adm
        moving_allowed = upper > 0.0 or lower < 0.0
        f_cmd = cmd.force_cmd_n if (cmd is not None and moving_allowed) else 0.0
        if abs(f_cmd) <= cfg.neutral_band_n:
            # operator neutral: stop and hold; the environment never moves the axis on its own
            free = adm.neutral_velocity()
            self._need_tare = True
        else:
            f_hat = self.force_estimate_n
            if self._need_tare:
                # tare at the start of each motion: the tissue pretension (and sensor bias)
                # at the resting position is not a command
                self.tare_n = f_hat
                adm.reset(self.v_setpoint)
                self._need_tare = False
            f_load = self.tare_n - f_hat
            free = adm.free_velocity(f_cmd - f_load)
        if not math.isfinite(pos):
            pos = 0.5 * (lim.pos_min_m + lim.pos_max_m)
        v = shape_velocity(free, self.v_setpoint, pos, upper, lower, lim, self._T, t - self._setpoint_t)
        # The rate limit lets every period decelerate by at least one period's worth. A period whose
        # clock did not advance has spent that period: credit it to the setpoint clock, or the next
        # period's elapsed time (from the last *advancing* t) would count it again and stop more
        # abruptly than max_decel (two repeated ticks: 5 periods' worth of deceleration in 3).
        self._setpoint_t = self._setpoint_t + self._T if self._clock_stuck else t
        adm.commit(v)
        self.v_setpoint = v
        if self.detector is not None:
            self._track_speed(t, v)
        if self._clamp_pending and self.clamp.engaged:
            self.clamp_applied_t_s = t
            self.clamp_times.append(t)
            self._clamp_pending = False

        # hold in position mode once stopped, so nothing (tissue, bias) can creep the axis
        axis = self._axis
        stopped = v == 0.0 and axis is not None and abs(axis.vel_mps) <= cfg.watchdog.standstill_speed_mps
        if v != 0.0:
            self._hold_pos = None
            self._standstill_since = math.nan
        elif stopped and axis is not None and self._hold_pos is None:
            self._hold_pos = axis.pos_m
            self._standstill_since = t
        if self.state == _STATE_FAULT and self._hold_pos is not None and math.isnan(self._standstill_since):
            self._standstill_since = t  # already standing still when the fault came
        if self.state == _STATE_FAULT and self._hold_pos is not None and (
            t - self._standstill_since >= cfg.watchdog.fault_disable_after_s
        ):
            return AxisCommand(t, _MODE_DISABLED, 0.0, lim.max_speed_mps, lim.drive_force_limit_n, self._seq_cmd)
        if self._hold_pos is not None and cfg.hold_mode == "position":
            return AxisCommand(t, _MODE_POSITION, self._hold_pos, lim.max_speed_mps, lim.drive_force_limit_n,
                               self._seq_cmd)
        return AxisCommand(t, _MODE_VELOCITY, v, lim.max_speed_mps, lim.drive_force_limit_n, self._seq_cmd)

    def _detail(self) -> str:
        parts = []
        if self.detector is None:
            parts.append("collision detection DISABLED")
        elif not self.armed:
            parts.append("detector warming up: +x blocked")
        latch = self.clamp.latch
        if latch is not None:  # i.e. self.clamp.engaged
            parts.append(f"clamped at {latch.pos_m * 1e3:.2f} mm")
        if self.detail:
            parts.append(self.detail)
        return "; ".join(parts)
