"""Detectors compared by the evaluation suite, behind one score interface.

``DETECTORS`` maps a short key (``fracture-teleop evaluate --detectors``) to
a :class:`~detection.baselines.base.DetectorSpec`. Every detector is causal
and implements :class:`~detection.baselines.base.ScoreDetector`
(``update(t_s, force_n) -> score``, ``reset()``, ``score_curve``); the offline
hindsight bound (:class:`~detection.baselines.hindsight.HindsightBound`) is
separate because it is not a detector.
"""

from __future__ import annotations

from detection.baselines import cusum, force_level, glr, slope_ratio, window_slope
from detection.baselines.base import DetectorSpec, ScoreDetector, SensorContext
from detection.baselines.hindsight import HindsightBound

__all__ = [
    "DETECTORS",
    "DEFAULT_KEYS",
    "DetectorSpec",
    "HindsightBound",
    "ScoreDetector",
    "SensorContext",
    "get",
]

_SPECS = [
    DetectorSpec(
        key="kropt-5-40",
        label="paper KR_opt a=5 b=40",
        description="slope ratio with the paper's optimisation (Eq. 11), its recommended windows",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_paper(5, 40, True),
        published_threshold=10.0,
    ),
    DetectorSpec(
        key="kropt-20-20",
        label="paper KR_opt a=b=20",
        description="slope ratio with the optimisation (Eq. 11), the windows of the paper's Fig. 11",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_paper(20, 20, True),
        published_threshold=10.0,
    ),
    DetectorSpec(
        key="kr-5-40",
        label="paper KR (Eq. 10) a=5 b=40",
        description="raw slope ratio without the optimisation",
        score_unit="KR (-)",
        factory=slope_ratio.make_paper(5, 40, False),
        published_threshold=10.0,
    ),
    DetectorSpec(
        key="kropt-time",
        label="KR_opt, windows 0.05 s / 0.4 s",
        description="paper's method with window durations kept at any sensor rate (not in the paper)",
        score_unit="KR_opt (-)",
        factory=slope_ratio.make_time_scaled,
        published_threshold=10.0,
    ),
    DetectorSpec(
        key="force-level",
        label="force level",
        description="compressive force -Fz above a level",
        score_unit="N",
        factory=force_level.make,
        log_scale=False,
    ),
    DetectorSpec(
        key="window-slope",
        label="newest-window slope",
        description="falling rate -K over the newest 0.05 s",
        score_unit="N/s",
        factory=window_slope.make,
        log_scale=False,
    ),
    DetectorSpec(
        key="cusum",
        label="CUSUM on line residual",
        description="one-sided CUSUM of the residual of a line extrapolated from the past 0.4 s",
        score_unit="sigma",
        factory=cusum.make,
    ),
    DetectorSpec(
        key="glr",
        label="GLR ramp change",
        description="windowed GLR for a downward ramp change (known noise sigma), 0.3 s window",
        score_unit="log-LR",
        factory=glr.make,
    ),
]

#: every compared detector, by key
DETECTORS: dict[str, DetectorSpec] = {s.key: s for s in _SPECS}

#: the detectors the evaluation runs unless told otherwise
DEFAULT_KEYS: tuple[str, ...] = tuple(DETECTORS)

#: key of the offline bound in tables and on the command line
HINDSIGHT_KEY = "hindsight"


def get(key: str) -> DetectorSpec:
    """The spec of one detector; ``KeyError`` lists the known keys."""
    try:
        return DETECTORS[key]
    except KeyError:
        raise KeyError(f"unknown detector {key!r}; known: {', '.join(DETECTORS)}") from None
