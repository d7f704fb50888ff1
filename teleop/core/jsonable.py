"""JSON has no NaN or infinity: the one conversion of non-finite numbers to ``null``.

Reports, telemetry records and scores carry ``math.nan`` for "not measured"
(no contact, no detection); :func:`json.dumps` would write the invalid token
``NaN``. Convert with :func:`finite_or_none` (one number) or :func:`json_safe`
(a nested structure) and dump with ``allow_nan=False`` so a missed one fails
loudly instead of writing a file other tools cannot read.
"""

from __future__ import annotations

import math
from typing import Any, SupportsFloat


def finite_or_none(x: SupportsFloat | None, ndigits: int | None = None) -> float | None:
    """``float(x)`` (rounded to ``ndigits`` if given), or ``None`` when ``x`` is None, NaN or ±inf.

    Accepts numpy scalars and ints; the result is always a plain ``float`` or ``None``.
    """
    if x is None:
        return None
    v = float(x)
    if not math.isfinite(v):
        return None
    return v if ndigits is None else round(v, ndigits)


def json_safe(x: Any) -> Any:
    """A copy of ``x`` with every non-finite float (at any depth in dicts, lists, tuples) as ``None``.

    Other values are returned unchanged (tuples become lists, as JSON would make them).
    """
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x
