"""Analysis of one force record: detections, Table 5 peaks, DI, delays.

:func:`analyse_curve` computes everything ``fracture-teleop detect --json``
prints; :meth:`CurveAnalysis.to_json_dict` is that JSON object. No matplotlib
here (plots live in :mod:`detection.plotting`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.curves import SlopeRatioCurves, check_curve, slope_ratio_curves
from detection.params import SlopeRatioParams
from detection.paper_metrics import (
    PEAK_LEVEL,
    PeakSummary,
    TwoSegmentFit,
    estimate_collision,
    instability_degree,
    interference_peaks,
)
from detection.slope import FloatArray


@dataclass(frozen=True, slots=True)
class Detection:
    """An upward crossing of the threshold by the detection curve."""

    index: int  #: sample index
    t_s: float  #: sample time, s
    kr_opt: float  #: KR_opt at that sample
    kr: float  #: KR at that sample

    def to_json_dict(self) -> dict[str, Any]:
        return {"index": self.index, "t": self.t_s, "kr_opt": json_float(self.kr_opt), "kr": json_float(self.kr)}


@dataclass(frozen=True)
class CurveAnalysis:
    """Everything known about one force record under one parameter set.

    Attributes
    ----------
    n_samples : int
    sample_rate_hz : float
        1 / median sample interval.
    params : SlopeRatioParams
    detections : tuple of Detection
        Every upward crossing of ``params.threshold`` by the detection curve
        (``KR_opt``, or ``KR`` when ``params.optimized`` is False).
    first_detection : Detection or None
    collision_time_s : float
    collision_time_source : {"given", "estimated"}
        "estimated" means the knee of a two-segment fit of the force
        (:func:`detection.paper_metrics.estimate_collision_time`).
    peaks_optimized, peaks_unoptimized : PeakSummary
        Table 5's NIP, MIP, VTP for ``KR_opt`` and for ``KR``.
    di : float or None
        Eq. 12 on the detection curve.
    delay_s : float or None
        First detection − collision time (negative: detected before the
        collision, i.e. a false alarm came first).
    peak_delay_s : float or None
        Target peak of the detection curve − collision time (Fig. 14).
    source : str or None
        Where the record came from (file name), for the JSON.
    collision_fit : TwoSegmentFit or None
        The fit behind an estimated collision time (its slopes show how
        clear the knee is); None when the time was given.
    t_s, force_n, curves
        The record and its curves (not part of the JSON).
    """

    n_samples: int
    sample_rate_hz: float
    params: SlopeRatioParams
    detections: tuple[Detection, ...]
    first_detection: Detection | None
    collision_time_s: float
    collision_time_source: Literal["given", "estimated"]
    peaks_optimized: PeakSummary
    peaks_unoptimized: PeakSummary
    di: float | None
    delay_s: float | None
    peak_delay_s: float | None
    source: str | None = None
    collision_fit: TwoSegmentFit | None = None
    t_s: FloatArray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    force_n: FloatArray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    curves: SlopeRatioCurves | None = field(default=None, repr=False, compare=False)

    @property
    def target_peak(self) -> PeakSummary:
        """The peak summary of the detection curve."""
        return self.peaks_optimized if self.params.optimized else self.peaks_unoptimized

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON object of ``fracture-teleop detect --json`` (no NaN/inf: null)."""
        return {
            "file": self.source,
            "n_samples": self.n_samples,
            "sample_rate_hz": json_float(self.sample_rate_hz),
            "params": self.params.to_json_dict(),
            "detections": [d.to_json_dict() for d in self.detections],
            "first_detection": self.first_detection.to_json_dict() if self.first_detection else None,
            "collision_time": json_float(self.collision_time_s),
            "collision_time_source": self.collision_time_source,
            "collision_fit": (
                {
                    "slope_before_n_s": json_float(self.collision_fit.slope_before_n_s),
                    "slope_after_n_s": json_float(self.collision_fit.slope_after_n_s),
                    "rms_residual_n": json_float(self.collision_fit.rms_residual_n),
                }
                if self.collision_fit is not None
                else None
            ),
            "peaks": {
                "optimized": self._peaks_json(self.peaks_optimized),
                "unoptimized": self._peaks_json(self.peaks_unoptimized),
            },
            "di": json_float(self.di),
            "delay_s": json_float(self.delay_s),
            "peak_delay_s": json_float(self.peak_delay_s),
        }

    def _peaks_json(self, p: PeakSummary) -> dict[str, Any]:
        index = p.target_index
        return {
            "nip": p.nip,
            "mip": json_float(p.mip),
            "vtp": json_float(p.vtp),
            "target_index": index,
            "target_t": float(self.t_s[index]) if index is not None and self.t_s.size else None,
        }


