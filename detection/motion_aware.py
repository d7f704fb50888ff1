"""Motion-aware collision detectors: they relate the force to the drive's own travel.

Why
---
Bone contact changes the *stiffness* the axis pushes against: ``dF/dx`` jumps
from the tissue's 0.1–2 N/mm to the bone chain's 9 N/mm (30° face) or tens of
N/mm. A force-*versus-time* slope confuses this with a change of speed (a 3×
speed-up triples it), which is what the paper's slope ratio, the time-based
CUSUM and GLR trip over. Against *travel*, a speed-up changes the tissue's
apparent stiffness at most between its static and its instantaneous value
(Eq. 1: ``K_t/2`` … ``K_t``), far below the bone's.

Every detector here uses ``pos_m`` and ``vel_mps`` of the drive's latest
state (``plant.interface.AxisState``) and is **silent unless the axis moves
toward the bone** (``vel_mps > min_speed_mps``, the drive servoing): its
score is 0 and its evidence is dropped while the axis stands still, moves
away or is disabled (the Kalman detector keeps it through pauses of up to
``hold_evidence_s``, a tremor's reversals). Without a drive state it is not ready.

Detectors
---------
:class:`StiffnessKalman` (``stiffness-kalman``)
    A Kalman filter of the force driven by the measured motion,
    ``F_i = F_{i-1} - k Δx_i - c Δv_i + w_i`` with the tissue's stiffness
    ``k`` and drag ``c`` as slowly varying states (their random walk scales
    with travel, so they never drift while the axis stands still; the level's
    random walk absorbs relaxation and creep at rest, Eq. 1's dashpot). A
    one-sided CUSUM tests its innovations for a stiffness increase of at least
    ``min_stiffness_change_n_per_m``: each sample adds the log-likelihood
    ratio ``(δ e - δ²/2) / S`` with ``δ = -ΔK_min Δx``, the innovation ``e``
    and its variance ``S``, at most ``max_step_llr`` — or more when the
    drive's own velocity dipped with the force (motion-corroborated, see
    :class:`KalmanParams`). Score: the CUSUM (log-LR).
:class:`StiffnessLsq` (``stiffness-lsq``)
    Least squares of force against *position* over the previous
    ``ref_window_s`` (recursive least squares with a rectangular window),
    extrapolated to the new sample; a CUSUM of the standardised extrapolation
    error with the same stiffness-change alternative. Score: log-LR.
:class:`StiffnessWindow` (``stiffness-window``)
    The newest window's ``-dF/dx`` (N/mm), least squares of force against
    position over the newest ``window_s``: the "window slope" baseline with
    travel in place of time. Score: N/mm.

The cores are pure functions of (state, inputs, params); the classes hold the
state (filterpy style). :mod:`detection.registry` names them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.contract import Detection, SensorContext, StreamingDetector, as_float_arrays, as_motion
from plant.interface import AxisMode, AxisState, ForceSample
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

__all__ = [
    "KalmanParams",
    "KalmanState",
    "StiffnessKalman",
    "StiffnessLsq",
    "StiffnessWindow",
    "kalman_step",
    "stiffness_walk_for",
]

_NAN = math.nan
_DISABLED = AxisMode.DISABLED


def _check_sample(t: float, f: float, x: float, v: float, t_last: float) -> None:
    if not (f - f == 0.0 and t - t == 0.0):
        raise ValueError(f"sample must be finite, got t_s={t!r}, force_n={f!r}")
    if not t > t_last:
        raise ValueError(f"t_s must increase: {t!r} after {t_last!r}")
    if x == x and not (x - x == 0.0 and v - v == 0.0):
        raise ValueError(f"drive state must be finite, got pos_m={x!r}, vel_mps={v!r}")


# --------------------------------------------------------------------------- Kalman + CUSUM


@dataclass(frozen=True, slots=True)
class KalmanParams:
    """Parameters of :func:`kalman_step` (SI units).

    Attributes
    ----------
    noise_sigma_n : float
        Sensor noise σ including quantisation (N).
    min_stiffness_change_n_per_m : float
        The smallest stiffness increase that is bone (N/m): the weakest of the
        CUSUM bank's alternatives (the others are 3× and 9× it). Softest bone
        chain here ≈ 9 N/mm (30° face); tissue's unexplained stiffness stays
        below half of it.
    level_walk_n2_per_s : float
        Random walk of the force level (N²/s): relaxation and creep that the
        motion does not explain.
    stiffness_walk_n2_per_m3 : float
        Random walk of the tissue stiffness per metre of travel ((N/m)²/m).
    drag_walk : float
        Random walk of the drag coefficient per m/s of velocity change
        ((N·s/m)²/(m/s)).
    initial_stiffness_n_per_m, initial_stiffness_sigma_n_per_m : float
        Prior of the tissue stiffness (N/m).
    initial_drag_sigma_n_s_per_m : float
        Prior σ of the drag coefficient (N·s/m), mean 0.
    max_tissue_stiffness_n_per_m : float
        The estimate is clipped to 0 … this (N/m): tissue is never as stiff
        as bone, so the filter never learns the bone as tissue.
    inertia_kg : float
        Mass whose inertia the sensor sees when the drive accelerates (kg):
        the innovation variance grows by ``(m a)²``, decaying with
        ``ring_time_s`` (the frame rings after a jerk).
    ring_time_s : float
        Decay time of the disturbance variance (s): the acceleration term and
        the innovations' excess over their model variance (self-scaling for
        vibration and unmodelled disturbances).
    max_step_llr : float
        Evidence one sample may add (log-LR): a single-sample event (spike,
        slip, jerk) cannot reach a threshold above it; a contact, which keeps
        the force falling, adds evidence in every sample.
    min_dip_mps, max_dip_mps_per_n, corroborated_step_llr : float
        **Motion-corroborated samples.** A contact slows the drive *through
        its force* (the velocity loop and the admittance yield to the bone's
        reaction): in the sample where the force falls, the drive's velocity
        falls below its recent (10 ms) mean by more than ``min_dip_mps`` (5×
        the rig's velocity noise of ≈ 0.01 mm/s), and by at most
        ``max_dip_mps_per_n`` (m/s) per newton of the force's fall (0.1–0.7
        mm/s per N on the calibration contacts with scripted motion, up to 1.3
        in closed loop, where the admittance yields to the force as well). A
        sensor spike or a bias step leaves the motion alone; a commanded stop
        slows the drive with little force change. Such a sample may add up to
        ``corroborated_step_llr`` instead of ``max_step_llr``, so one sample
        can decide — at sensor periods of ``corroborate_min_period_s`` (s) or
        longer only: at 1 kHz one capped sample already reaches the
        calibrated threshold, and a 1 ms dip is too short to tell a contact
        from a commanded stop.
    min_speed_mps : float
        Toward the bone faster than this, or the detector is silent (m/s).
    hold_evidence_s : float
        While the axis does not move toward the bone the score is 0 and no
        evidence is added; the evidence gathered is kept for this long (s)
        and then dropped (at once when the drive stops servoing). A 9 Hz
        tremor on the bone pushes for ≈ 55 ms at a time: its strokes add up
        (the closed-loop tremor at 1 mm/s on the 30° face was missed with the
        evidence dropped at every reversal); a stop or a retraction longer
        than 0.1 s starts afresh.
    warmup_samples : int
        Samples before the detector is ready.
    """

    noise_sigma_n: float
    min_stiffness_change_n_per_m: float = 4000.0
    level_walk_n2_per_s: float = 0.005
    stiffness_walk_n2_per_m3: float = 2.0e8
    drag_walk: float = 10.0
    initial_stiffness_n_per_m: float = 500.0
    initial_stiffness_sigma_n_per_m: float = 1000.0
    initial_drag_sigma_n_s_per_m: float = 10.0
    max_tissue_stiffness_n_per_m: float = 3000.0
    inertia_kg: float = 0.2
    ring_time_s: float = 0.1
    max_step_llr: float = 40.0
    min_speed_mps: float = 1.0e-4
    warmup_samples: int = 5
    min_dip_mps: float = 5.0e-5
    max_dip_mps_per_n: float = 2.0e-3
    corroborated_step_llr: float = 100.0
    corroborate_min_period_s: float = 0.005
    hold_evidence_s: float = 0.1
    #: the parameters :func:`kalman_step` reads per sample, as one tuple of plain numbers (derived, not a field
    #: to set): one unpack per sample instead of sixteen attribute lookups
    constants: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_number(self, "noise_sigma_n", "N", lo=0.0, lo_open=True)
        check_number(self, "min_stiffness_change_n_per_m", "N/m", lo=0.0, lo_open=True)
        check_number(self, "level_walk_n2_per_s", "N²/s", lo=0.0)
        check_number(self, "stiffness_walk_n2_per_m3", "(N/m)²/m", lo=0.0)
        check_number(self, "drag_walk", "(N·s/m)²/(m/s)", lo=0.0)
        check_number(self, "initial_stiffness_n_per_m", "N/m", lo=0.0)
        check_number(self, "initial_stiffness_sigma_n_per_m", "N/m", lo=0.0, lo_open=True)
        check_number(self, "initial_drag_sigma_n_s_per_m", "N·s/m", lo=0.0, lo_open=True)
        check_number(self, "max_tissue_stiffness_n_per_m", "N/m", lo=0.0, lo_open=True)
        check_number(self, "inertia_kg", "kg", lo=0.0)
        check_number(self, "ring_time_s", "s", lo=0.0, lo_open=True)
        check_number(self, "max_step_llr", "(log-LR)", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "min_speed_mps", "m/s", lo=0.0)
        check_number(self, "warmup_samples", "samples", lo=1, integer=True)
        check_number(self, "min_dip_mps", "m/s", lo=0.0)
        check_number(self, "max_dip_mps_per_n", "m/s per N", lo=0.0, allow_inf=True)
        check_number(self, "corroborated_step_llr", "(log-LR)", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "hold_evidence_s", "s", lo=0.0, hi=1.0)
        check_number(self, "corroborate_min_period_s", "s", lo=0.0)
        object.__setattr__(self, "constants", (
            self.noise_sigma_n * self.noise_sigma_n, self.level_walk_n2_per_s, self.stiffness_walk_n2_per_m3,
            self.drag_walk, self.ring_time_s, self.inertia_kg, self.min_speed_mps, self.max_step_llr,
            self.min_dip_mps, self.max_dip_mps_per_n, self.corroborated_step_llr, self.corroborate_min_period_s,
            self.min_stiffness_change_n_per_m, self.max_tissue_stiffness_n_per_m, self.warmup_samples,
            self.hold_evidence_s))


#: (n, t, x, v, F, k, c, pFF, pFk, pFc, pkk, pkc, pcc, V_dist, v_mean, cusum x3, t of the last sample toward the
#: bone): a plain tuple, cheap per sample
KalmanState = tuple[int, float, float, float, float, float, float, float, float, float, float, float, float,
                    float, float, float, float, float, float]
#: time base of the acceleration estimate (s)
_ACCEL_TIME_S = 0.01


def kalman_initial() -> KalmanState:
    """The state before the first sample (n = 0)."""
    return (0, -math.inf, _NAN, _NAN, _NAN, _NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            -math.inf)


def kalman_step(state: KalmanState, t: float, y: float, x: float, v: float, servoed: bool,
                p: KalmanParams) -> tuple[KalmanState, float]:
    """One sample of the motion-driven Kalman filter and its CUSUM bank: ``(new state, score)``.

    ``x``/``v`` NaN (no drive state): the state is unchanged and the score NaN.
    """
    n, t0, x0, v0, F, k, c, pFF, pFk, pFc, pkk, pkc, pcc, vd, vbar, c1, c2, c3, t_toward = state
    # the checks of _check_sample, inline (this runs once per force sample in the slave)
    if not (y - y == 0.0 and t - t == 0.0):
        raise ValueError(f"sample must be finite, got t_s={t!r}, force_n={y!r}")
    if not t > t0:
        raise ValueError(f"t_s must increase: {t!r} after {t0!r}")
    if x != x:
        return state, _NAN
    if not (x - x == 0.0 and v - v == 0.0):
        raise ValueError(f"drive state must be finite, got pos_m={x!r}, vel_mps={v!r}")
    # the parameters as one tuple of plain floats (KalmanParams.constants): one unpack, no attribute lookups
    (sig2, level_walk, stiffness_walk, drag_walk, ring_time, inertia, min_speed, cap0, min_dip, max_dip_per_n,
     cap_corroborated, corroborate_period, dk1, kmax, warmup, hold) = p.constants
    if n == 0:
        s_k = p.initial_stiffness_sigma_n_per_m
        s_c = p.initial_drag_sigma_n_s_per_m
        return (1, t, x, v, y, p.initial_stiffness_n_per_m, 0.0, sig2, 0.0, 0.0, s_k * s_k, 0.0, s_c * s_c,
                0.0, v, 0.0, 0.0, 0.0, -math.inf), _NAN
    u = x - x0
    w = v - v0
    dt = t - t0
    # predict: F_i = F - k u - c w (the force falls as the axis travels toward the bone)
    Fp = F - k * u - c * w
    a00 = pFF - 2.0 * u * pFk - 2.0 * w * pFc + u * u * pkk + 2.0 * u * w * pkc + w * w * pcc
    a0k = pFk - u * pkk - w * pkc
    a0c = pFc - u * pkc - w * pcc
    a00 += level_walk * dt
    bkk = pkk + stiffness_walk * abs(u)
    bcc = pcc + drag_walk * abs(w)
    e = y - Fp
    S = a00 + sig2
    # disturbance variance (ringing down): the inertia of this sample's acceleration, and the excess of
    # earlier *rising* innovations over their model variance (vibration rises as often as it falls;
    # bone contact never makes the force rise, so its own innovations do not mask it)
    decay = math.exp(-dt / ring_time)
    # acceleration from the velocity's departure from its recent (10 ms) mean: the same at any sensor
    # rate, and a speed-up only (it makes the sensed force fall; contact itself slows the axis)
    v_ref = vbar  # the velocity's recent (10 ms) mean before this sample: the reference of the dip test
    vbar += (v - vbar) * (1.0 - math.exp(-dt / _ACCEL_TIME_S))
    vd *= decay
    if v > vbar:
        jerk = inertia * (v - vbar) / _ACCEL_TIME_S
        jerk2 = jerk * jerk
        if jerk2 > vd:
            vd = jerk2
    Se = S + vd
    if e > 0.0:
        excess = e * e - Se
        if excess > 0.0:
            vd += excess * (1.0 - decay)
    # sequential test: a stiffness increase of dK adds -dK * u to the innovation
    toward = servoed and v > min_speed and u > 0.0
    if toward:
        cap = cap0
        # motion-corroborated: the drive slowed in this sample, by as much as the force's fall explains
        dip = v_ref - v
        if dip > min_dip and dip <= -e * max_dip_per_n and dt >= corroborate_period:
            cap = cap_corroborated
        d = -dk1 * u
        inc = (d * e - 0.5 * d * d) / Se
        c1 += inc if inc < cap else cap
        d *= 3.0
        inc = (d * e - 0.5 * d * d) / Se
        c2 += inc if inc < cap else cap
        d *= 3.0
        inc = (d * e - 0.5 * d * d) / Se
        c3 += inc if inc < cap else cap
        if c1 < 0.0:
            c1 = 0.0
        if c2 < 0.0:
            c2 = 0.0
        if c3 < 0.0:
            c3 = 0.0
        t_toward = t
    elif not servoed or t - t_toward > hold:
        c1 = c2 = c3 = 0.0
    # (else: a short pause or reversal toward/away — a tremor — keeps the evidence, adding none)
    # update
    inv = 1.0 / S
    kF = a00 * inv
    kk = a0k * inv
    kc = a0c * inv
    F = Fp + kF * e
    k += kk * e
    c += kc * e
    pFF = a00 - a00 * kF
    pFk = a0k - a00 * kk
    pFc = a0c - a00 * kc
    pkk = bkk - a0k * kk
    pkc = pkc - a0k * kc
    pcc = bcc - a0c * kc
    if k < 0.0:
        k = 0.0
    elif k > kmax:
        k = kmax
    n += 1
    if n <= warmup:
        score = _NAN
    elif toward:
        score = c1 if c1 > c2 else c2
        if c3 > score:
            score = c3
    else:
        score = 0.0
    return (n, t, x, v, F, k, c, pFF, pFk, pFc, pkk, pkc, pcc, vd, vbar, c1, c2, c3, t_toward), score


class StiffnessKalman(StreamingDetector):
    """Kalman filter of the force driven by the drive's motion, CUSUM on its innovations (log-LR)."""

    needs_motion = True

    def __init__(self, params: KalmanParams, threshold: float = math.inf) -> None:
        super().__init__(threshold)
        if not isinstance(params, KalmanParams):
            raise ConfigError("params: must be a KalmanParams")
        self.params = params
        self.state = kalman_initial()

    def reset(self) -> None:
        self.state = kalman_initial()

    @property
    def stiffness_n_per_m(self) -> float:
        """The tissue stiffness the filter currently explains the force with (N/m)."""
        return self.state[5]

    def update(self, t_s: float, force_n: float, pos_m: float = _NAN, vel_mps: float = _NAN,
               servoed: bool = False) -> float:
        self.state, score = kalman_step(self.state, float(t_s), float(force_n), float(pos_m), float(vel_mps),
                                        servoed, self.params)
        return score

    def step(self, sample: ForceSample, axis: AxisState | None) -> Detection:
        # the contract's step with update() inlined: this is the slave's per-sample path
        if axis is None:
            score = self.update(sample.t_s, sample.force_n)
        else:
            self.state, score = kalman_step(self.state, float(sample.t_s), float(sample.force_n), float(axis.pos_m),
                                            float(axis.vel_mps), axis.mode is not _DISABLED, self.params)
        ready = score == score
        return Detection(sample.t_s, score, ready, ready and score >= self._threshold)


