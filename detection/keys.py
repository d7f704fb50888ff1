"""The names of the registered detectors, importable without numpy (for ``--help`` and config checks).

:mod:`detection.registry` builds the detectors; it checks at import that its
keys are exactly :data:`KEYS` (and a test checks every CLI's choices against
it), so this module is the one list a command line or a configuration file
validates against.
"""

from __future__ import annotations

#: the production detector: what ``default`` means (SlaveConfig, slave, simulate, detect)
PRODUCTION = "stiffness-kalman"

#: every detector a user can name; ``default`` is an alias of :data:`PRODUCTION`, ``none`` detects nothing
KEYS: tuple[str, ...] = (
    "paper",
    "kropt-20-20",
    "kr-5-40",
    "kropt-time",
    "paper-guarded",
    "force-level",
    "window-slope",
    "cusum",
    "glr",
    "stiffness-kalman",
    "stiffness-lsq",
    "stiffness-window",
    "none",
    "default",
)

#: keys that name no detector of their own (not compared by ``evaluate`` unless asked)
ALIASES: dict[str, str] = {"default": PRODUCTION}
NONE = "none"

#: the detectors ``evaluate`` compares unless told otherwise
COMPARED: tuple[str, ...] = tuple(k for k in KEYS if k not in ALIASES and k != NONE)


def resolve(key: str) -> str:
    """The detector a key names (``default`` -> the production detector); ``ValueError`` if unknown."""
    if key not in KEYS:
        raise ValueError(f"unknown detector {key!r}; known: {', '.join(KEYS)}")
    return ALIASES.get(key, key)
