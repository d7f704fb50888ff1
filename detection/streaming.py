"""Streaming slope-ratio detector: one force sample in, one result out, O(1).

Same window convention and Eq. 11 rule as :mod:`detection.curves`, sample by
sample, for the slave's force stream.

Numerics
--------
The ring buffer (a+b+2 samples) holds, per sample, cumulative sums of the
*centred* values ``x = t − t_ref``, ``y = F − F_ref`` (Σx, Σy, Σx², Σxy);
a window's sums are the difference of two entries, so each sample costs a
constant number of additions whatever a and b are. Every a+b+2 samples the
reference moves to the newest sample and the cumulative sums of the ring are
recomputed from its raw samples. This keeps ``|x|`` within about two window
spans, so Eq. 8 never cancels catastrophically (even with ``t`` near 1e9 s or
a force offset of kilonewtons), and the cumulative sums never run over more
than 2(a+b+2) samples, so rounding cannot accumulate over hours of data. The
recompute costs O(a+b) once per a+b+2 samples: amortised O(1).
"""

from __future__ import annotations

import math
from itertools import accumulate
from typing import NamedTuple, NoReturn

from detection.errors import InvalidSampleError
from detection.params import SlopeRatioParams

_NAN = math.nan


class SlopeRatioResult(NamedTuple):
    """The detector's output for one sample (immutable).

    A :class:`typing.NamedTuple` rather than a frozen dataclass: it is built
    once per sample on the slave's hot path, and constructing one costs about
    0.3 µs against 0.75 µs for a frozen slotted dataclass (a fifth of the
    whole update). Fields are read by name; use ``_replace`` / ``_asdict``
    where a dataclass would use ``dataclasses.replace`` / ``asdict``.

    Attributes
    ----------
    t_s : float
        The sample's time, seconds.
    k_anew, k_ba : float
        Slopes of the newest and the older window, N/s (NaN until full).
    kr : float
        Raw ratio, Eq. 10 (NaN until ``ready``).
    kr_opt : float
        Optimised ratio, Eq. 11 (0 until ``ready``).
    collision : bool
        The detection curve (``kr_opt``, or ``kr`` when the detector is
        unoptimised) is at or above the threshold at this sample.
    ready : bool
        Both windows are full (sample index >= a+b).
    blanked : bool
        ``kr_opt`` is 0 because of a blanking span (Eq. 11, ``|K_ba| < A``).
    index : int
        0-based index of the sample since construction or :meth:`reset`.
    """

    t_s: float
    k_anew: float
    k_ba: float
    kr: float
    kr_opt: float
    collision: bool
    ready: bool
    blanked: bool
    # The field shadows tuple.index(); it is the public name and read by name only,
    # so mypy's NamedTuple-vs-tuple override check is silenced for this one line.
    index: int  # type: ignore[assignment]


#: builds a result from a tuple without NamedTuple.__new__'s argument handling
_make_result = tuple.__new__


