"""Configuration of the slope-ratio detector (paper Sec. 2.2, Eq. 10-11)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from teleop.core.validation import check_number


@dataclass(frozen=True, slots=True)
class SlopeRatioParams:
    """Parameters of the slope-ratio detector.

    Parameters
    ----------
    a : int
        Length of the newest window in samples: ``K_anew(i)`` is fitted over
        samples ``i-a … i`` (a+1 points). The paper recommends 5.
    b : int
        Length of the older window in samples: ``K_ba(i)`` is fitted over
        samples ``i-a-b … i-a`` (b+1 points, sharing sample ``i-a`` with the
        newest window). The paper recommends 40.
    min_slope_n_s : float
        The paper's A, in N/s: when ``|K_ba| < A`` the older window is taken
        as horizontal and ``KR_opt`` is blanked (0) for b samples. The paper
        uses 0.1 N/s, below the smallest tissue slope it measured (0.15 N/s).
    threshold : float
        Collision is declared when the detection curve is at or above this
        (dimensionless) value; the paper uses 10.
    optimized : bool
        Detect on ``KR_opt`` (Eq. 11, default) or on the raw ratio ``KR``
        (Eq. 10, only for comparison: it false-alarms on pauses).
    """

    a: int = 5
    b: int = 40
    min_slope_n_s: float = 0.1
    threshold: float = 10.0
    optimized: bool = True

    def __post_init__(self) -> None:
        for name in ("a", "b"):
            # at most 100 000 samples (1000 s at 100 Hz): a window is allocated at that size
            check_number(self, name, "samples", lo=2, hi=100_000, integer=True)
        check_number(self, "min_slope_n_s", "N/s", lo=0.0)
        check_number(self, "threshold", "(dimensionless)", lo=0.0, lo_open=True)
        object.__setattr__(self, "optimized", bool(self.optimized))

    @property
    def min_samples(self) -> int:
        """Samples needed before the first value of the ratio exists (a+b+1)."""
        return self.a + self.b + 1

    def to_json_dict(self) -> dict[str, Any]:
        """The parameters as plain JSON values (units in the key names)."""
        return asdict(self)

