"""The scripted operator (``slave --operator``) enables the way a person at the console does.

It presses the deadman one reaction time after the slave shows it is ready
(DISABLED, awaiting PRESS), lets go and presses again on REPRESS, and never
re-presses by itself once the slave has followed. A fixed-time press made
before the slave's rig telemetry was ready left the slave waiting for a
release and a new press forever (seen at load ~10: the axis never moved).
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as hst

from haptics.scripted_operator import ScriptedOperator, ScriptedParams
from teleop.protocol.messages import Awaiting, SafetyState, SafetyStatus

DT = 0.001


def _operator(when_ready: bool = True) -> ScriptedOperator:
    return ScriptedOperator("steady", ScriptedParams(speed_mps=0.003, damping_n_s_per_m=1500.0, gap_m=0.005,
                                                     enable_when_ready=when_ready))


def _status(state: SafetyState, awaiting: Awaiting) -> SafetyStatus:
    return SafetyStatus(t_s=0.0, seq=0, state=state, awaiting=awaiting)


NOT_READY = _status(SafetyState.DISABLED, Awaiting.CLEARING)
READY = _status(SafetyState.DISABLED, Awaiting.PRESS)
REPRESS = _status(SafetyState.DISABLED, Awaiting.REPRESS)
FOLLOWING = _status(SafetyState.FOLLOWING, Awaiting.NOTHING)
HOLD_REPRESS = _status(SafetyState.HOLD, Awaiting.REPRESS)


def _run(op: ScriptedOperator, timeline: list[tuple[float, SafetyStatus | None]], until_s: float) -> list[bool]:
    """Deadman per period; ``timeline``: (time, status shown from then on, once)."""
    out, pending = [], sorted(timeline, key=lambda x: x[0])
    for k in range(round(until_s / DT)):
        t = k * DT
        shown = False
        while pending and pending[0][0] <= t:  # every status is seen, in order
            op.observe(t, None, pending.pop(0)[1], ())
            shown = True
        if not shown:
            op.observe(t, None, None, ())
        out.append(op.act(t, DT).deadman)
    return out


def test_late_telemetry_the_press_waits_for_the_slave() -> None:
    op = _operator()
    held = _run(op, [(0.0, NOT_READY), (1.2, READY)], 2.0)
    first = held.index(True) * DT
    assert math.isclose(first, 1.2 + op.p.reaction_s, abs_tol=2 * DT)
    assert all(held[held.index(True):])  # then held


def test_a_too_early_press_is_released_and_pressed_again() -> None:
    op = _operator()
    held = _run(op, [(0.0, READY), (0.5, REPRESS), (0.52, READY)], 1.5)
    t_press = held.index(True) * DT
    assert math.isclose(t_press, op.p.reaction_s, abs_tol=2 * DT)
    released = [k * DT for k in range(1, len(held)) if held[k - 1] and not held[k]]
    assert released and math.isclose(released[0], 0.5, abs_tol=2 * DT)
    assert held[-1]


def test_after_following_it_never_re_presses_by_itself() -> None:
    op = _operator()
    held = _run(op, [(0.0, READY), (0.3, FOLLOWING), (0.8, HOLD_REPRESS)], 1.6)
    k = held.index(True)
    assert all(held[k:])  # the deadman stays held: the slave's HOLD needs a fresh press, which it never gets


def test_the_lockstep_default_presses_at_its_fixed_time() -> None:
    op = _operator(when_ready=False)
    held = _run(op, [], 0.2)
    assert held.index(True) * DT == op.p.enable_at_s


_STATES = [NOT_READY, READY, REPRESS, FOLLOWING, HOLD_REPRESS, _status(SafetyState.FAULT, Awaiting.RESET)]


@settings(max_examples=150, deadline=None)
@given(hst.lists(hst.tuples(hst.floats(0.0, 1.0), hst.sampled_from(_STATES)), max_size=12))
def test_no_press_before_the_slave_was_ready_and_no_release_after_following(
        timeline: list[tuple[float, SafetyStatus]]) -> None:
    op = _operator()
    events = sorted(timeline, key=lambda x: x[0])
    held = _run(op, list(events), 1.2)
    ready_at = min((t for t, s in events if s.state is SafetyState.DISABLED
                    and s.awaiting in (Awaiting.PRESS, Awaiting.REPRESS)), default=math.inf)
    followed_at = min((t for t, s in events if s.state is SafetyState.FOLLOWING), default=math.inf)
    for k, h in enumerate(held):
        t = k * DT
        if h and t < min(ready_at, followed_at):
            raise AssertionError(f"pressed at {t:.3f} s before the slave showed it was ready ({ready_at:.3f} s)")
        if t > followed_at + DT and k and held[k - 1] and not h:
            raise AssertionError(f"let go at {t:.3f} s after the slave followed at {followed_at:.3f} s")
