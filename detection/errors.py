"""Exceptions of the detection package."""

from __future__ import annotations


class InvalidSampleError(ValueError):
    """A force sample the detector cannot use: non-finite value or time not increasing.

    Raised by :meth:`detection.SlopeRatioDetector.update` *before* any state
    changes, so the caller may skip the sample and continue, or reset. Raised
    by the offline functions with the index of the first bad sample.
    """
