"""``fracture-teleop observe``: a passive zenoh observer of a running rig; the status line it (and demo, master) prints."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus
from teleop.observer import RigStatus


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.1, 0.1) | st.just(math.nan), st.sampled_from(list(SafetyState))),
                max_size=60))
def test_distance_travelled_is_the_path_length_of_the_finite_positions(trace: list[tuple[float, SafetyState]]) -> None:
    status = RigStatus()
    travelled = [0.0]
    for i, (pos, state) in enumerate(trace):
        status.on_feedback(Feedback(i * 0.002, i, 1.0, pos, 0.0, 0.0, state))
        assert status.travelled_m >= travelled[-1]  # never decreases, in every step
        travelled.append(status.travelled_m)
        assert status.state is state
    finite = [p for p, _ in trace if math.isfinite(p)]
    assert status.travelled_m == pytest.approx(sum(abs(b - a) for a, b in zip(finite, finite[1:])), abs=1e-12)


def test_status_line_names_state_force_distance_and_the_cause_of_a_hold() -> None:
    s = RigStatus()
    assert "waiting" in s.line(0.0)
    s.on_feedback(Feedback(0.0, 1, 2.5, 0.001, 0.0, 0.0, SafetyState.FOLLOWING))
    s.on_feedback(Feedback(0.1, 2, -1.25, 0.004, 0.0, 0.0, SafetyState.FOLLOWING))
    s.on_event(CollisionEvent(0.1, 1, 12.0, -1.25, 0.004))
    line = s.line(3.0)
    assert re.search(r"t=\s+3\.0s FOLLOWING\s+force -1\.250 N travelled\s+3\.00 mm collisions 1$", line), line
    s.on_status(SafetyStatus(0.2, 3, SafetyState.HOLD, ("HEARTBEAT_LOST",), "master heartbeat 52 ms old"))
    assert s.line(4.0).endswith("| hold because HEARTBEAT_LOST: master heartbeat 52 ms old")
    s.on_status(SafetyStatus(0.3, 4, SafetyState.FAULT, ("PLANT_FAULT",), ""))
    assert s.line(5.0).endswith("| fault because PLANT_FAULT")
    # the supervisor's cause outlives the fault: a cleared heartbeat loss still holds, and says what clears it
    s.on_status(SafetyStatus(0.4, 5, SafetyState.HOLD, (), "", cause="HEARTBEAT_LOST",
                             clears="release and press the deadman to resume"))
    assert s.line(6.0).endswith("| hold because HEARTBEAT_LOST (cleared); release and press the deadman to resume")
    s.on_status(SafetyStatus(0.5, 6, SafetyState.HOLD, ("COMMAND_LOST", "HEARTBEAT_LOST"), "", cause="HEARTBEAT_LOST"))
    assert s.line(7.0).endswith("| hold because HEARTBEAT_LOST (active now: COMMAND_LOST, HEARTBEAT_LOST)")
    assert "?" not in s.line(7.0)


@pytest.mark.multiprocess
@pytest.mark.slow
def test_observe_watches_a_running_demo_without_changing_it(tmp_path: Path) -> None:
    demo = subprocess.Popen([sys.executable, "-m", "teleop", "demo", "--json", "--duration", "7"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert demo.stderr is not None
        first = demo.stderr.readline()
        m = re.search(r"zenoh (\S+), rig id ([^,;\s]+)", first)
        assert m, first
        keys = re.search(r"mutual TLS \(([^)]+)\)", first)  # the demo's credentials (observer role inside)
        rec = tmp_path / "obs.mcap"
        obs = subprocess.run(
            [sys.executable, "-m", "teleop", "observe", "--connect", m[1], "--rig-id", m[2], "--duration", "5",
             "--json", "--record", str(rec), *(["--keys", keys[1]] if keys else [])],
            capture_output=True, text=True, timeout=60)
    finally:
        out, err = demo.communicate(timeout=60)
    assert obs.returncode == 0, obs.stderr
    report = json.loads(obs.stdout)
    assert report["streams"]["feedback"]["received"] > 1000  # 500 Hz for most of 5 s
    assert report["streams"]["status"]["received"] > 20
    lines = [ln for ln in obs.stderr.splitlines() if ln.startswith("rig t=")]
    assert len(lines) >= 4 and all("force" in ln and "travelled" in ln for ln in lines)
    # the rig never noticed: the demo ran as always (whether it went well on a starved host is
    # test_demo.py's question); what the observer reports is what the slave reported
    assert demo.returncode == 0, err[-1500:]
    summary = json.loads(out)
    assert report["state"] in {st for _, st in summary["states"]}, (report["state"], summary["states"])
    assert report["collisions"] == (1 if summary["detection_time_s"] is not None else 0) or report["collisions"] == 0
    if summary["detection_time_s"] is not None and report["collisions"]:
        assert report["travelled_m"] > 0.5e-3  # it pushed into the bone: the observer saw the axis move
    with rec.open("rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    counts = {c.topic: s.statistics.channel_message_counts.get(i, 0) for i, c in s.channels.items()}
    assert counts["/slave/feedback"] > 1000 and counts["/slave/safety"] > 20
    if not keys:  # with credentials the access control keeps the master's commands from an observer
        assert counts["/operator/command"] > 500


def test_observe_needs_somewhere_to_connect(capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.cli import main

    assert main(["observe", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--connect" in err
    # a TLS rig without credentials would be watched in silence: say so instead
    assert main(["observe", "--connect", "tls/127.0.0.1:9", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--keys" in err


@pytest.mark.multiprocess
@pytest.mark.slow
def test_master_records_its_side_and_prints_status_lines(tmp_path: Path) -> None:
    from teleop.rig_processes import RigSessionSpec, run_rig_session

    rec = tmp_path / "rec"
    rec.mkdir()
    master_mcap = tmp_path / "master.mcap"
    spec = RigSessionSpec(duration_s=4.0, record=rec, master_argv=("--record", str(master_mcap)))
    result = run_rig_session(spec, rec)
    telemetry = result.master["telemetry"]
    assert telemetry["dropped"] == 0 and telemetry["errors"] == 0
    with master_mcap.open("rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    counts = {c.topic: s.statistics.channel_message_counts.get(i, 0) for i, c in s.channels.items()}
    assert sum(counts.values()) == telemetry["written"]  # everything the hub wrote is in the file
    # the feedback the master rendered (the newest of each render period: under load two may arrive in
    # one) and its commands; how many depends on the host's load (500 Hz for 4 s is 2000, a loaded
    # 2-core host delivered 800), so the counts are checked against what the master itself reports
    received = result.master["streams"]["feedback"]["received"]
    assert 200 < counts["/slave/feedback"] <= received, (counts, received)
    assert counts["/operator/command"] > 200
    assert counts["/master/cue"] >= 1 and counts["/slave/safety"] > 10
    # with --record the master's log is never empty: its status lines (and INFO records) are in it
    log = (rec / "master.log").read_text()
    assert len([ln for ln in log.splitlines() if ln.startswith("master t=")]) >= 3, log
    assert "claimed rig" in log
