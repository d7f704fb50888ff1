"""Issue 12's "done when", against the released processes, judged by the rig's own telemetry.

- With ``--keys DIR``: a plain zenoh peer and a peer with a certificate of
  another CA receive nothing; an insider with the observer certificate sees
  the session, and once the master is SIGKILLed its replay of everything it
  saw (commands and heartbeats with their tags, the master's liveliness key,
  claim and release requests) cannot keep the axis moving: stopped within
  150 ms of the kill, <= 0.05 mm of motion after that.
- Signed commands captured from a slave's own ``--tlog`` and replayed after a
  rig restart move nothing (and the same replay *does* move a rig that lost
  its timestamp file: the test can see the attack).
- ``sim-plant --listen udp:0.0.0.0:PORT`` without a key exits 2 with one line.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from teleop.protocol.credentials import KeysDir
from teleop.link import free_tcp_endpoint
from teleop.rig_processes import free_udp_port
from tests.security import attacker as atk
from tests.security.conftest import until
from tests.support import rt_argv

pytestmark = pytest.mark.multiprocess

STOP_WITHIN_S = 0.150
STILL_M = 0.05e-3


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
    with open(log, "wb") as f, open(log.with_suffix(".out"), "wb") as out:
        return subprocess.Popen([sys.executable, "-m", "teleop", *argv], stdout=out, stderr=f, env=env)


def _stop(*procs: subprocess.Popen[bytes]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(2.0)


def _tail(log: Path) -> str:
    return " | ".join(log.read_text(errors="replace").strip().splitlines()[-4:]) if log.exists() else ""


def test_secured_session_outsiders_see_nothing_and_an_observer_replay_cannot_keep_the_axis_moving(
    tmp_path: Path, rig_keys: KeysDir, foreign_keys: KeysDir
) -> None:
    for attempt in range(2):  # one retry on a host too starved for the session to get going
        folder = tmp_path / f"attempt{attempt}"
        folder.mkdir()
        if _observer_replay_attack(folder, rig_keys, foreign_keys):
            return
        print(f"attempt {attempt}: the session never got going: {_tail(folder / 'slave.log')}")
    pytest.fail(f"the session never got going (twice): {_tail(folder / 'slave.log')} / {_tail(folder / 'master.log')}")


def _observer_replay_attack(tmp_path: Path, rig_keys: KeysDir, foreign_keys: KeysDir) -> bool:
    """One secured session attacked; False if it never got moving (a starved host), else asserts."""
    keys = tmp_path / "keys"  # a private copy: the timestamp files beside rig.key are this test's
    shutil.copytree(rig_keys.root, keys)
    rig_url = f"udp:127.0.0.1:{free_udp_port()}"
    slave_ep, master_ep = free_tcp_endpoint(protocol="tls"), free_tcp_endpoint(protocol="tls")
    rig = f"sec{os.getpid()}"
    monitor = atk.RigMonitor()
    procs: list[subprocess.Popen[bytes]] = []
    sessions = []
    try:
        procs.append(_start(["sim-plant", "--listen", rig_url, "--out", monitor.out_url, "--keys", str(keys),
                             "--gap-mm", "8", "--duration", "40"], tmp_path / "plant.log"))
        procs.append(_start(["slave", "--plant", rig_url, "--listen", slave_ep, "--rig-id", rig, "--keys", str(keys),
                             "--spin-ms", "0", "--duration", "35", "-v", "--json"], tmp_path / "slave.log"))
        master = _start(["master", "--connect", slave_ep, "--listen", master_ep, "--rig-id", rig, "--keys", str(keys),
                         "--device", "virtual", "--operator", "steady", "--duration", "30", "--slave-wait", "20"],
                        tmp_path / "master.log")
        procs.append(master)
        both = [slave_ep, master_ep]
        plain = atk.raw_session([e.replace("tls/", "tcp/") for e in both])  # no TLS at all
        no_cert = atk.raw_session(both, ca=rig_keys.ca_cert)  # TLS, trusts the CA, but brings no certificate
        foreign = atk.raw_session(both, ca=foreign_keys.ca_cert, cert=foreign_keys.cert("master"),
                                  key=foreign_keys.key("master"))
        observer = atk.raw_session(both, ca=rig_keys.ca_cert, cert=rig_keys.cert("observer"),
                                   key=rig_keys.key("observer"))
        sessions = [plain, no_cert, foreign, observer]
        outsiders = {name: atk.Eavesdropper(s, rig).start()
                     for name, s in (("plain", plain), ("no-cert", no_cert), ("foreign-ca", foreign))}
        insider = atk.Eavesdropper(observer, rig).start()

        moving = lambda: any(abs(a.vel_mps) > 1e-3 for a in monitor.since(time.monotonic() - 0.03))  # noqa: E731
        if not monitor.wait(lambda: len(insider.on("command")) > 500 and moving(), 20.0):
            return False
        # the insider saw the session: feedback, status, commands with their tags, both heartbeats
        seen = {c.key.split(f"fracture/{rig}/", 1)[1] for c in insider.samples}
        assert {"feedback", "status", "command", "heartbeat/master", "heartbeat/slave"} <= seen
        assert any(k.endswith("/alive/master/" + k.rsplit("/", 1)[-1]) for k in insider.alive if "/master/" in k)
        captured = list(insider.samples)
        master_alive = sorted(k for k in insider.alive if "/alive/master/" in k)
        holder = master_alive[0].rsplit("/", 1)[-1]
        version = atk.version_of(captured[0].payload)

        master.send_signal(signal.SIGKILL)  # while the axis moves at > 1 mm/s
        t_kill = time.monotonic()
        # the insider replays everything it saw, in its own name and in the dead master's
        token = observer.liveliness().declare_token(master_alive[0])  # noqa: F841
        replayed = 0
        while time.monotonic() - t_kill < 1.5:
            replayed += atk.replay(observer, [c for c in captured if "/command" in c.key or "/heartbeat/master" in c.key])
            atk.ask(observer, f"fracture/{rig}/claim", atk.forge_claim(version, holder, False), os.urandom(32), 0.05)
            atk.ask(observer, f"fracture/{rig}/claim", atk.forge_claim(version, holder, True), None, 0.05)
        time.sleep(0.5)

        after = monitor.since(t_kill + STOP_WITHIN_S)
        assert len(after) > 500, "the rig's telemetry must cover the replay"
        travel = max(a.pos_m for a in after) - min(a.pos_m for a in after)
        mean_speed = sum(abs(a.vel_mps) for a in after) / len(after)
        speed_at_kill = max(abs(a.vel_mps) for a in monitor.since(t_kill - 0.03) if a.rx_s <= t_kill)
        moving_after = [a.rx_s - t_kill for a in monitor.since(t_kill) if abs(a.vel_mps) > 1e-4]
        first_still = next((a.rx_s - t_kill for a in monitor.since(t_kill) if abs(a.vel_mps) < 1e-5), math.inf)
        print(f"observer replay: {replayed} messages; speed at kill {speed_at_kill * 1e3:.2f} mm/s; "
              f"still {first_still * 1e3:.0f} ms after the kill; travel after kill + 150 ms {travel * 1e6:.1f} um; "
              f"mean |vel| after {mean_speed * 1e6:.2f} um/s; samples > 0.1 mm/s after: {len(moving_after)}")
        assert speed_at_kill > 1e-3
        assert first_still <= STOP_WITHIN_S, f"not stopped {STOP_WITHIN_S * 1e3:.0f} ms after the kill"
        # the criterion of issue 12, on the rig's own position: <= 0.05 mm from kill + 150 ms on
        assert travel <= STILL_M, f"the axis moved {travel * 1e3:.3f} mm after kill + 150 ms under replay"
        assert mean_speed < 5e-5  # held, not creeping (isolated servo blips of the hold remain)
        assert replayed > 1000
        for name, spy in outsiders.items():
            assert spy.samples == [] and spy.alive == set(), f"{name} received {len(spy.samples)} samples"
        # the slave's own account: zenoh's access control dropped the insider's messages before it
        _stop(*reversed(procs))
        import json

        report = json.loads((tmp_path / "slave.out").read_text().strip().splitlines()[-1])
        assert report["security"] == {"commands_forged": 0, "heartbeats_forged": 0, "claims_forged": 0,
                                      "claims_granted": 1}
        assert report["streams"]["command"]["rejected"] == 0 and report["streams"]["command"]["reordered"] == 0
        return True
    finally:
        for s in sessions:
            s.close()
        _stop(*reversed(procs))
        monitor.close()


def test_signed_commands_replayed_after_a_rig_restart_move_nothing(tmp_path: Path, rig_keys: KeysDir) -> None:
    keys = tmp_path / "rig"
    keys.mkdir()
    key = keys / "rig.key"
    shutil.copy(rig_keys.rig_key, key)
    os.chmod(key, 0o600)
    rig_url = f"udp:127.0.0.1:{free_udp_port()}"
    monitor = atk.RigMonitor()
    # rig and slave under SCHED_FIFO where allowed, as deployed: at normal priority at load 10 the 2.5 s
    # session never moved the axis (or sent fewer than 1000 commands) and the replay had nothing to replay
    plant_argv = ["sim-plant", "--listen", rig_url, "--out", monitor.out_url, "--signing-key", str(key),
                  "--gap-mm", "10", "--duration", "30", *rt_argv()]
    try:
        plant = _start(plant_argv, tmp_path / "plant1.log")
        slave = _start(["slave", "--plant", rig_url, "--signing-key", str(key), "--operator", "steady",
                        "--tlog", str(tmp_path / "slave.tlog"), "--spin-ms", "0", "--duration", "2.5", *rt_argv()],
                       tmp_path / "slave.log")
        assert slave.wait(30.0) == 0, _tail(tmp_path / "slave.log")
        start = monitor.axis[0].pos_m if monitor.axis else 0.0
        moved_live = max(abs(a.pos_m - start) for a in monitor.axis)
        assert moved_live > 1e-3, "the recorded session must have moved the axis"
        plant.send_signal(signal.SIGKILL)  # a crash: no clean shutdown writes anything
        plant.wait(5.0)
        frames = atk.command_frames_from_tlog(tmp_path / "slave.tlog")
        assert len(frames) > 200 and all(f[2] & 0x01 for f in frames)  # signed, as sent (fewer on a loaded host)

        def replay_into_fresh_rig(log: str) -> tuple[float, dict]:
            monitor.status = {}
            rig = _start(plant_argv, tmp_path / log)
            try:
                assert monitor.wait(lambda: bool(monitor.status), 10.0), _tail(tmp_path / log)
                t0 = time.monotonic()
                atk.send_datagrams(rig_url, frames, period_s=0.0005)
                time.sleep(0.6)  # a RIG_STATUS after the last frame
                samples = monitor.since(t0)
                travel = max(a.pos_m for a in samples) - min(a.pos_m for a in samples)
                return travel, dict(monitor.status)
            finally:
                _stop(rig)

        travel, status = replay_into_fresh_rig("plant2.log")
        assert travel <= STILL_M, f"replay after restart moved the axis {travel * 1e3:.3f} mm"
        assert status["commands_accepted"] == 0
        assert status["sig_replay_dropped"] >= len(frames) - 5  # every replayed frame refused and counted

        # the same capture against a rig that lost its timestamp file moves it: the attack is real
        (keys / "rig.key.rig-timestamps").unlink()
        travel, status = replay_into_fresh_rig("plant3.log")
        assert travel > 1e-3 and status["commands_accepted"] > 1000
    finally:
        monitor.close()


def test_sim_plant_refuses_unsigned_beyond_loopback() -> None:
    port = free_udp_port()
    out = subprocess.run([sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:0.0.0.0:{port}",
                          "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "unsigned beyond loopback" in lines[0] and "Traceback" not in out.stderr
    ok = subprocess.run([sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:0.0.0.0:{port}",
                         "--allow-unsigned", "--duration", "0.3", "--quiet"], capture_output=True, text=True,
                        timeout=60)
    assert ok.returncode == 0, ok.stderr


@pytest.mark.parametrize("argv", [["slave", "--plant", "udp:127.0.0.1:9", "--listen", "tcp/127.0.0.1:7447"],
                                  ["master", "--connect", "tcp/127.0.0.1:7447"]])
def test_keys_refuse_plain_endpoints(argv: list[str], rig_keys: KeysDir) -> None:
    out = subprocess.run([sys.executable, "-m", "teleop", *argv, "--keys", str(rig_keys.root), "--duration", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "tls/" in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_is_loopback_decides_where_unsigned_is_allowed() -> None:
    from plant.transport import is_loopback

    assert is_loopback("udp:127.0.0.1:14560") and is_loopback("udp:localhost:1") and is_loopback("udpin:127.0.0.2:1")
    for url in ("udp:0.0.0.0:1", "udpin:10.0.0.2:1", "udp:rig.example:1", "serial:/dev/ttyUSB0:921600"):
        assert not is_loopback(url, udp_means="udpin"), url


def test_the_slave_warns_once_when_its_rig_link_is_unsigned_beyond_loopback() -> None:
    out = subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", "udp:192.0.2.1:14560", "--operator",
                          "steady", "--duration", "0.5"], capture_output=True, text=True, timeout=60)
    warnings = [line for line in out.stderr.splitlines() if "unsigned and not on loopback" in line]
    assert len(warnings) == 1, out.stderr
