"""Progress across attempts: the curriculum (``train --next``) and the trainee's report.

Both are pure functions of the stored attempts; the CLI prints and plots them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim_plant.cases import CASES, TrainingCase
from teleop.training.store import AttemptRecord


def next_case(best: dict[str, float], pass_score: float, cases: Sequence[TrainingCase] = CASES) -> TrainingCase:
    """The next case of the curriculum.

    The cases are taken in order; a trainee advances past a case once its best
    score reaches ``pass_score``. With every case passed, the one with the
    lowest best score comes back (practice the weakest).
    """
    for case in cases:
        if best.get(case.name, -1.0) < pass_score:
            return case
    return min(cases, key=lambda c: (best.get(c.name, 0.0), -cases.index(c)))


def report(trainee: str, attempts: Sequence[AttemptRecord], pass_score: float,
           cases: Sequence[TrainingCase] = CASES) -> dict[str, Any]:
    """The trainee's progress: attempts oldest first, best per scenario, the next case."""
    best: dict[str, dict[str, Any]] = {}
    for a in attempts:
        b = best.get(a.scenario)
        if b is None or a.score > b["score"]:
            best[a.scenario] = {"score": a.score, "attempt_id": a.id, "started_utc": a.started_utc}
    scores = {k: v["score"] for k, v in best.items()}
    nxt = next_case(scores, pass_score, cases)
    return {
        "trainee": trainee,
        "attempts": [a.to_json_dict() for a in attempts],
        "best": best,
        "passed": [c.name for c in cases if scores.get(c.name, -1.0) >= pass_score],
        "pass_score": pass_score,
        "next_scenario": nxt.name,
    }


def plot_progress(rep: dict[str, Any], out: Path) -> None:
    """Score per attempt (oldest left), one marker colour per scenario, the pass bar dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    attempts = rep["attempts"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    xs = list(range(1, len(attempts) + 1))
    ax.plot(xs, [a["score"] for a in attempts], color="0.6", lw=1, zorder=1)
    scenarios = list(dict.fromkeys(a["scenario"] for a in attempts))
    for name in scenarios:
        pts = [(i, a["score"]) for i, a in zip(xs, attempts, strict=True) if a["scenario"] == name]
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], label=name, zorder=2)
    ax.axhline(rep["pass_score"], color="k", ls="--", lw=0.8, label=f"pass ({rep['pass_score']:g})")
    ax.set_ylim(0, 100)
    ax.set_xlabel("attempt")
    ax.set_ylabel("score")
    ax.set_title(f"training progress: {rep['trainee']}")
    if attempts:
        ax.set_xticks(xs if len(xs) <= 20 else xs[:: max(1, len(xs) // 20)])
        ax.legend(fontsize="small", loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
