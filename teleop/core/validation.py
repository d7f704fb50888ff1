"""One range check for the numeric fields of frozen configuration dataclasses.

Every configuration dataclass of the project validates itself in
``__post_init__``; :func:`check_number` is the shared check for the common case
"this field is a real number inside these bounds", so that every package
refuses the same inputs (bools, NaN, strings) with the same kind of one-line
:class:`~teleop.core.errors.ConfigError`::

    AdmittanceParams.mass_kg = -1 kg: must be > 0

Cross-field rules, enumerations and patterns stay with the dataclass that owns
them.
"""

from __future__ import annotations

import math
import numbers
import operator
from typing import NoReturn, SupportsIndex, cast

from teleop.core.errors import ConfigError

__all__ = ["check_number"]


def _fmt(value: float) -> str:
    # shortest round-trip text, without a trailing ".0": "0", "0.002", "1e-08", "inf"
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def check_number(
    obj: object,
    name: str,
    unit: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
    integer: bool = False,
) -> float:
    """Validate the numeric field ``obj.name`` and store it back coerced.

    Parameters
    ----------
    obj : object
        The (usually frozen) dataclass instance, inside its ``__post_init__``.
    name : str
        Field name; the error message says ``ClassName.name``.
    unit : str
        Unit for the message, e.g. ``"m/s"``, ``"Hz"``, ``"(fraction)"``.
    lo, hi : float, optional
        Bounds; ``None`` means unbounded on that side.
    lo_open, hi_open : bool
        Make the lower / upper bound exclusive (``>`` / ``<``) instead of
        inclusive (``>=`` / ``<=``).
    allow_inf : bool
        Accept ±inf (still subject to the bounds); NaN is always refused.
    integer : bool
        Require an integer (``int`` or a numpy integer; ``5.0`` is refused) and
        store an ``int``; otherwise any real number is accepted and stored as
        ``float``.

    Returns
    -------
    float or int
        The coerced value, as stored on ``obj``.

    Raises
    ------
    ConfigError
        The value is a bool, not a real number (not an integer with
        ``integer=True``), NaN, infinite without ``allow_inf``, or outside the
        bounds. The one-line message names ``ClassName.field``, the value, the
        unit and the violated bound.
    """
    value = getattr(obj, name)
    number: float | int
    shown = _shown(value)
    # bool is an int subclass: True would silently pass as 1; a plain float skips the ABC check
    if type(value) is not float and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
        _fail(obj, name, unit, shown, "must be an integer" if integer else "must be a number")
    if integer:
        if not hasattr(type(value), "__index__"):  # numpy integers yes, 5.0 no
            _fail(obj, name, unit, shown, "must be an integer")
        number = operator.index(cast(SupportsIndex, value))  # the __index__ check above narrows it
    else:
        try:
            number = float(value)
        except OverflowError:  # an integer beyond float range, e.g. 10**400 from a JSON or TOML file
            _fail(obj, name, unit, shown, "must be a finite number")
        if math.isnan(number) or (math.isinf(number) and not allow_inf):
            _fail(obj, name, unit, shown, "must not be NaN" if allow_inf else "must be a finite number")
    # messages are built only on failure: effects are validated on the render path
    if lo is not None and (number <= lo if lo_open else number < lo):
        _fail(obj, name, unit, _fmt(number) if not integer else shown, f"must be {'>' if lo_open else '>='} {_fmt(lo)}",
              _span(lo, hi, lo_open, hi_open, unit))
    if hi is not None and (number >= hi if hi_open else number > hi):
        _fail(obj, name, unit, _fmt(number) if not integer else shown, f"must be {'<' if hi_open else '<='} {_fmt(hi)}",
              _span(lo, hi, lo_open, hi_open, unit))
    object.__setattr__(obj, name, number)
    return number


def _shown(value: object, limit: int = 40) -> str:
    """``repr(value)``, cut to one short line (a file may hold a 400-digit number or a huge list)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        # not str(value): CPython refuses to format integers of more than 4300 digits
        digits = int(abs(value).bit_length() * math.log10(2)) + 1
        return f"{'-' if value < 0 else ''}an integer of ~{digits} digits"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _span(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, unit: str) -> str:
    if lo is None or hi is None:
        return ""
    return f" (range {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}{' ' + unit if unit else ''})"


def _fail(obj: object, name: str, unit: str, shown: str, rule: str, span: str = "") -> NoReturn:
    unit_text = f" {unit}" if unit else ""
    raise ConfigError(f"{type(obj).__name__}.{name} = {shown}{unit_text}: {rule}{span}")
