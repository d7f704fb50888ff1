"""Scripted operator motion: what the distal fragment is commanded to do.

A profile is a list of constant-velocity segments (positive velocity pushes
toward the proximal fragment, ``plant.interface`` convention), optionally
with operator tremor superimposed. The suite's generator samples it at the
rig's control rate and sends the result to the simulated drive as velocity
setpoints. Pure data and pure functions: no rig here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

MM = 1e-3


@dataclass(frozen=True)
class Segment:
    """Hold ``vel_mps`` for ``duration_s``."""

    duration_s: float
    vel_mps: float

    def __post_init__(self) -> None:
        check_number(self, "duration_s", "s", lo=0.0, lo_open=True)
        check_number(self, "vel_mps", "m/s")


@dataclass(frozen=True)
class MotionProfile:
    """Velocity segments plus optional sinusoidal tremor.

    Attributes
    ----------
    segments : tuple of Segment
        Played in order; after the last, its velocity continues (a push that
        goes on until contact and beyond, like a hurried operator).
    tremor_amplitude_m : float
        Peak displacement of the tremor (m, >= 0). Physiological hand tremor
        is 8-12 Hz and of the order of 0.1 mm at the instrument tip; a
        teleoperation master scales it down, a direct joystick does not.
    tremor_freq_hz : float
        Tremor frequency (Hz, > 0).
    tremor_from_s : float
        Tremor starts at this time (s, >= 0), e.g. once the fragments are
        apart, so that it cannot touch the bone during the first pull.
    """

    segments: tuple[Segment, ...]
    tremor_amplitude_m: float = 0.0
    tremor_freq_hz: float = 10.0
    tremor_from_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.segments:
            raise ConfigError("segments must not be empty")
        check_number(self, "tremor_amplitude_m", "m", lo=0.0)
        check_number(self, "tremor_freq_hz", "Hz", lo=0.0, lo_open=True)
        check_number(self, "tremor_from_s", "s", lo=0.0)

    @staticmethod
    def of(pairs: Sequence[tuple[float, float]], **kw: float) -> MotionProfile:
        """From ``(duration_s, vel_mps)`` pairs."""
        return MotionProfile(tuple(Segment(d, v) for d, v in pairs), **kw)

    @property
    def has_tremor(self) -> bool:
        return self.tremor_amplitude_m > 0.0

    def segment_ends_s(self) -> NDArray[np.float64]:
        """End time of each segment (s)."""
        return np.cumsum([s.duration_s for s in self.segments])

    def segment_end_positions_m(self) -> NDArray[np.float64]:
        """Commanded displacement at the end of each segment (m), without tremor."""
        return np.cumsum([s.duration_s * s.vel_mps for s in self.segments])

    @property
    def duration_s(self) -> float:
        """Length of the scripted part (the last velocity continues after it)."""
        return float(sum(s.duration_s for s in self.segments))

    def velocity(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Commanded velocity (m/s) at times ``t_s`` (s from the profile's start)."""
        t = np.asarray(t_s, dtype=float)
        ends = np.cumsum([s.duration_s for s in self.segments])
        vels = np.array([s.vel_mps for s in self.segments])
        idx = np.minimum(np.searchsorted(ends, t, side="right"), len(vels) - 1)
        v = vels[idx]
        if self.tremor_amplitude_m:
            w = 2.0 * math.pi * self.tremor_freq_hz
            tt = np.clip(t - self.tremor_from_s, 0.0, None)
            v = v + np.where(t >= self.tremor_from_s, self.tremor_amplitude_m * w * np.cos(w * tt), 0.0)
        return v

    def position(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Commanded displacement (m) from the start, integral of :meth:`velocity`."""
        t = np.asarray(t_s, dtype=float)
        starts = np.concatenate(([0.0], np.cumsum([s.duration_s for s in self.segments])))
        vels = np.array([s.vel_mps for s in self.segments])
        seg_pos = np.concatenate(([0.0], np.cumsum(vels * np.diff(starts))))
        idx = np.minimum(np.searchsorted(starts[1:], t, side="right"), len(vels) - 1)
        x = seg_pos[idx] + vels[idx] * (t - starts[idx])
        if self.tremor_amplitude_m:
            w = 2.0 * math.pi * self.tremor_freq_hz
            tt = np.clip(t - self.tremor_from_s, 0.0, None)
            x = x + self.tremor_amplitude_m * np.sin(w * tt)
        return x
