"""The slave's safety invariants, checked from outside over a trace of control periods.

An independent, pure monitor: it judges what the slave *did* — the state it
reported, the velocity it commanded, the force the axis felt, the deadman the
slave received — and never calls the core's decision code (the supervisor, the
setpoint shaping or the fault table). Any test can attach it to a trace: the
lockstep session, the real-time process, a cross-process run that decodes the
rig's own telemetry (``sim-plant --out``), or a hypothesis state machine.

The invariants (docs/safety.md, "Invariants"), for every period:

``stop_bound``
    In HOLD, FAULT, DISABLED and COLLISION_CLAMPED the commanded velocity
    toward the bone (+x) is at most the state's bound: 0 in HOLD, FAULT and
    DISABLED, ``clamp_speed_mps`` when clamped — after the deceleration ramp.
    During the ramp it falls at least at ``max_decel_mps2`` from the velocity
    of the last period before the stop. The only exception is HOLD's relief
    direction: with the axis in tension at or above ``relief_force_n`` (the
    force limit's clear level), or back inside from below ``pos_min_m``, +x
    may move.
``hold_travel``
    (when positions are recorded) in HOLD, FAULT and DISABLED the axis does
    not advance toward the bone further than the stopping distance from the
    entry velocity plus ``hold_travel_m``.
``resume_intent``
    Leaving HOLD or DISABLED toward motion (FOLLOWING, COLLISION_CLAMPED)
    needs a deadman *release* followed by a *press*, both observed in
    commands the slave received after the cause had cleared (and after the
    stop began). FAULT is never left toward motion (only by a reset, to DISABLED).
``force_limit``
    ``|force_n| <= force_limit_n + force_margin_n``.
``named_cause``
    Every state other than FOLLOWING carries a non-empty cause (when the
    trace reports causes at all).

Records (:class:`PeriodRecord`) are small and plain so that a stream built
from rig telemetry can be fed in as well; unknown fields are ``None``/NaN and
the checks that need them are skipped. :class:`InputWatch` is an independent
observer of the slave's inputs that says whether a cause of a stop is present
(heartbeat, command, force and axis ages, bad samples, the force limit, drive
faults, the rig link: acknowledgement age, a drive that follows someone else,
the rig naming another commander) — a harness that feeds the slave can use it to fill
:attr:`PeriodRecord.cause_present`.

Example
-------
>>> from teleop.protocol.messages import SafetyState
>>> recs = [PeriodRecord(0.001 * k, SafetyState.HOLD, "HEARTBEAT_LOST", 0.0) for k in range(3)]
>>> check_trace(recs, MonitorLimits())
[]
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from collections import deque
from dataclasses import dataclass

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, SensorFlag
from teleop.core.errors import ConfigError
from teleop.core.frozen import fast_init
from teleop.protocol.messages import OperatorCommand, SafetyState

__all__ = [
    "INVARIANTS",
    "InputWatch",
    "InvariantMonitor",
    "MonitorLimits",
    "PeriodRecord",
    "SlaveObserver",
    "Violation",
    "assert_invariants",
    "check_trace",
    "commanded_velocity",
    "format_violations",
]

#: the invariant names a :class:`Violation` carries
INVARIANTS = ("stop_bound", "hold_travel", "resume_intent", "force_limit", "named_cause")

# Enum members as module constants: on Python 3.11 each ``SafetyState.HOLD`` read goes through
# EnumType's __getattr__ hook, and the monitor runs every control period (issue 14)
_HOLD, _FAULT, _DISABLED = SafetyState.HOLD, SafetyState.FAULT, SafetyState.DISABLED
_FOLLOWING, _CLAMPED = SafetyState.FOLLOWING, SafetyState.COLLISION_CLAMPED
_VELOCITY = AxisMode.VELOCITY
_STOPPED = frozenset((_HOLD, _FAULT, _DISABLED))
_MOVING = frozenset((_FOLLOWING, _CLAMPED))
_RESTRICTED = _STOPPED | {_CLAMPED}


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class PeriodRecord:
    """What one control period did, as seen from outside the core.

    Parameters
    ----------
    t_s
        The period's time, s (any clock, increasing).
    state
        The safety state the slave reported for this period.
    cause
        The cause the slave named for that state (``SafetyStatus.cause``);
        ``None`` if the source does not report one.
    v_cmd_mps
        The velocity commanded along +x (toward the bone), m/s: the setpoint
        in VELOCITY mode, 0 for a position hold or a disabled drive
        (:func:`commanded_velocity`).
    deadman
        The deadman bit of the newest operator command the slave *received*
        in this period; ``None`` if none arrived (the last one still counts).
    cause_present
        Whether a cause of a stop is present by an independent measurement
        (:class:`InputWatch`); ``None`` if unknown.
    force_n
        The force on the axis (sensor Fz, tension +, contact −), N; NaN if
        unknown. The force limit is judged on it: give the true force where
        the harness knows it.
    pos_m
        The axis position, m; NaN if unknown.
    measured_force_n
        The newest force sample the slave had received (what its relief
        decision could see), N; NaN: judge the relief on ``force_n``.
    """

    t_s: float
    state: SafetyState
    cause: str | None
    v_cmd_mps: float
    deadman: bool | None = None
    cause_present: bool | None = None
    force_n: float = math.nan
    pos_m: float = math.nan
    measured_force_n: float = math.nan


@dataclass(frozen=True, slots=True)
class Violation:
    """One period that broke one invariant."""

    t_s: float
    invariant: str  #: one of :data:`INVARIANTS`
    message: str

    def __str__(self) -> str:
        return f"t={self.t_s:.4f} s {self.invariant}: {self.message}"


@dataclass(frozen=True, slots=True)
class MonitorLimits:
    """The numbers the invariants are checked against (SI).

    ``ramp_delay_s``: how much later than the state change the recorded
    velocity may start to fall (0 for traces of the core's own setpoint; the
    drive's lag for velocities measured on the rig). ``check_resume``: False
    for traces that do not see the deadman (rig telemetry alone).
    """

    max_decel_mps2: float = 0.5
    clamp_speed_mps: float = 0.0
    force_limit_n: float = 30.0
    force_margin_n: float = 5.0
    relief_force_n: float = 28.0
    speed_tolerance_mps: float = 1e-9
    ramp_delay_s: float = 0.0
    hold_travel_m: float = 5e-5
    check_resume: bool = True
    pos_min_m: float = -math.inf

    def __post_init__(self) -> None:
        for name in ("max_decel_mps2", "force_limit_n"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"MonitorLimits.{name} = {v!r}: must be a finite number > 0")
        for name in ("clamp_speed_mps", "force_margin_n", "relief_force_n", "speed_tolerance_mps",
                     "ramp_delay_s", "hold_travel_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"MonitorLimits.{name} = {v!r}: must be a finite number >= 0")

    @classmethod
    def from_config(cls, config: object, **overrides: object) -> MonitorLimits:
        """Limits from a :class:`teleop.slave.config.SlaveConfig` (its numbers, not its code)."""
        lim = config.limits  # type: ignore[attr-defined]
        values: dict[str, object] = {
            "max_decel_mps2": lim.max_decel_mps2,
            "clamp_speed_mps": config.clamp.clamp_speed_mps,  # type: ignore[attr-defined]
            "force_limit_n": lim.force_limit_n,
            "relief_force_n": lim.force_limit_n - lim.force_limit_hysteresis_n,
            "pos_min_m": lim.pos_min_m,
        }
        values.update(overrides)
        return cls(**values)  # type: ignore[arg-type]


def commanded_velocity(command: AxisCommand | None) -> float:
    """The velocity an axis command asks for along +x: its setpoint in VELOCITY mode, else 0."""
    if command is None or command.mode != _VELOCITY:
        return 0.0
    return float(command.setpoint)


class InvariantMonitor:
    """Checks :class:`PeriodRecord` s one at a time (see the module docstring).

    Keeps every violation in :attr:`violations` (and returns the new ones from
    :meth:`observe`), counted per invariant in :attr:`counts`.
    """

    def __init__(self, limits: MonitorLimits | None = None) -> None:
        self.limits = limits or MonitorLimits()
        self.violations: list[Violation] = []
        self.counts: Counter[str] = Counter()
        self.periods = 0
        self._prev: PeriodRecord | None = None
        # the deceleration envelope of the current restricted episode
        self._ramp_t = math.nan
        self._ramp_v = 0.0
        # the stop episode: travel limit and the release/press seen after the cause cleared
        self._travel_max_m = math.inf
        self._relief_seen = False
        self._released = False
        self._pressed = False

    # ------------------------------------------------------------------
    def observe(self, rec: PeriodRecord) -> list[Violation]:
        """Check one period; returns the violations it produced."""
        lim = self.limits
        prev = self._prev
        if (prev is not None and rec.state is _FOLLOWING and prev.state is _FOLLOWING and rec.t_s > prev.t_s
                and not abs(rec.force_n) > lim.force_limit_n + lim.force_margin_n):
            # FOLLOWING on, time moving, force within the limit (most periods): every check below holds
            # trivially (no episode, no bound, no travel limit, no cause needed), so skip them (issue 14)
            self.periods += 1
            self._prev = rec
            return []
        new: list[Violation] = []
        self.periods += 1
        if prev is not None and not rec.t_s > prev.t_s:
            new.append(Violation(rec.t_s, "stop_bound", f"time not increasing ({prev.t_s} -> {rec.t_s})"))
        entering = prev is None or rec.state != prev.state

        # -- episode bookkeeping on a state change -------------------------
        if entering:
            from_moving = prev is None or prev.state not in _RESTRICTED
            if rec.state in _RESTRICTED and (from_moving or rec.state in _MOVING):
                # a new deceleration envelope from the last period before the restriction
                self._ramp_t = prev.t_s if prev is not None else rec.t_s
                self._ramp_v = max(prev.v_cmd_mps, 0.0) if prev is not None else 0.0
            if rec.state in _STOPPED:
                self._released = self._pressed = False
                if prev is None or prev.state not in _STOPPED:
                    self._relief_seen = False
                    v0 = self._ramp_v
                    p0 = rec.pos_m if math.isfinite(rec.pos_m) or prev is None else prev.pos_m
                    stop = v0 * v0 / (2.0 * lim.max_decel_mps2) + v0 * lim.ramp_delay_s
                    self._travel_max_m = p0 + stop + lim.hold_travel_m if math.isfinite(p0) else math.inf
            if prev is not None and prev.state in _STOPPED and rec.state not in _STOPPED:
                new.extend(self._check_resume(prev, rec))

        # -- the operator's intent, observed while stopped -------------------
        if rec.state in _STOPPED:
            if rec.cause_present:
                self._released = self._pressed = False
            elif rec.deadman is False:
                self._released, self._pressed = True, False
            elif rec.deadman is True and self._released:
                self._pressed = True

        # -- velocity bound ------------------------------------------------
        if rec.state in _RESTRICTED:
            seen_f = rec.measured_force_n if math.isfinite(rec.measured_force_n) else rec.force_n
            relief = rec.state == _HOLD and (
                (math.isfinite(seen_f) and seen_f >= lim.relief_force_n)
                or (math.isfinite(rec.pos_m) and rec.pos_m < lim.pos_min_m))
            if relief:
                # +x is allowed now; when the relief ends the stop ramps down from this period's velocity
                self._relief_seen = True
                self._ramp_t, self._ramp_v = rec.t_s, max(rec.v_cmd_mps, 0.0)
            bound = lim.clamp_speed_mps if rec.state == _CLAMPED else 0.0
            ramp_left = self._ramp_v - lim.max_decel_mps2 * max(0.0, rec.t_s - self._ramp_t - lim.ramp_delay_s)
            allowed = math.inf if relief else max(bound, ramp_left)
            if rec.v_cmd_mps > allowed + lim.speed_tolerance_mps or math.isnan(rec.v_cmd_mps):
                new.append(Violation(
                    rec.t_s, "stop_bound",
                    f"{rec.state.name}: commanded {rec.v_cmd_mps * 1e3:.4f} mm/s toward the bone, "
                    f"bound {allowed * 1e3:.4f} mm/s ({rec.t_s - self._ramp_t:.4f} s after the stop began)",
                ))

        # -- travel while stopped ------------------------------------------
        if (rec.state in _STOPPED and not self._relief_seen and math.isfinite(rec.pos_m)
                and rec.pos_m > self._travel_max_m):
            new.append(Violation(
                rec.t_s, "hold_travel",
                f"{rec.state.name}: axis at {rec.pos_m * 1e3:.4f} mm, beyond the stopping point "
                f"{self._travel_max_m * 1e3:.4f} mm",
            ))

        # -- force ---------------------------------------------------------
        if math.isfinite(rec.force_n) and abs(rec.force_n) > lim.force_limit_n + lim.force_margin_n:
            new.append(Violation(
                rec.t_s, "force_limit",
                f"|force| {abs(rec.force_n):.3f} N > limit {lim.force_limit_n:g} N + margin {lim.force_margin_n:g} N",
            ))

        # -- cause ---------------------------------------------------------
        if rec.state != _FOLLOWING and rec.cause is not None and not rec.cause.strip():
            new.append(Violation(rec.t_s, "named_cause", f"{rec.state.name} without a named cause"))

        self._prev = rec
        for v in new:
            self.counts[v.invariant] += 1
        self.violations.extend(new)
        return new

    def _check_resume(self, prev: PeriodRecord, rec: PeriodRecord) -> list[Violation]:
        if rec.state not in _MOVING:
            return []
        if prev.state == _FAULT:
            return [Violation(rec.t_s, "resume_intent", f"FAULT left for {rec.state.name} without a reset")]
        if not self.limits.check_resume:
            return []
        if rec.cause_present:
            return [Violation(rec.t_s, "resume_intent",
                              f"{prev.state.name} -> {rec.state.name} while a cause is present")]
        # this period's command counts (the press arrives in the period the slave resumes)
        pressed = self._pressed or (self._released and rec.deadman is True)
        if not pressed:
            what = "a press" if self._released else "a deadman release and press"
            return [Violation(rec.t_s, "resume_intent",
                              f"{prev.state.name} -> {rec.state.name} without {what} after the cause cleared")]
        return []

    def extend(self, records: Iterable[PeriodRecord]) -> list[Violation]:
        new: list[Violation] = []
        for r in records:
            new.extend(self.observe(r))
        return new


def check_trace(records: Iterable[PeriodRecord], limits: MonitorLimits | None = None) -> list[Violation]:
    """Every invariant violation in a trace (empty: all invariants held in every period)."""
    mon = InvariantMonitor(limits)
    mon.extend(records)
    return mon.violations


def format_violations(violations: list[Violation], first: int = 5) -> str:
    """A short human summary: counts per invariant and the first few violations."""
    if not violations:
        return "no invariant violations"
    counts = Counter(v.invariant for v in violations)
    head = ", ".join(f"{name}: {n}" for name, n in counts.items())
    lines = [f"{len(violations)} invariant violation(s) ({head}); first:"]
    lines.extend(f"  {v}" for v in violations[:first])
    return "\n".join(lines)


def assert_invariants(records: Iterable[PeriodRecord] | list[Violation], limits: MonitorLimits | None = None) -> None:
    """Raise AssertionError (with :func:`format_violations`) if any invariant was violated."""
    items = list(records)
    violations = [v for v in items if isinstance(v, Violation)]
    recs = [r for r in items if isinstance(r, PeriodRecord)]
    if recs:
        violations += check_trace(recs, limits)
    if violations:
        raise AssertionError(format_violations(violations))


# ---------------------------------------------------------------------------
# An independent observer of the slave's inputs: is a cause of a stop present?
# ---------------------------------------------------------------------------

_IGNORED_DRIVE_BITS = DriveFault.COMMAND_TIMEOUT  # a disabled drive reports it; never a reason to doubt a resume
_JUDGED_DRIVE_INT = int(~_IGNORED_DRIVE_BITS)  # as a plain int: IntFlag's & and ~ build enum members per call
_INVALID_INT = int(SensorFlag.INVALID)
_SATURATED_INT = int(SensorFlag.SATURATED)
#: states flagging the drive's own reaction are not judged for agreement with the slave's commands
_DRIVE_OWN_BITS = DriveFault.COMMAND_TIMEOUT | DriveFault.FOLLOWING_ERROR | DriveFault.ESTOP | DriveFault.INTERNAL


class InputWatch:
    """Whether a cause of HOLD/FAULT is present, from what the slave received (docs/safety.md rules).

    Written from the documented fault table, not from the core: the harness
    that feeds the slave passes every input here too, then asks
    :meth:`cause_present` for the period. Where the table leaves room it
    errs toward "no cause" (the monitor then demands less, never a false
    violation).

    Parameters
    ----------
    period_s, heartbeat_timeout_s, command_timeout_s, force_stale_s, axis_timeout_s
        The watchdogs: a heartbeat or command counts as lost once older than
        its timeout minus one period; force and axis state once older than
        their timeouts.
    force_limit_n, force_clear_n
        The force limit and the level it clears below.
    pos_min_m, pos_max_m, pos_tolerance_m
        Soft limits and the tolerance beyond them.
    ack_timeout_s, ack_sustain_s
        RIG_LINK_DELAYED: the rig's acknowledgement of the slave's commands
        (``AxisState.command_seq``) older than ``ack_timeout_s`` for
        ``ack_sustain_s`` (only for states that carry it).
    mismatch_s, mismatch_window_s, mismatch_tol_mps
        DRIVE_MISMATCH: a drive state whose mode is none of the commands' of
        the last ``mismatch_window_s``, or whose velocity is outside their
        setpoints' range (and 0) by ``mismatch_tol_mps``, for ``mismatch_s``.
        COMMANDER_LOST: while :meth:`commander` says the rig names another.
    """

    def __init__(self, *, period_s: float, heartbeat_timeout_s: float, command_timeout_s: float,
                 force_stale_s: float, axis_timeout_s: float, force_limit_n: float, force_clear_n: float,
                 pos_min_m: float = -math.inf, pos_max_m: float = math.inf, pos_tolerance_m: float = 0.0,
                 ack_timeout_s: float = math.inf, ack_sustain_s: float = 0.0, mismatch_s: float = math.inf,
                 mismatch_window_s: float = 0.25, mismatch_tol_mps: float = 0.002) -> None:
        self.period_s = period_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.command_timeout_s = command_timeout_s
        self.force_stale_s = force_stale_s
        self.axis_timeout_s = axis_timeout_s
        self.force_limit_n = force_limit_n
        self.force_clear_n = force_clear_n
        self.pos_min_m = pos_min_m - pos_tolerance_m
        self.pos_max_m = pos_max_m + pos_tolerance_m
        self._hb_rx = -math.inf
        self._hb_key: tuple[str, int, float] | None = None
        self._cmd_rx = -math.inf
        self._cmd: OperatorCommand | None = None
        self._force_rx = -math.inf
        self._force_last: tuple[float, int] | None = None
        self._axis_rx = -math.inf
        self._axis_t = -math.inf
        self._axis_bad = False
        self._over_limit = False
        self._event = False  # a momentary cause (bad sample, bad command) in this period
        self.force_n = math.nan
        self.pos_m = math.nan
        # the rig link (states that carry command_seq): what was sent when, what the drive answers
        self.ack_timeout_s, self.ack_sustain_s = ack_timeout_s, ack_sustain_s
        self.mismatch_s, self.mismatch_window_s, self.mismatch_tol_mps = mismatch_s, mismatch_window_s, mismatch_tol_mps
        self._sent: dict[int, float] = {}
        self._sent_order: deque[int] = deque()
        self._commanded: deque[tuple[float, AxisMode, float]] = deque()
        self._first_sent = math.nan
        self._acked_sent = -math.inf
        self._acks = False
        self._ack_high_since = math.nan
        self._disagree_since = math.nan
        self._disagree = False
        self._other_commander = False

    @classmethod
    def from_config(cls, config: object) -> InputWatch:
        """The watchdog numbers of a :class:`teleop.slave.config.SlaveConfig`."""
        c = config
        lim = c.limits  # type: ignore[attr-defined]
        wd = c.watchdog  # type: ignore[attr-defined]
        return cls(
            period_s=c.control_period_s,  # type: ignore[attr-defined]
            heartbeat_timeout_s=wd.heartbeat_timeout_s, command_timeout_s=wd.command_timeout_s,
            force_stale_s=c.force_stale_s, axis_timeout_s=wd.axis_state_timeout_s,  # type: ignore[attr-defined]
            force_limit_n=lim.force_limit_n, force_clear_n=lim.force_limit_n - lim.force_limit_hysteresis_n,
            pos_min_m=lim.pos_min_m, pos_max_m=lim.pos_max_m, pos_tolerance_m=lim.pos_limit_tolerance_m,
            ack_timeout_s=wd.rig_ack_timeout_s, ack_sustain_s=wd.rig_ack_sustain_s, mismatch_s=wd.drive_mismatch_s,
        )

    def heartbeat(self, rx_s: float, node_id: str, seq: int, t_s: float) -> None:
        key = self._hb_key
        if key is None or key[0] != node_id or seq > key[1] or (seq < key[1] and t_s > key[2]):
            self._hb_key = (node_id, seq, t_s)
            self._hb_rx = rx_s

    def command(self, rx_s: float, cmd: OperatorCommand) -> bool | None:
        """Account for a received command; returns its deadman if it counts as new, else None."""
        old = self._cmd
        if old is not None and not (cmd.seq > old.seq or (cmd.seq < old.seq and cmd.t_s > old.t_s)):
            return None
        if not math.isfinite(cmd.force_cmd_n):
            self._event = True
            return None
        self._cmd, self._cmd_rx = cmd, rx_s
        return cmd.deadman

    def force(self, rx_s: float, sample: ForceSample) -> None:
        f = sample.force_n
        flags = int(sample.flags)
        if not math.isfinite(f) or flags & _INVALID_INT or not math.isfinite(sample.t_s):
            self._event = True
            return
        last = self._force_last
        if last is not None and (sample.t_s <= last[0] or sample.seq <= last[1]):
            self._event = True
            return
        self._force_last = (sample.t_s, sample.seq)
        self._force_rx = rx_s
        self.force_n = f
        if abs(f) > self.force_limit_n:
            self._over_limit = True
        elif abs(f) < self.force_clear_n:
            self._over_limit = False
        if flags & _SATURATED_INT:
            self._event = True

    def axis(self, rx_s: float, state: AxisState) -> None:
        if not (math.isfinite(state.pos_m) and math.isfinite(state.vel_mps) and math.isfinite(state.t_s)):
            self._event = True
            return
        if state.t_s <= self._axis_t:
            return
        self._axis_t, self._axis_rx = state.t_s, rx_s
        self._axis_bad = bool(int(state.faults) & _JUDGED_DRIVE_INT)
        self.pos_m = state.pos_m
        if state.command_seq is not None:
            self._rig_answer(rx_s, state)

    def sent(self, t_s: float, command: AxisCommand) -> None:
        """The axis command the slave sent in the period at ``t_s`` (times the rig's acknowledgements)."""
        seq = command.seq & 0xFFFFFFFF
        if seq not in self._sent:
            self._sent_order.append(seq)
            if len(self._sent_order) > 4096:
                self._sent.pop(self._sent_order.popleft(), None)
        self._sent[seq] = t_s
        if math.isnan(self._first_sent):
            self._first_sent = t_s
        v = command.setpoint if command.mode == _VELOCITY else 0.0
        self._commanded.append((t_s, command.mode, v))
        while len(self._commanded) > 1 and self._commanded[1][0] < t_s - self.mismatch_window_s:
            self._commanded.popleft()

    def commander(self, other: bool) -> None:
        """Whether the rig's newest RIG_STATUS names a commander other than this slave."""
        self._other_commander = other

    def _rig_answer(self, rx_s: float, state: AxisState) -> None:
        self._acks = True
        sent = self._sent.get((state.command_seq or 0) & 0xFFFFFFFF)
        if sent is not None:
            self._acked_sent = max(self._acked_sent, sent)
        # the drive's own reactions (a timeout, an e-stop ...) are other rows of the table
        if not self._commanded or state.faults & _DRIVE_OWN_BITS:
            self._disagree_since = math.nan
            return
        modes = {m for _, m, _ in self._commanded}
        vs = [v for _, _, v in self._commanded]
        tol = self.mismatch_tol_mps
        agrees = state.mode in modes and min(min(vs), 0.0) - tol <= state.vel_mps <= max(max(vs), 0.0) + tol
        if agrees:
            self._disagree_since = math.nan
        elif math.isnan(self._disagree_since):
            self._disagree_since = rx_s

    def _rig_link_cause(self, t_s: float) -> bool:
        if not self._acks:
            return False
        ref = self._acked_sent if math.isfinite(self._acked_sent) else self._first_sent
        age = t_s - ref if math.isfinite(ref) else 0.0
        if age <= self.ack_timeout_s:
            self._ack_high_since = math.nan
            delayed = False
        else:
            if math.isnan(self._ack_high_since):
                self._ack_high_since = t_s
            delayed = t_s - self._ack_high_since >= self.ack_sustain_s
        mismatch = not math.isnan(self._disagree_since) and t_s - self._disagree_since >= self.mismatch_s
        return delayed or mismatch or self._other_commander

    def cause_present(self, t_s: float) -> bool:
        """True if any cause is present in the period at ``t_s``; clears this period's momentary events."""
        T = self.period_s
        present = (
            self._event
            or t_s - self._hb_rx > self.heartbeat_timeout_s - T
            or t_s - self._cmd_rx > self.command_timeout_s - T
            or t_s - self._force_rx > self.force_stale_s
            or t_s - self._axis_rx > self.axis_timeout_s
            or self._over_limit
            or self._axis_bad
            or (math.isfinite(self.pos_m) and not (self.pos_min_m <= self.pos_m <= self.pos_max_m))
            or self._rig_link_cause(t_s)
        )
        self._event = False
        return bool(present)


class SlaveObserver:
    """Watch a slave from outside, one control period at a time: its inputs, its command, its state.

    Joins an :class:`InputWatch` (fed with exactly what the slave received)
    and an :class:`InvariantMonitor`. The harness calls :meth:`observe` after
    each step with the period's inputs and the slave's outputs; ``force_n``
    and ``pos_m`` default to what the slave measured (pass the rig's truth
    where the harness has it).

    Parameters
    ----------
    config
        The slave's :class:`teleop.slave.config.SlaveConfig` (its numbers).
    limits
        Monitor limits; default :meth:`MonitorLimits.from_config`.
    keep_records
        Keep every :class:`PeriodRecord` in :attr:`records` (memory grows with the run).
    """

    def __init__(self, config: object, limits: MonitorLimits | None = None, *, keep_records: bool = False) -> None:
        self.monitor = InvariantMonitor(limits or MonitorLimits.from_config(config))
        self.watch = InputWatch.from_config(config)
        self.records: list[PeriodRecord] | None = [] if keep_records else None

    @property
    def violations(self) -> list[Violation]:
        return self.monitor.violations

    def observe(self, t_s: float, command: OperatorCommand | None, heartbeat: object | None,
                telemetry: Iterable[object], state: SafetyState, cause: str | None,
                axis_command: AxisCommand | None, *, force_n: float = math.nan,
                pos_m: float = math.nan, commander_other: bool | None = None) -> list[Violation]:
        """Account for one period; returns the violations it produced.

        ``commander_other``: whether the rig's newest RIG_STATUS names another
        commander (None: the harness does not know).
        """
        w = self.watch
        if commander_other is not None:
            w.commander(commander_other)
        deadman = w.command(t_s, command) if command is not None else None
        if heartbeat is not None:
            w.heartbeat(t_s, heartbeat.node_id, heartbeat.seq, heartbeat.t_s)  # type: ignore[attr-defined]
        for r in telemetry:
            value = r.value  # type: ignore[attr-defined]
            if isinstance(value, ForceSample):
                w.force(r.rx_s, value)  # type: ignore[attr-defined]
            elif isinstance(value, AxisState):
                w.axis(r.rx_s, value)  # type: ignore[attr-defined]
        present = w.cause_present(t_s)
        if axis_command is not None:
            w.sent(t_s, axis_command)
        rec = PeriodRecord(
            t_s, state, cause, commanded_velocity(axis_command), deadman, present,
            force_n if math.isfinite(force_n) else w.force_n, pos_m if math.isfinite(pos_m) else w.pos_m,
            w.force_n,
        )
        if self.records is not None:
            self.records.append(rec)
        return self.monitor.observe(rec)
