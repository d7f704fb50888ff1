"""One BLAS thread per process: the project's matrices are tiny, its parallelism is processes.

OpenBLAS (numpy's and scipy's wheels each bring one) starts a thread per core
and, after every threaded call, keeps those threads spinning for a while in
case another call follows. The project's linear algebra is a handful of small
solves when a session is set up (the estimator's Riccati equation, the
stability proof), and its parallelism is worker processes, one per core: the
spinning threads of one worker took CPU from the other. Measured 2026-12-24
(docs/campaigns.md), each pair interleaved on the same machine: one lockstep
session, 87–88 → 59 CPU µs per 1 ms period for the process, the main
thread's own 59–60 µs unchanged (the spinning ran on the other core);
``simulate --experiment all`` (two workers), median of six runs 6.60 → 6.23 s
wall and 11.9 → 10.7 CPU s; ``experiments --table all``, three runs each,
1.16–1.18 → 0.99–1.00 s wall.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

__all__ = ["BLAS_THREADS_VARIABLE", "limit_blas_threads"]

#: the variable OpenBLAS reads its thread count from when it loads
BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"


def limit_blas_threads(environ: MutableMapping[str, str] = os.environ) -> None:
    """Ask for one BLAS thread, unless the user chose a number (their choice stands).

    OpenBLAS reads the variable once, when numpy or scipy first loads it: the
    setting takes effect in this process only if neither is imported yet, and
    in every process started from it (the workers of ``--jobs``).
    """
    environ.setdefault(BLAS_THREADS_VARIABLE, "1")
