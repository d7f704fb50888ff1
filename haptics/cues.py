"""Haptic cues: what the operator feels for a collision, HOLD, FAULT, a lost link.

Design (see docs/haptics.md): the force rendering is smoothed by two
first-order stages (corner 20 Hz each), so a slave force -- sampled at 100 Hz,
hence nothing above 50 Hz in it -- reaches the stick attenuated 7x at 50 Hz and
26x at 100 Hz. Every cue is a vibration at or above 2.5x that corner, with a
whole-millisecond period (the unit of SDL and Linux effects), and its own rhythm:

=============  ==========  ==============================================  ============
cue            frequency   pattern                                          plus
=============  ==========  ==============================================  ============
COLLISION      100 Hz      strong burst (0.3 s), then steady while clamped  virtual wall
HOLD           50 Hz       one pulse per second (0.15 s on)
REPRESS        50 Hz       three short pulses per second: HOLD whose cause has
                           cleared, waiting for a deadman release and press
FAULT          50 Hz       fast pulses, 4 per second
LINK_LOST      50 Hz       double pulse once per second                     force fades
=============  ==========  ==============================================  ============

The collision cue is the only *continuous* vibration, the only one at its
frequency and the only one that comes with a wall resisting further push, so
it cannot be mistaken for a force nor for the other cues. This module is pure:
it maps (cue, time since the cue began) to the effect to play.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from functools import lru_cache

from haptics.device import PeriodicEffect, Waveform
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number


class CueKind(IntEnum):
    """Cues in increasing priority (the highest active one plays)."""

    NONE = 0
    HOLD = 1
    COLLISION = 2
    FAULT = 3
    LINK_LOST = 4
    #: HOLD (or DISABLED) whose cause has cleared: release and press the deadman to move again.
    #: (After LINK_LOST in value so that the existing numbering stays; selected in HOLD's place.)
    REPRESS = 5


def _check_pattern(name: str, pattern: tuple[float, ...]) -> None:
    if len(pattern) < 2 or len(pattern) % 2:
        raise ConfigError(f"{name} must be (on_s, off_s, ...) pairs, got {pattern}")
    if any(not (0.01 <= p <= 10.0) for p in pattern):
        raise ConfigError(f"{name} durations must be in [0.01, 10] s, got {pattern}")


@dataclass(frozen=True, slots=True)
class CueConfig:
    """Cue parameters. Levels are fractions of the device's max force.

    Patterns are ``(on_s, off_s, on_s, off_s, ...)`` repeated from the cue's start.
    """

    collision_frequency_hz: float = 100.0
    collision_burst_s: float = 0.3
    collision_burst_level: float = 1.0
    collision_hold_level: float = 0.5
    #: a collision event without a clamp state keeps the cue this long (events
    #: and feedback travel separately: the state may arrive a little later)
    collision_event_grace_s: float = 0.5
    wall_stiffness_n_m: float = 1500.0
    alert_frequency_hz: float = 50.0
    hold_pattern_s: tuple[float, ...] = (0.15, 0.85)
    hold_level: float = 0.4
    fault_pattern_s: tuple[float, ...] = (0.1, 0.15)
    fault_level: float = 0.6
    link_lost_pattern_s: tuple[float, ...] = (0.1, 0.1, 0.1, 0.7)
    link_lost_level: float = 0.5
    repress_pattern_s: tuple[float, ...] = (0.06, 0.08, 0.06, 0.08, 0.06, 0.66)
    repress_level: float = 0.4

    def __post_init__(self) -> None:
        for name in ("collision_frequency_hz", "alert_frequency_hz"):
            check_number(self, name, "Hz", lo=10.0, hi=500.0)
        ratio = self.collision_frequency_hz / self.alert_frequency_hz
        if 1.0 / 1.5 < ratio < 1.5:
            raise ConfigError(
                "collision_frequency_hz and alert_frequency_hz must differ by at least a factor 1.5 "
                f"to be told apart, got {self.collision_frequency_hz} Hz and {self.alert_frequency_hz} Hz"
            )
        for name in ("collision_burst_level", "collision_hold_level", "hold_level", "fault_level", "link_lost_level",
                     "repress_level"):
            check_number(self, name, "(fraction of the device's max force)", lo=0.0, lo_open=True, hi=1.0)
        check_number(self, "collision_burst_s", "s", lo=0.05, hi=2.0)
        check_number(self, "collision_event_grace_s", "s", lo=0.0, hi=5.0)
        check_number(self, "wall_stiffness_n_m", "N/m", lo=0.0, hi=1e5)
        _check_pattern("hold_pattern_s", self.hold_pattern_s)
        _check_pattern("fault_pattern_s", self.fault_pattern_s)
        _check_pattern("link_lost_pattern_s", self.link_lost_pattern_s)
        _check_pattern("repress_pattern_s", self.repress_pattern_s)

    @property
    def lowest_frequency_hz(self) -> float:
        return min(self.collision_frequency_hz, self.alert_frequency_hz)


def pattern_on(pattern: tuple[float, ...], elapsed_s: float) -> bool:
    """Whether a repeating on/off pattern is "on" ``elapsed_s`` after its start."""
    phase = math.fmod(max(0.0, elapsed_s), sum(pattern))
    for i, segment in enumerate(pattern):
        if phase < segment:
            return i % 2 == 0
        phase -= segment
    return False


@lru_cache(maxsize=64)
def _sine(frequency_hz: float, magnitude_n: float) -> PeriodicEffect:
    # A handful of distinct effects exist; building (and validating) one per
    # render step would be wasted work, and the same object compares equal fast.
    return PeriodicEffect(frequency_hz, magnitude_n, Waveform.SINE)


def cue_effect(kind: CueKind, elapsed_s: float, max_force_n: float, config: CueConfig) -> PeriodicEffect | None:
    """The vibration to play for ``kind``, ``elapsed_s`` after the cue began (None: silence)."""
    if kind == CueKind.NONE or max_force_n <= 0.0:
        return None
    if kind == CueKind.COLLISION:
        level = config.collision_burst_level if elapsed_s < config.collision_burst_s else config.collision_hold_level
        return _sine(config.collision_frequency_hz, level * max_force_n)
    pattern, level = {
        CueKind.HOLD: (config.hold_pattern_s, config.hold_level),
        CueKind.FAULT: (config.fault_pattern_s, config.fault_level),
        CueKind.LINK_LOST: (config.link_lost_pattern_s, config.link_lost_level),
        CueKind.REPRESS: (config.repress_pattern_s, config.repress_level),
    }[kind]
    if not pattern_on(pattern, elapsed_s):
        return None
    return _sine(config.alert_frequency_hz, level * max_force_n)


def wall_edge(edge_m: float, push_pos_m: float, floor_m: float) -> float:
    """Ratchet the wall back with a retreating stick, never behind ``floor_m``.

    The wall appears where the stick is when the collision is signalled and
    follows the stick only backwards: the operator can back off but cannot push
    in again. It only moves while the stick is not touching it, so it never
    stores energy the hand did not put in (the wall stays passive).
    """
    if edge_m != edge_m:  # NaN: the wall appears at the stick (or the deadband edge)
        return max(floor_m, push_pos_m)
    return max(floor_m, min(edge_m, push_pos_m))


def wall_force(push_pos_m: float, edge_m: float, config: CueConfig) -> float:
    """The virtual wall's force (N, negative: resists the push) beyond ``edge_m``."""
    penetration = push_pos_m - edge_m
    if penetration <= 0.0:
        return 0.0
    return -config.wall_stiffness_n_m * penetration
