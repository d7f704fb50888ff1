"""``fracture-teleop slave``: the slave core at the control rate against a rig over MAVLink 2.

The same :class:`~teleop.slave.SlaveCore` as the lockstep session, now paced
by :class:`~teleop.realtime.DeadlineLoop` on the slave's monotonic clock and
talking to a real rig or to ``fracture-teleop sim-plant`` through
:class:`plant.link.PlantLink`. The operator is either a scripted operator in
this process (``--operator hurried``, bench tests of the whole real-time
chain) or none: then the axis stays DISABLED, and a master drives the rig
through the zenoh slave node (``python -m teleop.node_slave``), which runs
this same core.

Status lines on stderr every ``--status-period`` seconds carry the safety
state, the active faults and the loop timing (period p50/p99/max, overruns).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from teleop.errors import UserError

HELP = "run the slave (admittance, clamp, supervisor) at the control rate against a rig over MAVLink"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", required=True, metavar="URL",
                        help="rig link: udp:HOST:PORT (rig there), udpin:HOST:PORT, serial:DEV:BAUD")
    parser.add_argument("--config", type=Path, metavar="FILE", help="slave configuration (TOML or JSON)")
    parser.add_argument("--signing-key", metavar="FILE", help="32-byte MAVLink signing key")
    parser.add_argument("--tlog", metavar="FILE.tlog", help="record the rig traffic")
    parser.add_argument("--operator", default="none",
                        help="scripted operator in this process (hurried, steady, cautious) or none")
    parser.add_argument("--speed-mm-s", type=float, default=9.0, help="scripted operator's speed (mm/s)")
    parser.add_argument("--detector", default="paper", choices=("paper", "none"))
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S seconds")
    parser.add_argument("--status-period", type=float, default=1.0, metavar="S", help="status line period")
    parser.add_argument("--spin-ms", type=float, default=0.2, help="busy-wait before each deadline (ms)")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run under SCHED_FIFO at priority N (1-99; needs CAP_SYS_NICE); 0 = normal")
    parser.add_argument("--json", action="store_true", help="print a JSON report at the end")


def run(args: argparse.Namespace) -> int:
    import time

    from plant.interface import AxisCommand, AxisMode
    from plant.link import PlantLink
    from teleop.messages import Heartbeat, OperatorCommand, SafetyState
    from teleop.realtime import DeadlineLoop, quiet_gc, set_realtime_priority
    from teleop.session.operators import OPERATORS, OperatorProfile, make_operator
    from teleop.slave import SlaveConfig, SlaveCore, load_config
    from teleop.slave.stability import require_stable

    if not (args.duration > 0.0):
        raise UserError(f"--duration {args.duration}: must be > 0 s")
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority {args.rt_priority}: must be 0 … 99")
    if not (args.status_period > 0.0):
        raise UserError(f"--status-period {args.status_period}: must be > 0 s")
    if args.operator != "none" and args.operator not in OPERATORS:
        raise UserError(f"--operator {args.operator!r}: expected none or one of {', '.join(OPERATORS)}")
    config = load_config(args.config) if args.config else SlaveConfig()
    require_stable(config)
    core = SlaveCore(config, detector="paper" if args.detector == "paper" else None)
    operator = None
    if args.operator != "none":
        operator = make_operator(args.operator, OperatorProfile(
            speed_mps=args.speed_mm_s * 1e-3, damping_n_s_per_m=config.admittance.damping_n_s_per_m))
    T = config.control_period_s
    clock = time.monotonic
    link = PlantLink.open(args.plant, key_file=args.signing_key, tlog=args.tlog, clock=clock)
    report: dict[str, Any] = {"plant": args.plant, "operator": args.operator, "states": [], "faults": [],
                              "detections": []}
    if args.rt_priority:
        report["scheduling"] = set_realtime_priority(args.rt_priority)
        print(f"slave: {report['scheduling']}", file=sys.stderr)
    last_cmd: AxisCommand | None = None
    try:
        first = _await_telemetry(link, clock, 5.0)
        loop = DeadlineLoop(T, spin_s=args.spin_ms * 1e-3, clock=clock)
        gc_guard = quiet_gc()  # no cyclic-GC pause inside a period (nothing in the loop forms cycles)
        t0 = loop.start()
        next_status = t0 + args.status_period
        hb_every = max(1, round(0.01 / T))
        k = 0
        fb = st = None
        evs: tuple[Any, ...] = ()
        peak = 0.0
        pending = first
        while True:
            now = loop.wait()
            if now - t0 >= args.duration:
                break
            k += 1
            telemetry = pending + list(link.poll())
            pending = []
            cmd = hb = None
            if operator is not None:
                operator.observe(now - t0, fb, st, evs)
                a = operator.act(now - t0, T)
                cmd = OperatorCommand(now, k, a.force_cmd_n, a.deadman, a.acknowledge)
                if k % hb_every == 0:
                    hb = Heartbeat(now, k // hb_every, "local-operator")
            out = core.step(now, cmd, hb, telemetry)
            link.send(out.command)
            last_cmd = out.command
            fb, st, evs = out.feedback or fb, out.status, out.events
            if math.isfinite(core.force_n):
                peak = max(peak, abs(core.force_n))
            for ev in out.events:
                report["detections"].append({"t_s": round(ev.t_s - t0, 4), "kr_opt": ev.kr_opt,
                                             "force_n": ev.force_n, "pos_m": ev.pos_m})
            if out.status is not None:
                if not report["states"] or report["states"][-1][1] != out.status.state.name:
                    report["states"].append([round(now - t0, 4), out.status.state.name])
                for f in out.status.faults:
                    if f not in report["faults"] and core.state != SafetyState.DISABLED:
                        report["faults"].append(f)
            if now >= next_status:
                next_status += args.status_period
                print(f"slave t={now - t0:7.2f}s {core.state.name} faults=[{', '.join(core.active_faults)}] "
                      f"| {loop.stats.summary().line()}", file=sys.stderr)
    except KeyboardInterrupt:
        pass
    finally:
        if "gc_guard" in locals():
            gc_guard.close()
        _hold(link, last_cmd, clock)
        health = link.health()
        link.close()
    report["final_state"] = core.state.name
    report["peak_abs_force_n"] = round(peak, 3)
    report["loop"] = loop.stats.summary().to_json_dict() if "loop" in locals() else {}
    report["link"] = {"force_rate_hz": round(health.force_rate_hz, 2), "state_rate_hz": round(health.state_rate_hz, 2),
                      "force_gaps": health.force_gaps, "errors": health.errors}
    if args.json:
        json.dump(report, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(f"slave: final state {report['final_state']}, {len(report['detections'])} detection(s), "
              f"faults {report['faults'] or 'none'}; loop {report['loop']}")
    return 0


def _await_telemetry(link: Any, clock: Any, timeout_s: float) -> list[Any]:
    import time

    deadline = clock() + timeout_s
    while clock() < deadline:
        got = list(link.poll())
        if got:
            return got
        time.sleep(0.005)
    raise UserError(f"no telemetry from the rig within {timeout_s:g} s: is it running and reachable?")


def _hold(link: Any, last: Any, clock: Any) -> None:
    """On exit: a zero-velocity command, so the drive decelerates and holds (its timeout backs this up)."""
    from dataclasses import replace

    from plant.interface import AxisMode

    if last is None or last.mode == AxisMode.DISABLED:
        return
    try:
        link.send(replace(last, t_s=clock(), mode=AxisMode.VELOCITY, setpoint=0.0, seq=last.seq + 1))
    except OSError:
        pass
