"""Configuration of the slope-ratio detector (paper Sec. 2.2, Eq. 10-11)."""

from __future__ import annotations

import math
import numbers
import operator
from dataclasses import asdict, dataclass
from typing import Any

from teleop.errors import ConfigError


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
            value = getattr(self, name)
            try:
                if isinstance(value, bool):
                    raise TypeError
                value = operator.index(value)  # accepts numpy integers, refuses 5.0
            except TypeError:
                raise ConfigError(f"{name} = {value!r} samples: must be an integer") from None
            object.__setattr__(self, name, value)
            if value < 2:
                raise ConfigError(f"{name} = {value} samples: must be at least 2")
        if not _finite_real(self.min_slope_n_s):
            raise ConfigError(f"min_slope_n_s = {self.min_slope_n_s!r} N/s: must be a finite number")
        object.__setattr__(self, "min_slope_n_s", float(self.min_slope_n_s))
        if self.min_slope_n_s < 0:
            raise ConfigError(f"min_slope_n_s = {self.min_slope_n_s} N/s: must be >= 0")
        if not _finite_real(self.threshold):
            raise ConfigError(f"threshold = {self.threshold!r} (dimensionless): must be a finite number")
        object.__setattr__(self, "threshold", float(self.threshold))
        if self.threshold <= 0:
            raise ConfigError(f"threshold = {self.threshold} (dimensionless): must be > 0")
        object.__setattr__(self, "optimized", bool(self.optimized))

    @property
    def min_samples(self) -> int:
        """Samples needed before the first value of the ratio exists (a+b+1)."""
        return self.a + self.b + 1

    def to_json_dict(self) -> dict[str, Any]:
        """The parameters as plain JSON values (units in the key names)."""
        return asdict(self)


def _finite_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