#: the stiffness walk of :class:`KalmanParams` ((N/m)²/m) at sensors up to NOISY_SENSOR_SIGMA_N
STIFFNESS_WALK_N2_PER_M3 = 2.0e8
#: sensor noise σ (N) above which the stiffness walk grows in proportion to σ, up to MAX_WALK_GAIN times
NOISY_SENSOR_SIGMA_N = 0.01
MAX_WALK_GAIN = 5.0


def stiffness_walk_for(noise_sigma_n: float) -> float:
    """The stiffness random walk ((N/m)²/m) for a sensor of this noise σ (N).

    Why it grows with a noisy sensor: each sample tells the filter less about the
    tissue's stiffness, so after a motion onset (the tissue is stiffer right after
    a hold or a reversal than the filter learned before it) the filter learns the
    new stiffness slowly, and for tens of samples its innovations fall faster than
    the noise — the weakest CUSUMs of the bank drift up on them. That was the
    mechanism of the false alarms at σ = 0.05 and 0.1 N (docs/evaluation.md). A
    faster walk shortens the lag. At σ ≤ 0.01 N the filter learns the stiffness
    within a few samples anyway, and a faster walk only lets it absorb part of a
    contact (up to the clip, ``max_tissue_stiffness_n_per_m``), so it is kept.
    The proportional rule and its cap (5×, reached at σ = 0.05 N) were chosen by
    cross-validation on the calibration split (docs/evaluation.md).
    """
    gain = min(max(noise_sigma_n / NOISY_SENSOR_SIGMA_N, 1.0), MAX_WALK_GAIN)
    return STIFFNESS_WALK_N2_PER_M3 * gain


