"""Bone collision detection from the slope ratio of the force curve.

Cai et al., "Bone collision detection method for robot assisted fracture
reduction based on force curve slope" (Sec. 2.2, Eq. 8-12). See
``docs/detection.md`` for the window convention and the metrics.

- :class:`SlopeRatioDetector`: streaming, O(1) per sample, for the slave.
- :func:`slope_ratio_curves`: the same curves for a whole record, vectorised.
- :mod:`detection.analysis`, :mod:`detection.paper_metrics`,
  :mod:`detection.sweep`: the paper's evaluation (Table 5, Figs. 13-15).

The names below are imported on first use, so that importing a CLI module of
this package (``fracture-teleop --help``) does not pay for numpy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from detection.curves import SlopeRatioCurves, slope_ratio_curves
    from detection.errors import InvalidSampleError
    from detection.params import SlopeRatioParams
    from detection.streaming import SlopeRatioDetector, SlopeRatioResult

_EXPORTS = {
    "InvalidSampleError": "detection.errors",
    "SlopeRatioCurves": "detection.curves",
    "SlopeRatioDetector": "detection.streaming",
    "SlopeRatioParams": "detection.params",
    "SlopeRatioResult": "detection.streaming",
    "slope_ratio_curves": "detection.curves",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'detection' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
