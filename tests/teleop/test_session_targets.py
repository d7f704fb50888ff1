"""Issue 5 targets in lockstep, on the worst cases of the full run (the full 38 runs: docs/safety.md).

``fracture-teleop simulate --experiment all --speed-mm-s paper,9`` covers all
19 experiments at their speeds and at 9 mm/s; here the runs that came out
worst there (highest force: 1.4 at 9 mm/s; longest travel: 3.1 at 9 mm/s; the
heaviest tissue 1.6; the paper's lowest slope ratio 3.1 at 1 mm/s) plus the
contrast without detector and the release/re-arm cycle.
"""

from __future__ import annotations

import pytest

from teleop.studies import SessionSpec
from tests.teleop.monitor import run_checked

T = 0.001


@pytest.mark.parametrize(("experiment", "speed"), [("1.4", 9.0), ("3.1", 9.0), ("1.6", 9.0), ("4.5", None)])
def test_collision_clamped_fast_with_low_force(experiment: str, speed: float | None) -> None:
    r = run_checked(SessionSpec(experiment=experiment, speed_mm_s=speed))
    assert r.detected and r.false_detections == 0
    assert r.detection_time_s >= r.contact_time_s
    assert r.clamp_time_s - r.detection_time_s <= T + 1e-9  # within one control period
    assert r.peak_contact_force_n <= 10.0
    assert r.travel_after_contact_mm <= 0.5
    assert r.standstill_time_s > r.clamp_time_s
    assert r.final_state == "COLLISION_CLAMPED" and not r.faults
    assert r.speed_at_contact_mm_s > 0.75 * r.speed_mm_s  # the approach really was at speed


@pytest.mark.slow
def test_slowest_lowest_ratio_experiment() -> None:
    r = run_checked(SessionSpec(experiment="3.1"))  # 1 mm/s, 30°: the paper's smallest VTP group
    assert r.detected and r.false_detections == 0
    assert r.peak_contact_force_n <= 10.0 and r.travel_after_contact_mm <= 0.5


def test_without_detector_the_force_runs_far_higher() -> None:
    with_det = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0))
    without = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, detector="none"))
    assert not without.detected and without.detections_s == []
    assert without.peak_contact_force_n > 2.5 * with_det.peak_contact_force_n
    assert without.travel_after_contact_mm > 3.0 * with_det.travel_after_contact_mm


def test_release_by_retract_rearms_and_the_second_approach_is_caught() -> None:
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, operator="cautious", after_contact_s=4.0))
    assert r.false_detections == 0
    assert len(r.detections_s) == 2  # first contact, then the re-armed detector on the second approach
    assert r.peak_contact_force_n <= 10.0
    assert r.final_state == "COLLISION_CLAMPED"


def test_lockstep_run_is_deterministic() -> None:
    a = run_checked(SessionSpec(experiment="2.1", speed_mm_s=9.0, seed=3)).to_json_dict()
    b = run_checked(SessionSpec(experiment="2.1", speed_mm_s=9.0, seed=3)).to_json_dict()
    assert a == b
