"""The project modules a running ``fracture-teleop slave`` and ``master`` load, measured from outside.

Starts the real chain — ``sim-plant`` (MAVLink over UDP), ``slave`` (zenoh
listen on loopback TCP), ``master`` (virtual device, scripted operator) — as
three processes, the slave and the master with ``PYTHONPROFILEIMPORTTIME=1``,
lets them run until the master's claim is granted and a few seconds pass, and
parses the import-time lines of their stderr (``import time: self | cumulative
| name``). Used by tests/test_layers.py; ``python -m tests.support.node_imports``
prints the lists.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from teleop.link import free_tcp_endpoint
from tests.support import free_udp_port

_LINE = re.compile(r"^import time:\s+\d+ \|\s+\d+ \| (?P<indent>\s*)(?P<name>[\w.]+)\s*$")
PROJECT = ("teleop", "haptics", "detection", "plant", "sim_plant")


@dataclass(frozen=True, slots=True)
class NodeImports:
    slave: tuple[str, ...]  #: every module the slave process imported, in order
    master: tuple[str, ...]
    slave_stderr: str
    master_stderr: str
    enabled: bool  #: the master's operator enabled the slave (the chain really ran)

    @staticmethod
    def project(modules: tuple[str, ...]) -> list[str]:
        return sorted({m for m in modules if m.split(".")[0] in PROJECT})


def parse_importtime(stderr: str) -> tuple[str, ...]:
    """Every module name of the ``-X importtime`` lines, in the order they finished importing."""
    return tuple(m.group("name") for line in stderr.splitlines() if (m := _LINE.match(line)))


def importers(stderr: str, module_prefix: str) -> set[str]:
    """The top-level imports (the outermost importing module) under which ``module_prefix…`` was loaded.

    ``-X importtime`` prints a module after its own imports, indented two
    spaces per level of nesting; the outermost importer is the next line at
    indentation 0.
    """
    rows = [(len(m.group("indent")) // 2, m.group("name")) for line in stderr.splitlines()
            if (m := _LINE.match(line))]
    out: set[str] = set()
    for i, (level, name) in enumerate(rows):
        if name == module_prefix or name.startswith(module_prefix + "."):
            top = next((n for lv, n in rows[i:] if lv == 0), name)
            out.add(top)
    return out


def run_chain(seconds: float = 3.0, env_extra: dict[str, str] | None = None) -> NodeImports:
    """Run rig, slave and master for about ``seconds`` after the slave is up; their imports."""
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "cache"), **(env_extra or {}))
        prof = dict(env, PYTHONPROFILEIMPORTTIME="1")
        port, endpoint, rig_id = free_udp_port(), free_tcp_endpoint(), f"imports{os.getpid()}"
        zenoh_cfg = tmp / "zenoh.json5"
        zenoh_cfg.write_text("{ mode: 'peer', scouting: { multicast: { enabled: false } } }\n")
        py = [sys.executable, "-m", "teleop"]
        procs: list[subprocess.Popen[str]] = []
        try:
            rig_log = tmp / "rig.log"
            with rig_log.open("w") as log:
                rig = subprocess.Popen(py + ["sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--duration", "90"],
                                       stdout=subprocess.DEVNULL, stderr=log, text=True, env=env)
            procs.append(rig)
            deadline = time.monotonic() + 60.0
            while "listening" not in rig_log.read_text() and rig.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert "listening" in rig_log.read_text(), rig_log.read_text()
            slave_log, master_log = tmp / "slave.log", tmp / "master.log"
            with slave_log.open("w") as log:
                slave = subprocess.Popen(py + ["slave", "--plant", f"udp:127.0.0.1:{port}", "--zenoh-config",
                                               str(zenoh_cfg), "--listen", endpoint, "--rig-id", rig_id,
                                               "--spin-ms", "0", "--duration", "120", "--status-period", "0.5"],
                                         stdout=subprocess.DEVNULL, stderr=log, text=True, env=prof)
            procs.append(slave)
            with master_log.open("w") as log:
                master = subprocess.Popen(py + ["master", "--device", "virtual", "--operator", "steady",
                                                "--connect", endpoint, "--rig-id", rig_id, "--duration", "120",
                                                "--slave-wait", "60"],
                                          stdout=subprocess.DEVNULL, stderr=log, text=True, env=prof)
            procs.append(master)
            # run until the slave has been ENABLED by the master's operator, then a little longer
            deadline = time.monotonic() + 90.0
            while time.monotonic() < deadline and slave.poll() is None and master.poll() is None:
                if " FOLLOWING faults=" in slave_log.read_text():
                    break
                time.sleep(0.1)
            enabled = " FOLLOWING faults=" in slave_log.read_text()
            time.sleep(seconds)
            for p in (master, slave):
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            master.wait(timeout=30.0)
            slave.wait(timeout=30.0)
            slave_err, master_err = slave_log.read_text(), master_log.read_text()
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    return NodeImports(parse_importtime(slave_err), parse_importtime(master_err), slave_err, master_err, enabled)


def main() -> int:
    got = run_chain()
    print(f"the master's operator enabled the slave: {got.enabled}")
    for name, mods in (("slave", got.slave), ("master", got.master)):
        proj = NodeImports.project(mods)
        print(f"{name}: {len(mods)} modules, {len(proj)} of the project")
        for m in proj:
            print(f"  {m}")
    bad = [m for m in got.slave + got.master if m.startswith("matplotlib")]
    print(f"matplotlib modules: {len(bad)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