def json_float(value: float | None) -> float | None:
    """A float for JSON: NaN and ±inf (not valid JSON) become None."""
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def upward_crossings(curve: FloatArray, threshold: float) -> NDArray[np.intp]:
    """Indices where ``curve`` reaches ``threshold`` from below (NaN is below)."""
    above = np.asarray(curve, dtype=np.float64) >= threshold
    previous = np.concatenate(([False], above[:-1]))
    return np.flatnonzero(above & ~previous)


def analyse_curve(
    t_s: ArrayLike,
    force_n: ArrayLike,
    params: SlopeRatioParams,
    collision_time_s: float | None = None,
    *,
    source: str | None = None,
    level: float = PEAK_LEVEL,
) -> CurveAnalysis:
    """Run the detector over a record and evaluate it as the paper does.

    Parameters
    ----------
    t_s, force_n : array_like
        The record: strictly increasing time (s), finite force (N), at least
        ``params.a + params.b + 1`` samples.
    params : SlopeRatioParams
    collision_time_s : float, optional
        The true collision time. Without it, it is *estimated* from the force
        curve (knee of the best continuous two-segment linear fit) and the
        result says so (``collision_time_source == "estimated"``).
    source : str, optional
        Name of the record, copied into the JSON.
    level : float
        Peaks/troughs at or below this are ignored (5 in the paper).

    Raises
    ------
    detection.InvalidSampleError
        Bad samples or too few of them.
    """
    t, f = check_curve(t_s, force_n, min_samples=params.min_samples)
    curves = slope_ratio_curves(t, f, params.a, params.b, params.min_slope_n_s)
    fit: TwoSegmentFit | None = None
    if collision_time_s is None:
        fit = estimate_collision(t, f)
        collision = fit.t_break_s
        collision_source: Literal["given", "estimated"] = "estimated"
    else:
        collision = float(collision_time_s)
        collision_source = "given"
    detection_curve = curves.detection_curve(params.optimized)
    detections = tuple(
        Detection(int(i), float(t[i]), float(curves.kr_opt[i]), float(curves.kr[i]))
        for i in upward_crossings(detection_curve, params.threshold)
    )
    peaks_opt = interference_peaks(t, curves.kr_opt, collision, params.a, params.b, level)
    peaks_raw = interference_peaks(t, curves.detection_curve(False), collision, params.a, params.b, level)
    target = peaks_opt if params.optimized else peaks_raw
    first = detections[0] if detections else None
    return CurveAnalysis(
        n_samples=int(t.size),
        sample_rate_hz=float(1.0 / np.median(np.diff(t))),
        params=params,
        detections=detections,
        first_detection=first,
        collision_time_s=collision,
        collision_time_source=collision_source,
        peaks_optimized=peaks_opt,
        peaks_unoptimized=peaks_raw,
        di=instability_degree(detection_curve, level),
        delay_s=first.t_s - collision if first else None,
        peak_delay_s=float(t[target.target_index]) - collision if target.target_index is not None else None,
        source=source,
        collision_fit=fit,
        t_s=t,
        force_n=f,
        curves=curves,
    )
