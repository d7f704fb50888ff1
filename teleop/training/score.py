"""Scoring one training attempt: a pure function over its recorded trace.

The score (0–100) is a weighted sum of component sub-scores. Each component
is a number measured from the attempt's ground truth — the simulated rig's own
record (``sim-plant --truth``), the commands the trainee's station sent
(``master --record-commands``) and the slave's state changes — never from the
slave's self-assessment alone. A sub-score is 100 at or below the component's
``good`` bar, 0 at or beyond its ``bad`` bar and linear in between.

Components (value, unit; default bars and weights in :class:`ScoringConfig`):

``peak_contact_force_n``
    largest bone-on-bone contact force of the whole rig run, N (truth);
``mean_contact_force_n``
    mean contact force while the fragments touched, N (truth);
``collisions``
    contact episodes: the fragments touched, separated for at least
    ``collision_separation_s`` and touched again (truth). One is the reduction;
``clamps``
    times the slave had to clamp the motion on a detected collision (its
    state changes from ``FOLLOWING`` into ``COLLISION_CLAMPED``; re-entering
    the clamp after a HOLD is the same clamp);
``travel_after_contact_mm``
    forward path of the distal fragment after first contact (sum of its
    motions toward the proximal fragment), mm (truth);
``time_to_reduce_s``
    from the first deadman press to first contact, s; its bars grow with the
    approach distance (``good = time_allowance_s + gap / good_speed``);
``jerk_rms_n_per_s2``
    smoothness: RMS of the second time derivative of the commanded force on a
    ``jerk_grid_hz`` grid, N/s². With the admittance (velocity ∝ force) it is
    the jerk of the commanded motion times the damping;
``deadman_releases``
    times the trainee let go of the deadman while the slave was following or
    clamped (letting go in HOLD to resume is the procedure, not a mistake);
``faults``
    faults the trainee's handling caused (force, position or drive limits,
    invalid commands). Faults of the host (watchdogs of a stalled process) are
    reported as ``system_faults`` and make the attempt ``disturbed``, but do
    not lower the score.

An attempt that never brought the fragments into contact is not a reduction:
its time component is 0 and its score is capped at ``unreduced_cap``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from teleop.core.errors import ConfigError
from teleop.core.jsonable import finite_or_none
from teleop.core.validation import check_number

__all__ = [
    "COMPONENTS",
    "OPERATOR_FAULTS",
    "AttemptScore",
    "AttemptTrace",
    "Bar",
    "ComponentScore",
    "ScoringConfig",
    "score_attempt",
]

FloatArray = NDArray[np.float64]

#: bump when a change of the scoring would make old and new scores incomparable
SCORING_VERSION = 1

#: component name -> (unit, what it measures) — the order of the report
COMPONENTS: dict[str, tuple[str, str]] = {
    "peak_contact_force_n": ("N", "peak contact force"),
    "mean_contact_force_n": ("N", "mean contact force"),
    "collisions": ("", "collisions"),
    "clamps": ("", "clamps"),
    "travel_after_contact_mm": ("mm", "travel after contact"),
    "time_to_reduce_s": ("s", "time to reduce"),
    "jerk_rms_n_per_s2": ("N/s²", "smoothness (jerk of the commanded force)"),
    "deadman_releases": ("", "deadman releases"),
    "faults": ("", "faults"),
}

#: slave faults a trainee's handling can cause; every other one is the host's or the rig's
OPERATOR_FAULTS = frozenset({"FORCE_LIMIT", "FORCE_SATURATED", "POSITION_LIMIT", "DRIVE_LIMIT", "COMMAND_INVALID"})
#: never counted as a fault: the deadman is its own component
_NOT_FAULTS = frozenset({"DEADMAN_RELEASED"})


@dataclass(frozen=True, slots=True)
class Bar:
    """Sub-score 100 at or below ``good``, 0 at or beyond ``bad`` (``bad > good``), linear between."""

    good: float
    bad: float

    def __post_init__(self) -> None:
        check_number(self, "good", "(component unit)", lo=0.0)
        check_number(self, "bad", "(component unit)", lo=0.0)
        if not self.bad > self.good:
            raise ConfigError(f"Bar.bad = {self.bad!r}: must be > good ({self.good!r})")

    def subscore(self, value: float) -> float:
        if not math.isfinite(value):
            return 0.0
        return float(100.0 * min(1.0, max(0.0, (self.bad - value) / (self.bad - self.good))))


def _default_bars() -> dict[str, Bar]:
    return {
        "peak_contact_force_n": Bar(0.5, 4.0),
        "mean_contact_force_n": Bar(0.3, 3.0),
        "collisions": Bar(1.0, 4.0),
        "clamps": Bar(1.0, 4.0),
        "travel_after_contact_mm": Bar(0.05, 0.5),
        "time_to_reduce_s": Bar(0.0, 1.0),  # placeholder: scaled by the approach distance (see ScoringConfig)
        "jerk_rms_n_per_s2": Bar(100.0, 1000.0),
        "deadman_releases": Bar(0.0, 3.0),
        "faults": Bar(0.0, 2.0),
    }


def _default_weights() -> dict[str, float]:
    return {
        "peak_contact_force_n": 25.0,
        "mean_contact_force_n": 10.0,
        "collisions": 10.0,
        "clamps": 10.0,
        "travel_after_contact_mm": 10.0,
        "time_to_reduce_s": 10.0,
        "jerk_rms_n_per_s2": 10.0,
        "deadman_releases": 5.0,
        "faults": 10.0,
    }


@dataclass(frozen=True, slots=True)
class ScoringConfig:
    """Weights and bars of the score (documented in the module docstring).

    ``weights`` must cover every component of :data:`COMPONENTS` and sum to 100.
    The time bars are ``good = time_allowance_s + gap_mm / good_speed_mm_s``
    and ``bad = bad_time_factor * good``, the gap being the true start distance.
    """

    weights: dict[str, float] = field(default_factory=_default_weights)
    bars: dict[str, Bar] = field(default_factory=_default_bars)
    time_allowance_s: float = 1.0
    good_speed_mm_s: float = 1.5
    bad_time_factor: float = 4.0
    collision_separation_s: float = 0.1
    jerk_grid_hz: float = 100.0
    unreduced_cap: float = 40.0
    #: the score a case needs before ``train --next`` moves on
    pass_score: float = 75.0

    def __post_init__(self) -> None:
        missing = set(COMPONENTS) - set(self.weights) or set(COMPONENTS) - set(self.bars)
        extra = (set(self.weights) | set(self.bars)) - set(COMPONENTS)
        if missing or extra:
            raise ConfigError(f"ScoringConfig.weights/bars: missing {sorted(missing)}, unknown {sorted(extra)}")
        for name, w in self.weights.items():
            if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0.0):
                raise ConfigError(f"ScoringConfig.weights[{name!r}] = {w!r} points: must be >= 0")
        if abs(sum(self.weights.values()) - 100.0) > 1e-9:
            raise ConfigError(f"ScoringConfig.weights: sum to {sum(self.weights.values()):g} points, must be 100")
        check_number(self, "time_allowance_s", "s", lo=0.0)
        check_number(self, "good_speed_mm_s", "mm/s", lo=0.0, lo_open=True)
        check_number(self, "bad_time_factor", "(factor)", lo=1.0, lo_open=True)
        check_number(self, "collision_separation_s", "s", lo=0.0)
        check_number(self, "jerk_grid_hz", "Hz", lo=10.0, hi=1000.0)
        check_number(self, "unreduced_cap", "points", lo=0.0, hi=100.0)
        check_number(self, "pass_score", "points", lo=0.0, hi=100.0)

    def time_bar(self, gap_mm: float) -> Bar:
        good = self.time_allowance_s + max(0.0, gap_mm) / self.good_speed_mm_s
        return Bar(good, self.bad_time_factor * good)


def _array(x: Any, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size and not np.all(np.isfinite(a)):
        raise ConfigError(f"AttemptTrace.{name}: values must be finite")
    return a


@dataclass(frozen=True, slots=True)
class AttemptTrace:
    """What one attempt recorded; every time on the host's wall clock, s.

    Parameters
    ----------
    start_wall_s, stop_wall_s
        The master's loop: the attempt.
    truth_wall_s, truth_pos_m, truth_contact_force_n, truth_in_contact
        The rig's ground truth per rig step (position toward the proximal
        fragment, contact force >= 0, gap closed). ``truth_gap0_m`` is the
        true start distance.
    command_wall_s, command_force_n, command_deadman
        Every operator command sent to the slave.
    slave_states, slave_faults
        ``(wall_s, name)`` of each state change and each raised fault.
    system_events
        ``(wall_s or nan, name)`` faults of the host and link seen outside the
        slave (the master's LINK_LOST, the rig's command timeouts).
    """

    start_wall_s: float
    stop_wall_s: float
    truth_wall_s: FloatArray
    truth_pos_m: FloatArray
    truth_contact_force_n: FloatArray
    truth_in_contact: NDArray[np.bool_]
    truth_gap0_m: float
    command_wall_s: FloatArray
    command_force_n: FloatArray
    command_deadman: NDArray[np.bool_]
    slave_states: tuple[tuple[float, str], ...] = ()
    slave_faults: tuple[tuple[float, str], ...] = ()
    system_events: tuple[tuple[float, str], ...] = ()

    def __post_init__(self) -> None:
        check_number(self, "start_wall_s", "s")
        check_number(self, "stop_wall_s", "s")
        if self.stop_wall_s < self.start_wall_s:
            raise ConfigError("AttemptTrace.stop_wall_s: must be >= start_wall_s")
        check_number(self, "truth_gap0_m", "m", lo=-1.0, hi=1.0)
        for name in ("truth_wall_s", "truth_pos_m", "truth_contact_force_n", "command_wall_s", "command_force_n"):
            object.__setattr__(self, name, _array(getattr(self, name), name))
        object.__setattr__(self, "truth_in_contact", np.asarray(self.truth_in_contact, dtype=bool).reshape(-1))
        object.__setattr__(self, "command_deadman", np.asarray(self.command_deadman, dtype=bool).reshape(-1))
        n = self.truth_wall_s.size
        if not (self.truth_pos_m.size == self.truth_contact_force_n.size == self.truth_in_contact.size == n):
            raise ConfigError("AttemptTrace.truth_*: arrays must have the same length")
        m = self.command_wall_s.size
        if not (self.command_force_n.size == self.command_deadman.size == m):
            raise ConfigError("AttemptTrace.command_*: arrays must have the same length")
        for name in ("truth_wall_s", "command_wall_s"):
            a = getattr(self, name)
            if a.size > 1 and np.any(np.diff(a) < 0.0):
                raise ConfigError(f"AttemptTrace.{name}: times must not decrease")
        for name in ("slave_states", "slave_faults", "system_events"):
            object.__setattr__(self, name, tuple((float(t), str(s)) for t, s in getattr(self, name)))


@dataclass(frozen=True, slots=True)
class ComponentScore:
    name: str
    value: float
    unit: str
    subscore: float  #: 0 … 100
    weight: float  #: points at stake
    points: float  #: weight · subscore / 100
    bar: Bar

    def to_json_dict(self) -> dict[str, Any]:
        return {"value": finite_or_none(self.value), "unit": self.unit, "subscore": round(self.subscore, 1),
                "weight": self.weight, "points": round(self.points, 2),
                "good": self.bar.good, "bad": self.bar.bad}


@dataclass(frozen=True, slots=True)
class AttemptScore:
    """The score of one attempt and how it came about."""

    score: float  #: 0 … 100, rounded to 0.1
    components: tuple[ComponentScore, ...]
    reduced: bool  #: the fragments met
    weakest: str  #: the component that cost the most points
    feedback: str  #: plain language, about the weakest component
    duration_s: float
    contact_time_s: float  #: first contact, s after the attempt's start (NaN: none)
    system_faults: tuple[str, ...]  #: host or link faults during the attempt (not scored)
    #: when each of ``system_faults`` was raised, s after the attempt's start (NaN: not known)
    system_fault_times_s: tuple[float, ...] = ()

    @property
    def disturbed(self) -> bool:
        """Host or link faults during the attempt: the score may not reflect the trainee."""
        return bool(self.system_faults)

    def value(self, name: str) -> float:
        return next(c.value for c in self.components if c.name == name)

    def to_json_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"score": self.score}
        out.update({c.name: finite_or_none(c.value) for c in self.components})
        out.update({
            "duration_s": round(self.duration_s, 3),
            "reduced": self.reduced,
            "contact_time_s": finite_or_none(self.contact_time_s),
            "components": {c.name: c.to_json_dict() for c in self.components},
            "weakest": self.weakest,
            "feedback": self.feedback,
            "system_faults": list(self.system_faults),
            "system_fault_times_s": [finite_or_none(t, 3) for t in self.system_fault_times_s],
            "disturbed": self.disturbed,
            "scoring_version": SCORING_VERSION,
        })
        return out


# ---------------------------------------------------------------------------
# components (pure functions over arrays)
# ---------------------------------------------------------------------------
def contact_episodes(wall_s: FloatArray, in_contact: NDArray[np.bool_], separation_s: float) -> int:
    """Number of contacts separated by at least ``separation_s`` out of contact."""
    if not in_contact.any():
        return 0
    idx = np.flatnonzero(in_contact)
    starts = [idx[0]]
    # a new episode: the previous contact sample lies more than separation_s before
    gaps = wall_s[idx[1:]] - wall_s[idx[:-1]]
    new = np.flatnonzero((np.diff(idx) > 1) & (gaps >= separation_s))
    starts.extend(idx[1:][new].tolist())
    return len(starts)


def forward_travel_m(pos_m: FloatArray) -> float:
    """Path travelled toward +x (the proximal fragment), m."""
    if pos_m.size < 2:
        return 0.0
    d = np.diff(pos_m)
    return float(d[d > 0.0].sum())


def jerk_rms(wall_s: FloatArray, force_n: FloatArray, grid_hz: float) -> float:
    """RMS of d²F/dt² of a force resampled on a ``grid_hz`` grid, N/s² (0 for < 3 grid points)."""
    if wall_s.size < 2 or wall_s[-1] - wall_s[0] < 3.0 / grid_hz:
        return 0.0
    h = 1.0 / grid_hz
    grid = np.arange(wall_s[0], wall_s[-1], h)
    f = np.interp(grid, wall_s, force_n)
    if f.size < 3:
        return 0.0
    d2 = np.diff(f, 2) / (h * h)
    return float(np.sqrt(np.mean(d2 * d2)))


#: states in which letting go of the deadman stops a moving reduction (a mistake); in HOLD, FAULT
#: or DISABLED a release (and press) is the procedure that resumes or resets
_MOVING_STATES = frozenset({"FOLLOWING", "COLLISION_CLAMPED"})


def deadman_releases(wall_s: FloatArray, deadman: NDArray[np.bool_], states: Sequence[tuple[float, str]]) -> int:
    """Deadman falling edges while the slave was following or clamped (not the release that resumes a HOLD)."""
    if wall_s.size < 2:
        return 0
    edges = np.flatnonzero(deadman[:-1] & ~deadman[1:]) + 1
    if not states:
        return int(edges.size)
    times = np.array([t for t, _ in states])
    names = [n for _, n in states]
    count = 0
    for t in wall_s[edges]:
        k = int(np.searchsorted(times, t, side="right")) - 1
        if k < 0 or names[k] in _MOVING_STATES:
            count += 1
    return count


def _in_window(events: Sequence[tuple[float, str]], lo: float, hi: float) -> list[tuple[float, str]]:
    return [(t, name) for t, name in events if (math.isnan(t) or lo < t <= hi)]


def score_attempt(trace: AttemptTrace, config: ScoringConfig | None = None) -> AttemptScore:
    """Score one attempt (deterministic, no I/O)."""
    cfg = config or ScoringConfig()
    t0, t1 = trace.start_wall_s, trace.stop_wall_s
    touching = trace.truth_in_contact
    reduced = bool(touching.any())
    first = int(np.argmax(touching)) if reduced else -1
    contact_wall = float(trace.truth_wall_s[first]) if reduced else math.nan

    force = trace.truth_contact_force_n
    peak = float(force.max()) if force.size else 0.0
    mean = float(force[touching].mean()) if reduced else 0.0
    collisions = contact_episodes(trace.truth_wall_s, touching, cfg.collision_separation_s)
    travel_mm = forward_travel_m(trace.truth_pos_m[first:]) * 1e3 if reduced else 0.0

    # the attempt proper: from the first deadman press to the master's stop
    pressed = np.flatnonzero(trace.command_deadman)
    enable_wall = float(trace.command_wall_s[pressed[0]]) if pressed.size else t0
    during = (trace.command_wall_s >= enable_wall) & (trace.command_wall_s <= t1)
    releases = deadman_releases(trace.command_wall_s[during], trace.command_deadman[during], trace.slave_states)
    jerk = jerk_rms(trace.command_wall_s[during], trace.command_force_n[during], cfg.jerk_grid_hz)
    time_to_reduce = max(0.0, contact_wall - enable_wall) if reduced else math.inf

    following = next((t for t, s in trace.slave_states if s == "FOLLOWING"), math.inf)
    lo = min(following, enable_wall)
    # a clamp engages when following; COLLISION_CLAMPED re-entered from HOLD or DISABLED is the same clamp
    clamps = sum(1 for (_, before), (t, s) in zip(trace.slave_states, trace.slave_states[1:])
                 if s == "COLLISION_CLAMPED" and before == "FOLLOWING" and lo < t <= t1)
    raised = _in_window(trace.slave_faults, lo, t1)
    operator_faults = [(t, f) for t, f in raised if f in OPERATOR_FAULTS]
    system_events = [(t, f) for t, f in raised if f not in OPERATOR_FAULTS and f not in _NOT_FAULTS]
    system_events += _in_window(trace.system_events, lo, t1)
    if any(f == "COMMAND_TIMEOUT" for _, f in system_events):
        # the drive's own command timeout shows at the slave as DRIVE_LIMIT: a stall, not the trainee
        system_events += [e for e in operator_faults if e[1] == "DRIVE_LIMIT"]
        operator_faults = [e for e in operator_faults if e[1] != "DRIVE_LIMIT"]
    system_events.sort(key=lambda e: (math.isnan(e[0]), e[0]))
    system = [f for _, f in system_events]

    values = {
        "peak_contact_force_n": peak,
        "mean_contact_force_n": mean,
        "collisions": float(collisions),
        "clamps": float(clamps),
        "travel_after_contact_mm": travel_mm,
        "time_to_reduce_s": time_to_reduce,
        "jerk_rms_n_per_s2": jerk,
        "deadman_releases": float(releases),
        "faults": float(len(operator_faults)),
    }
    bars = dict(cfg.bars)
    bars["time_to_reduce_s"] = cfg.time_bar(trace.truth_gap0_m * 1e3)
    comps = []
    for name, (unit, _what) in COMPONENTS.items():
        sub = bars[name].subscore(values[name])
        w = cfg.weights[name]
        comps.append(ComponentScore(name, values[name], unit, sub, w, w * sub / 100.0, bars[name]))
    total = sum(c.points for c in comps)
    if not reduced:
        total = min(total, cfg.unreduced_cap)
    score = round(min(100.0, max(0.0, total)), 1)
    # the weakest: most points lost (ties: the earlier, more important component)
    weakest = max(comps, key=lambda c: (round(c.weight - c.points, 9), -list(COMPONENTS).index(c.name)))
    if not reduced:
        weakest = next(c for c in comps if c.name == "time_to_reduce_s")
    feedback = feedback_for(weakest, reduced, perfect=all(c.subscore >= 100.0 for c in comps))
    if system and not reduced:
        feedback = (f"The rig stopped on a fault of the computer, not yours ({', '.join(sorted(set(system)))}), "
                    "before the fragments met: this attempt says nothing about your handling. Please repeat it.")
    return AttemptScore(
        score=score, components=tuple(comps), reduced=reduced, weakest=weakest.name,
        feedback=feedback,
        duration_s=t1 - t0, contact_time_s=contact_wall - t0 if reduced else math.nan,
        system_faults=tuple(system), system_fault_times_s=tuple(t - t0 for t, _ in system_events),
    )


def feedback_for(c: ComponentScore, reduced: bool, perfect: bool = False) -> str:
    """One or two plain sentences on what to do better in ``c``."""
    if perfect:
        return "Every component within its target: a clean reduction. Try a harder scenario (--next)."
    v, good = c.value, c.bar.good
    if c.name == "time_to_reduce_s" and not reduced:
        return ("The fragments never met: the reduction was not completed. Keep advancing steadily until you "
                "feel the bone contact (the force changes and the stick vibrates).")
    texts = {
        "peak_contact_force_n": (f"You pressed the fragments together with up to {v:.2f} N (aim for at most "
                                 f"{good:.2f} N). Slow down as you near the bone and stop pushing as soon as you "
                                 "feel the contact or the collision vibration."),
        "mean_contact_force_n": (f"While the bones touched you kept {v:.2f} N on them on average (aim for at most "
                                 f"{good:.2f} N). Once you feel contact, relax the push instead of holding it."),
        "collisions": (f"The fragments collided {v:.0f} times. Touch once, then hold still: every new collision "
                       "risks damaging the fracture faces."),
        "clamps": (f"The safety clamp had to stop you {v:.0f} times. After a collision warning, pull back a "
                   "little before you acknowledge and approach again more slowly."),
        "travel_after_contact_mm": (f"You kept driving {v:.2f} mm into the contact (aim for at most "
                                    f"{good:.2f} mm). Stop advancing the moment you feel the bone."),
        "time_to_reduce_s": (f"The approach took {v:.1f} s (target {good:.1f} s for this distance). Advance at an "
                             "even, confident pace while you are still far from the bone."),
        "jerk_rms_n_per_s2": (f"Your force command was jerky ({v:.0f} N/s², aim below {good:.0f}). Change the "
                              "push gradually: no sudden starts, stops or corrections."),
        "deadman_releases": (f"You let go of the enable (deadman) button {v:.0f} times. Keep it pressed for the "
                             "whole reduction; releasing it stops the robot."),
        "faults": (f"Your handling raised {v:.0f} safety fault(s) (force or travel limits). Push more gently and "
                   "stay within the working range."),
    }
    return texts[c.name]
