"""Parameter sweep over the window lengths (a, b) (paper Figs. 13-15)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from numpy.typing import ArrayLike

from detection.analysis import analyse_curve, json_float
from detection.curves import check_curve
from detection.params import SlopeRatioParams
from detection.paper_metrics import estimate_collision_time


@dataclass(frozen=True, slots=True)
class SweepRow:
    """The paper's performance figures for one (a, b) pair."""

    a: int
    b: int
    vtp: float | None  #: target peak of the detection curve (Fig. 13)
    nip: int  #: interference peaks before it
    mip: float  #: the largest of them (0 if none)
    di: float | None  #: instability degree, Eq. 12 (Fig. 15)
    delay_s: float | None  #: first detection − collision time
    peak_delay_s: float | None  #: target peak − collision time (Fig. 14)
    first_detection_t_s: float | None
    n_detections: int

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "a": self.a,
            "b": self.b,
            "vtp": json_float(self.vtp),
            "nip": self.nip,
            "mip": json_float(self.mip),
            "di": json_float(self.di),
            "delay_s": json_float(self.delay_s),
            "peak_delay_s": json_float(self.peak_delay_s),
            "first_detection_t": json_float(self.first_detection_t_s),
            "n_detections": self.n_detections,
        }


@dataclass(frozen=True, slots=True)
class SweepResult:
    """All pairs of one sweep, a-major order."""

    collision_time_s: float
    collision_time_source: Literal["given", "estimated"]
    min_slope_n_s: float
    threshold: float
    optimized: bool
    rows: tuple[SweepRow, ...]
    n_samples: int
    source: str | None = None

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "file": self.source,
            "n_samples": self.n_samples,
            "collision_time": self.collision_time_s,
            "collision_time_source": self.collision_time_source,
            "params": {"min_slope_n_s": self.min_slope_n_s, "threshold": self.threshold, "optimized": self.optimized},
            "results": [row.to_json_dict() for row in self.rows],
        }


def sweep_windows(
    t_s: ArrayLike,
    force_n: ArrayLike,
    a_values: Sequence[int],
    b_values: Sequence[int],
    *,
    min_slope_n_s: float = 0.1,
    threshold: float = 10.0,
    optimized: bool = True,
    collision_time_s: float | None = None,
    source: str | None = None,
) -> SweepResult:
    """Analyse a record for every (a, b) pair with one collision time.

    The collision time (given, or estimated once from the force curve) is the
    same for all pairs so their delays are comparable.

    Raises
    ------
    teleop.core.errors.ConfigError
        A bad a, b, A or threshold (the message names it).
    detection.InvalidSampleError
        Bad samples, or fewer than a+b+1 of them for some pair.
    """
    params = [
        SlopeRatioParams(a=a, b=b, min_slope_n_s=min_slope_n_s, threshold=threshold, optimized=optimized)
        for a in a_values
        for b in b_values
    ]
    need = max((p.min_samples for p in params), default=0)
    t, f = check_curve(t_s, force_n, min_samples=need)
    if collision_time_s is None:
        collision = estimate_collision_time(t, f)
        how: Literal["given", "estimated"] = "estimated"
    else:
        collision = float(collision_time_s)
        how = "given"
    rows = []
    for p in params:
        r = analyse_curve(t, f, p, collision)
        peaks = r.target_peak
        rows.append(
            SweepRow(
                a=p.a,
                b=p.b,
                vtp=peaks.vtp,
                nip=peaks.nip,
                mip=peaks.mip,
                di=r.di,
                delay_s=r.delay_s,
                peak_delay_s=r.peak_delay_s,
                first_detection_t_s=r.first_detection.t_s if r.first_detection else None,
                n_detections=len(r.detections),
            )
        )
    return SweepResult(
        collision_time_s=collision,
        collision_time_source=how,
        min_slope_n_s=float(min_slope_n_s),
        threshold=float(threshold),
        optimized=optimized,
        rows=tuple(rows),
        n_samples=int(t.size),
        source=source,
    )
