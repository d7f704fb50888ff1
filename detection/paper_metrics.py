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

    Model ``F = c0 + c1·t + c2·max(0, t − τ)``. Every knee between samples
    is scored at once in O(N): with ``r`` the residual of the straight-line
    fit, adding the hinge ``h`` lowers the squared error by
    ``(h·r)² / |h⊥|²`` (``h⊥``: ``h`` minus its projection on the line), and
    both terms come from prefix sums. Sums are taken over the *shorter* side of
    the knee, relative to that end of the record, so a knee a few samples from
    either end of a long record is scored as accurately as one in the middle.
    The best knee is then refined continuously between its neighbours. At least
    3 samples lie on each side of the knee.

    Parameters
    ----------
    t_s, force_n : array_like
        A force record, strictly increasing time, >= 6 samples. It should span
        the approach and the contact only (like the paper's Fig. 9); a record
        that also contains the pull-away phase has a stronger knee there.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    size = t.size
    if size < 6:
        raise ValueError(f"a two-segment fit needs at least 6 samples, got {size}")
    # centre and scale: u in [-1, 1], g of unit spread
    t_mid = 0.5 * (t[0] + t[-1])
    t_scale = 0.5 * (t[-1] - t[0])
    u = (t - t_mid) / t_scale
    f_scale = float(np.std(f)) or 1.0
    g = (f - f.mean()) / f_scale
    scorer = _KneeScorer(u, g)
    # coarse: knee at sample s-1, hinge non-zero from sample s on
    starts = np.arange(3, size - 2)
    scores = scorer.scores(starts, u[starts - 1])
    best = int(starts[np.argmax(scores)])
    # fine: the knee anywhere in the two intervals around that sample, by
    # zooming a 65-point grid three times (to ~1/64³ of a sample interval)
    knee, knee_score = float(u[best - 1]), float(scores.max())
    for s in (best - 1, best):
        if not 3 <= s <= size - 3:
            continue
        lo, hi = float(u[s - 1]), float(u[s])
        for _ in range(3):
            taus = np.linspace(lo, hi, 65)
            fine = scorer.scores(np.full(taus.size, s), taus)
            k = int(np.argmax(fine))
            if fine[k] > knee_score:
                knee, knee_score = float(taus[k]), float(fine[k])
            step = (hi - lo) / 64
            lo, hi = max(float(u[s - 1]), taus[k] - step), min(float(u[s]), taus[k] + step)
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


class _KneeScorer:
    """Error reduction of adding a hinge ``max(0, u − τ)`` to a straight-line fit of ``g``."""

    def __init__(self, u: FloatArray, g: FloatArray) -> None:
        n = u.size
        self.n = n
        self.u0, self.u_end = float(u[0]), float(u[-1])
        mean_u = float(u.mean())
        uc = u - mean_u
        self.suu = float(np.dot(uc, uc))
        r = g - g.mean() - uc * (float(np.dot(uc, g)) / self.suu)  # residual of the line fit
        self.d_head = self.u0 - mean_u
        self.d_tail = self.u_end - mean_u

        def prefix(values: FloatArray) -> FloatArray:  # sums over j < s, index s
            out = np.empty(n + 1)
            out[0] = 0.0
            np.cumsum(values, out=out[1:])
            return out

        def suffix(values: FloatArray) -> FloatArray:  # sums over j >= s, index s
            out = np.empty(n + 1)
            out[n] = 0.0
            np.cumsum(values[::-1], out=out[n - 1 :: -1] if n else out[:0])
            return out

        uo = u - self.u0  # >= 0, small near the start
        ue = u - self.u_end  # <= 0, small near the end
        self.h1, self.h2, self.hr0, self.hr1 = prefix(uo), prefix(uo * uo), prefix(r), prefix(uo * r)
        self.t1, self.t2, self.tr0, self.tr1 = suffix(ue), suffix(ue * ue), suffix(r), suffix(ue * r)

    def scores(self, tail_start: NDArray[np.intp], tau: FloatArray) -> FloatArray:
        """``(h·r)² / |h⊥|²`` for hinges at ``tau`` that are non-zero from ``tail_start`` on."""
        n = self.n
        s = np.asarray(tail_start)
        head = s < n - s
        num = np.empty(s.size)
        den = np.empty(s.size)
        # shorter side is the head: h = (u − τ) + p, p = τ − u on the head; the
        # line part is in the span, so h⊥ = p⊥ and h·r = p·r
        hs = s[head]
        m = hs.astype(np.float64)
        to = tau[head] - self.u0
        h1, h2 = self.h1[hs], self.h2[hs]
        sp = to * m - h1
        spp = to * to * m - 2.0 * to * h1 + h2
        sup = (to * h1 - h2) + self.d_head * sp
        num[head] = to * self.hr0[hs] - self.hr1[hs]
        den[head] = spp - sp * sp / n - sup * sup / self.suu
        # shorter side is the tail: h = u − τ there
        ts = s[~head]
        m = (n - ts).astype(np.float64)
        te = tau[~head] - self.u_end
        t1, t2 = self.t1[ts], self.t2[ts]
        sh = t1 - te * m
        shh = t2 - 2.0 * te * t1 + te * te * m
        suh = (t2 - te * t1) + self.d_tail * sh
        num[~head] = self.tr1[ts] - te * self.tr0[ts]
        den[~head] = shh - sh * sh / n - suh * suh / self.suu
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where(den > 0.0, num * num / den, 0.0)
        return score


def push_extreme_index(force_n: ArrayLike, head: int = 5) -> int:
    """Index of the sample farthest from the record's start value: where the push stopped.

    In a reduction the force moves away from its starting value while the axis
    pushes (through tissue, then faster on bone contact) and turns back once
    the push stops — the slave's collision clamp, the operator letting go, a
    pull-away. That turning point (the peak contact force, a trough when the
    push drives Fz down) is the strongest knee of the whole record, but it is
    not the collision: the collision is the steepening before it. The start
    value is the median of the first ``head`` samples (sensor noise).
    """
    f = np.asarray(force_n, dtype=np.float64)
    if f.size == 0:
        return 0
    start = float(np.median(f[: max(1, head)]))
    return int(np.argmax(np.abs(f - start)))


def estimate_collision(t_s: ArrayLike, force_n: ArrayLike, half_width: int = 20) -> TwoSegmentFit:
    """Estimate the collision from the force curve alone (see :func:`estimate_collision_time`).

    Returns the final (local) two-segment fit, whose slopes tell how clear
    the knee is: similar slopes mean there is no collision to find.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    end = push_extreme_index(f) + 1
    stopped = end < t.size - 3  # the push stopped (and the force turned back) before the record ended
    if stopped and end >= 2 * 3 + 1:  # enough to fit either side of a knee: cut where the push stopped
        t, f = t[:end], f[:end]
    fit = _refine_locally(t, f, fit_two_segments(t, f), half_width)
    if stopped and t.size > 2 * half_width + 1:
        # A stop soon after contact (the slave's clamp: tens of ms) leaves the contact's steep
        # segment short, and a longer record's strongest knee is then elsewhere (where the axis
        # started moving). The collision is the knee just before the stop where the force
        # steepens most toward the push: try it, keep whichever knee steepens more.
        direction = 1.0 if f[-1] >= float(np.median(f[:5])) else -1.0
        tail = slice(t.size - 2 * half_width - 1, t.size)
        late = _refine_locally(t, f, fit_two_segments(t[tail], f[tail]), half_width)
        if _steepening(late, direction) > _steepening(fit, direction):
            fit = late
    return fit


def _steepening(fit: TwoSegmentFit, direction: float) -> float:
    """How much steeper toward the push (``direction`` +1 or -1) the force gets at the knee, N/s."""
    return direction * (fit.slope_after_n_s - fit.slope_before_n_s)


def _refine_locally(t: FloatArray, f: FloatArray, fit: TwoSegmentFit, half_width: int) -> TwoSegmentFit:
    """Refit on the ``half_width`` samples either side of the knee while that window moves (at most 5 times)."""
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
    continuous two-segment linear fit (:func:`fit_two_segments`) of the
    record up to where the push stopped (:func:`push_extreme_index`: a
    recording that goes on past the clamp has its strongest knee there, not
    at the contact), then refitted on the ``half_width`` samples either side of it
    (the paper fits 20 points on each side, Sec. 4.1), which keeps the
    curvature of the contact force (Eq. 5) from pulling the knee early. The
    local refit is repeated while its window moves (at most 5 times).

    It is an estimate (typically within a sample or two on clean curves): pass
    the true time when it is known.
    """
    return estimate_collision(t_s, force_n, half_width).t_break_s
