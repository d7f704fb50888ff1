"""The closed-loop evaluation's runner: one lockstep session per case of :mod:`detection.evaluation.closed_loop`.

The evaluation (groups, summary, targets, report) lives in ``detection.evaluation`` and never
imports the session; this studies module drives the session and is passed to it as its
:data:`~detection.evaluation.closed_loop.CaseRunner` (``fracture-teleop evaluate`` does so,
:mod:`teleop.cli_evaluate`). Issue 11: outside ``teleop/`` only the kernel is imported.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from detection.evaluation.closed_loop import ClosedLoopCase
from detection.evaluation.closed_loop import closed_loop_results as _closed_loop_results
from teleop.studies.lockstep import SessionSpec, run_session

__all__ = ["closed_loop_results", "run_case"]


def run_case(case: ClosedLoopCase) -> dict[str, Any]:
    """One lockstep run, as its JSON dict plus the case's group (picklable in and out: for workers)."""
    r = run_session(SessionSpec(experiment=case.experiment, speed_mm_s=case.speed_mm_s, operator=case.operator,
                                detector=case.detector, seed=case.seed,
                                gap_m=None if case.gap_mm is None else case.gap_mm * 1e-3))
    d = r.to_json_dict()
    d["group"] = case.group
    d["reached_bone"] = math.isfinite(r.contact_time_s)
    return d


def closed_loop_results(suite: str, progress: Callable[[str], None] | None = None, jobs: int = 1,
                        scheduler: Any = None, detectors: Sequence[str] | None = None) -> dict[str, Any]:
    """:func:`detection.evaluation.closed_loop.closed_loop_results` with this module's :func:`run_case`."""
    return _closed_loop_results(suite, run_case, progress, jobs=jobs, scheduler=scheduler, detectors=detectors)
