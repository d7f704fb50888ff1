"""Test helpers that observe the system from outside (not through the project's own links)."""

from __future__ import annotations

import socket


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: SCHED_FIFO priority of the rig and the slave in load-sensitive process tests (as the demo runs them)
RT_PRIORITY = 10


def rt_argv(priority: int = RT_PRIORITY) -> list[str]:
    """``--rt-priority N`` for a rig or slave process when this user may run SCHED_FIFO, else [].

    The real-time parts run so in deployment (docs/safety.md, "Real-time process"); on a host loaded by
    other jobs at normal priority the rig and the slave miss their periods, the slave's watchdogs hold
    the axis (correctly) and a test never reaches the situation it is about.
    """
    from teleop.core.realtime import realtime_refusal

    return ["--rt-priority", str(priority)] if realtime_refusal(priority) is None else []
