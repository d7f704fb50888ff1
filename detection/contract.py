"""The one collision-detector contract: the slave, sessions, the evaluation and the CLI use it alike.

A detector is stepped once per *validated* force sample together with the
drive's latest state (``plant.interface`` types: position, velocity, mode):

    det.step(sample: ForceSample, axis: AxisState | None) -> Detection

and returns a frozen :class:`Detection`: a **score** (higher = more like bone
contact), whether it is **ready** (enough history to decide), and whether it
declares a **collision**. The rule linking them is part of the contract and is
tested for every registered detector:

    collision  ==  ready and score >= threshold

so a threshold sweep over the score (the evaluation) sees exactly the
decisions the slave acts on. A detector that gates (e.g. is silent while the
axis does not move toward the bone) folds the gate into its score.

Detectors that use the motion say so (``needs_motion``); given ``axis=None``
they are not ready. Offline, ``score_curve(t_s, force_n, pos_m, vel_mps)``
returns the scores of a whole recording as ``step`` would from a reset state
(tested sample by sample); the motion arrays are the drive's latest state at
each force sample.

Style: a pure core per detector (``step(state, inputs) -> (state, output)``
where it pays) under a thin stateful class (filterpy style). The concrete
detectors are named in :mod:`detection.registry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.interface import AxisMode, AxisState, ForceSample
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

__all__ = [
    "CollisionDetector",
    "Detection",
    "MotionArrays",
    "SensorContext",
    "StreamingDetector",
    "as_float_arrays",
    "as_motion",
    "detection_of",
]


@dataclass(frozen=True, slots=True)
class Detection:
    """A detector's output for one force sample.

    Attributes
    ----------
    t_s : float
        The force sample's time (sensor clock), s.
    score : float
        Higher means more like bone contact; NaN (or any value below the
        threshold) while not ready. Its unit is the detector's
        (``DetectorSpec.score_unit``).
    ready : bool
        The detector has enough history to decide.
    collision : bool
        ``ready and score >= threshold``: the detector declares bone contact.
    """

    t_s: float
    score: float
    ready: bool
    collision: bool


def detection_of(t_s: float, score: float, ready: bool, threshold: float) -> Detection:
    """The :class:`Detection` for a score, applying the contract's rule (NaN never collides)."""
    return Detection(t_s, score, ready, ready and score >= threshold)


@dataclass(frozen=True)
class SensorContext:
    """What an engineer knows about the installed force sensor.

    Attributes
    ----------
    sample_rate_hz : float
        Nominal sample rate (Hz). Detectors with windows defined in seconds
        convert them to samples with it; the paper's detector uses sample
        counts as published and ignores it.
    noise_sigma_n : float
        Standard deviation of the sensor noise including quantisation (N),
        from the datasheet or a bias check at start-up. The model-based
        detectors (CUSUM, GLR, the stiffness detectors) use it.
    """

    sample_rate_hz: float
    noise_sigma_n: float

    def __post_init__(self) -> None:
        check_number(self, "sample_rate_hz", "Hz", lo=0.0, lo_open=True)
        check_number(self, "noise_sigma_n", "N", lo=0.0, lo_open=True)

    def samples(self, seconds: float, minimum: int = 2) -> int:
        """A duration in seconds as a whole number of samples (at least ``minimum``)."""
        return max(minimum, int(round(seconds * self.sample_rate_hz)))


