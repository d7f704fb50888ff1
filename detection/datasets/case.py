"""One recording of the scenario suite: a force stream and its ground truth."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: the split a case belongs to: thresholds are chosen on CALIBRATION only
CALIBRATION = "calibration"
TEST = "test"
SPLITS = (CALIBRATION, TEST)


@dataclass(frozen=True, eq=False)
class Case:
    """A force recording with a known contact time, or none.

    Attributes
    ----------
    name : str
        Unique and stable, e.g. ``"paper/1.4/seed-3"``.
    group : str
        Condition group (one table row per detector and group).
    split : str
        ``"calibration"`` or ``"test"``.
    seed : int
        The seed the case was generated from.
    t_s : ndarray
        Sensor sample times (s), strictly increasing; gaps where samples
        were dropped.
    force_n : ndarray
        Sensor Fz (N), ``plant.interface`` sign convention.
    contact_time_s : float or None
        True first bone contact (s, from the simulator's ground truth), or
        None for a session without contact.
    sample_rate_hz : float
        Nominal sensor rate (Hz).
    noise_sigma_n : float
        Sensor noise standard deviation including quantisation (N): what an
        engineer would configure for a model-based detector.
    sensor : str
        The sensor configuration (rate and noise) as a label. Thresholds are
        calibrated per sensor configuration, as an installer would for the
        sensor actually fitted.
    tags : mapping
        Descriptive factors (experiment id, speed, noise level, fault kind...).
    pos_m, vel_mps : ndarray or None
        The drive's latest state (position, m; velocity, m/s;
        ``plant.interface`` signs) at each force sample, as the slave knows
        it; None for a recording without the drive's motion.
    """

    name: str
    group: str
    split: str
    seed: int
    t_s: NDArray[np.float64]
    force_n: NDArray[np.float64]
    contact_time_s: float | None
    sample_rate_hz: float
    noise_sigma_n: float
    sensor: str = "default"
    tags: Mapping[str, str | float] = field(default_factory=dict)
    pos_m: NDArray[np.float64] | None = None
    vel_mps: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.t_s.shape != self.force_n.shape or self.t_s.ndim != 1:
            raise ValueError(f"{self.name}: t_s and force_n must be 1-D of equal length")
        if (self.pos_m is None) != (self.vel_mps is None):
            raise ValueError(f"{self.name}: give both pos_m and vel_mps, or neither")
        if self.pos_m is not None and self.vel_mps is not None and not (
            self.pos_m.shape == self.t_s.shape == self.vel_mps.shape
        ):
            raise ValueError(f"{self.name}: pos_m and vel_mps must have one value per force sample")

    @property
    def has_contact(self) -> bool:
        return self.contact_time_s is not None

    @property
    def has_motion(self) -> bool:
        return self.pos_m is not None

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0
