"""Does the drive do what this slave commands, and how old is the rig's answer? (pure, time passed in)

:class:`DriveWatch` is fed every axis command the core sends and every axis
state it receives; it answers two questions for the supervisor
(:mod:`teleop.slave.faults`):

``link_delayed(t)`` — RIG_LINK_DELAYED (HOLD)
    The rig acknowledges each command it accepts: ``AxisState.command_seq``
    is the seq of the newest one (RIG_AXIS_STATE.command_seq). The
    *acknowledgement age* is ``t`` minus the send time of the newest
    acknowledged command: on a healthy link about one round trip (1–3 ms on
    loopback at 1 kHz), on a link with 50 ms of delay each way over 100 ms,
    and growing without bound while commands are lost or refused. Above
    ``max_age_s`` without a break for ``sustain_s`` the telemetry the slave
    acts on — force and position — is that old too, and its commands act that
    late: the force limit and the detector cannot be kept, so the axis holds.
    ``sustain_s`` keeps a single scheduling stall of the slave itself (after
    which fresh acknowledgements arrive within a few periods) from stopping
    the axis. Until the first acknowledgement, the age counts from the first
    command: a link that never answers in time is delayed from
    ``max_age_s + sustain_s`` after the slave's first period on. Only states that carry ``command_seq`` count; a plant without
    it (an in-process rig) is not checked.

``mismatch(t)`` — DRIVE_MISMATCH (FAULT)
    Every state must agree with some command sent in the last ``window_s``
    (a round trip and the drive's ramp): its mode among their modes, and
    its velocity within ``speed_tol_mps`` of the range spanned by their
    velocity setpoints and 0 (0 for POSITION holds and DISABLED: an obstacle
    may slow the axis, nothing of this slave's makes it faster or reverse it). States flagging the
    drive's own reactions (COMMAND_TIMEOUT: stopping on its own;
    FOLLOWING_ERROR, ESTOP, INTERNAL) are not judged: other faults cover
    them. A disagreement that lasts ``mismatch_s`` means the drive follows
    someone else's commands (a second commander) or none at all.

Both judge only states that come through the rig protocol (they carry
``command_seq``); an in-process rig or a test bench is not checked.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault

__all__ = ["DriveWatch", "DriveWatchParams"]

_U32 = 0xFFFFFFFF
_VELOCITY = AxisMode.VELOCITY  # a module constant: each enum member read costs on Python 3.11 (issue 14)
_DRIVE_OWN = DriveFault.COMMAND_TIMEOUT | DriveFault.FOLLOWING_ERROR | DriveFault.ESTOP | DriveFault.INTERNAL


@dataclass(frozen=True, slots=True)
class DriveWatchParams:
    max_age_s: float = 0.04  #: acknowledgement age above this …
    sustain_s: float = 0.02  #: … for this long without a break → RIG_LINK_DELAYED
    window_s: float = 0.25  #: commands a state may answer (round trip + ramp)
    mismatch_s: float = 0.1  #: disagreement this long → DRIVE_MISMATCH
    speed_tol_mps: float = 0.002  #: velocity tolerance around the commanded range


class DriveWatch:
    """Acknowledgement age and command agreement of one drive (see the module docstring)."""

    def __init__(self, params: DriveWatchParams | None = None, keep: int = 4096) -> None:
        self.p = params or DriveWatchParams()
        self._sent: dict[int, float] = {}  # seq (uint32) -> send time, the newest ``keep``
        self._order: deque[int] = deque()
        self._keep = keep
        self._history: deque[tuple[float, AxisMode, float]] = deque()  # (t, mode, velocity) commanded
        self._first_sent = math.nan
        self.acked_sent_s = -math.inf  #: send time of the newest acknowledged command
        self.acks_seen = False  #: the plant acknowledges at all (states carry command_seq)
        self.proven = False  #: one acknowledgement has come back within max_age_s (the link is usable)
        self._high_since = math.nan
        self._bad_since = math.nan
        self.max_age_seen_s = 0.0
        self.detail = ""

    # ------------------------------------------------------------------ inputs

    def on_command(self, t_s: float, cmd: AxisCommand) -> None:
        seq = cmd.seq & _U32
        if seq not in self._sent:
            self._order.append(seq)
            if len(self._order) > self._keep:
                self._sent.pop(self._order.popleft(), None)
        self._sent[seq] = t_s
        if math.isnan(self._first_sent):
            self._first_sent = t_s
        v = cmd.setpoint if cmd.mode == _VELOCITY else 0.0
        self._history.append((t_s, cmd.mode, v))
        horizon = t_s - self.p.window_s
        # keep one command older than the window: the drive may still be executing it
        while len(self._history) > 1 and self._history[1][0] < horizon:
            self._history.popleft()

    def on_state(self, t_s: float, state: AxisState) -> None:
        """A new axis state, processed at ``t_s`` (the core's period time)."""
        if state.command_seq is None:
            return  # not from the rig protocol (an in-process rig or a bench): nothing to judge
        self.acks_seen = True
        sent = self._sent.get(state.command_seq & _U32)
        if sent is not None and sent > self.acked_sent_s:
            self.acked_sent_s = sent
            if t_s - sent <= self.p.max_age_s:
                self.proven = True
        self._judge(t_s, state)

    # ------------------------------------------------------------------ answers

    def ack_age_s(self, t_s: float) -> float:
        """``t_s`` minus the send time of the newest acknowledged command (from the first command if none yet)."""
        ref = self.acked_sent_s if math.isfinite(self.acked_sent_s) else self._first_sent
        return t_s - ref if math.isfinite(ref) else 0.0

    def link_delayed(self, t_s: float) -> bool:
        if not self.acks_seen:
            return False
        age = self.ack_age_s(t_s)
        self.max_age_seen_s = max(self.max_age_seen_s, age)
        if age <= self.p.max_age_s:
            self._high_since = math.nan
            return False
        if math.isnan(self._high_since):
            self._high_since = t_s
        if t_s - self._high_since >= self.p.sustain_s:
            # sustained like any other delay (a start-up stall of the slave's own first periods is not a
            # bad link: a press the operator makes then must still count)
            if self.proven:
                self.detail = (f"rig acknowledges commands {age * 1e3:.0f} ms after they were sent "
                               f"(limit {self.p.max_age_s * 1e3:.0f} ms)")
            else:
                self.detail = (f"no acknowledgement of a command within {self.p.max_age_s * 1e3:.0f} ms yet "
                               f"(oldest unanswered: {age * 1e3:.0f} ms)")
            return True
        return False

    def mismatch(self, t_s: float) -> bool:
        return not math.isnan(self._bad_since) and t_s - self._bad_since >= self.p.mismatch_s

    def _judge(self, t_s: float, state: AxisState) -> None:
        if not self._history or state.faults & _DRIVE_OWN:
            self._bad_since = math.nan
            return
        modes = {m for _, m, _ in self._history}
        vs = [v for _, _, v in self._history]
        tol = self.p.speed_tol_mps
        # 0 is always in range: an obstacle (bone, tissue) may slow the axis down to standstill, never
        # drive it faster than commanded or the other way
        lo, hi = min(min(vs), 0.0) - tol, max(max(vs), 0.0) + tol
        ok = state.mode in modes and lo <= state.vel_mps <= hi
        if ok:
            self._bad_since = math.nan
            return
        if math.isnan(self._bad_since):
            self._bad_since = t_s
            self.detail = (f"drive in {state.mode.name} at {state.vel_mps * 1e3:.2f} mm/s while this slave commanded "
                           f"{'/'.join(sorted(m.name for m in modes))} at {min(vs) * 1e3:.2f}…{max(vs) * 1e3:.2f} mm/s")
