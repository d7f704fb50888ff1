"""``sim-plant --rt-priority N``: the rig's process really runs under SCHED_FIFO, judged by the kernel."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from teleop.cli import main
from teleop.core.realtime import realtime_refusal

PRIORITY = 7


def _fifo_allowed_in_a_child(prefix: list[str]) -> bool:
    probe = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({PRIORITY}))"
    return subprocess.run([*prefix, sys.executable, "-c", probe], capture_output=True).returncode == 0


def test_refusal_agrees_with_the_kernel() -> None:
    # what the demo asks beforehand must match what sched_setscheduler then does
    assert (realtime_refusal(PRIORITY) is None) == _fifo_allowed_in_a_child([])
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("setpriv not installed: cannot drop CAP_SYS_NICE for the refused case")
    dropped = [setpriv, "--bounding-set=-sys_nice", "--inh-caps=-sys_nice"]
    code = "from teleop.core.realtime import realtime_refusal as r; import sys; sys.exit(0 if r(%d) is None else 1)"
    said_allowed = subprocess.run([*dropped, sys.executable, "-c", code % PRIORITY]).returncode == 0
    assert said_allowed == _fifo_allowed_in_a_child(dropped)


def test_out_of_range_priority_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim-plant", "--listen", "udp:127.0.0.1:0", "--rt-priority", "100", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rt-priority 100" in err[0]


@pytest.mark.multiprocess
def test_the_rig_process_runs_under_sched_fifo() -> None:
    if realtime_refusal(PRIORITY) is not None:
        pytest.skip(f"SCHED_FIFO not allowed here: {realtime_refusal(PRIORITY)}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", "udp:127.0.0.1:0", "--experiment", "4.5",
         "--rt-priority", str(PRIORITY), "--duration", "3", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        policy, priority = None, None
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                policy = os.sched_getscheduler(proc.pid)  # the kernel's view, not the rig's report
                priority = os.sched_getparam(proc.pid).sched_priority
            except ProcessLookupError:
                break
            if policy == os.SCHED_FIFO:
                break
            time.sleep(0.05)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert policy == os.SCHED_FIFO and priority == PRIORITY, err
    assert proc.returncode == 0, err
    assert f"sim-plant: SCHED_FIFO priority {PRIORITY}" in err
    assert json.loads(out.strip().splitlines()[-1])["scheduling"] == f"SCHED_FIFO priority {PRIORITY}"


def test_the_demo_passes_the_priority_when_allowed_and_warns_once_otherwise(
        capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.cli_demo import DEMO_RT_PRIORITY, rt_priority_argv

    assert rt_priority_argv(DEMO_RT_PRIORITY, None) == ("--rt-priority", str(DEMO_RT_PRIORITY))
    assert rt_priority_argv(0) == ()
    assert capsys.readouterr().err == ""
    assert rt_priority_argv(DEMO_RT_PRIORITY, "needs CAP_SYS_NICE") == ()
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "warning" in err[0] and "CAP_SYS_NICE" in err[0]
