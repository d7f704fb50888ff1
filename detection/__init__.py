"""Bone collision detection from the slope ratio of the force curve.

Cai et al., "Bone collision detection method for robot assisted fracture
reduction based on force curve slope" (Sec. 2.2, Eq. 8-12). See
``docs/detection.md`` for the window convention and the metrics.

- :class:`SlopeRatioDetector`: streaming, O(1) per sample, for the slave.
- :func:`slope_ratio_curves`: the same curves for a whole record, vectorised.
- :mod:`detection.analysis`, :mod:`detection.paper_metrics`,
  :mod:`detection.sweep`: the paper's evaluation (Table 5, Figs. 13-15).
"""

from detection.curves import SlopeRatioCurves, slope_ratio_curves
from detection.errors import InvalidSampleError
from detection.params import SlopeRatioParams
from detection.streaming import SlopeRatioDetector, SlopeRatioResult

__all__ = [
    "InvalidSampleError",
    "SlopeRatioCurves",
    "SlopeRatioDetector",
    "SlopeRatioParams",
    "SlopeRatioResult",
    "slope_ratio_curves",
]
