"""Least-squares slope of a force curve over sliding windows (paper Eq. 8, 9).

Timestamps may be non-uniform. Slopes are in N/s when ``t`` is in seconds and
``f`` in newtons.

Numerics
--------
Eq. 8 written with raw sums (``Σt·F − Σt·ΣF/n``) cancels catastrophically when
``t`` is large (a Unix time of 1e9 s) or ``F`` carries a large offset. Every
function here works on *centred* values instead: the sliding sums are taken of
``t − t_ref`` and ``F − F_ref`` with a reference close to the window (the
centre of a short block of samples), so the subtraction in Eq. 8 loses at most
a couple of digits, independent of the absolute time or force level.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: window ends per block of the offline computation. Each block is centred on
#: its own reference; larger blocks amortise the block overlap better but grow
#: the centred values (and so the cancellation in Eq. 8) linearly.
_BLOCK = 128
#: blocks processed per numpy pass (~16k samples: the stacked temporaries
#: stay within a few MB of cache)
_BLOCKS_PER_CHUNK = 128


def ls_slope(t_s: ArrayLike, force_n: ArrayLike) -> float:
    """Least-squares slope of one window (Eq. 8), centred for accuracy.

    Parameters
    ----------
    t_s, force_n : array_like
        At least two points with distinct times.

    Returns
    -------
    float
        Slope in N/s.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    dt = t - t.mean()
    return float(np.dot(dt, f - f.mean()) / np.dot(dt, dt))


