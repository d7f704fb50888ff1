"""The simulated rig, the slave and the master as three child processes on loopback.

One run of the whole system as the user runs it: ``fracture-teleop sim-plant``
(the MAVLink 2 rig server), ``fracture-teleop slave`` and ``fracture-teleop
master``, each a separate process joined by MAVLink over UDP and zenoh over
TCP on 127.0.0.1 (free ports chosen here). :func:`run_rig_session` starts
them, waits for the master to finish its ``duration_s``, stops everything —
also on SIGINT/SIGTERM, children in reverse start order, and via
``PR_SET_PDEATHSIG`` if this process dies — and returns the three processes'
``--json`` reports. ``fracture-teleop demo`` and ``fracture-teleop train`` are
thin adapters over it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from haptics.backends import BACKENDS
from teleop.core.errors import ConfigError, UserError
from teleop.core.validation import check_number

DEVICES = tuple(BACKENDS)  #: the master's --device choices (haptics.backends)


@dataclass(frozen=True, slots=True)
class RigSessionSpec:
    """What to run: the rig, the operator's device and the recordings.

    Parameters
    ----------
    duration_s
        The master's run (the reduction), s; the rig and the slave outlive it.
    rig_argv
        How ``sim-plant`` selects its rig: ``("--experiment", "4.5")`` or
        ``("--scenario", NAME)``.
    gap_mm
        Start this far from bone contact, mm.
    seed
        Rig (tissue, sensor) and virtual operator seed.
    device
        The master's device: ``virtual`` or a real joystick (``sdl``, ``evdev``).
    operator
        The virtual operator's profile (``device == "virtual"`` only; it knows the gap).
    speed_mm_s
        The virtual operator's nominal speed, mm/s (None: its standard push).
    device_wait_s
        With a real device: how long the master waits for it, s.
    record
        Folder for the slave's ``session.mcap``, ``session.tlog`` and ``feedback.csv`` (None: none).
    plant_argv, slave_argv, master_argv
        Further options for each child (e.g. a ground-truth recording).
    label
        Prefix of the rig id and of the start line on stderr.
    verbose
        Children log their state changes to stderr (their log files). With
        ``record`` they always do, and the master writes a status line a
        second: the recorded logs are never empty.
    status_period_s
        Print a status line this often (0: none), from a passive
        :class:`teleop.observer.Observer` in this process.
    keys
        A credentials folder (``fracture-teleop keys init``): zenoh over mutual
        TLS with access control, the rig link signed with its ``rig.key``
        (``None``: plain TCP, unsigned MAVLink, both on loopback only).
    """

    duration_s: float
    rig_argv: tuple[str, ...] = ("--experiment", "4.5")
    gap_mm: float = 4.0
    seed: int = 0
    device: str = "virtual"
    operator: str = "hurried"
    #: the virtual operator's nominal speed, mm/s (None: its standard push, ≈ 3 mm/s on the default slave)
    speed_mm_s: float | None = None
    device_wait_s: float = 30.0
    record: Path | None = None
    plant_argv: tuple[str, ...] = ()
    slave_argv: tuple[str, ...] = ()
    master_argv: tuple[str, ...] = ()
    label: str = "demo"
    verbose: bool = False
    #: a status line (state, force, distance travelled, why it holds) this often on stderr, from a
    #: passive observer of the rig's zenoh traffic in this process (0: none)
    status_period_s: float = 0.0
    keys: Path | None = None

    def __post_init__(self) -> None:
        check_number(self, "duration_s", "s", lo=0.5, hi=3600.0)
        check_number(self, "gap_mm", "mm", lo=0.0, hi=50.0)
        if self.speed_mm_s is not None:
            check_number(self, "speed_mm_s", "mm/s", lo=0.1, hi=20.0)
        check_number(self, "seed", "(integer)", lo=0, integer=True)
        check_number(self, "device_wait_s", "s", lo=0.0, hi=3600.0)
        if self.device not in DEVICES:
            raise ConfigError(f"RigSessionSpec.device = {self.device!r}: expected one of {', '.join(DEVICES)}")
        for name in ("rig_argv", "plant_argv", "slave_argv", "master_argv"):
            object.__setattr__(self, name, tuple(str(a) for a in getattr(self, name)))


@dataclass(slots=True)
class RigSessionResult:
    """The three processes' ``--json`` reports (empty dict: none) and how the run ended."""

    master: dict[str, Any] = field(default_factory=dict)
    slave: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False  #: stopped by SIGINT/SIGTERM before the master finished
    logs: Path | None = None  #: where plant.log, slave.log and master.log are
    endpoints: dict[str, str] = field(default_factory=dict)  #: rig (MAVLink), zenoh and the rig id


