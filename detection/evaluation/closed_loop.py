"""Closed-loop evaluation: the slave with any detector, judged by what the bone feels.

Runs the slave's lockstep session (a runner passed in by the studies layer,
:func:`teleop.studies.closed_loop.run_case` over :func:`teleop.studies.run_session`: a
scripted operator of :mod:`haptics.operator_profiles` -> slave core with
admittance, detector, clamp and supervisor -> simulated rig, the realistic
rig by default) for groups of cases, once per slave detector, and reports per
run what the rig's ground truth says: detected (y/n), false detections (before
the contact, or any at all when the profile never reaches the bone), peak
contact force, travel after contact and the approach time (push start ->
contact). No threshold is tuned here: each detector runs as the slave
configures it.

Groups (``full``; ``quick`` runs experiment 4.5 of the first and the steady approach):

- ``paper experiments``: the 19 experiments at their own speeds (paper protocol,
  hurried operator);
- ``9 mm/s``: the 19 experiments at 9 mm/s;
- ``operator <profile>``: every operator profile on the heaviest tissue (1.6),
  the softest contact (3.1, 30°) and the hardest experiment (4.5) at 1, 5 and
  9 mm/s;
- ``long approach``: gaps 10, 20 and 30 mm at 1, 5 and 9 mm/s (4.5, 3.1); 30 mm is the whole
  soft range the slave allows behind the contact (``limits.pos_min_m``): from farther it never enables;
- ``softest contact``: experiment 3.1 (30°) at 1, 3, 5, 7 and 9 mm/s;
- ``steady approach``: the steady operator at 9 mm/s from 20 mm on 1.6, 3.1 and
  4.5 — the approach time against the same run without a detector is the
  evidence for the slave's approach envelope (docs/safety.md).

The targets (issue 17): no missed contact, no false detection, peak contact
force <= 5 N, travel after contact <= 0.3 mm in every group; and every run ran (a run whose
slave never left DISABLED counts as ``never_enabled`` and fails its group).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

ALL_EXPERIMENTS: tuple[str, ...] = tuple(
    [f"1.{i}" for i in range(1, 7)]
    + [f"2.{i}" for i in range(1, 5)]
    + [f"3.{i}" for i in range(1, 5)]
    + [f"4.{i}" for i in range(1, 6)]
)
#: experiments run closed-loop per suite (the ``paper experiments`` group)
CLOSED_LOOP_EXPERIMENTS: dict[str, tuple[str, ...]] = {"quick": ("4.5",), "full": ALL_EXPERIMENTS}
#: the session's detector choices compared when none are asked for
SESSION_DETECTORS: tuple[str, ...] = ("default", "none")
#: seed of the closed-loop runs (a test-split seed)
SEED = 101
#: the issue's closed-loop targets
TARGET_PEAK_FORCE_N = 5.0
TARGET_TRAVEL_MM = 0.3
#: a steady approach with a detector may take at most this much longer than without one
TARGET_APPROACH_RATIO = 1.15

_PROFILES = ("steady", "hurried", "cautious", "irregular", "tremor", "restart", "tissue")


@dataclass(frozen=True, slots=True)
class ClosedLoopCase:
    """One lockstep run: the group it belongs to and everything that makes it."""

    group: str
    experiment: str
    speed_mm_s: float | None  #: None: the experiment's own speed
    operator: str
    gap_mm: float | None  #: None: the paper protocol (start at contact, pull 4 mm, push back)
    detector: str
    seed: int = SEED


def _cases_without_detector(suite: str) -> list[tuple[str, str, float | None, str, float | None]]:
    out: list[tuple[str, str, float | None, str, float | None]] = []
    if suite == "quick":
        out += [("paper experiments", "4.5", None, "hurried", None),
                ("steady approach", "4.5", 9.0, "steady", 20.0)]
        return out
    out += [("paper experiments", e, None, "hurried", None) for e in ALL_EXPERIMENTS]
    out += [("9 mm/s", e, 9.0, "hurried", None) for e in ALL_EXPERIMENTS]
    out += [(f"operator {p}", e, v, p, None) for p in _PROFILES for e in ("1.6", "3.1", "4.5") for v in (1.0, 5.0, 9.0)]
    out += [("long approach", e, v, "hurried", g) for e in ("4.5", "3.1") for g in (10.0, 20.0, 30.0)
            for v in (1.0, 5.0, 9.0)]
    out += [("softest contact", "3.1", v, "hurried", None) for v in (1.0, 3.0, 5.0, 7.0, 9.0)]
    out += [("steady approach", e, 9.0, "steady", 20.0) for e in ("1.6", "3.1", "4.5")]
    return out


def closed_loop_cases(suite: str, detectors: Sequence[str] = SESSION_DETECTORS) -> list[ClosedLoopCase]:
    """The closed-loop cases of ``suite`` (``quick`` or ``full``) for each detector key.

    ``none`` is always run for the ``steady approach`` group: the approach-time ratio needs it.
    """
    base = _cases_without_detector(suite)
    keys = list(dict.fromkeys(detectors))
    cases = [ClosedLoopCase(g, e, v, o, gap, d) for d in keys for (g, e, v, o, gap) in base]
    if "none" not in keys:
        cases += [ClosedLoopCase(g, e, v, o, gap, "none") for (g, e, v, o, gap) in base if g == "steady approach"]
    return cases


#: runs one case: ``run_case(case) -> dict`` (the lockstep session's JSON dict plus ``group`` and
#: ``reached_bone``); picklable for worker processes. The studies layer has it
#: (:func:`teleop.studies.closed_loop.run_case`) and passes it in: the evaluation does not import the
#: session (issue 11, layering).
CaseRunner = Callable[[ClosedLoopCase], dict[str, Any]]


def session_key(case: ClosedLoopCase) -> tuple[Any, ...]:
    """What makes the lockstep session of ``case`` (all but its group; the speed resolved)."""
    speed = case.speed_mm_s
    if speed is None:
        from sim_plant.experiments import get_preset

        speed = get_preset(case.experiment).speed_mm_s
    return (case.experiment, float(speed), case.operator, case.gap_mm, case.detector, case.seed)


def _stats(values: Sequence[float | None]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "max": None}
    return {"median": float(np.median(v)), "max": float(v.max())}


def summarise(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per detector, per group and ``all``: counts, worst values and whether the targets hold."""
    out: dict[str, dict[str, Any]] = {}
    for det in dict.fromkeys(r["detector"] for r in runs):
        mine = [r for r in runs if r["detector"] == det]
        groups: dict[str, Any] = {}
        for g in [*dict.fromkeys(r["group"] for r in mine), "all"]:
            rs = mine if g == "all" else [r for r in mine if r["group"] == g]
            contacts = [r for r in rs if r["reached_bone"]]
            missed = sum(1 for r in contacts if not r["detected"])
            false = sum(int(r["false_detections"]) for r in rs)
            # a run whose slave never left DISABLED tested nothing (a start it refuses, a bad case)
            never_enabled = sum(1 for r in rs if not r["enabled"])
            pf = _stats([r["peak_contact_force_n"] for r in contacts])
            tr = _stats([r["travel_after_contact_mm"] for r in contacts])
            meets = None
            if det != "none":
                meets = (missed == 0 and false == 0 and never_enabled == 0 and (pf["max"] or 0.0) <= TARGET_PEAK_FORCE_N
                         and (tr["max"] or 0.0) <= TARGET_TRAVEL_MM)
            groups[g] = {
                "runs": len(rs), "never_enabled": never_enabled, "contacts": len(contacts),
                "detected": len(contacts) - missed, "missed": missed,
                "false_detections": false, "peak_contact_force_n": pf, "travel_after_contact_mm": tr,
                "approach_time_s": _stats([r["approach_time_s"] for r in contacts]),
                "invariant_violations": sum(int(r["invariant_violations"]) for r in rs),
                "meets_targets": meets,
            }
        out[det] = groups
    return out


