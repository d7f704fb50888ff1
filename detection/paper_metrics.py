"""The paper's evaluation metrics of a slope-ratio curve (Sec. 4.2, Table 5, Eq. 12).

Definitions (documented in ``docs/detection.md``)
------------------------------------------------
- **Peak**: a local maximum of the curve with value > ``level`` (5 in the
  paper: "only peaks with a value greater than 5 are calculated"). A plateau
  counts once, at its middle sample; the first and last samples are never
  peaks (a neighbour is missing). NaN counts as lower than everything.
- **Trough**: a local minimum with value > ``level`` (so it lies between two
  peaks of one excursion above the level).
- **Target window** for a collision at ``t_c``: sample indices
  ``[i_c − a, i_c + a + b]``, ``i_c`` the first sample at or after ``t_c``.
  The paper's main peak comes about ``a`` samples after the contact; after
  ``i_c + a + b`` both windows lie after the contact and the ratio is back
  near 1, so a peak there is not the collision's. The ``− a`` margin allows
  for an estimated collision time that is a little late.
- **VTP**: the value of the highest peak in the target window (None if none).
- **Interference peaks** (NIP = count, MIP = maximum, 0 if none): the peaks
  with index < ``cut``, where ``cut`` is the later of the target window's
  start and the start of the target peak's excursion (the run of samples
  > ``level`` that contains it); without a target peak, ``cut`` is the
  window's start. So every peak before the target window counts, and so does
  a separate excursion inside the window before the target's, but ripple on
  the target's own rising flank does not.
- **DI** (Eq. 12): ``(Σ peaks − Σ troughs) / max peak`` over the whole curve
  given; None when the curve has no peak. 1 means a single clean peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from detection.slope import FloatArray

#: the paper's level below which peaks and troughs are ignored
PEAK_LEVEL = 5.0


@dataclass(frozen=True, slots=True)
class PeakSummary:
    """Table 5's numbers for one curve.

    Attributes
    ----------
    nip : int
        Number of interference peaks before the target peak.
    mip : float
        Largest interference peak (0 when there is none).
    vtp : float or None
        Value of the target peak, None when the target window has no peak.
    target_index : int or None
        Sample index of the target peak.
    interference_indices : tuple of int
        Sample indices of the interference peaks.
    """

    nip: int
    mip: float
    vtp: float | None
    target_index: int | None
    interference_indices: tuple[int, ...] = ()


def _extrema(curve: ArrayLike, level: float, maxima: bool) -> NDArray[np.intp]:
    x = np.asarray(curve, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"curve must be 1-D, got shape {x.shape}")
    x = np.where(np.isnan(x), -np.inf, x)
    if not maxima:
        x = -x
    if x.size < 3:
        return np.empty(0, dtype=np.intp)
    # runs of equal values, so that a plateau is one candidate
    starts = np.flatnonzero(np.concatenate(([True], x[1:] != x[:-1])))
    ends = np.concatenate((starts[1:], [x.size])) - 1
    values = x[starts]
    inner = np.arange(1, values.size - 1)
    is_extremum = (values[inner] > values[inner - 1]) & (values[inner] > values[inner + 1])
    runs = inner[is_extremum]
    index = starts[runs] + (ends[runs] - starts[runs]) // 2
    original = np.asarray(curve, dtype=np.float64)[index]
    return index[original > level]


def find_peaks_above(curve: ArrayLike, level: float = PEAK_LEVEL) -> NDArray[np.intp]:
    """Indices of the local maxima of ``curve`` whose value is > ``level``."""
    return _extrema(curve, level, maxima=True)


def find_troughs_above(curve: ArrayLike, level: float = PEAK_LEVEL) -> NDArray[np.intp]:
    """Indices of the local minima of ``curve`` whose value is > ``level``."""
    return _extrema(curve, level, maxima=False)


def target_window(t_s: ArrayLike, collision_time_s: float, a: int, b: int) -> tuple[int, int]:
    """Inclusive index range ``(first, last)`` in which the target peak is sought."""
    t = np.asarray(t_s, dtype=np.float64)
    i_c = int(np.searchsorted(t, collision_time_s, side="left"))
    return max(0, i_c - a), min(t.size - 1, i_c + a + b)


def interference_peaks(
    t_s: ArrayLike,
    curve: ArrayLike,
    collision_time_s: float,
    a: int,
    b: int,
    level: float = PEAK_LEVEL,
) -> PeakSummary:
    """NIP, MIP and VTP of a slope-ratio curve (Table 5) for a known collision time.

    Parameters
    ----------
    t_s : array_like
        Sample times, s.
    curve : array_like
        ``KR_opt`` (after optimisation) or ``KR`` (before).
    collision_time_s : float
        The collision time, s (given, or from :func:`estimate_collision_time`).
    a, b : int
        The detector's windows, which set the target window (module docstring).
    level : float
        Peaks at or below this are ignored (5 in the paper).
    """
    x = np.asarray(curve, dtype=np.float64)
    peaks = find_peaks_above(x, level)
    first, last = target_window(t_s, collision_time_s, a, b)
    in_window = peaks[(peaks >= first) & (peaks <= last)]
    target: int | None = None
    cut = first
    if in_window.size:
        target = int(in_window[np.argmax(x[in_window])])
        below = np.flatnonzero(~(x[:target] > level))
        excursion_start = int(below[-1]) + 1 if below.size else 0
        cut = max(first, excursion_start)
    interference = peaks[peaks < cut]
    return PeakSummary(
        nip=int(interference.size),
        mip=float(x[interference].max()) if interference.size else 0.0,
        vtp=float(x[target]) if target is not None else None,
        target_index=target,
        interference_indices=tuple(int(i) for i in interference),
    )


def instability_degree(curve: ArrayLike, level: float = PEAK_LEVEL) -> float | None:
    """DI = (sum of peaks − sum of troughs) / largest peak (Eq. 12), all > ``level``.

    Returns None when there is no peak above ``level``.
    """
    x = np.asarray(curve, dtype=np.float64)
    peaks = x[find_peaks_above(x, level)]
    if peaks.size == 0:
        return None
    troughs = x[find_troughs_above(x, level)]
    with np.errstate(invalid="ignore"):
        di = (peaks.sum() - troughs.sum()) / peaks.max()
    return float(di) if math.isfinite(di) else None


@dataclass(frozen=True, slots=True)
class TwoSegmentFit:
    """Best continuous two-segment line through a force curve.

    Attributes
    ----------
    t_break_s : float
        Time of the knee (the paper's "inflection point"), s: an *estimate*
        of the collision time from the force alone.
    slope_before_n_s, slope_after_n_s : float
        Slopes of the two segments, N/s.
    rms_residual_n : float
        Root-mean-square residual of the fit, N.
    """

    t_break_s: float
    slope_before_n_s: float
    slope_after_n_s: float
    rms_residual_n: float


def fit_two_segments(t_s: ArrayLike, force_n: ArrayLike) -> TwoSegmentFit:
    """Least-squares continuous piecewise-linear fit with one free knee.

    Model ``F = c0 + c1·t + c2·max(0, t − τ)``. Every sample time is tried
    as τ at once from suffix sums (O(N)); the best one is then refined
    continuously between its neighbours. At least 3 samples lie on each side
    of the knee.

    Parameters
    ----------
    t_s, force_n : array_like
        A force record, strictly increasing time, >= 6 samples. It should span
        the approach and the contact only (like the paper's Fig. 9); a record
        that also contains the pull-away phase has a stronger knee there.
    """
    from scipy.optimize import minimize_scalar

    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    size = t.size
    if size < 6:
        raise ValueError(f"a two-segment fit needs at least 6 samples, got {size}")
    # centre and scale so the normal equations are well conditioned
    t_mid = 0.5 * (t[0] + t[-1])
    t_scale = 0.5 * (t[-1] - t[0])
    u = (t - t_mid) / t_scale
    f_mean = f.mean()
    f_scale = float(np.std(f)) or 1.0
    g = (f - f_mean) / f_scale

    def suffix(values: FloatArray) -> FloatArray:
        return np.cumsum(values[::-1])[::-1]

    n_all, s_u, s_uu, s_g, s_ug, s_gg = size, u.sum(), (u * u).sum(), g.sum(), (u * g).sum(), (g * g).sum()
    # knee at u[k]; hinge non-zero for j > k
    k = np.arange(2, size - 3)
    tail0 = (size - 1 - k).astype(np.float64)
    tail1 = suffix(u)[k + 1]
    tail2 = suffix(u * u)[k + 1]
    tailg = suffix(g)[k + 1]
    tailug = suffix(u * g)[k + 1]
    tau = u[k]
    s_h = tail1 - tau * tail0
    s_hh = tail2 - 2 * tau * tail1 + tau * tau * tail0
    s_uh = tail2 - tau * tail1
    s_hg = tailug - tau * tailg
    m = np.empty((k.size, 3, 3))
    m[:, 0, 0] = n_all
    m[:, 0, 1] = m[:, 1, 0] = s_u
    m[:, 1, 1] = s_uu
    m[:, 0, 2] = m[:, 2, 0] = s_h
    m[:, 1, 2] = m[:, 2, 1] = s_uh
    m[:, 2, 2] = s_hh
    rhs = np.stack([np.full(k.size, s_g), np.full(k.size, s_ug), s_hg], axis=1)
    coef = np.linalg.solve(m, rhs[..., None])[..., 0]
    rss = s_gg - np.einsum("ij,ij->i", coef, rhs)
    best = int(np.argmin(rss))

    def exact_rss(knee: float) -> float:
        basis = np.stack([np.ones(size), u, np.maximum(0.0, u - knee)], axis=1)
        _, residual, _, _ = np.linalg.lstsq(basis, g, rcond=None)
        return float(residual[0]) if residual.size else 0.0

    lo = u[k[best] - 1]
    hi = u[k[best] + 1]
    refined = minimize_scalar(exact_rss, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    knee = float(refined.x) if refined.fun <= exact_rss(u[k[best]]) else float(u[k[best]])
    basis = np.stack([np.ones(size), u, np.maximum(0.0, u - knee)], axis=1)
    c, *_ = np.linalg.lstsq(basis, g, rcond=None)
    residual = g - basis @ c
    slope_scale = f_scale / t_scale
    return TwoSegmentFit(
        t_break_s=float(t_mid + knee * t_scale),
        slope_before_n_s=float(c[1] * slope_scale),
        slope_after_n_s=float((c[1] + c[2]) * slope_scale),
        rms_residual_n=float(np.sqrt(np.mean(residual**2)) * f_scale),
    )


def estimate_collision(t_s: ArrayLike, force_n: ArrayLike, half_width: int = 20) -> TwoSegmentFit:
    """Estimate the collision from the force curve alone (see :func:`estimate_collision_time`).

    Returns the final (local) two-segment fit, whose slopes tell how clear
    the knee is: similar slopes mean there is no collision to find.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    fit = fit_two_segments(t, f)
    if half_width < 3 or t.size <= 2 * half_width + 1:
        return fit
    previous: tuple[int, int] | None = None
    for _ in range(5):
        i = int(np.searchsorted(t, fit.t_break_s))
        first = min(max(0, i - half_width), t.size - 2 * half_width - 1)
        window = (first, first + 2 * half_width + 1)
        if window == previous:
            break
        previous = window
        fit = fit_two_segments(t[window[0] : window[1]], f[window[0] : window[1]])
    return fit


def estimate_collision_time(t_s: ArrayLike, force_n: ArrayLike, half_width: int = 20) -> float:
    """Estimate the collision time from the force curve alone, s.

    The paper's "inflection point of the curve": the knee of the best
    continuous two-segment linear fit (:func:`fit_two_segments`) of the whole
    record, then refitted on the ``half_width`` samples either side of it
    (the paper fits 20 points on each side, Sec. 4.1), which keeps the
    curvature of the contact force (Eq. 5) from pulling the knee early. The
    local refit is repeated while its window moves (at most 5 times).

    It is an estimate (typically within a sample or two on clean curves): pass
    the true time when it is known.
    """
    return estimate_collision(t_s, force_n, half_width).t_break_s
