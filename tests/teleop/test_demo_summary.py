"""The demo's summary from the three processes' reports (no processes: the pure merge)."""

from __future__ import annotations

import argparse

from teleop.cli_demo import summarise

ARGS = argparse.Namespace(experiment="4.5", operator="hurried", device="virtual")


def test_faults_count_only_during_the_reduction() -> None:
    master = {
        "start_wall_s": 100.0, "stop_wall_s": 112.0, "link_lost": 2,
        # waiting for the slave's first feedback at start-up, then a real loss at 105 s
        "cues": [(100.2, "LINK_LOST"), (100.9, "NONE"), (105.0, "LINK_LOST"), (105.3, "NONE")],
    }
    slave = {
        "states": [(100.0, "DISABLED"), (100.86, "FOLLOWING")],
        "faults": [(100.1, "COMMAND_LOST"), (106.0, "FORCE_STALE"), (112.5, "HEARTBEAT_LOST")],
    }
    faults = summarise(master, slave, {"command_timeouts": 0}, ARGS)["faults"]
    assert faults == [
        {"node": "slave", "fault": "FORCE_STALE", "t_s": 6.0},
        {"node": "master", "fault": "LINK_LOST", "t_s": 5.0, "count": 1},
    ]


def test_detection_clamp_and_cue_times_share_one_origin() -> None:
    master = {"start_wall_s": 100.0, "stop_wall_s": 112.0, "cue_wall_s": 102.0021}
    slave = {"detection_wall_s": 102.0, "clamp_wall_s": 102.0, "event_sent_wall_s": 102.0004, "states": []}
    s = summarise(master, slave, {"contact_wall_s": 101.98}, ARGS)
    assert s["contact_time_s"] < s["detection_time_s"] == s["clamp_time_s"]
    assert s["detection_time_s"] < s["event_sent_time_s"] < s["cue_time_s"]


def test_text_summary_names_the_longest_stall(capsys) -> None:
    from teleop.cli_demo import _print_summary

    master = {"start_wall_s": 100.0, "stop_wall_s": 112.0, "loop": {"period_max_ms": 47.8}}
    slave = {"states": [], "loop": {"period_max_ms": 7.4}}
    _print_summary(summarise(master, slave, {"max_loop_gap_ms": 31.0}, ARGS))
    out = capsys.readouterr().out
    assert "longest loop stall master 47.8 ms, slave 7.4 ms, rig 31.0 ms" in out
    _print_summary(summarise(master, slave, {}, ARGS))  # an older or silent rig: no number, no crash
    assert capsys.readouterr().out.rstrip().endswith("rig —")