@runtime_checkable
class CollisionDetector(Protocol):
    """What the slave, the sessions, the evaluation and ``detect`` need from a detector."""

    #: the detector reads the drive's state (position, velocity, mode); without it, it is never ready
    needs_motion: bool

    @property
    def threshold(self) -> float:
        """``collision`` when ``score >= threshold`` (and ready)."""
        ...

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        """Take one validated force sample and the drive's latest state; decide.

        Raises ``ValueError`` (``detection.InvalidSampleError`` for the paper's
        detector) for a non-finite value or a time not after the previous
        sample's; the state is then unchanged and the caller decides the safe
        reaction (the slave latches DETECTOR_ERROR).
        """
        ...

    def reset(self) -> None:
        """Forget every sample (after a clamp release, a reset, a gap)."""
        ...

    def score_curve(
        self,
        t_s: ArrayLike,
        force_n: ArrayLike,
        pos_m: ArrayLike | None = None,
        vel_mps: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Scores of a whole recording as ``step`` gives them from a reset state (state untouched)."""
        ...


@dataclass(frozen=True)
class MotionArrays:
    """The drive's latest state at each force sample of a recording (offline form of ``AxisState``)."""

    pos_m: NDArray[np.float64]
    vel_mps: NDArray[np.float64]


def as_float_arrays(t_s: ArrayLike, force_n: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate a recording: 1-D, equal length, finite, strictly increasing time."""
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(force_n, dtype=float)
    if t.ndim != 1 or t.shape != f.shape:
        raise ValueError(f"t_s and force_n must be 1-D of equal length, got {t.shape} and {f.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
        raise ValueError("t_s and force_n must be finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t_s must be strictly increasing")
    return t, f


def as_motion(n: int, pos_m: ArrayLike | None, vel_mps: ArrayLike | None) -> MotionArrays | None:
    """Validated motion arrays of length ``n``, or None when the recording has none."""
    if pos_m is None and vel_mps is None:
        return None
    if pos_m is None or vel_mps is None:
        raise ValueError("give both pos_m and vel_mps, or neither")
    p = np.asarray(pos_m, dtype=float)
    v = np.asarray(vel_mps, dtype=float)
    if p.shape != (n,) or v.shape != (n,):
        raise ValueError(f"pos_m and vel_mps must be 1-D of length {n}, got {p.shape} and {v.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
        raise ValueError("pos_m and vel_mps must be finite")
    return MotionArrays(p, v)


class StreamingDetector:
    """Base of the detectors written as a float-level ``update``: the contract around it.

    Subclasses implement ``update(t_s, force_n, pos_m, vel_mps, servoed) ->
    score`` (NaN while not ready; ``pos_m``/``vel_mps`` NaN when no drive
    state is known, ``servoed`` False when the drive is DISABLED) and
    ``reset()``. This class supplies :meth:`step` (from ``plant.interface``
    values) and a :meth:`score_curve` that runs ``update`` over a recording
    on a copy of a fresh state, so the two agree by construction.
    """

    needs_motion: bool = False

    def __init__(self, threshold: float = math.inf) -> None:
        if not isinstance(threshold, (int, float)) or threshold != threshold:
            raise ConfigError(f"threshold = {threshold!r}: must be a number (score units)")
        self._threshold = float(threshold)

    @property
    def threshold(self) -> float:
        return self._threshold

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        raise NotImplementedError

    def reset(self) -> None:
        raise NotImplementedError

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        if axis is None:
            score = self.update(sample.t_s, sample.force_n)
        else:
            score = self.update(sample.t_s, sample.force_n, axis.pos_m, axis.vel_mps,
                                axis.mode is not AxisMode.DISABLED)
        ready = score == score
        return Detection(sample.t_s, score, ready, ready and score >= self._threshold)

    def fresh(self) -> StreamingDetector:
        """An independent detector in the reset state with the same configuration."""
        import copy

        other = copy.deepcopy(self)
        other.reset()
        return other

    def score_curve(
        self,
        t_s: ArrayLike,
        force_n: ArrayLike,
        pos_m: ArrayLike | None = None,
        vel_mps: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        t, f = as_float_arrays(t_s, force_n)
        motion = as_motion(t.size, pos_m, vel_mps)
        det = self.fresh()
        out = np.empty(t.size)
        upd = det.update
        if motion is None:
            for i, (ti, fi) in enumerate(zip(t.tolist(), f.tolist())):
                out[i] = upd(ti, fi)
        else:
            for i, (ti, fi, pi, vi) in enumerate(zip(t.tolist(), f.tolist(), motion.pos_m.tolist(),
                                                     motion.vel_mps.tolist())):
                out[i] = upd(ti, fi, pi, vi, True)
        return out