class SlopeRatioDetector:
    """Streaming slope-ratio bone collision detector (paper Sec. 2.2).

    Parameters
    ----------
    a, b : int
        Window lengths in samples (>= 2): ``K_anew`` over samples ``i−a … i``,
        ``K_ba`` over ``i−a−b … i−a``.
    min_slope : float
        The paper's A in N/s (>= 0).
    threshold : float
        Collision when the detection curve is >= threshold (> 0).
    optimized : bool
        Threshold ``KR_opt`` (Eq. 11) or the raw ``KR`` (Eq. 10).

    Examples
    --------
    >>> det = SlopeRatioDetector()
    >>> result = det.update(0.0, 3.2)
    >>> result.ready
    False
    """

    __slots__ = (
        "_params",
        "_cfg",
        "_cap",
        "_t",
        "_f",
        "_cum",
        "_count",
        "_t_last",
        "_t_ref",
        "_f_ref",
        "_blank_until",
    )

    def __init__(
        self,
        a: int = 5,
        b: int = 40,
        min_slope: float = 0.1,
        threshold: float = 10.0,
        optimized: bool = True,
    ) -> None:
        params = SlopeRatioParams(a=a, b=b, min_slope_n_s=min_slope, threshold=threshold, optimized=optimized)
        self._params = params
        # samples i-a-b-1 … i: the oldest one is still needed to leave the older window
        self._cap = params.a + params.b + 2
        # one tuple, unpacked once per sample: cheaper than eight attribute reads
        self._cfg = (
            params.a,
            params.b,
            self._cap,
            1.0 / (params.a + 1),
            1.0 / (params.b + 1),
            params.min_slope_n_s,
            params.threshold,
            params.optimized,
        )
        self.reset()

    @classmethod
    def from_params(cls, params: SlopeRatioParams) -> SlopeRatioDetector:
        """A detector configured by a :class:`SlopeRatioParams`."""
        return cls(params.a, params.b, params.min_slope_n_s, params.threshold, params.optimized)

    @property
    def params(self) -> SlopeRatioParams:
        return self._params

    @property
    def samples_seen(self) -> int:
        """Samples accepted since construction or the last :meth:`reset`."""
        return self._count

    def copy(self) -> SlopeRatioDetector:
        """An independent detector in the same state (e.g. to try samples without committing)."""
        other = SlopeRatioDetector.__new__(SlopeRatioDetector)
        for name in self.__slots__:
            value = getattr(self, name)
            setattr(other, name, list(value) if isinstance(value, list) else value)
        return other

    def reset(self) -> None:
        """Forget all samples (e.g. after a gap in the force stream)."""
        cap = self._cap
        self._t = [0.0] * cap
        self._f = [0.0] * cap
        #: per slot, cumulative Σx, Σy, Σx², Σx·y of the centred samples from the
        #: oldest sample kept at the last rebase up to this slot's sample
        self._cum: list[tuple[float, float, float, float]] = [(0.0, 0.0, 0.0, 0.0)] * cap
        self._count = 0
        self._t_last = -math.inf
        self._t_ref = 0.0
        self._f_ref = 0.0
        self._blank_until = 0

    def update(self, t_s: float, force_n: float) -> SlopeRatioResult:
        """Add one sample and return the detector's output for it.

        Parameters
        ----------
        t_s : float
            Sample time in seconds; must be later than the previous sample's.
        force_n : float
            Force in newtons; must be finite.

        Raises
        ------
        InvalidSampleError
            Non-finite time or force, or time not after the previous sample.
            The detector's state is left unchanged.
        """
        t = float(t_s)
        f = float(force_n)
        # one test for the common case: x - x == 0 is False for NaN and ±inf
        if not (t > self._t_last and f - f == 0.0 and t - t == 0.0):
            self._refuse(t, f)
        a, b, cap, inv_na, inv_nb, min_slope, threshold, optimized = self._cfg
        i = self._count
        slot = i % cap
        self._t[slot] = t
        self._f[slot] = f
        self._t_last = t
        self._count = i + 1
        cum = self._cum
        if slot == 0:  # every cap samples, starting with the first
            self._rebase(i)
            cx, cy, cxx, cxy = cum[0]
        else:
            x = t - self._t_ref
            y = f - self._f_ref
            px, py, pxx, pxy = cum[slot - 1]
            cx = px + x
            cy = py + y
            cxx = pxx + x * x
            cxy = pxy + x * y
            cum[slot] = (cx, cy, cxx, cxy)
        if i < a:
            return _make_result(SlopeRatioResult, (t, _NAN, _NAN, _NAN, 0.0, False, False, False, i))
        # window sums are differences of the cumulative sums; C(-1) = 0
        if i > a:
            ox, oy, oxx, oxy = cum[(i - a - 1) % cap]
            a1 = cx - ox
            a2 = cxx - oxx
            af = cy - oy
            axy = cxy - oxy
        else:
            a1, a2, af, axy = cx, cxx, cy, cxy
        # Eq. 8 from the centred sums (inlined: this is the hot path)
        mean_x = a1 * inv_na
        sxx = a2 - a1 * mean_x
        k_anew = (axy - af * mean_x) / sxx if sxx > 0.0 else _NAN
        if i < a + b:
            return _make_result(SlopeRatioResult, (t, k_anew, _NAN, _NAN, 0.0, False, False, False, i))
        nx, ny, nxx, nxy = cum[(i - a) % cap]
        if i > a + b:
            ox, oy, oxx, oxy = cum[(i - a - b - 1) % cap]
            b1 = nx - ox
            b2 = nxx - oxx
            bf = ny - oy
            bxy = nxy - oxy
        else:
            b1, b2, bf, bxy = nx, nxx, ny, nxy
        mean_x = b1 * inv_nb
        sxx = b2 - b1 * mean_x
        k_ba = (bxy - bf * mean_x) / sxx if sxx > 0.0 else _NAN
        if k_ba != 0.0:
            kr = k_anew / k_ba
        elif k_anew == 0.0 or k_anew != k_anew:
            kr = _NAN
        else:
            kr = math.copysign(math.inf, k_anew)
        blanked = False
        if i < self._blank_until:
            kr_opt = 0.0
            blanked = True
        elif k_ba != k_ba:  # degenerate window (cannot happen with increasing time)
            kr_opt = 0.0
        elif abs(k_ba) < min_slope or k_ba == 0.0:
            kr_opt = 0.0
            blanked = True
            self._blank_until = i + b
        elif k_ba * k_anew < 0.0 or kr != kr:
            kr_opt = 0.0
        else:
            kr_opt = kr
        level = kr_opt if optimized else kr
        return _make_result(SlopeRatioResult, (t, k_anew, k_ba, kr, kr_opt, level >= threshold, True, blanked, i))

    def _refuse(self, t: float, f: float) -> NoReturn:
        if not (math.isfinite(f) and math.isfinite(t)):
            raise InvalidSampleError(f"sample at t = {t!r} s: non-finite value (t_s = {t!r}, force_n = {f!r})")
        raise InvalidSampleError(f"sample at t = {t!r} s is not after the previous sample at {self._t_last!r} s")

    def _rebase(self, i: int) -> None:
        """Make sample ``i`` the reference and recompute the cumulative sums of the ring.

        Cumulative sums restart at the oldest sample still needed
        (``i − a − b − 1``), so every window difference after this rebase and
        before the next one is between entries computed from that start.
        """
        a, b, cap = self._cfg[:3]
        ts, fs = self._t, self._f
        t_ref = self._t_ref = ts[i % cap]
        f_ref = self._f_ref = fs[i % cap]
        slots = [j % cap for j in range(max(0, i - a - b - 1), i + 1)]
        xs = [ts[s] - t_ref for s in slots]
        ys = [fs[s] - f_ref for s in slots]
        rows = zip(
            accumulate(xs),
            accumulate(ys),
            accumulate([x * x for x in xs]),
            accumulate([x * y for x, y in zip(xs, ys)]),
        )
        cum = self._cum
        for s, row in zip(slots, rows):
            cum[s] = row