def make_kalman(ctx: SensorContext, threshold: float = math.inf) -> StiffnessKalman:
    return StiffnessKalman(KalmanParams(noise_sigma_n=ctx.noise_sigma_n,
                                        stiffness_walk_n2_per_m3=stiffness_walk_for(ctx.noise_sigma_n)), threshold)


# --------------------------------------------------------------------------- windowed LS in x


class _TravelWindow(StreamingDetector):
    """The last ``n`` (x, F) pairs; common input checks and the motion gate."""

    needs_motion = True

    def __init__(self, n: int, min_speed_mps: float, threshold: float) -> None:
        super().__init__(threshold)
        if n < 3:
            raise ConfigError(f"window must hold >= 3 samples, got {n}")
        self._n = n
        self._min_speed = float(min_speed_mps)
        self._x: deque[float] = deque(maxlen=n)
        self._f: deque[float] = deque(maxlen=n)
        self._t_last = -math.inf

    def reset(self) -> None:
        self._x.clear()
        self._f.clear()
        self._t_last = -math.inf

    def _push(self, t: float, f: float, x: float, v: float) -> bool:
        _check_sample(t, f, x, v, self._t_last)
        self._t_last = t
        if x != x:
            return False
        self._x.append(x)
        self._f.append(f)
        return True