def ls_slope_std(t_s: ArrayLike, force_n: ArrayLike) -> float:
    """Standard deviation of the least-squares slope of one window (Eq. 9).

    Parameters
    ----------
    t_s, force_n : array_like
        At least three points with distinct times.

    Returns
    -------
    float
        ``sqrt(Σ(F − F̂)² / ((n − 2) Σ(t − t̄)²))`` in N/s.
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(force_n, dtype=np.float64)
    n = t.size
    if n < 3:
        raise ValueError(f"Eq. 9 needs at least 3 points, got {n}")
    dt = t - t.mean()
    df = f - f.mean()
    sxx = float(np.dot(dt, dt))
    k = float(np.dot(dt, df)) / sxx
    residual = df - k * dt
    return float(np.sqrt(np.dot(residual, residual) / ((n - 2) * sxx)))


@overload
def windowed_slopes(
    t_s: ArrayLike, force_n: ArrayLike, lengths: Sequence[int], *, with_std: Literal[False] = False
) -> list[FloatArray]: ...
@overload
def windowed_slopes(
    t_s: ArrayLike, force_n: ArrayLike, lengths: Sequence[int], *, with_std: Literal[True]
) -> list[tuple[FloatArray, FloatArray]]: ...
@overload
def windowed_slopes(
    t_s: ArrayLike, force_n: ArrayLike, lengths: Sequence[int], *, with_std: bool
) -> list[FloatArray] | list[tuple[FloatArray, FloatArray]]: ...
def windowed_slopes(
    t_s: ArrayLike,
    force_n: ArrayLike,
    lengths: Sequence[int],
    *,
    with_std: bool = False,
) -> list[FloatArray] | list[tuple[FloatArray, FloatArray]]:
    """Least-squares slopes over trailing windows of several lengths, vectorised.

    For every sample ``i`` and every ``n`` in ``lengths`` the slope (Eq. 8) of
    samples ``i−n+1 … i`` (n points, ending at ``i``); NaN for ``i < n−1``.

    Parameters
    ----------
    t_s, force_n : array_like
        1-D arrays of equal length; ``t_s`` strictly increasing (not checked
        here: see :func:`detection.curves.check_curve`).
    lengths : sequence of int
        Window lengths in points, each >= 2 (>= 3 with ``with_std``).
    with_std : bool
        Also return the slope's standard deviation (Eq. 9) per window.

    Returns
    -------
    list
        One array per length, in the order given (a ``(slope, std)`` pair of
        arrays per length when ``with_std``).

    Notes
    -----
    The samples are cut into blocks of ``_BLOCK`` window ends, each extended
    backwards by ``max(lengths) − 1`` samples and centred on its own middle
    sample; windowed sums are differences of cumulative sums within a block.
    Cost is O(N) independent of the window lengths; the error of the slopes
    is ~1e-12 of the curve's typical slope for any absolute time and force
    offset. The standard deviations are computed from explicit residuals
    (O(N·n)).
    """
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    f = np.ascontiguousarray(force_n, dtype=np.float64)
    if t.ndim != 1 or t.shape != f.shape:
        raise ValueError(f"t_s and force_n must be 1-D and of equal length, got {t.shape} and {f.shape}")
    lengths = [int(n) for n in lengths]
    if not lengths or min(lengths) < (3 if with_std else 2):
        raise ValueError(f"window lengths must be >= {3 if with_std else 2} points, got {lengths}")
    size = t.size
    outputs = [np.full(size, np.nan) for _ in lengths]
    stds = [np.full(size, np.nan) for _ in lengths] if with_std else []
    if size == 0:
        return [(o, s) for o, s in zip(outputs, stds)] if with_std else outputs

    overlap = max(lengths) - 1
    width = _BLOCK + overlap
    n_blocks = -(-size // _BLOCK)
    # Front padding makes every block the same shape; windows that touch the
    # padding are overwritten with NaN at the end.
    padded_size = n_blocks * _BLOCK + overlap
    tp = np.empty(padded_size)
    fp = np.empty(padded_size)
    tp[:overlap] = t[0]
    fp[:overlap] = f[0]
    tp[overlap : overlap + size] = t
    fp[overlap : overlap + size] = f
    tp[overlap + size :] = t[-1]
    fp[overlap + size :] = f[-1]
    rows_t = np.lib.stride_tricks.sliding_window_view(tp, width)[::_BLOCK]
    rows_f = np.lib.stride_tricks.sliding_window_view(fp, width)[::_BLOCK]

    # Windows reaching into the padding divide 0 by 0; they are discarded.
    with np.errstate(invalid="ignore", divide="ignore"):
        for start in range(0, n_blocks, _BLOCKS_PER_CHUNK):
            stop = min(start + _BLOCKS_PER_CHUNK, n_blocks)
            _slopes_of_blocks(
                rows_t[start:stop],
                rows_f[start:stop],
                lengths,
                overlap,
                [o[start * _BLOCK : stop * _BLOCK] for o in outputs],
            )
    for n, out in zip(lengths, outputs):
        out[: n - 1] = np.nan
    for n, out in zip(lengths, stds):
        if size >= n:
            _direct_std(t, f, n, out)
    return [(o, s) for o, s in zip(outputs, stds)] if with_std else outputs


def _slopes_of_blocks(
    rows_t: FloatArray,
    rows_f: FloatArray,
    lengths: list[int],
    overlap: int,
    outputs: list[FloatArray],
) -> None:
    """Fill ``outputs`` (flat views, one per length) for a stack of blocks."""
    n_rows, width = rows_t.shape
    centre = width // 2
    # Layout (series, position in block, block): the cumulative sum runs along
    # the middle axis, so each step is one contiguous vector add across all
    # blocks (SIMD) instead of a serial scan per block. The four centred series
    # x, y, x², x·y are stacked so one cumsum and one difference per window
    # length serve all of them.
    series = np.empty((4, width, n_rows))
    x, y, xx, xy = series
    np.subtract(rows_t.T, rows_t[:, centre], out=x)
    np.subtract(rows_f.T, rows_f[:, centre], out=y)
    np.multiply(x, x, out=xx)
    np.multiply(x, y, out=xy)
    # cumulative sums with a leading zero row: window sum = c[p+1] - c[p+1-n]
    sums = np.empty((4, width + 1, n_rows))
    sums[:, 0, :] = 0.0
    np.cumsum(series, axis=1, out=sums[:, 1:, :])
    hi = sums[:, overlap + 1 : width + 1, :]
    for index, n in enumerate(lengths):
        s_t, s_f, s_tt, s_tf = hi - sums[:, overlap + 1 - n : width + 1 - n, :]
        mean_t = s_t / n
        sxx = s_tt - s_t * mean_t
        sxy = s_tf - s_f * mean_t
        np.divide(sxy, sxx, out=sxy)
        out = outputs[index]
        out[:] = sxy.T.reshape(-1)[: out.size]


def _direct_std(t: FloatArray, f: FloatArray, n: int, out: FloatArray) -> None:
    """Eq. 9 per window from explicit residuals (O(N·n); diagnostics, not the hot path).

    The sliding-sum form ``Σ(F−F̄)² − K·Sxy`` cancels badly when the fit is
    good, which is exactly when Eq. 9 matters, so residuals are formed
    explicitly in chunks of windows.
    """
    tw = np.lib.stride_tricks.sliding_window_view(t, n)
    fw = np.lib.stride_tricks.sliding_window_view(f, n)
    chunk = max(1, 65536 // n)
    for start in range(0, tw.shape[0], chunk):
        dt = tw[start : start + chunk]
        dt = dt - dt.mean(axis=1, keepdims=True)
        df = fw[start : start + chunk]
        df = df - df.mean(axis=1, keepdims=True)
        sxx = np.einsum("ij,ij->i", dt, dt)
        slope = np.einsum("ij,ij->i", dt, df) / sxx
        residual = df - slope[:, None] * dt
        sse = np.einsum("ij,ij->i", residual, residual)
        out[n - 1 + start : n - 1 + start + dt.shape[0]] = np.sqrt(sse / ((n - 2) * sxx))
