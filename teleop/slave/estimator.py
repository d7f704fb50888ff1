"""Kalman estimate of the sensor force between samples.

The force sensor runs at its own rate (100 Hz on the paper's rig), the
controller at 1 kHz. Rather than a stair-step, the controller uses the
prediction of a two-state Kalman filter: state ``(Fz, dFz/dt)``, a random walk
of the force rate driven by white force jerk of spectral density ``q``::

    x_k+1 = F(dt) x_k + w,   F = [[1, dt], [0, 1]],
    Q(dt) = q [[dt³/3, dt²/2], [dt²/2, dt]],   z_k = [1, 0] x_k + v,  R = σ².

The model and its validation are filterpy's (:func:`filterpy_filter`); the
loop runs the same equations written out for two states (:func:`kf_update`,
≈ 2 µs instead of ≈ 20 µs), and a test shows the two agree to round-off. The
time step is the sensor's own time stamp difference, so a lost sample simply
widens the prediction. At the nominal rate the gain converges to the
steady-state gain (:func:`steady_state_gain`) that the stability proof uses.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from teleop.slave.config import EstimatorParams

if TYPE_CHECKING:
    import numpy as np
    from filterpy.kalman import KalmanFilter

__all__ = [
    "ForceEstimator",
    "KFState",
    "filterpy_filter",
    "kf_init",
    "kf_predict",
    "kf_update",
    "steady_state_gain",
]

#: prior σ of the force rate at the first sample (N/s): wide, the data decides
RATE_PRIOR_N_S = 50.0


class KFState(NamedTuple):
    """Estimate after the last measurement (sensor time ``t_s``) and its covariance."""

    t_s: float
    f_n: float
    rate_n_s: float
    p00: float
    p01: float
    p11: float


def kf_init(t_s: float, z_n: float, params: EstimatorParams) -> KFState:
    """The filter after its first measurement."""
    return KFState(t_s, z_n, 0.0, params.noise_n**2, 0.0, RATE_PRIOR_N_S**2)


def kf_update(state: KFState, t_s: float, z_n: float, params: EstimatorParams) -> KFState:
    """Predict to the sample time ``t_s`` (> ``state.t_s``) and fuse ``z_n``."""
    dt = t_s - state.t_s
    q = params.jerk_psd_n2_s3
    # predict
    f = state.f_n + dt * state.rate_n_s
    r = state.rate_n_s
    p00 = state.p00 + 2.0 * dt * state.p01 + dt * dt * state.p11 + q * dt**3 / 3.0
    p01 = state.p01 + dt * state.p11 + q * dt * dt / 2.0
    p11 = state.p11 + q * dt
    # update (scalar measurement of the force)
    s = p00 + params.noise_n**2
    k0 = p00 / s
    k1 = p01 / s
    innov = z_n - f
    # The short form (I-KH)P equals filterpy's Joseph form to round-off for this 2x2 filter.
    return KFState(
        t_s,
        f + k0 * innov,
        r + k1 * innov,
        (1.0 - k0) * p00,
        (1.0 - k0) * p01,
        p11 - k1 * p01,
    )


def kf_predict(state: KFState, horizon_s: float) -> float:
    """Force predicted ``horizon_s`` after the last sample's time."""
    return state.f_n + horizon_s * state.rate_n_s


class ForceEstimator:
    """Stateful wrapper: feed samples with :meth:`update`, read :meth:`predict`."""

    __slots__ = ("params", "state")

    def __init__(self, params: EstimatorParams) -> None:
        self.params = params
        self.state: KFState | None = None

    def reset(self) -> None:
        self.state = None

    def update(self, t_s: float, z_n: float) -> KFState:
        if self.state is None or not math.isfinite(self.state.f_n):
            self.state = kf_init(t_s, z_n, self.params)
        else:
            self.state = kf_update(self.state, t_s, z_n, self.params)
        return self.state

    def predict(self, horizon_s: float) -> float:
        """The force ``horizon_s`` after the last sample (its value if not extrapolating)."""
        if self.state is None:
            return math.nan
        if not self.params.extrapolate:
            return self.state.f_n
        return kf_predict(self.state, horizon_s)


def _model(params: EstimatorParams, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    import numpy as np

    q = params.jerk_psd_n2_s3
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    H = np.array([[1.0, 0.0]])
    R = np.array([[params.noise_n**2]])
    return F, Q, H, R


def filterpy_filter(params: EstimatorParams, dt: float, t0_s: float = 0.0, z0_n: float = 0.0) -> KalmanFilter:
    """The same filter as a filterpy ``KalmanFilter`` (the reference for tests; filterpy is in the ``test`` extra)."""
    import numpy as np
    from filterpy.kalman import KalmanFilter

    init = kf_init(t0_s, z0_n, params)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = _model(params, dt)
    kf.x = np.array([[init.f_n], [init.rate_n_s]])
    kf.P = np.array([[init.p00, init.p01], [init.p01, init.p11]])
    return kf


def steady_state_gain(params: EstimatorParams, dt: float) -> np.ndarray:
    """Steady-state Kalman gain ``K`` (2,) at sample period ``dt`` (discrete Riccati equation)."""
    import numpy as np
    from scipy.linalg import solve_discrete_are

    F, Q, H, R = _model(params, dt)
    # The filter's a-priori covariance solves the DARE of the dual (F', H') problem.
    P = solve_discrete_are(F.T, H.T, Q, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    return K.ravel()