def _fit(xs: list[float], fs: list[float]) -> tuple[float, float, float, float, float]:
    """Least-squares line of F on x: (slope, x_mean, f_mean, sxx, rss), centred for numerical safety."""
    n = len(xs)
    xm = sum(xs) / n
    fm = sum(fs) / n
    sxx = sxf = sff = 0.0
    for xi, fi in zip(xs, fs):
        dx = xi - xm
        df = fi - fm
        sxx += dx * dx
        sxf += dx * df
        sff += df * df
    slope = sxf / sxx if sxx > 0.0 else 0.0
    rss = sff - slope * sxf
    return slope, xm, fm, sxx, rss if rss > 0.0 else 0.0


class StiffnessLsq(_TravelWindow):
    """CUSUM of the error of a force-vs-position line fitted to the previous window (log-LR)."""

    def __init__(self, n_ref: int, sigma_n: float, min_stiffness_change_n_per_m: float = 4000.0,
                 min_speed_mps: float = 1.0e-4, threshold: float = math.inf) -> None:
        super().__init__(n_ref + 1, min_speed_mps, threshold)
        if not (math.isfinite(sigma_n) and sigma_n > 0):
            raise ConfigError(f"sigma_n must be > 0 N, got {sigma_n!r}")
        self._sigma2 = float(sigma_n) ** 2
        self._dk = float(min_stiffness_change_n_per_m)
        self._cus = 0.0

    def reset(self) -> None:
        super().reset()
        self._cus = 0.0

    def update(self, t_s: float, force_n: float, pos_m: float = _NAN, vel_mps: float = _NAN,
               servoed: bool = False) -> float:
        t, f, x, v = float(t_s), float(force_n), float(pos_m), float(vel_mps)
        if not self._push(t, f, x, v):
            return _NAN
        if len(self._x) < self._n:
            return _NAN
        xs = list(self._x)
        fs = list(self._f)
        slope, xm, fm, sxx, _ = _fit(xs[:-1], fs[:-1])
        # a slope the tissue cannot have (a fit over almost no travel) is not extrapolated
        slope = min(max(slope, -3000.0), 0.0) if sxx > 0.0 else 0.0
        dx = x - xm
        u = x - xs[-2]
        pred = fm + slope * dx
        var = self._sigma2 * (1.0 + 1.0 / (self._n - 1) + (dx * dx / sxx if sxx > 0.0 else 0.0))
        e = f - pred
        toward = servoed and v > self._min_speed and u > 0.0
        if toward:
            # the alternative: a stiffness step of dK at the previous sample's position, growing with travel
            d = -self._dk * (x - xs[-2])
            self._cus = max(0.0, self._cus + (d * e - 0.5 * d * d) / var)
            return self._cus
        self._cus = 0.0
        return 0.0

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        """Scores of a whole recording, equal to :meth:`update` sample by sample (bit for bit).

        The offline form vectorises the windows' sums (the O(window) part of
        every sample) and runs only the CUSUM's recursion per sample; see
        :func:`_lsq_curve`. Without motion it is the streaming loop.
        """
        t, f = as_float_arrays(t_s, force_n)
        motion = as_motion(t.size, pos_m, vel_mps)
        if motion is None or t.size < self._n:
            return super().score_curve(t_s, force_n, pos_m, vel_mps)
        return _lsq_curve(f, motion.pos_m, motion.vel_mps, self._n, self._sigma2, self._dk, self._min_speed)


