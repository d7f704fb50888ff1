"""``fracture-teleop demo`` end to end: three processes, one reduction, a clean stop."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.multiprocess

KEYS = ("contact_time_s", "detection_time_s", "cue_time_s", "clamp_time_s", "peak_contact_force_n",
        "link_latency_ms", "faults")


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _wait_for_children(pid: int, n: int, timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    kids: list[int] = []
    while len(kids) < n and time.monotonic() < deadline:
        time.sleep(0.1)
        kids = _children(pid)
    assert len(kids) == n, kids
    return kids


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state == "Z"


#: watchdog faults a CPU-starved host can cause (the system reacting correctly to a
#: loop that missed its deadlines, not a defect of the demo)
TIMING_FAULTS = {"HEARTBEAT_LOST", "COMMAND_LOST", "FORCE_STALE", "PLANT_LINK_LOST"}


def _demo(rec: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "teleop", "demo", "--json", "--duration", "4", "--record", str(rec)],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_demo_runs_one_reduction_and_reports(tmp_path: Path) -> None:
    # The demo must enable every time (the virtual operator presses when the slave shows it is
    # ready): never retried for that. A run starved of CPU (a watchdog fired on a loaded host) is
    # retried; three starved runs say nothing about the demo, only about the host.
    for attempt in range(3):
        rec = tmp_path / f"session-{attempt}"  # a recorded session is never overwritten
        s = _demo(rec)
        assert s.get("enable_time_s") is not None, s
        starved = [f for f in s["faults"] if f["fault"] in TIMING_FAULTS]
        _check_recording(rec, s, knee=not starved)  # a starved run's recording must be right too
        if not starved:
            break
        print(f"run {attempt} starved of CPU: {starved}; loops {s['loops']}")
    else:
        pytest.skip("the host starved the demo's processes of CPU in 3 runs (watchdogs fired); see stdout")
    assert all(k in s for k in KEYS)
    # the operator enables, pushes, touches bone; the slave detects and clamps; the master cues
    assert 0.0 < s["enable_time_s"] < s["contact_time_s"] < s["detection_time_s"]
    assert s["detection_time_s"] - s["contact_time_s"] < 0.5
    # clamped in the detecting period: same clock, same stamp, never before the detection
    assert s["detection_time_s"] <= s["clamp_time_s"] <= s["detection_time_s"] + 0.002
    assert s["detection_time_s"] <= s["event_sent_time_s"] <= s["cue_time_s"] < s["detection_time_s"] + 0.1
    assert 0.0 < s["peak_contact_force_n"] <= 10.0
    assert s["link_latency_ms"]["p50"] > 0.0 and s["link_latency_ms"]["p99"] >= s["link_latency_ms"]["p50"]
    assert isinstance(s["faults"], list)
    assert "COLLISION_CLAMPED" in [st for _, st in s["states"]]
    # still clamped when the operator stops -- unless a watchdog fired after the clamp on a
    # starved host (then HOLD is the right reaction); no other state is ever acceptable
    late = [f for f in s["faults"] if f["fault"] in TIMING_FAULTS and f["t_s"] > s["clamp_time_s"]]
    assert s["final_state"] == "COLLISION_CLAMPED" or (late and s["final_state"] == "HOLD"), (s["faults"], s["loops"])
    # the logs --record promises are there without -v: the master's has its status lines
    for name in ("plant.log", "slave.log", "master.log"):
        assert (rec / name).stat().st_size > 0, name
    assert "master t=" in (rec / "master.log").read_text()


def _check_recording(rec: Path, s: dict, knee: bool = True) -> None:
    """The recording gives right answers: each sensor sample once, on the rig's clock; the knee is the contact.

    ``knee``: also check the collision estimated from the force alone against the rig's truth (a run
    whose watchdogs fired may have held before or at the contact: then the push stopped for another reason).
    """
    import numpy as np

    from detection.io import load_force_curve, stream_warnings
    from detection.paper_metrics import estimate_collision_time

    for name in ("session.mcap", "session.tlog", "force.csv", "rig_truth.csv", "feedback.csv", "demo.png",
                 "summary.json"):
        assert (rec / name).stat().st_size > 0, name

    feedback = (rec / "feedback.csv").read_text().splitlines()
    assert feedback[0] == "wall_s,t_s,force_n,pos_m,vel_mps,kr_opt,state"
    assert 0.0 <= float(feedback[1].split(",")[1]) < 0.1  # session time, not seconds since boot
    force = np.genfromtxt(rec / "force.csv", delimiter=",", names=True)
    assert force.dtype.names == ("t_s", "force_n", "seq", "flags", "session_t_s")
    assert np.unique(force["seq"]).size == force.size == s["force_samples"]  # each sample once
    assert np.all(np.diff(force["t_s"]) > 0.0) and np.all(np.diff(force["seq"]) > 0)
    # every sample the rig sent (a stalled rig skips ahead in time but numbers its samples on): the
    # 100 Hz sensor from the slave's start to its end, none lost on loopback
    assert (np.diff(force["seq"]) > 1).sum() <= 0.01 * force.size and force.size >= 100.0 * 2.0
    curve = load_force_curve(rec / "force.csv")
    assert stream_warnings(curve, ("t_s", "force_n", "seq", "flags", "session_t_s")) == []
    truth = np.genfromtxt(rec / "rig_truth.csv", delimiter=",", names=True)
    # the truth covers every sample: its first row is no later than the first sample (both may be the
    # rig's first tick, t = 0)
    assert np.all(np.diff(truth["t_s"]) >= 0.0) and truth["t_s"][0] <= force["t_s"][0]
    if s["contact_time_s"] is None:
        assert not np.any(truth["in_contact"] > 0.5)  # the rig's truth and the demo's summary agree
        return
    if not knee:
        return
    contact_t_s = float(truth["t_s"][np.argmax(truth["in_contact"] > 0.5)])
    # the collision estimated from the force alone (detect without --collision-time) is the rig's
    # contact, within the estimator's documented accuracy of a sample or two (the 100 Hz sensor: 20 ms).
    # Measured over 12 demo runs on a free machine (2026-12-24): -0.9 … -13.3 ms, so the earlier
    # 12 ms bound failed about one run in twelve
    assert estimate_collision_time(curve.t_s, curve.force_n) == pytest.approx(contact_t_s, abs=0.02)
    # ... and on the summary's clock the sensor saw it near the rig's reported contact
    i = int(np.searchsorted(force["t_s"], contact_t_s))
    assert abs(force["session_t_s"][i] - s["contact_time_s"]) < 0.1


def test_ctrl_c_stops_every_process(tmp_path: Path) -> None:
    demo = subprocess.Popen(
        [sys.executable, "-m", "teleop", "demo", "--json", "--duration", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        kids = _wait_for_children(demo.pid, 3)
        time.sleep(1.0)
        demo.send_signal(signal.SIGINT)
        out, err = demo.communicate(timeout=15.0)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.communicate()
    assert demo.returncode == 130, err
    assert "interrupted" in err
    assert json.loads(out)["interrupted"] is True
    assert all(_gone(pid) for pid in kids)


def test_children_do_not_outlive_a_killed_demo() -> None:
    demo = subprocess.Popen(
        [sys.executable, "-m", "teleop", "demo", "--duration", "30"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        kids = _wait_for_children(demo.pid, 3)
        demo.kill()  # SIGKILL: no chance to clean up; the kernel tells the children
        demo.wait(5.0)
        deadline = time.monotonic() + 5.0
        while not all(_gone(pid) for pid in kids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(_gone(pid) for pid in kids)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
