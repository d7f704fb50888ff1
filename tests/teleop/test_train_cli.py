"""``fracture-teleop train`` end to end, through the real CLI processes.

One pair of virtual attempts (steady, hurried) on the same case and seed is
run once for the module: each is the demo's three processes (sim-plant, the
real slave, the master), scored from the rig's ground truth, stored in a real
SQLite file; ``train --report`` must list both with the scores they printed.
"""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from teleop.training.score import COMPONENTS

pytestmark = pytest.mark.multiprocess

CASE = "first-reduction"
#: contact comes ~2.7 s (steady) / ~1.8 s (hurried) after the deadman press: 5 s leave the hurried overrun in
DURATION_S = 5.0
#: a hurried attempt must lose at least this much against a steady one (measured ~20 points before the
#: production detector learned to decide on one drive-corroborated sample, f41d6c6, which halved the hurried
#: peak force; measured since: 98.5 vs 91.1, a gap of 7.4, on 2026-12-21 at load ~1)
FAIR_MARGIN = 4.0


def _train(*argv: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "teleop", "train", *argv], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "FRACTURE_TELEOP_DEBUG": ""})


#: a pair the host disturbed (a stalled process tripped a watchdog) is run again, this often at most
RETRIES = 1


def _comparable(a: dict[str, Any]) -> bool:
    """Reduced, and no host fault before contact + 1 s (the approach and the contact force are the skill)."""
    return bool(a["reduced"]) and all(t is not None and t > a["contact_time_s"] + 1.0
                                      for t in a["system_fault_times_s"])


def _pair(db: Path) -> dict[str, Any]:
    out: dict[str, Any] = {"db": db}
    for profile in ("steady", "hurried"):
        t = time.monotonic()
        proc = _train("--trainee", "Ada Lovelace", "--scenario", CASE, "--operator", profile, "--seed", "0",
                      "--duration", str(DURATION_S), "--db", str(db), "--json")
        assert proc.returncode == 0, proc.stderr
        out[profile] = json.loads(proc.stdout)
        out[f"{profile}_wall_s"] = time.monotonic() - t
    return out


