"""Closed-loop consequences of each detector: peak contact force, travel after contact.

These need the slave's lockstep session (issue 5: admittance control, the
collision clamp and the supervisor driving the simulated rig). Until that
session exists this module reports the metric as not yet available, with the
reason, and the report says so.
"""

from __future__ import annotations

from collections.abc import Callable


def closed_loop_results(suite: str, progress: Callable[[str], None] | None = None) -> dict[str, object]:
    """Closed-loop results for the suite, or ``{"available": False, "reason": ...}``."""
    try:
        import teleop.session  # noqa: F401
    except ImportError:
        return {
            "available": False,
            "reason": "the closed-loop lockstep session (teleop.session, issue 5) is not in this build",
        }
    return {
        "available": False,
        "reason": "teleop.session exists but its interface is not yet wired into the evaluation",
    }