def approach_ratios(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``steady approach`` group: per detector, approach time / the same run's without a detector."""
    base = {(r["experiment"], r["speed_mm_s"], r["gap_mm"]): r["approach_time_s"]
            for r in runs if r["group"] == "steady approach" and r["detector"] == "none"}
    out: dict[str, dict[str, Any]] = {}
    for r in runs:
        if r["group"] != "steady approach" or r["detector"] == "none":
            continue
        ref = base.get((r["experiment"], r["speed_mm_s"], r["gap_mm"]))
        ratio = (r["approach_time_s"] / ref) if r["approach_time_s"] is not None and ref else None
        d = out.setdefault(r["detector"], {"ratios": {}, "max_ratio": None})
        d["ratios"][r["experiment"]] = None if ratio is None else round(ratio, 4)
    for d in out.values():
        vals = [v for v in d["ratios"].values() if v is not None]
        d["max_ratio"] = max(vals) if vals else None
        d["meets_target"] = bool(vals) and max(vals) <= TARGET_APPROACH_RATIO
    return out


def closed_loop_results(
    suite: str, run_case: CaseRunner, progress: Callable[[str], None] | None = None, jobs: int = 1,
    scheduler: Any = None, detectors: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Closed-loop results for ``suite``, or ``{"available": False, "reason": ...}``.

    ``run_case``: runs one :class:`ClosedLoopCase` (:data:`CaseRunner`, the studies layer's
    :func:`teleop.studies.closed_loop.run_case`). ``detectors``: slave detector keys (default
    :data:`SESSION_DETECTORS`).
    """
    keys = tuple(detectors) if detectors else SESSION_DETECTORS
    cases = closed_loop_cases(suite, keys)
    # groups overlap (the hurried operator at 9 mm/s on 3.1 is in three): a session is deterministic,
    # so each distinct one runs once and every group that has it gets its result
    keys_of = [session_key(c) for c in cases]
    slot: dict[tuple[Any, ...], int] = {}
    distinct: list[ClosedLoopCase] = []
    for c, key in zip(cases, keys_of):
        if key not in slot:
            slot[key] = len(distinct)
            distinct.append(c)
    if progress:
        progress(f"closed loop: {len(cases)} runs, {len(distinct)} distinct lockstep sessions "
                 f"(detectors {', '.join(keys)})")
    try:
        from teleop.core.parallel import map_cases

        ran = map_cases(run_case, distinct, jobs=jobs, scheduler=scheduler)
    except Exception as exc:  # noqa: BLE001 - another team's module: report, do not crash the evaluation
        return {"available": False, "reason": f"the lockstep session failed: {type(exc).__name__}: {exc}"}
    runs = [{**ran[slot[key]], "group": c.group} for c, key in zip(cases, keys_of)]
    summary = summarise(runs)
    ratios = approach_ratios(runs)
    return {
        "available": True,
        "seed": SEED,
        "runs": runs,
        "summary": summary,
        "approach_ratio": ratios,
        "markdown": _markdown(runs, summary, ratios),
    }


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _markdown(runs: Sequence[dict[str, Any]], summary: dict[str, Any], ratios: dict[str, Any]) -> str:
    lines = [
        "Lockstep sessions (`teleop.studies.run_session`, realistic rig, seed "
        f"{SEED}): the slave with each detector as configured, scripted operators of "
        "`haptics.operator_profiles`; ground truth from the rig. Targets: no missed contact, no false detection, "
        f"peak contact force <= {TARGET_PEAK_FORCE_N:g} N, travel after contact <= {TARGET_TRAVEL_MM:g} mm.",
        "",
        "| detector | group | runs | contacts | missed | false | peak contact N median / max | "
        "travel after contact mm median / max | approach s median | targets |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for det, groups in summary.items():
        for g, s in groups.items():
            pf, tr, ap = s["peak_contact_force_n"], s["travel_after_contact_mm"], s["approach_time_s"]
            meets = {True: "met", False: "**missed**", None: "-"}[s["meets_targets"]]
            runs_note = f" (**{s['never_enabled']} never enabled**)" if s["never_enabled"] else ""
            lines.append(
                f"| {det} | {g} | {s['runs']}{runs_note} | {s['contacts']} | {s['missed']} | {s['false_detections']} | "
                f"{_fmt(pf['median'])} / {_fmt(pf['max'])} | {_fmt(tr['median'], 3)} / {_fmt(tr['max'], 3)} | "
                f"{_fmt(ap['median'])} | {meets} |"
            )
    if ratios:
        lines += ["", f"Steady approach at 9 mm/s from 20 mm: approach time with the detector / without "
                      f"(target <= {TARGET_APPROACH_RATIO:g}):", ""]
        for det, r in ratios.items():
            parts = ", ".join(f"{e}: {_fmt(v, 3)}" for e, v in r["ratios"].items())
            lines.append(f"- {det}: {parts} (max {_fmt(r['max_ratio'], 3)})")
    bad = [r for r in runs if r["detector"] != "none" and (
        not r["enabled"] or (r["reached_bone"] and not r["detected"]) or r["false_detections"]
        or (r["peak_contact_force_n"] or 0.0) > TARGET_PEAK_FORCE_N
        or (r["travel_after_contact_mm"] or 0.0) > TARGET_TRAVEL_MM)]
    if bad:
        lines += ["", "Runs that miss a target:", "",
                  "| detector | group | experiment | mm/s | gap mm | operator | detected | false | peak N | "
                  "travel mm | final state |", "|---|---|---|---:|---:|---|---|---:|---:|---:|---|"]
        for r in bad:
            lines.append(
                f"| {r['detector']} | {r['group']} | {r['experiment']} | {r['speed_mm_s']:g} | "
                f"{_fmt(r['gap_mm'], 0) if r['gap_mm'] is not None else '-'} | {r['operator']} | "
                f"{'y' if r['detected'] else 'n'} | {r['false_detections']} | {_fmt(r['peak_contact_force_n'])} | "
                f"{_fmt(r['travel_after_contact_mm'], 3)} | {r['final_state']} |"
            )
    return "\n".join(lines)
