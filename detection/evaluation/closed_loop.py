"""Closed-loop consequences: peak contact force and travel after contact.

Runs the slave's lockstep session (:func:`teleop.session.run_session`:
scripted hurried operator -> slave core with admittance, detector and clamp
-> simulated rig) for the paper's experiments, once with the slave's
slope-ratio detector and once without a detector, and reports what the bone
feels. The session builds its own detector (``"paper"`` or ``"none"``), so
the baselines cannot be run closed-loop until it accepts a detector object;
this is said in the result. If the session is missing or fails, the result
says why and the report marks the metric as not available.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

#: experiments run closed-loop per suite
CLOSED_LOOP_EXPERIMENTS: dict[str, tuple[str, ...]] = {
    "quick": ("4.5",),
    "full": tuple(
        [f"1.{i}" for i in range(1, 7)]
        + [f"2.{i}" for i in range(1, 5)]
        + [f"3.{i}" for i in range(1, 5)]
        + [f"4.{i}" for i in range(1, 6)]
    ),
}
#: the session's detector choices compared
SESSION_DETECTORS = ("paper", "none")
#: seed of the closed-loop runs (a test-split seed)
SEED = 101

NOT_WIRED = (
    "baselines are not run closed-loop: teleop.session.run_session builds its own detector "
    "('paper' or 'none') and does not yet accept a detector object"
)


def _run_one(item: tuple[str, str]) -> dict[str, Any]:
    from teleop.session import SessionSpec, run_session

    experiment, detector = item
    return run_session(SessionSpec(experiment=experiment, detector=detector, seed=SEED)).to_json_dict()


def _stats(values: Sequence[float | None]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "max": None}
    return {"median": float(np.median(v)), "max": float(v.max())}


def closed_loop_results(
    suite: str, progress: Callable[[str], None] | None = None, jobs: int = 1, scheduler: Any = None
) -> dict[str, Any]:
    """Closed-loop results for ``suite``, or ``{"available": False, "reason": ...}``."""
    try:
        import teleop.session  # noqa: F401
    except ImportError as exc:
        return {"available": False, "reason": f"the closed-loop lockstep session is not in this build ({exc})"}
    items = [(e, d) for e in CLOSED_LOOP_EXPERIMENTS.get(suite, ()) for d in SESSION_DETECTORS]
    if progress:
        progress(f"closed loop: {len(items)} lockstep sessions (hurried operator, slave detector vs none)")
    try:
        from teleop.core.parallel import map_cases

        runs = map_cases(_run_one, items, jobs=jobs, scheduler=scheduler)
    except Exception as exc:  # noqa: BLE001 - another team's module: report, do not crash the evaluation
        return {"available": False, "reason": f"the lockstep session failed: {type(exc).__name__}: {exc}"}
    summary = {}
    for d in SESSION_DETECTORS:
        rs = [r for r in runs if r["detector"] == d]
        summary[d] = {
            "runs": len(rs),
            "detected": sum(bool(r["detected"]) for r in rs),
            "false_detections": sum(int(r["false_detections"]) for r in rs),
            "peak_contact_force_n": _stats([r["peak_contact_force_n"] for r in rs]),
            "travel_after_contact_mm": _stats([r["travel_after_contact_mm"] for r in rs]),
        }
    return {
        "available": True,
        "seed": SEED,
        "runs": runs,
        "summary": summary,
        "note": NOT_WIRED,
        "markdown": _markdown(runs, summary),
    }


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _markdown(runs: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    lines = [
        "Lockstep session (`teleop.session.run_session`, hurried operator who keeps pushing after contact, "
        f"seed {SEED}): the slave with its slope-ratio detector (paper a=5, b=40, threshold 10, plus the slave's "
        "own guards) against no detector.",
        "",
        "| slave detector | runs | detected | false detections | peak contact force N median / max | "
        "travel after contact mm median / max |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for d, s in summary.items():
        pf, tr = s["peak_contact_force_n"], s["travel_after_contact_mm"]
        lines.append(
            f"| {d} | {s['runs']} | {s['detected']} | {s['false_detections']} | {_fmt(pf['median'])} / "
            f"{_fmt(pf['max'])} | {_fmt(tr['median'], 3)} / {_fmt(tr['max'], 3)} |"
        )
    lines += ["", "| experiment | detector | detected | peak contact force N | travel after contact mm | final state |",
              "|---|---|---:|---:|---:|---|"]
    for r in runs:
        lines.append(
            f"| {r['experiment']} | {r['detector']} | {r['detected']} | {_fmt(r['peak_contact_force_n'])} | "
            f"{_fmt(r['travel_after_contact_mm'], 3)} | {r['final_state']} |"
        )
    lines += ["", NOT_WIRED + "."]
    return "\n".join(lines)
