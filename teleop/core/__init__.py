"""The kernel's bottom half: what every package of the project may import.

- :mod:`teleop.core.errors`: ``UserError`` / ``ConfigError`` (one line, exit 2).
- :mod:`teleop.core.validation`: the one validator of numbers in config dataclasses.
- :mod:`teleop.core.jsonable`: JSON has no NaN/inf; the one conversion to ``null``.
- :mod:`teleop.core.parallel`: map a function over cases (process pool or dask).
- :mod:`teleop.core.realtime`: deadline loop, loop statistics, real-time priority.
- :mod:`teleop.core.frozen`: a cheaper ``__init__`` for the frozen messages built every period.
- :mod:`teleop.core.blas`: one BLAS thread per process (the command line asks before numpy loads).

Rule (enforced by tests/test_layers.py): modules here import only the standard
library, numpy and each other; nothing else of the project.
"""
