"""A cheaper ``__init__`` for frozen, slotted dataclasses built every control period.

``@dataclass(frozen=True, slots=True)`` makes its ``__init__`` store each field
with ``object.__setattr__(self, name, value)`` (the class's own ``__setattr__``
refuses): a global lookup, an attribute lookup and a call per field, about
0.15–0.3 µs each on this machine. A lockstep period builds about ten such
messages (``AxisCommand``, ``AxisState``, ``Received``, ``OperatorCommand``,
``SlaveOutput``, ``PeriodRecord`` …), so the stores alone were a tenth of its
cost (issue 14). :func:`fast_init` replaces the generated ``__init__`` by one
that stores through each slot's own descriptor (bound once, at class creation):
the same objects, about 40 % cheaper to build, still frozen.

Only for what ``dataclasses`` generates plainly: every field in ``__init__``,
defaults as plain values (no ``default_factory``), no ``InitVar``; a
``__post_init__`` is called as before. Anything else raises TypeError when the
class is decorated. ``tests/teleop/test_frozen_init.py`` checks the result equals
the dataclass's own ``__init__`` (values, defaults, keywords, errors, frozen).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

__all__ = ["fast_init"]

T = TypeVar("T")


def fast_init(cls: type[T]) -> type[T]:
    """Decorator (above ``@dataclass(frozen=True, slots=True)``): a cheaper, equivalent ``__init__``."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"fast_init: {cls.__name__} is not a frozen, slotted dataclass")
    names: list[str] = []
    defaults: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init or f.kw_only or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"fast_init: {cls.__name__}.{f.name}: only init fields with plain defaults")
        names.append(f.name)
        if f.default is not dataclasses.MISSING:
            defaults[f.name] = f.default
        elif defaults:
            raise TypeError(f"fast_init: {cls.__name__}.{f.name}: a field without default after one with")
    if any(isinstance(v, dataclasses.InitVar) or "InitVar" in str(v)
           for v in getattr(cls, "__annotations__", {}).values()):
        raise TypeError(f"fast_init: {cls.__name__}: InitVar fields are not supported")
    # each slot's descriptor, found along the MRO (a subclass's fields may live in a base's slots)
    setters = {n: getattr(cls, n).__set__ for n in names}
    args = ", ".join(f"{n}=_d_{n}" if n in defaults else n for n in names)
    body = [f"        _s_{n}(self, {n})" for n in names]
    if hasattr(cls, "__post_init__"):
        body.append("        self.__post_init__()")
    outer = ", ".join([f"_s_{n}" for n in names] + [f"_d_{n}" for n in defaults])
    src = f"def _make({outer}):\n    def __init__(self, {args}) -> None:\n" + "\n".join(body or ["        pass"]) \
        + "\n    return __init__\n"
    namespace: dict[str, Any] = {}
    exec(src, {}, namespace)  # noqa: S102 - source built above from the class's own field names
    init = namespace["_make"](*[setters[n] for n in names], *[defaults[n] for n in defaults])
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls
