"""Ctrl-C during ``evaluate --jobs 2``: stops at once, exit 130, no worker left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.multiprocess


def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(entry.name))
            except OSError:
                continue
    return kids


def test_ctrl_c_stops_a_parallel_suite_promptly() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop", "evaluate", "--suite", "full", "--jobs", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # wait until the workers are simulating
            if "simulated" in line:
                break
        workers = _children(proc.pid)
        assert workers
        sent = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        rest = proc.communicate(timeout=20)[1]
        stopped_after = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130
    assert rest.strip().splitlines()[-1] == "fracture-teleop evaluate: interrupted" and "Traceback" not in rest
    assert stopped_after < 10.0  # not the minutes the rest of the suite would take
    deadline = time.monotonic() + 5.0
    while any(os.path.exists(f"/proc/{pid}") for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(os.path.exists(f"/proc/{pid}") for pid in workers)
