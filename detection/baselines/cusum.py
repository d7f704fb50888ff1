"""CUSUM on the residual of a line extrapolated from the past window.

At each sample the line fitted (Eq. 8) to the previous ``ref_window_s`` of
samples is extrapolated to the new sample's time. Contact makes the force fall
faster than the tissue line predicts, so the standardised residual

    z_i = -(F_i - F_hat_i) / (sigma * sqrt(1 + 1/n + (t_i - t_mean)^2 / S_tt))

turns positive and stays so. A one-sided CUSUM accumulates it,
``S_i = max(0, S_{i-1} + z_i - drift)``; the score is ``S_i`` (in units of
sigma). It is the classical sequential test for a mean shift, applied to the
prediction error of a local linear model; it needs the sensor's noise sigma.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.baselines._lsq import fit_lines
from detection.baselines.base import SensorContext, WindowedStream
from teleop.core.errors import ConfigError

#: default reference window: 0.4 s, the paper's b = 40 samples at 100 Hz
DEFAULT_REF_WINDOW_S = 0.4
#: default drift: residuals below 1 sigma never accumulate
DEFAULT_DRIFT = 1.0


def _z(t: NDArray[np.float64], f: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Standardised negative prediction error of the last column from the others."""
    fit = fit_lines(t[..., :-1], f[..., :-1])
    dt = t[..., -1] - fit.t_mean
    pred = fit.f_mean + fit.slope * dt
    scale = sigma * np.sqrt(1.0 + 1.0 / fit.n + dt * dt / fit.stt)
    return -(f[..., -1] - pred) / scale


class LineCusumDetector(WindowedStream):
    """One-sided CUSUM of the line-extrapolation residual; score in sigma."""

    def __init__(self, n_ref: int, sigma_n: float, drift: float = DEFAULT_DRIFT, threshold: float = math.inf) -> None:
        super().__init__(n_ref + 1, threshold)
        if not (math.isfinite(sigma_n) and sigma_n > 0):
            raise ConfigError(f"sigma_n must be > 0 N, got {sigma_n!r}")
        if not (math.isfinite(drift) and drift >= 0):
            raise ConfigError(f"drift must be >= 0 (sigma), got {drift!r}")
        self._sigma = float(sigma_n)
        self._drift = float(drift)
        self._s = 0.0

    def reset(self) -> None:
        super().reset()
        self._s = 0.0

    def _statistic(self, t: NDArray[np.float64], f: NDArray[np.float64]) -> NDArray[np.float64]:
        return _z(t, f, self._sigma)

    def update(self, t_s: float, force_n: float, pos_m: float = math.nan, vel_mps: float = math.nan,
               servoed: bool = False) -> float:
        z = self._newest(t_s, force_n)
        if math.isnan(z):
            return math.nan
        self._s = max(0.0, self._s + z - self._drift)
        return self._s

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        out = self.window_statistics(t_s, force_n)
        n = self._n
        if out.size < n:
            return out
        # Lindley's recursion S_i = max(0, S_{i-1} + x_i) in closed form:
        # S_i = C_i - min(0, min_{k<=i} C_k) with C the running sum of x.
        c = np.cumsum(out[n - 1 :] - self._drift)
        out[n - 1 :] = c - np.minimum(np.minimum.accumulate(c), 0.0)
        return out


def make(
    ctx: SensorContext, threshold: float = math.inf, ref_window_s: float = DEFAULT_REF_WINDOW_S,
    drift: float = DEFAULT_DRIFT,
) -> LineCusumDetector:
    return LineCusumDetector(ctx.samples(ref_window_s, minimum=3), ctx.noise_sigma_n, drift, threshold)