# ---------------------------------------------------------------------------
# security options shared by the commands that run the three processes
# ---------------------------------------------------------------------------
def add_security_arguments(parser: argparse.ArgumentParser) -> None:
    """``--keys DIR`` / ``--insecure`` (mutually exclusive); default: fresh credentials (see :func:`session_keys`)."""
    security = parser.add_mutually_exclusive_group()
    security.add_argument("--keys", metavar="DIR",
                          help="credentials of 'fracture-teleop keys init DIR' (default: fresh ones in a temp folder)")
    security.add_argument("--insecure", action="store_true",
                          help="plain TCP zenoh and unsigned MAVLink (loopback only), as before the security work")


def session_keys(args: argparse.Namespace, scratch: Path) -> Path | None:
    """The run's credentials folder: None with ``--insecure``, ``--keys DIR``, else fresh ones under ``scratch``.

    ``scratch`` must be a temporary folder, never a recording: the keys are secrets.
    """
    if args.insecure:
        return None
    if args.keys:
        return Path(args.keys)
    from teleop.credentials import init_keys

    return init_keys(scratch / "keys").root


# ---------------------------------------------------------------------------
# process plumbing
# ---------------------------------------------------------------------------
#: the rig's and the slave's SCHED_FIFO priority in the demo and in training attempts: under load a
#: normal-priority rig stalls 25-110 ms and trips the slave's stale-force watchdog (issue 14); low, so a
#: real RT task still wins
RT_PRIORITY = 10


def rt_priority_argv(priority: int, refusal: str | None | bool = True, *, prog: str = "demo") -> tuple[str, ...]:
    """``--rt-priority N`` for the rig and the slave when this user may; else () and one warning line.

    ``refusal`` is :func:`teleop.core.realtime.realtime_refusal`'s answer (True: ask it); ``prog`` names
    the command in the warning.
    """
    if priority == 0:
        return ()
    if refusal is True:
        from teleop.core.realtime import realtime_refusal

        refusal = realtime_refusal(priority)
    if not refusal:
        return ("--rt-priority", str(priority))
    print(f"fracture-teleop {prog}: warning: rig and slave at normal priority, SCHED_FIFO {priority} not allowed "
          f"({refusal}); under load the rig may stall and trip the slave's watchdog", file=sys.stderr, flush=True)
    return ()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the child gets SIGTERM if the parent dies (even by SIGKILL): no orphans."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    os.setpgrp()  # Ctrl-C reaches the parent only; it stops the children in order


