"""A delayed, lossy link between the slave and the rig (issue 10 item 5), judged by the rig's own telemetry.

Three parts, no mocks: ``fracture-teleop sim-plant`` (its ``--json`` ground
truth: peak contact force) with ``--out`` to an independent pymavlink monitor
(``tests/support/rig_monitor.py``), ``fracture-teleop slave`` with the hurried
scripted operator pushing into the bone at 9 mm/s, and between them
:class:`plant.impair.ImpairedUdpProxy` (loopback, seeded, bounded in time).
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time

import pytest

from plant.impair import ImpairedUdpProxy
from tests.support import free_udp_port
from tests.support.rig_monitor import RigMonitor

pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]

FORCE_LIMIT_N = 30.0  # the slave's default limits.force_limit_n
STATUS = re.compile(r"^slave t=\s*([0-9.]+)s (\w+)\b.*? faults=\[([^\]]*)\]")  # a cause may follow the state



@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return dict(os.environ)  # the session's shared cache (tests/conftest.py)


def _run(env: dict[str, str], *, impair_at_s: float | None, seed: int) -> dict[str, object]:
    """sim-plant <- proxy <- slave (hurried, 9 mm/s); the proxy goes bad at ``impair_at_s`` of the slave's run."""
    port = free_udp_port()
    monitor = RigMonitor()
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--out", monitor.url,
         "--experiment", "4.5", "--duration", "60", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines: list[tuple[float, str]] = []
    switched: list[float] = []
    try:
        assert "listening" in (rig.stderr.readline() if rig.stderr else "")
        bad = dict(delay_s=0.05, jitter_s=0.01, loss=0.2)
        with ImpairedUdpProxy(("127.0.0.1", port), seed=seed, max_duration_s=60.0,
                              **(bad if impair_at_s is None else {})) as proxy:
            slave = subprocess.Popen(
                [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{proxy.port}", "--operator",
                 "hurried", "--speed-mm-s", "9", "--duration", "6", "--status-period", "0.05", "--spin-ms", "0",
                 "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)

            def read_status() -> None:
                assert slave.stderr is not None
                for line in slave.stderr:
                    now = time.monotonic()
                    lines.append((now, line.rstrip()))
                    m = STATUS.match(line)
                    if m and impair_at_s is not None and not switched and float(m.group(1)) >= impair_at_s:
                        proxy.impair(**bad)  # the link goes bad in the middle of the approach
                        switched.append(now)

            stdout_chunks: list[str] = []

            def read_stdout() -> None:
                assert slave.stdout is not None
                stdout_chunks.append(slave.stdout.read())

            # Both pipes are read by threads of their own: communicate() would read (and close)
            # stderr underneath the status reader.
            reader = threading.Thread(target=read_status, daemon=True)
            out_reader = threading.Thread(target=read_stdout, daemon=True)
            reader.start()
            out_reader.start()
            slave.wait(timeout=90)
            reader.join(timeout=5)
            out_reader.join(timeout=5)
            out = "".join(stdout_chunks)
            for pipe in (slave.stdout, slave.stderr):
                if pipe is not None:
                    pipe.close()
            up, down = proxy.up, proxy.down
        rig.terminate()
        rig_out, _ = rig.communicate(timeout=20)
    finally:
        for proc in (rig,):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        monitor.close()
    assert slave.returncode == 0, "\n".join(text for _, text in lines[-5:])
    return {"report": json.loads(out), "truth": json.loads(rig_out.strip().splitlines()[-1]), "lines": lines,
            "switched": switched, "monitor": monitor, "up": up, "down": down}


def test_a_link_that_goes_bad_mid_approach_stops_the_axis_and_names_the_cause(env: dict[str, str]) -> None:
    """50 ms ± 10 ms and 20 % loss each way from 1.9 s on, while the operator pushes back toward the bone."""
    r = _run(env, impair_at_s=1.9, seed=3)
    report, truth, lines, monitor = r["report"], r["truth"], r["lines"], r["monitor"]
    assert isinstance(report, dict) and isinstance(truth, dict) and isinstance(lines, list)
    assert isinstance(monitor, RigMonitor)
    assert r["switched"], "the slave never reached 1.9 s of its run"
    t_bad = r["switched"][0]
    # the proxy really impaired the link: about a fifth of the datagrams lost each way
    assert 0.1 < r["up"].dropped / r["up"].received < 0.3  # type: ignore[attr-defined]
    after = monitor.axis_between(t_bad + 0.3, t_bad + 3.5)
    travel_mm = (max(a.pos_m for a in after) - min(a.pos_m for a in after)) * 1e3 if after else math.nan
    print(f"peak contact force {truth['peak_contact_force_n']:.2f} N; travel from 0.3 s after the link went bad "
          f"{travel_mm:.4f} mm; faults {sorted({n for _, n in report['faults']})}")
    # ground truth: the contact force never exceeded the limit ...
    assert truth["peak_contact_force_n"] <= FORCE_LIMIT_N, truth
    # ... the axis stood still (rig telemetry) from 0.3 s after the link went bad to the end ...
    assert len(after) > 500
    assert travel_mm <= 0.05, travel_mm
    # ... and the slave said why: RIG_LINK_DELAYED in its status lines and its report
    status = [(t, STATUS.match(text)) for t, text in lines]
    late = [m for t, m in status if m is not None and t > t_bad + 0.3]
    assert late and all(m.group(2) != "FOLLOWING" and "RIG_LINK_DELAYED" in m.group(3) for m in late), late[:3]
    assert "RIG_LINK_DELAYED" in {name for _, name in report["faults"]}
    assert report["final_state"] in ("HOLD", "DISABLED", "FAULT")


def test_a_bad_link_from_the_start_holds_the_axis_and_names_the_cause(env: dict[str, str]) -> None:
    """The issue's run: 50 ms ± 10 ms and 20 % loss each way from the start (the scripted operator presses at 50 ms)."""
    r = _run(env, impair_at_s=None, seed=1)
    report, truth, monitor = r["report"], r["truth"], r["monitor"]
    assert isinstance(report, dict) and isinstance(truth, dict) and isinstance(monitor, RigMonitor)
    states = report["states"]
    print(f"peak contact force {truth['peak_contact_force_n']:.2f} N; states {[s for _, s in states]}")
    assert truth["peak_contact_force_n"] <= FORCE_LIMIT_N
    # at most the first tens of ms in FOLLOWING (the link counts as delayed 60 ms after the first period) ...
    following = sum(b[0] - a[0] for a, b in zip(states, [*states[1:], [report["stop_wall_s"], ""]])
                    if a[1] in ("FOLLOWING", "COLLISION_CLAMPED"))
    assert following <= 0.1, states
    assert "RIG_LINK_DELAYED" in {name for _, name in report["faults"]}
    assert report["final_state"] != "FOLLOWING"
    # ... and the rig's axis never went anywhere (onset speed 1 mm/s for those periods at most)
    assert monitor.axis and (max(a.pos_m for a in monitor.axis) - monitor.axis[0].pos_m) <= 5e-5