@pytest.fixture(scope="module")
def attempts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One steady and one hurried attempt in a fresh database (again on a starved host, see RETRIES)."""
    for attempt in range(RETRIES + 1):
        out = _pair(tmp_path_factory.mktemp("training") / "training.sqlite")
        out["disturbed"] = [p for p in ("steady", "hurried") if not _comparable(out[p])]
        if not out["disturbed"]:
            break
        print(f"pair {attempt} disturbed by the host: " + "; ".join(
            f"{p}: {out[p]['system_faults']}" for p in out["disturbed"]))
    return out


def test_list_scenarios_json_has_at_least_six() -> None:
    proc = _train("--list-scenarios", "--json", timeout=30)
    assert proc.returncode == 0, proc.stderr
    cases = json.loads(proc.stdout)["scenarios"]
    assert len(cases) >= 6
    for c in cases:
        assert set(c) == {"name", "description", "difficulty"} and 1 <= c["difficulty"] <= 5


def test_attempt_json_carries_score_and_components(attempts: dict[str, Any]) -> None:
    for profile in ("steady", "hurried"):
        a = attempts[profile]
        for key in ("score", "peak_contact_force_n", "collisions", "duration_s", "components", "feedback",
                    "attempt_id", "recording"):
            assert key in a, key
        assert set(a["components"]) == set(COMPONENTS)
        assert 0.0 <= a["score"] <= 100.0
        assert a["reduced"] or profile in attempts["disturbed"]  # only a host fault may stop the approach
        assert a["scenario"] == CASE and a["operator"] == profile and a["device"] == "virtual"
        assert DURATION_S - 0.5 <= a["duration_s"] <= DURATION_S + 0.5
        assert a["weakest"] in COMPONENTS and len(a["feedback"]) > 20
        assert Path(a["recording"]).stat().st_size > 0
        # the attempt's recording: the session's MCAP where it writes one, else the slave's tlog
        mcap = Path(a["folder"]) / "session.mcap"
        assert Path(a["recording"]) == (mcap if mcap.exists() else Path(a["folder"]) / "session.tlog")
        # secured as the demo is by default, and no secret lands in the recording
        assert a["secured"] is True
        assert not [f for f in Path(a["folder"]).rglob("*") if f.suffix in (".key", ".pem")]
        print(f"{profile}: score {a['score']}, peak {a['peak_contact_force_n']:.2f} N, "
              f"wall {attempts[profile + '_wall_s']:.1f} s, system faults {a['system_faults']}")


def test_scored_from_the_rigs_ground_truth(attempts: dict[str, Any]) -> None:
    for profile in ("steady", "hurried"):
        a = attempts[profile]
        folder = Path(a["folder"])
        plant = json.loads((folder / "reports.json").read_text())["plant"]
        # the peak is the rig's own (sim-plant --json), not the slave's measured force
        assert a["peak_contact_force_n"] == pytest.approx(plant["peak_contact_force_n"], rel=1e-9)
        assert plant["truth_rows"] > 5000 and (folder / "truth.csv").exists() and (folder / "commands.csv").exists()
        stored = json.loads((folder / "attempt.json").read_text())
        assert stored["score"] == a["score"] and stored["attempt_id"] == a["attempt_id"]


def test_hurried_scores_measurably_below_steady(attempts: dict[str, Any]) -> None:
    steady, hurried = attempts["steady"], attempts["hurried"]
    if attempts["disturbed"]:
        # a watchdog tripped by a CPU-starved host can stop an attempt before contact: no skill comparison then
        pytest.skip(f"host disturbed the approach in every pair ({attempts['disturbed']}); "
                    f"scores steady {steady['score']}, hurried {hurried['score']}")
    assert hurried["peak_contact_force_n"] > steady["peak_contact_force_n"]
    assert steady["score"] - hurried["score"] >= FAIR_MARGIN, (steady["score"], hurried["score"])


def test_report_lists_both_with_the_printed_scores(attempts: dict[str, Any], tmp_path: Path) -> None:
    db = attempts["db"]
    plot = tmp_path / "progress.png"
    proc = _train("--report", "--trainee", "Ada Lovelace", "--db", str(db), "--json", "--plot", str(plot),
                  timeout=60)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    listed = rep["attempts"]
    assert [a["score"] for a in listed] == [attempts["steady"]["score"], attempts["hurried"]["score"]]  # oldest first
    assert [a["operator"] for a in listed] == ["steady", "hurried"]
    assert rep["best"][CASE]["score"] == max(attempts["steady"]["score"], attempts["hurried"]["score"])
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the file is real SQLite, read here without the project's code
    raw = sqlite3.connect(db)
    try:
        rows = raw.execute("SELECT a.score, a.recording FROM attempts a JOIN trainees t ON a.trainee_id = t.id "
                           "WHERE t.name = 'Ada Lovelace' ORDER BY a.id").fetchall()
    finally:
        raw.close()
    assert [r[0] for r in rows] == [attempts["steady"]["score"], attempts["hurried"]["score"]]
    assert [r[1] for r in rows] == [attempts["steady"]["recording"], attempts["hurried"]["recording"]]
    text = _train("--report", "--trainee", "Ada Lovelace", "--db", str(db), timeout=60)
    assert text.returncode == 0 and f"{attempts['steady']['score']:.1f}" in text.stdout


def test_next_follows_the_curriculum(attempts: dict[str, Any]) -> None:
    from sim_plant.cases import CASES

    best = max(attempts["steady"]["score"], attempts["hurried"]["score"])
    # advance past the first case once its best score reaches the bar (75)
    assert attempts["hurried"]["next_scenario"] == (CASES[1].name if best >= 75.0 else CASES[0].name)


def test_a_database_locked_during_the_attempt_keeps_the_attempt(tmp_path: Path) -> None:
    db = tmp_path / "training.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop", "train", "--trainee", "Bo", "--scenario", "pause-then-contact",
         "--duration", "3", "--seed", "0", "--db", str(db), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    holder = None
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()  # printed once the database was checked, as the attempt starts
        assert "recording in" in first, first
        holder = sqlite3.connect(db, isolation_level=None)
        holder.execute("BEGIN EXCLUSIVE")  # another writer holds the file while the trainee is busy
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        if holder is not None:
            holder.execute("ROLLBACK")
            holder.close()
    assert proc.returncode == 2, err
    lines = [ln for ln in err.strip().splitlines() if "error" in ln]
    assert len(lines) == 1 and "locked" in lines[0] and "NOT stored" in lines[0]
    printed = json.loads(out)  # the trainee still sees the score
    folder = Path(printed["folder"])
    assert str(folder) in lines[0]
    kept = json.loads((folder / "attempt.json").read_text())
    assert kept["score"] == printed["score"] and Path(kept["recording"]).exists()
    raw = sqlite3.connect(db)
    try:
        assert raw.execute("SELECT count(*) FROM attempts").fetchone()[0] == 0
    finally:
        raw.close()


def test_a_joystick_that_never_comes_is_one_line(tmp_path: Path) -> None:
    proc = _train("--trainee", "Cy", "--device", "sdl", "--device-wait", "0", "--db", str(tmp_path / "t.sqlite"),
                  timeout=60)
    assert proc.returncode == 2
    errors = [ln for ln in proc.stderr.strip().splitlines() if "error" in ln]
    assert len(errors) == 1 and "joystick" in errors[0] and "Traceback" not in proc.stderr


def test_ctrl_c_stops_the_attempt_keeps_the_recording_and_stores_nothing(tmp_path: Path) -> None:
    import signal

    db = tmp_path / "training.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop", "train", "--trainee", "Di", "--scenario", CASE, "--db", str(db)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        assert "recording in" in first, first
        folder = Path(first.rsplit("recording in ", 1)[1].strip())
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "not scored" in err and str(folder) in err
    assert (folder / "slave.log").exists() and (folder / "reports.json").exists()
    raw = sqlite3.connect(db)
    try:
        assert raw.execute("SELECT count(*) FROM attempts").fetchone()[0] == 0
    finally:
        raw.close()