class Children:
    """Child processes, each logging stderr to ``logs/<name>.log``; stopped in reverse start order."""

    def __init__(self, logs: Path, verbose: bool = False) -> None:
        self.logs = logs
        self.verbose = verbose
        self.procs: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        log = open(self.logs / f"{name}.log", "wb")  # noqa: SIM115 - owned by the child
        env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
        proc = subprocess.Popen(
            [sys.executable, *argv], stdout=subprocess.PIPE, stderr=log, env=env,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        log.close()
        self.procs.append((name, proc))
        return proc

    def check_alive(self) -> None:
        for name, proc in self.procs:
            if proc.poll() is not None and proc.returncode != 0:
                tail = (self.logs / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise UserError(f"the {name} process exited with status {proc.returncode}: {' | '.join(tail)}")

    def stop(self, grace_s: float = 3.0) -> None:
        for _name, proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for _name, proc in self.procs:
            try:
                proc.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)

    def output(self, proc: subprocess.Popen[bytes]) -> dict[str, Any]:
        """The last JSON object the child printed on stdout ({} if none)."""
        assert proc.stdout is not None
        text = proc.stdout.read().decode("utf-8", "replace").strip()
        proc.stdout.close()
        for line in reversed(text.splitlines()):
            if line.startswith("{"):
                try:
                    out = json.loads(line)
                except ValueError:
                    break
                return out if isinstance(out, dict) else {}
        return {}


# ---------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------
def run_rig_session(spec: RigSessionSpec, logs: Path) -> RigSessionResult:
    """Run the three processes once; return their reports.

    SIGINT/SIGTERM during the run stop it (``interrupted``); a child that
    exits with an error, or a master or slave that gives no report, raises
    :class:`~teleop.core.errors.UserError` naming it with the tail of its log.
    """
    from teleop.link.config import free_tcp_endpoint

    udp = f"udp:127.0.0.1:{free_udp_port()}"
    zenoh_ep = free_tcp_endpoint(protocol="tls" if spec.keys is not None else "tcp")
    keys = ["--keys", str(spec.keys)] if spec.keys is not None else []
    rig_id = f"{spec.label}{os.getpid()}"
    d = spec.duration_s
    verbose = ["-v"] if spec.verbose or spec.record is not None else []
    master_status = ["--status-period", "1"] if spec.record is not None else []
    children = Children(logs, spec.verbose)
    stop = {"flag": False}
    previous = {s: signal.signal(s, lambda *_: stop.update(flag=True)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        plant = children.start("plant", [
            "-m", "teleop", "sim-plant", "--listen", udp, *spec.rig_argv,
            "--gap-mm", str(spec.gap_mm), "--seed", str(spec.seed), "--duration", str(d + 20.0), "--json",
            *keys, *spec.plant_argv,
        ])
        slave_argv = [
            # sleep-only pacing: three processes share the host's cores
            "-m", "teleop", "slave", "--plant", udp, "--listen", zenoh_ep, "--rig-id", rig_id, "--spin-ms", "0",
            "--duration", str(d + 15.0), "--json", *verbose, *keys,
        ]
        if spec.record is not None:
            slave_argv += ["--tlog", str(spec.record / "session.tlog"),
                           "--record-csv", str(spec.record / "feedback.csv"),
                           "--record", str(spec.record / "session.mcap")]
        slave = children.start("slave", [*slave_argv, *spec.slave_argv])
        if spec.device == "virtual":
            device_argv = ["--device", "virtual", "--operator", spec.operator, "--seed", str(spec.seed),
                           "--gap-mm", str(spec.gap_mm)]
            if spec.speed_mm_s is not None:
                device_argv += ["--speed-mm-s", str(spec.speed_mm_s)]
            device_wait = 0.0
        else:  # a trainee's joystick: the master waits for it before it connects
            device_wait = spec.device_wait_s
            device_argv = ["--device", spec.device, "--device-wait", str(device_wait)]
        master = children.start("master", [
            "-m", "teleop", "master", *device_argv,
            "--connect", zenoh_ep, "--rig-id", rig_id, "--duration", str(d), "--slave-wait", "15", "--json",
            *verbose, *keys, *master_status, *spec.master_argv,
        ])
        secured = f"signed, mutual TLS ({spec.keys})" if spec.keys is not None else "unsigned, plain TCP (insecure)"
        print(f"{spec.label}: rig {udp}, zenoh {zenoh_ep}, rig id {rig_id}, {secured}; one {d:g} s reduction "
              "(Ctrl-C stops)", file=sys.stderr, flush=True)
        observer = _observer(spec, zenoh_ep, rig_id)
        started = time.monotonic()
        next_status = started + (spec.status_period_s or math.inf)
        deadline = time.monotonic() + d + 25.0 + device_wait
        try:
            while master.poll() is None and not stop["flag"] and time.monotonic() < deadline:
                children.check_alive()
                time.sleep(0.05)
                if observer is not None and time.monotonic() >= next_status:
                    next_status += spec.status_period_s
                    print(observer.line(time.monotonic() - started, spec.label), file=sys.stderr, flush=True)
        finally:
            if observer is not None:
                observer.close()
        interrupted = stop["flag"]
        if master.poll() is None:
            master.send_signal(signal.SIGTERM)
        try:
            master.wait(5.0)
        except subprocess.TimeoutExpired:
            master.kill()
        children.stop()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        children.stop(grace_s=1.0)
    result = RigSessionResult(
        master=children.output(master), slave=children.output(slave), plant=children.output(plant),
        interrupted=interrupted, logs=logs, endpoints={"rig": udp, "zenoh": zenoh_ep, "rig_id": rig_id},
    )
    if (not result.master or not result.slave) and not interrupted:
        missing = "master" if not result.master else "slave"
        tail = (logs / f"{missing}.log").read_text(errors="replace").strip().splitlines()[-3:]
        raise UserError(f"the {missing} process gave no report: {' | '.join(tail) or 'no output'}")
    return result


def _observer(spec: RigSessionSpec, zenoh_ep: str, rig_id: str) -> Any:
    """A passive observer for the status lines (None without them, or if it cannot join: they are a convenience)."""
    if not spec.status_period_s > 0.0:
        return None
    from teleop.observer import Observer
    from teleop.transport_options import TransportOptions

    try:
        return Observer(TransportOptions(rig_id=rig_id, connect=(zenoh_ep,), keys_dir=spec.keys)).open()
    except UserError as exc:
        print(f"{spec.label}: no status lines: {exc}", file=sys.stderr, flush=True)
        return None
