"""The detector registry: one key per detector, for the slave, sessions, the evaluation and the CLI.

``DETECTORS`` maps a key (:data:`detection.keys.KEYS`) to a
:class:`DetectorSpec`; :func:`make` builds a fresh detector that satisfies
:class:`detection.contract.CollisionDetector` for a sensor, at the spec's
default threshold or a given one. ``paper`` is Eq. 11 exactly as published
(a=5, b=40, A=0.1 N/s, threshold 10); ``default`` names the production
detector (:data:`detection.keys.PRODUCTION`); ``none`` never declares.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection import keys as _keys
from detection import motion_aware
from detection.baselines import cusum, force_level, glr, slope_ratio, window_slope
from detection.contract import CollisionDetector, SensorContext, StreamingDetector, as_float_arrays

__all__ = ["DETECTORS", "DetectorSpec", "NullDetector", "compared_keys", "get", "make"]


@dataclass(frozen=True)
class DetectorSpec:
    """A named detector configuration.

    Attributes
    ----------
    key : str
        Registry key (``--detector``, ``--detectors``, ``SlaveConfig.detector``).
    label : str
        Human-readable name for tables and plots.
    description : str
        One sentence: what it computes.
    score_unit : str
        Unit of the score (for axis labels).
    factory : callable
        ``factory(SensorContext, threshold) -> CollisionDetector`` (a fresh detector).
    default_threshold : callable
        ``default_threshold(SensorContext) -> float``: the threshold the slave
        uses unless configured otherwise (the published one, or the
        evaluation's calibrated one; docs/evaluation.md says which run).
    needs_motion : bool
        The detector reads the drive's position and velocity.
    published_threshold : float or None
        A fixed threshold from the literature (the paper's 10), also reported
        uncalibrated by the evaluation.
    log_scale : bool
        Sweep thresholds on a logarithmic grid (scores spanning decades).
    """

    key: str
    label: str
    description: str
    score_unit: str
    factory: Callable[[SensorContext, float], CollisionDetector]
    default_threshold: Callable[[SensorContext], float]
    needs_motion: bool = False
    published_threshold: float | None = None
    log_scale: bool = True

    def make(self, ctx: SensorContext, threshold: float | None = None) -> CollisionDetector:
        """A fresh detector for this sensor (at ``threshold``, or the default one)."""
        return self.factory(ctx, self.default_threshold(ctx) if threshold is None else float(threshold))


class NullDetector(StreamingDetector):
    """``none``: ready at once, never declares (score -inf). Contrast runs only."""

    def __init__(self, threshold: float = math.inf) -> None:
        super().__init__(threshold)

    def reset(self) -> None:
        pass

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        return -math.inf

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        t, _ = as_float_arrays(t_s, force_n)
        return np.full(t.size, -math.inf)


def _fixed(value: float) -> Callable[[SensorContext], float]:
    return lambda ctx: value


_SPECS = [
    DetectorSpec(
        key="paper",
        label="paper KR_opt a=5 b=40",
        description="slope ratio with the paper's optimisation (Eq. 11), its recommended windows, exactly as published",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_paper(5, 40, True),
        default_threshold=_fixed(slope_ratio.PAPER_THRESHOLD),
        published_threshold=slope_ratio.PAPER_THRESHOLD,
    ),
    DetectorSpec(
        key="kropt-20-20",
        label="paper KR_opt a=b=20",
        description="slope ratio with the optimisation (Eq. 11), the windows of the paper's Fig. 11",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_paper(20, 20, True),
        default_threshold=_fixed(slope_ratio.PAPER_THRESHOLD),
        published_threshold=slope_ratio.PAPER_THRESHOLD,
    ),
    DetectorSpec(
        key="kr-5-40",
        label="paper KR (Eq. 10) a=5 b=40",
        description="raw slope ratio without the optimisation",
        score_unit="KR (-)",
        factory=slope_ratio.make_paper(5, 40, False),
        default_threshold=_fixed(slope_ratio.PAPER_THRESHOLD),
        published_threshold=slope_ratio.PAPER_THRESHOLD,
    ),
    DetectorSpec(
        key="kropt-time",
        label="KR_opt, windows 0.05 s / 0.4 s",
        description="paper's method with window durations kept at any sensor rate (not in the paper)",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_time_scaled,
        default_threshold=_fixed(slope_ratio.PAPER_THRESHOLD),
        published_threshold=slope_ratio.PAPER_THRESHOLD,
    ),
    DetectorSpec(
        key="paper-guarded",
        label="paper KR_opt + slave guards",
        description="KR_opt a=5 b=40 silenced within b samples of a flat/sign-changing older window and on a rising force",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_guarded,
        default_threshold=_fixed(slope_ratio.PAPER_THRESHOLD),
        published_threshold=slope_ratio.PAPER_THRESHOLD,
    ),
    DetectorSpec(
        key="force-level",
        label="force level",
        description="compressive force -Fz above a level",
        score_unit="N",
        factory=force_level.make,
        default_threshold=_fixed(0.5),
        log_scale=False,
    ),
    DetectorSpec(
        key="window-slope",
        label="newest-window slope",
        description="falling rate -K over the newest 0.05 s",
        score_unit="N/s",
        factory=window_slope.make,
        default_threshold=_fixed(15.0),
        log_scale=False,
    ),
    DetectorSpec(
        key="cusum",
        label="CUSUM on line residual",
        description="one-sided CUSUM of the residual of a line extrapolated from the past 0.4 s",
        score_unit="sigma",
        factory=cusum.make,
        default_threshold=_fixed(60.0),
    ),
    DetectorSpec(
        key="glr",
        label="GLR ramp change",
        description="windowed GLR for a downward ramp change (known noise sigma), 0.3 s window",
        score_unit="log-LR",
        factory=glr.make,
        default_threshold=_fixed(200.0),
    ),
    DetectorSpec(
        key="stiffness-kalman",
        label="stiffness Kalman + CUSUM",
        description="Kalman filter of the force driven by the drive's travel (tissue stiffness, drag, level), "
        "CUSUM on its innovations for a stiffness increase >= 4 N/mm, silent unless moving toward the bone",
        score_unit="log-LR",
        factory=motion_aware.make_kalman,
        # above one sample's capped evidence (max_step_llr = 40): a single-sample spike, slip or jerk never
        # declares; a sample the drive's own dip corroborates may add 100, so a contact can decide on its
        # first sample (docs/evaluation.md has the calibrated thresholds)
        default_threshold=_fixed(50.0),
        needs_motion=True,
    ),
    DetectorSpec(
        key="stiffness-lsq",
        label="force-vs-position LS + CUSUM",
        description="line of force against position over the past 0.3 s, CUSUM of the extrapolation error for a "
        "stiffness increase >= 4 N/mm, silent unless moving toward the bone",
        score_unit="log-LR",
        factory=motion_aware.make_lsq,
        default_threshold=_fixed(50.0),
        needs_motion=True,
    ),
    DetectorSpec(
        key="stiffness-window",
        label="newest-window stiffness -dF/dx",
        description="-dF/dx over the newest 0.05 s while moving toward the bone",
        score_unit="N/mm",
        factory=motion_aware.make_window,
        default_threshold=_fixed(4.0),
        needs_motion=True,
        log_scale=False,
    ),
    DetectorSpec(
        key="none",
        label="no detector",
        description="never declares a collision (contrast runs)",
        score_unit="-",
        factory=lambda ctx, threshold: NullDetector(threshold),
        default_threshold=_fixed(math.inf),
        log_scale=False,
    ),
]

#: every detector by key (``default`` included, as the production detector's spec under its own key)
DETECTORS: dict[str, DetectorSpec] = {s.key: s for s in _SPECS}
DETECTORS["default"] = DETECTORS[_keys.PRODUCTION]

if tuple(DETECTORS) != _keys.KEYS:  # pragma: no cover - a developer error, caught by every import
    raise RuntimeError(f"detection.keys.KEYS {_keys.KEYS} != registry {tuple(DETECTORS)}")


def get(key: str) -> DetectorSpec:
    """The spec of one detector (``default``: the production one); ``KeyError`` lists the known keys."""
    try:
        return DETECTORS[key]
    except KeyError:
        raise KeyError(f"unknown detector {key!r}; known: {', '.join(DETECTORS)}") from None


def make(key: str, ctx: SensorContext, threshold: float | None = None) -> CollisionDetector:
    """A fresh detector named ``key`` for the sensor ``ctx``."""
    return get(key).make(ctx, threshold)


def compared_keys() -> tuple[str, ...]:
    """The detectors ``evaluate`` compares by default (no aliases, not ``none``)."""
    return _keys.COMPARED