#: elements per block of the vectorised fits (rows = this // window): 128 KB temporaries stay in the
#: core's cache; measured on the full suite's 28 cases at 1 kHz (2026-12-24): 1 << 14 2.7 s,
#: 1 << 12 3.7 s, 1 << 16 6.3 s, 1 << 19 6.6 s for stiffness-lsq
_LSQ_BLOCK_ELEMENTS = 1 << 14


def _window_fits(X: NDArray[np.float64], F: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """:func:`_fit`'s (x_mean, f_mean, sxx, sxf) of every row of windows ``X``, ``F``, bit for bit.

    Running sums (``np.cumsum`` adds left to right, as ``sum`` and the loop's
    ``+=`` do on Python 3.11; ``+ 0.0`` gives their ``0 +`` start for a sum of
    signed zeros), then the same elementwise operations.
    """
    m = X.shape[1]
    xm = (np.cumsum(X, axis=1)[:, -1] + 0.0) / m
    fm = (np.cumsum(F, axis=1)[:, -1] + 0.0) / m
    DX = X - xm[:, None]
    DF = F - fm[:, None]
    sxx = np.cumsum(DX * DX, axis=1)[:, -1] + 0.0
    sxf = np.cumsum(DX * DF, axis=1)[:, -1] + 0.0
    return xm, fm, sxx, sxf


def _lsq_curve(f: NDArray[np.float64], x: NDArray[np.float64], v: NDArray[np.float64], n: int, sigma2: float,
               dk: float, min_speed: float) -> NDArray[np.float64]:
    """:meth:`StiffnessLsq.update` over a whole recording with motion (every position finite).

    Equal bit for bit because every float operation is the streaming one in
    the same order: the window fits of :func:`_window_fits`, the same
    elementwise IEEE operations, the CUSUM recursion in Python. Sample
    ``i >= n - 1`` fits the ``n - 1`` samples before it (the streaming
    window's ``xs[:-1]``); earlier samples are NaN (not ready).
    """
    size = x.size
    m = n - 1
    out = np.full(size, np.nan)
    rows = size - n + 1  # samples n-1 .. size-1
    xw = np.lib.stride_tricks.sliding_window_view(x[:-1], m)
    fw = np.lib.stride_tricks.sliding_window_view(f[:-1], m)
    inc = np.empty(rows)
    toward = np.empty(rows, dtype=bool)
    block = max(1, _LSQ_BLOCK_ELEMENTS // m)
    var0 = 1.0 + 1.0 / (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for r0 in range(0, rows, block):
            r1 = min(rows, r0 + block)
            xm, fm, sxx, sxf = _window_fits(xw[r0:r1], fw[r0:r1])
            fitted = sxx > 0.0
            slope = np.where(fitted, np.minimum(np.maximum(sxf / sxx, -3000.0), 0.0), 0.0)
            xi = x[r0 + m:r1 + m]  # the sample each window predicts
            dx = xi - xm
            u = xi - x[r0 + m - 1:r1 + m - 1]  # travel since the previous sample
            e = f[r0 + m:r1 + m] - (fm + slope * dx)
            var = sigma2 * (var0 + np.where(fitted, dx * dx / sxx, 0.0))
            d = -dk * u
            inc[r0:r1] = (d * e - 0.5 * d * d) / var
            toward[r0:r1] = (v[r0 + m:r1 + m] > min_speed) & (u > 0.0)
    scores = []
    cus = 0.0
    for step, go in zip(inc.tolist(), toward.tolist()):
        if go:
            cus = max(0.0, cus + step)
            scores.append(cus)
        else:
            cus = 0.0
            scores.append(0.0)
    out[m:] = scores
    return out


class StiffnessWindow(_TravelWindow):
    """``-dF/dx`` of the newest window, N/mm, while the axis moves toward the bone (else 0)."""

    def __init__(self, n: int, min_travel_m: float = 5.0e-6, min_speed_mps: float = 1.0e-4,
                 threshold: float = math.inf) -> None:
        super().__init__(n, min_speed_mps, threshold)
        self._min_travel = float(min_travel_m)

    def update(self, t_s: float, force_n: float, pos_m: float = _NAN, vel_mps: float = _NAN,
               servoed: bool = False) -> float:
        t, f, x, v = float(t_s), float(force_n), float(pos_m), float(vel_mps)
        if not self._push(t, f, x, v):
            return _NAN
        if len(self._x) < self._n:
            return _NAN
        if not (servoed and v > self._min_speed) or x - self._x[0] < self._min_travel:
            return 0.0
        slope, _, _, _, _ = _fit(list(self._x), list(self._f))
        return -slope * 1e-3  # N/m -> N/mm

    def score_curve(self, t_s: ArrayLike, force_n: ArrayLike, pos_m: ArrayLike | None = None,
                    vel_mps: ArrayLike | None = None) -> NDArray[np.float64]:
        """Scores of a whole recording, equal to :meth:`update` sample by sample (bit for bit).

        Vectorised over the windows (:func:`_window_fits`); without motion it is the streaming loop.
        """
        t, f = as_float_arrays(t_s, force_n)
        motion = as_motion(t.size, pos_m, vel_mps)
        n = self._n
        if motion is None or t.size < n:
            return super().score_curve(t_s, force_n, pos_m, vel_mps)
        x, v = motion.pos_m, motion.vel_mps
        out = np.full(t.size, np.nan)
        xw = np.lib.stride_tricks.sliding_window_view(x, n)
        fw = np.lib.stride_tricks.sliding_window_view(f, n)
        rows = xw.shape[0]  # the window ending at sample n-1+r
        block = max(1, _LSQ_BLOCK_ELEMENTS // n)
        with np.errstate(divide="ignore", invalid="ignore"):
            for r0 in range(0, rows, block):
                r1 = min(rows, r0 + block)
                _, _, sxx, sxf = _window_fits(xw[r0:r1], fw[r0:r1])
                slope = np.where(sxx > 0.0, sxf / sxx, 0.0)
                xi = x[r0 + n - 1:r1 + n - 1]
                moving = (v[r0 + n - 1:r1 + n - 1] > self._min_speed) & ~(xi - x[r0:r1] < self._min_travel)
                out[r0 + n - 1:r1 + n - 1] = np.where(moving, -slope * 1e-3, 0.0)
        return out


def make_lsq(ctx: SensorContext, threshold: float = math.inf, ref_window_s: float = 0.3) -> StiffnessLsq:
    return StiffnessLsq(ctx.samples(ref_window_s, minimum=5), ctx.noise_sigma_n, threshold=threshold)


def make_window(ctx: SensorContext, threshold: float = math.inf, window_s: float = 0.05) -> StiffnessWindow:
    return StiffnessWindow(ctx.samples(window_s, minimum=4), threshold=threshold)
