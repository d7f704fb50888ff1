"""The closed-loop evaluation: its groups cover the issue's ground, its summary counts what the rig saw."""

from __future__ import annotations

import pytest

from detection.evaluation.closed_loop import (
    ALL_EXPERIMENTS,
    ClosedLoopCase,
    approach_ratios,
    closed_loop_cases,
    summarise,
)
from teleop.studies.closed_loop import run_case
from haptics.operator_profiles import PROFILES


def test_the_full_groups_cover_every_profile_gap_speed_and_experiment() -> None:
    cases = closed_loop_cases("full", ("paper",))
    assert {c.operator for c in cases} == set(PROFILES)
    assert {c.experiment for c in cases} == set(ALL_EXPERIMENTS)
    assert max(c.gap_mm or 0.0 for c in cases) == 30.0  # the whole soft range behind the contact
    speeds = {c.speed_mm_s for c in cases if c.speed_mm_s is not None}
    assert min(speeds) == 1.0 and max(speeds) == 9.0
    # the envelope's evidence needs the same steady approach without a detector
    assert any(c.detector == "none" and c.group == "steady approach" for c in cases)
    assert len(closed_loop_cases("quick", ("paper", "none"))) <= 4  # the quick suite stays quick


def _run(det: str, group: str = "g", *, reached: bool = True, detected: bool = True, false: int = 0,
         peak: float = 1.0, travel: float = 0.1, approach: float = 2.0, exp: str = "4.5") -> dict[str, object]:
    return {"detector": det, "group": group, "experiment": exp, "speed_mm_s": 9.0, "gap_mm": 20.0,
            "reached_bone": reached, "detected": detected, "false_detections": false,
            "peak_contact_force_n": peak if reached else 0.1, "travel_after_contact_mm": travel if reached else None,
            "approach_time_s": approach if reached else None, "invariant_violations": 0, "final_state": "X",
            "enabled": True,
            "operator": "steady"}


def test_summary_counts_misses_false_detections_and_the_targets() -> None:
    runs = [_run("d"), _run("d", reached=False), _run("d", "h", detected=False), _run("d", "k", false=1),
            _run("d", "p", peak=5.5), _run("none")]
    s = summarise(runs)
    assert s["d"]["g"]["contacts"] == 1 and s["d"]["g"]["runs"] == 2 and s["d"]["g"]["meets_targets"]
    assert s["d"]["h"]["missed"] == 1 and not s["d"]["h"]["meets_targets"]
    assert s["d"]["k"]["false_detections"] == 1 and not s["d"]["k"]["meets_targets"]
    assert not s["d"]["p"]["meets_targets"]  # 5.5 N > 5 N
    assert s["d"]["all"]["runs"] == 5 and s["d"]["all"]["missed"] == 1
    assert s["none"]["all"]["meets_targets"] is None  # no targets for the contrast


def test_a_run_whose_slave_never_enabled_fails_its_group() -> None:
    runs = [_run("d", "long approach"), {**_run("d", "long approach", reached=False), "enabled": False}]
    s = summarise(runs)["d"]["long approach"]
    assert s["never_enabled"] == 1 and not s["meets_targets"]
    assert summarise([_run("d")])["d"]["g"]["never_enabled"] == 0


def test_approach_ratio_is_against_the_same_run_without_a_detector() -> None:
    runs = [_run("none", "steady approach", approach=2.0), _run("d", "steady approach", approach=2.2),
            _run("none", "steady approach", approach=2.0, exp="3.1"),
            _run("d", "steady approach", approach=2.4, exp="3.1")]
    r = approach_ratios(runs)["d"]
    assert r["ratios"] == {"4.5": pytest.approx(1.1), "3.1": pytest.approx(1.2)}
    assert r["max_ratio"] == pytest.approx(1.2) and not r["meets_target"]


def test_a_real_closed_loop_run_reports_what_the_rig_saw() -> None:
    r = run_case(ClosedLoopCase("operator restart", "4.5", 9.0, "restart", None, "paper"))
    assert r["group"] == "operator restart" and r["reached_bone"] and r["enabled"]
    assert r["approach_time_s"] > 0.5  # 4 mm with a 1 s pause before the bone
    assert r["invariant_violations"] == 0


def test_every_case_starts_where_the_slave_would_enable() -> None:
    """A start behind the soft limit leaves the slave DISABLED (POSITION_LIMIT) for the whole run: such a
    case measures nothing and would only look like an approach that never reached the bone (the 40 mm
    long approaches did, until they were checked)."""
    from sim_plant.experiments import get_preset, rig_params_for
    from teleop.slave.config import SlaveConfig
    from teleop.studies.lockstep import check_start_for_slave

    for case in closed_loop_cases("full"):
        if case.gap_mm is not None:
            contact = rig_params_for(get_preset(case.experiment)).contact.contact_pos_m
            check_start_for_slave(SlaveConfig(), contact - case.gap_mm * 1e-3)


def test_a_session_from_behind_the_soft_limit_is_refused() -> None:
    from teleop.core.errors import UserError
    from teleop.studies.lockstep import SessionSpec, run_session

    with pytest.raises(UserError, match="soft limits"):
        run_session(SessionSpec(experiment="4.5", speed_mm_s=9.0, gap_m=0.04))


def test_a_session_shared_by_groups_runs_once_and_each_group_gets_it() -> None:
    from detection.evaluation.closed_loop import closed_loop_results, session_key
    from sim_plant.experiments import get_preset

    calls: list[ClosedLoopCase] = []

    def fake(case: ClosedLoopCase) -> dict[str, object]:
        calls.append(case)
        speed = case.speed_mm_s if case.speed_mm_s is not None else get_preset(case.experiment).speed_mm_s
        return {**_run(case.detector, case.group, exp=case.experiment), "speed_mm_s": speed,
                "gap_mm": case.gap_mm, "operator": case.operator}

    out = closed_loop_results("full", fake)
    cases = closed_loop_cases("full")
    assert len(calls) == len({session_key(c) for c in cases}) < len(cases)
    assert [(r["group"], r["experiment"], r["detector"]) for r in out["runs"]] == [
        (c.group, c.experiment, c.detector) for c in cases]
    # the hurried operator at 9 mm/s on 3.1 without a gap is one session in three groups
    shared = [r for r in out["runs"] if r["experiment"] == "3.1" and r["speed_mm_s"] == 9.0
              and r["gap_mm"] is None and r["operator"] == "hurried" and r["detector"] == "default"]
    assert {r["group"] for r in shared} == {"9 mm/s", "operator hurried", "softest contact"}
