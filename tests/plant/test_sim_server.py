"""The simulated rig as a protocol server, driven through PlantLink over real loopback UDP."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from plant.dialect import RIG_COMPONENT_ID, RIG_SYSTEM_ID
from plant.endpoint import MavEndpoint
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample
from plant.link import PlantLink
from plant.tlog import TlogWriter, read_force_curve
from plant.transport import UdpListener
from sim_plant.experiments import rig_params_for
from sim_plant.params import RigParams
from sim_plant.rig import SimRig
from sim_plant.server import ServerConfig, SimPlantServer

from .conftest import wait_for

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def _params(sensor_rate_hz=100.0, state_rate_hz=100.0, experiment=None):
    p = rig_params_for(experiment) if experiment else RigParams()
    return replace(p, sensor=replace(p.sensor, rate_hz=sensor_rate_hz), axis=replace(p.axis, state_rate_hz=state_rate_hz))


@contextlib.contextmanager
def serving(*, speedup=1.0, key=None, outs=(), record=None, lease_s=None, **params_kw):
    listener = UdpListener("127.0.0.1", 0, outputs=tuple(outs))
    tlog = TlogWriter(record) if record else None
    ep = MavEndpoint(listener, source_system=RIG_SYSTEM_ID, source_component=RIG_COMPONENT_ID, key=key, tlog=tlog)
    config = ServerConfig(speedup=speedup) if lease_s is None else ServerConfig(speedup=speedup, commander_lease_s=lease_s)
    server = SimPlantServer(SimRig(_params(**params_kw), seed=1), ep, config)
    stop = threading.Event()
    thread = threading.Thread(target=server.run, args=(stop,), daemon=True)
    thread.start()
    host, port = listener.local_address
    try:
        yield server, f"udp:{host}:{port}"
    finally:
        stop.set()
        thread.join(timeout=5)
        server.close()


class Collector:
    """Polls a link (sending a command at a fixed rig-independent wall rate if given)."""

    def __init__(self, link):
        self.link = link
        self.values = []

    def run_for(self, wall_s, command=None, period_s=0.01):
        end = time.monotonic() + wall_s
        seq = 0
        while time.monotonic() < end:
            if command is not None:
                seq += 1
                self.link.send(replace(command, seq=seq, t_s=time.monotonic()))
            self.values.extend(self.link.poll())
            time.sleep(period_s)
        self.values.extend(self.link.poll())
        return self

    def states(self):
        return [r.value for r in self.values if isinstance(r.value, AxisState)]

    def forces(self):
        return [r for r in self.values if isinstance(r.value, ForceSample)]


PULL = AxisCommand(0.0, AxisMode.VELOCITY, -0.005, 0.01, 100.0, 0)  # 5 mm/s away from the bone


def test_round_trip_command_motion_telemetry():
    with serving(speedup=2.0) as (server, url), PlantLink.open(url) as link:
        c = Collector(link).run_for(0.5, PULL)
        states = c.states()
        assert states and states[-1].mode is AxisMode.VELOCITY
        assert states[-1].vel_mps == pytest.approx(-0.005, rel=0.05)
        assert states[-1].pos_m < -0.002  # ~0.9 s of rig time at 5 mm/s, minus the ramp
        assert c.forces() and link.sensor_config.sample_rate_hz == 100.0
        assert link.axis_config.command_timeout_s == pytest.approx(0.1)
        assert link.last_heartbeat_rx_s == link.last_heartbeat_rx_s  # not NaN: rig heartbeat seen
        assert server.commands_accepted >= 20 and server.commands_refused == 0
        assert link.health().errors == 0


def test_force_rate_within_2_percent_of_sensor_rate():
    speedup, rate = 4.0, 100.0
    with serving(speedup=speedup, sensor_rate_hz=rate, state_rate_hz=20.0) as (_, url), PlantLink.open(url) as link:
        Collector(link).run_for(0.3)  # settle
        c = Collector(link).run_for(2.5, period_s=0.005)
        rx = np.array([r.rx_s for r in c.forces()])
        seq = np.array([r.value.seq for r in c.forces()], dtype=float)
        # wall time per sample as the least-squares slope of arrival time against sequence number:
        # one burst delayed by a loaded host at either end of the window does not bias it, as the
        # first-to-last difference did (measured 105 Hz under load 5)
        measured_hz = 1.0 / float(np.polyfit(seq, rx, 1)[0]) / speedup  # per rig second
        assert measured_hz == pytest.approx(rate, rel=0.02)
        health = link.health()
        assert health.force_rate_hz == pytest.approx(rate * speedup, rel=0.1)
        assert health.force_gaps == 0


def test_command_timeout_decelerates_within_limit_and_holds():
    with serving(speedup=1.0, state_rate_hz=200.0) as (server, url), PlantLink.open(url) as link:
        Collector(link).run_for(0.4, PULL)
        c = Collector(link).run_for(0.6)  # no more commands
        states = c.states()
        first = next((i for i, s in enumerate(states) if s.faults & DriveFault.COMMAND_TIMEOUT), None)
        assert first is not None, "drive never reported COMMAND_TIMEOUT"
        stopping = states[max(0, first - 1) :]
        assert abs(stopping[0].vel_mps) > 0.003, "was not moving when the timeout fired"
        decel = server.rig.params.axis.decel_limit_mps2
        for a, b in zip(stopping, stopping[1:]):  # slope of the stop ramp, 1 encoder count of slack
            assert abs(b.vel_mps - a.vel_mps) <= decel * (b.t_s - a.t_s) * 1.2 + 5e-4, (a, b)
        hold = [s for s in stopping if s.t_s > stopping[0].t_s + 0.1]
        # velocity estimate noise is one encoder count per servo tick (0.2 mm/s)
        assert hold and max(abs(s.vel_mps) for s in hold) < 5e-4
        assert max(s.pos_m for s in hold) - min(s.pos_m for s in hold) < 5e-6
        assert all(s.faults & DriveFault.COMMAND_TIMEOUT for s in hold)
        assert any("timeout" in t.text for t in link.status_texts)
        assert wait_for(lambda: (list(link.poll()), link.rig_status and link.rig_status.command_timeouts >= 1)[1])


def test_out_of_limit_command_refused_with_status_not_executed():
    too_fast = AxisCommand(0.0, AxisMode.VELOCITY, -0.2, 0.05, 100.0, 0)  # 200 mm/s: beyond the drive
    with serving(speedup=1.0) as (server, url), PlantLink.open(url) as link:
        c = Collector(link).run_for(0.25, too_fast, period_s=0.05)
        assert server.commands_accepted == 0 and server.commands_refused >= 3
        assert all(abs(s.vel_mps) < 1e-6 and s.mode is AxisMode.DISABLED for s in c.states())
        texts = [t.text for t in link.status_texts]
        assert any(t.startswith("refused command") and t.endswith("beyond +/-0.05") for t in texts), texts
        assert wait_for(lambda: (list(link.poll()), link.rig_status and link.rig_status.commands_refused >= 3)[1])
        assert link.rig_status.last_refused_seq == server.last_refused_seq
        assert link.rig_status.faults & DriveFault.COMMAND_REFUSED


def test_signing_counters_visible_in_rig_status(key, key_file, tmp_path):
    from plant.signing import new_key_file

    with serving(key=key) as (server, url):
        with PlantLink.open(url, key_file=key_file) as good:
            Collector(good).run_for(0.15, PULL)
            assert server.commands_accepted >= 5
            with PlantLink.open(url) as unsigned, PlantLink.open(url, key_file=new_key_file(tmp_path / "x")) as wrong:
                for link in (unsigned, wrong):
                    Collector(link).run_for(0.1, PULL)
            accepted = server.commands_accepted
            assert wait_for(lambda: (list(good.poll()), good.rig_status.sig_bad_dropped >= 5)[1])
            status = good.rig_status
            assert status.signing and status.sig_unsigned_dropped >= 5 and status.sig_bad_dropped >= 5
            assert server.commands_accepted == accepted  # nothing from the others got through
            assert good.health().errors == 0


def test_telemetry_copied_to_out_endpoints_and_recorded_then_detected(tmp_path, capsys):
    from teleop.cli import main

    monitor = MavEndpoint(UdpListener("127.0.0.1", 0), source_system=250, source_component=1)
    out = monitor.transport.local_address
    rec = tmp_path / "rig.tlog"
    push = AxisCommand(0.0, AxisMode.VELOCITY, 0.004, 0.01, 100.0, 0)
    try:
        with serving(speedup=4.0, outs=[out], record=rec, experiment="4.5") as (_, url), PlantLink.open(url) as link:
            Collector(link).run_for(0.25, PULL)
            Collector(link).run_for(0.6, push)  # back through contact into the bone
            got = monitor.receive()
            assert any(m.get_type() == "RIG_FORCE_SAMPLE" for _, m in got)
    finally:
        monitor.close()
    t, f = read_force_curve(rec)
    assert len(t) > 200 and f.min() < f[0]
    capsys.readouterr()
    assert main(["detect", str(rec), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_samples"] == len(t)


def test_longest_loop_stall_is_measured():
    """A host that starves the rig's loop shows in max_loop_gap_s (the demo reports it beside faults)."""
    listener = UdpListener("127.0.0.1", 0)
    ep = MavEndpoint(listener, source_system=RIG_SYSTEM_ID, source_component=RIG_COMPONENT_ID)
    server = SimPlantServer(SimRig(_params(), seed=1), ep, ServerConfig())
    now = [100.0]

    def sleep(dt: float) -> None:
        now[0] += dt + (0.04 if 100.0049 < now[0] < 100.0061 else 0.0)  # one 40 ms stall

    try:
        server.run(threading.Event(), duration_s=0.1, clock=lambda: now[0], sleep=sleep)
    finally:
        server.close()
    assert server.max_loop_gap_s == pytest.approx(0.041, abs=1e-6)
