"""Least-squares line fits over sliding windows, centred for numerical safety.

Both the streaming detectors (one window at a time) and their offline
counterparts (all windows of a recording at once) call :func:`fit_lines`, so
the two agree to rounding. Time is centred on each window's own mean before
any sum is formed: timestamps of 1e9 s and force offsets of kilonewtons do not
cancel catastrophically.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

#: rows of windows processed at once by the offline functions (bounds memory)
CHUNK_ROWS = 16384


class LineFit(NamedTuple):
    """Least-squares lines, one per window (arrays broadcast over windows)."""

    slope: NDArray[np.float64]  #: N/s
    t_mean: NDArray[np.float64]  #: s, the window's mean time
    f_mean: NDArray[np.float64]  #: N, the line's value at ``t_mean``
    stt: NDArray[np.float64]  #: s^2, sum of squared centred times
    rss: NDArray[np.float64]  #: N^2, residual sum of squares
    n: int  #: points per window


def fit_lines(t: NDArray[np.float64], f: NDArray[np.float64]) -> LineFit:
    """Fit a line to each row of ``t``/``f`` (shape ``(..., n)``)."""
    n = t.shape[-1]
    t_mean = t.mean(axis=-1)
    f_mean = f.mean(axis=-1)
    tc = t - t_mean[..., None]
    fc = f - f_mean[..., None]
    stt = np.einsum("...i,...i->...", tc, tc)
    stf = np.einsum("...i,...i->...", tc, fc)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = stf / stt
    resid = fc - slope[..., None] * tc
    rss = np.einsum("...i,...i->...", resid, resid)
    return LineFit(slope, t_mean, f_mean, stt, rss, n)


def windows(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """All length-``n`` windows of ``x`` as rows (a view, no copy)."""
    return sliding_window_view(x, n)


def chunk_rows(n: int) -> int:
    """Rows per chunk for windows of ``n`` samples (about 128 K floats, 1 MB, per ``n``-wide block).

    Small enough that a statistic's temporaries stay in the core's cache: the GLR baseline
    (``n`` = eight times its window) over the full suite's 28 cases at 1 kHz took 16.7 s with
    1 M floats, 4.3 s with 128 K (2026-12-24, free machine; the curves equal bit for bit, each row
    is computed on its own).
    """
    return max(8, min(CHUNK_ROWS, (1 << 17) // max(n, 1)))
