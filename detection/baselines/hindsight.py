"""Offline hindsight bound: where the contact could be located knowing everything.

Not a detector: it sees the whole recording, future included, and is told
that exactly one change of slope lies in a search interval around the
contact. ruptures' exact dynamic programme (``Dynp``) with the continuous
piecewise-linear cost (``clinear``) then finds the best kink. The error of
that kink against the true contact is the floor no causal detector can beat
with this sensor; a causal detector's delay above it is the price of
deciding online.

ruptures' ``clinear`` cost indexes samples uniformly; with sensor dropouts the
time axis is slightly warped, which only makes the bound looser.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from detection.baselines.base import as_float_arrays
from teleop.core.validation import check_number

#: label used in tables
LABEL = "hindsight bound (ruptures Dynp, clinear)"


@dataclass(frozen=True)
class HindsightBound:
    """Search ``[contact - before_s, contact + after_s]`` for one kink.

    Attributes
    ----------
    before_s, after_s : float
        Extent of the search interval around the true contact (s, > 0).
    min_size : int
        Fewest samples in each segment.
    max_points : int
        Candidate positions are thinned (ruptures ``jump``) so that at most
        about this many are tried, which bounds the cost at 1 kHz.
    """

    before_s: float = 0.3
    after_s: float = 0.3
    min_size: int = 3
    max_points: int = 600

    def __post_init__(self) -> None:
        for name in ("before_s", "after_s"):
            check_number(self, name, "s", lo=0.0, lo_open=True)
        check_number(self, "min_size", "samples", lo=2, integer=True)

    def locate(self, t_s: ArrayLike, force_n: ArrayLike, contact_time_s: float) -> int:
        """Index of the first sample after the best kink near ``contact_time_s``."""
        import ruptures as rpt

        t, f = as_float_arrays(t_s, force_n)
        lo = int(np.searchsorted(t, contact_time_s - self.before_s))
        hi = int(np.searchsorted(t, contact_time_s + self.after_s, side="right"))
        seg = f[lo:hi]
        if seg.size < 2 * self.min_size + 1:
            raise ValueError(f"only {seg.size} samples around the contact: too few to locate it")
        jump = max(1, seg.size // self.max_points)
        algo = rpt.Dynp(model="clinear", min_size=self.min_size, jump=jump).fit(seg)
        bkp = algo.predict(n_bkps=1)[0]
        return lo + int(bkp)
