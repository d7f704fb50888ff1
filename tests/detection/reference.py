"""Brute-force references for the detector tests: numpy.polyfit per window, Eq. 11 per sample."""

from __future__ import annotations

import numpy as np


def polyfit_slope(t: np.ndarray, f: np.ndarray) -> float:
    # centring is part of a sound reference: polyfit on raw t ≈ 1e9 is ill-conditioned
    return float(np.polyfit(t - t.mean(), f - f.mean(), 1)[0])


def reference_curves(t, f, a: int, b: int, min_slope: float) -> dict[str, np.ndarray]:
    """The issue's definition, literally: windows, Eq. 10, Eq. 11 in a sequential loop."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    n = t.size
    k_anew = np.full(n, np.nan)
    k_ba = np.full(n, np.nan)
    for i in range(n):
        if i >= a:
            k_anew[i] = polyfit_slope(t[i - a : i + 1], f[i - a : i + 1])
        if i >= a + b:
            k_ba[i] = polyfit_slope(t[i - a - b : i - a + 1], f[i - a - b : i - a + 1])
    kr = np.full(n, np.nan)
    kr_opt = np.zeros(n)
    blanked = np.zeros(n, dtype=bool)
    blank_until = 0
    for i in range(a + b, n):
        if k_ba[i] != 0:
            kr[i] = k_anew[i] / k_ba[i]
        else:
            kr[i] = np.nan if k_anew[i] == 0 else np.copysign(np.inf, k_anew[i])
        if i < blank_until:
            blanked[i] = True
        elif abs(k_ba[i]) < min_slope or k_ba[i] == 0:
            blanked[i] = True
            blank_until = i + b
        elif k_ba[i] * k_anew[i] < 0:
            pass
        else:
            kr_opt[i] = kr[i]
    return {"k_anew": k_anew, "k_ba": k_ba, "kr": kr, "kr_opt": kr_opt, "blanked": blanked}


def assert_close_scaled(actual, expected, rtol: float = 1e-9, scale: float | None = None) -> None:
    """``|actual − expected| <= rtol·(|expected| + scale)``, NaN where expected is NaN.

    ``scale`` (default: median |expected|) keeps a pure relative test from
    failing at zero crossings, where any rounding is "infinitely" relative.
    """
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    np.testing.assert_array_equal(np.isnan(actual), np.isnan(expected))
    m = ~np.isnan(expected)
    if not m.any():
        return
    if scale is None:
        scale = float(np.median(np.abs(expected[m])))
    err = np.abs(actual[m] - expected[m])
    bound = rtol * (np.abs(expected[m]) + scale)
    worst = int(np.argmax(err / bound))
    assert np.all(err <= bound), (
        f"max scaled error {err[worst] / (np.abs(expected[m][worst]) + scale):.3g} > {rtol:g} "
        f"at {np.flatnonzero(m)[worst]}: {actual[m][worst]!r} vs {expected[m][worst]!r}"
    )


def signal(kind: str, n: int, rng: np.random.Generator, *, t0: float = 0.0, f0: float = 0.0, dt: float = 0.01,
           jitter: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Test signals: ``random`` (random walk), ``piecewise`` (linear pieces + small noise), ``approach``
    (tissue slope then a steep contact, like the paper's curves)."""
    steps = dt * (1.0 + jitter * rng.uniform(-1.0, 1.0, n))
    t = t0 + np.concatenate(([0.0], np.cumsum(steps[1:])))
    u = t - t0
    if kind == "random":
        f = np.cumsum(rng.normal(0.0, 0.05, n))
    elif kind == "piecewise":
        knots = np.sort(rng.uniform(u[0], u[-1], 4))
        slopes = rng.uniform(-3.0, 3.0, 5)
        f = slopes[0] * u
        for k, s in zip(knots, np.diff(slopes)):
            f = f + s * np.maximum(0.0, u - k)
        f = f + rng.normal(0.0, 1e-3, n)
    elif kind == "approach":
        tc = u[int(0.7 * n)]
        f = 3.0 - 0.2 * u - 8.0 * np.maximum(0.0, u - tc) + rng.normal(0.0, 0.004, n)
    else:
        raise ValueError(kind)
    return t, f0 + f
