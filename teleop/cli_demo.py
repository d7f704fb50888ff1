"""``fracture-teleop demo``: the whole system, three processes on loopback, one reduction.

Starts the simulated rig (``sim-plant``: the MAVLink 2 rig server with the
paper's experiment), the slave node and the master node with the virtual
operator, each a separate process joined by MAVLink over UDP and zenoh over
TCP on 127.0.0.1 (free ports chosen here). The operator pushes the distal
fragment toward the proximal one; the slave detects the bone contact, clamps
the motion and the master plays the collision cue. Then everything stops —
also on Ctrl-C, children first — and a summary is printed (``--json``: one
object). The processes are run by :func:`teleop.rig_processes.run_rig_session`
(shared with ``fracture-teleop train``); this module adds the summary and plot.

Secured by default: fresh credentials (``fracture-teleop keys init``) in a
temporary folder, so zenoh runs over mutual TLS with access control by role
and the rig link is signed (docs/security.md); ``--keys DIR`` uses a folder
of your own, ``--insecure`` runs plain TCP and unsigned MAVLink as before.

Times in the summary are seconds from the start of the master's loop
(``t = 0``), all on the host's one wall clock:

``contact_time_s``
    the simulated rig's ground truth: first rig step with the bone gap closed;
``detection_time_s``
    start of the slave's control period in which the detector fired;
``clamp_time_s``
    start of the first control period whose axis setpoint obeyed the clamp.
    The slave clamps in the period that detects, so this normally *equals*
    ``detection_time_s`` (same clock, same stamp) and is never earlier;
``event_sent_time_s``
    when the slave published the collision event (later in that period);
``cue_time_s``
    when the master commanded the collision cue to its device.

So ``contact <= detection <= clamp`` and ``detection <= event_sent <= cue``.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import tempfile
from pathlib import Path
from typing import Any

from haptics.backends import BACKENDS
from haptics.operator_profiles import PROFILES
from teleop.core.jsonable import json_safe

HELP = "run the simulated rig, the slave and the master (virtual operator) as three processes: one reduction"

#: what ``--record DIR`` writes
RECORD_FILES = ("session.mcap", "session.tlog", "feedback.csv", "summary.json", "demo.png", "plant.log", "slave.log", "master.log")


#: the rig's and the slave's SCHED_FIFO priority in the demo: under load a normal-priority rig stalls
#: 25-110 ms and trips the slave's stale-force watchdog (issue 14); low, so a real RT task still wins
#: (teleop.rig_processes.RT_PRIORITY: also the training attempts')
DEMO_RT_PRIORITY = 10


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--record", metavar="DIR",
                        help="save session.mcap (every channel, raw MAVLink), tlog, feedback CSV, logs, summary "
                             "and a plot in DIR")
    parser.add_argument("--status-period", type=float, default=None, metavar="S",
                        help="a status line (state, force, distance travelled, why it holds) this often on stderr "
                             "(default: 1 s at a terminal, none otherwise; 0: none)")
    parser.add_argument("--foxglove", metavar="HOST:PORT", default=None,
                        help="serve the slave's Foxglove live view there, e.g. 127.0.0.1:8765 (docs/foxglove.md)")
    parser.add_argument("--duration", type=float, default=12.0, metavar="S", help="reduction length (default 12 s)")
    parser.add_argument("--experiment", default="4.5", metavar="ID", help="paper experiment of the rig (default 4.5)")
    parser.add_argument(
        "--operator", choices=tuple(PROFILES), default="hurried", metavar="PROFILE",
        help=f"virtual operator: {', '.join(PROFILES)} (default: hurried, keeps pushing after contact; "
             "docs/operators.md)",
    )
    parser.add_argument("--speed-mm-s", type=float, default=None, metavar="V",
                        help="the virtual operator's nominal speed, mm/s (default: its standard push, ≈ 3 mm/s)")
    parser.add_argument(
        "--device", choices=tuple(BACKENDS), default="virtual",
        help="the master's device: the virtual operator (default) or a real force-feedback joystick, "
             "so a trainee drives the simulated rig (use a longer --duration)",
    )
    parser.add_argument("--device-wait", type=float, default=30.0, metavar="S",
                        help="with a real device: how long the master waits for it to be plugged in (default 30 s)")
    parser.add_argument("--gap-mm", type=float, default=4.0, metavar="MM",
                        help="start this far from bone contact (default 4 mm, the paper's pull)")
    parser.add_argument("--seed", type=int, default=0, help="rig and operator seed")
    parser.add_argument("--rig", choices=("realistic", "ideal"), default="realistic",
                        help="simulated rig: realistic (default; sensor noise spectrum, drift, lead-screw ripple and "
                             "backlash, stick-slip, vibration) or ideal (docs/sim_plant.md)")
    parser.add_argument("-v", "--verbose", action="store_true", help="children log their state changes to stderr")
    parser.add_argument("--rt-priority", type=int, default=DEMO_RT_PRIORITY, metavar="N",
                        help="run the simulated rig and the slave under SCHED_FIFO at priority N when this user "
                             f"may (default {DEMO_RT_PRIORITY}; 0 = normal priority; otherwise one warning line)")
    from teleop.rig_processes import add_security_arguments

    add_security_arguments(parser)  # --keys DIR / --insecure, shared with train


# ---------------------------------------------------------------------------
# the demo
# ---------------------------------------------------------------------------
def run(args: argparse.Namespace) -> int:
    from teleop.core.errors import EXIT_INTERRUPTED, UserError

    if not 0.0 <= args.device_wait <= 600.0:
        raise UserError(f"--device-wait {args.device_wait} s: expected 0..600 s")
    if not 2.0 <= args.duration <= 600.0:
        raise UserError(f"--duration {args.duration} s: expected 2..600 s")
    if not 0.5 <= args.gap_mm <= 20.0:
        raise UserError(f"--gap-mm {args.gap_mm} mm: expected 0.5..20 mm")
    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: must be a non-negative integer")
    if args.status_period is not None and not (args.status_period >= 0.0 and math.isfinite(args.status_period)):
        raise UserError(f"--status-period {args.status_period}: must be >= 0 s (0: no status lines)")
    if args.foxglove is not None:
        from teleop.telemetry.sinks import parse_host_port

        host, port = parse_host_port(args.foxglove)  # a bad address fails here, not in the slave process
        if port == 0:  # the slave serves it: choose the port here, so the demo can name it
            with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
                sock.bind((host, 0))
                port = int(sock.getsockname()[1])
            args.foxglove = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority {args.rt_priority}: must be 0 … 99")
    from sim_plant.experiments import rig_params_for

    rig_params_for(args.experiment)  # an unknown id fails here, not in a child process
    record = Path(args.record) if args.record else None
    if record is not None:
        try:
            record.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--record {record}: {exc.strerror or exc}") from None
        earlier = [name for name in RECORD_FILES if (record / name).exists()]
        if earlier:  # a recorded session is evidence: never overwrite it
            raise UserError(f"--record {record}: already holds a recorded session ({', '.join(earlier)}); "
                            "choose a new folder")
    tmp = tempfile.TemporaryDirectory(prefix="fracture-demo-")
    logs = record if record is not None else Path(tmp.name)
    try:
        from teleop.rig_processes import session_keys

        keys = session_keys(args, Path(tmp.name))  # never into --record: they are secrets
        summary = _run_demo(args, logs, record, keys)
    finally:
        tmp.cleanup()
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        _print_summary(summary)
    if record is not None:
        (record / "summary.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    if summary["interrupted"]:
        print("fracture-teleop demo: interrupted; every process stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def rt_priority_argv(priority: int, refusal: str | None | bool = True) -> tuple[str, ...]:
    """``--rt-priority N`` for the rig and the slave when this user may; else () and one warning line.

    ``refusal`` is :func:`teleop.core.realtime.realtime_refusal`'s answer (True: ask it).
    """
    from teleop.rig_processes import rt_priority_argv as argv

    return argv(priority, refusal, prog="demo")


def _run_demo(args: argparse.Namespace, logs: Path, record: Path | None, keys: Path | None) -> dict[str, Any]:
    from teleop.rig_processes import RigSessionSpec, run_rig_session
    rt_argv = rt_priority_argv(args.rt_priority)

    spec = RigSessionSpec(
        duration_s=args.duration, rig_argv=("--experiment", args.experiment, "--rig", args.rig), gap_mm=args.gap_mm, seed=args.seed,
        device=args.device, operator=args.operator, speed_mm_s=args.speed_mm_s, device_wait_s=args.device_wait, record=record,
        label="demo", verbose=args.verbose, keys=keys, plant_argv=rt_argv,
        slave_argv=(*rt_argv, *(("--foxglove", args.foxglove) if args.foxglove is not None else ())),
        status_period_s=(args.status_period if args.status_period is not None
                         else 1.0 if sys.stderr.isatty() else 0.0),
    )
    if args.foxglove is not None:
        print(f"demo: Foxglove live view on ws://{args.foxglove} (open it in the Foxglove app; "
              "layout docs/foxglove-layout.json, guide docs/foxglove.md)", file=sys.stderr, flush=True)
    result = run_rig_session(spec, logs)
    summary = summarise(result.master, result.slave, result.plant, args)
    summary["interrupted"] = result.interrupted
    summary["secured"] = keys is not None
    if record is not None:
        summary["record"] = str(record)
        try:
            _plot(record, summary)
        except Exception as exc:  # a plot is a convenience; the data is already saved
            summary["plot_error"] = f"{type(exc).__name__}: {exc}"
    return summary


def summarise(m: dict[str, Any], s: dict[str, Any], p: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """One summary from the three processes' reports (wall times -> s from the master's start)."""
    t0 = m.get("start_wall_s") or s.get("start_wall_s") or 0.0

    def rel(x: float | None) -> float | None:
        return None if x is None else x - t0

    enabled = next((t for t, st in s.get("states", []) if st == "FOLLOWING"), None)
    # Before the operator enables, a slave without a master reports COMMAND_LOST
    # and friends; after the master stops, it holds on HEARTBEAT_LOST: both expected.
    end = m.get("stop_wall_s") or math.inf
    faults = [
        {"node": "slave", "fault": f, "t_s": rel(t)}
        for t, f in s.get("faults", []) if enabled is not None and enabled < t < end
    ]
    # The master's LINK_LOST cue also shows while it waits for the slave's first
    # feedback (the slave's loop starts once the rig answers): only a loss
    # during the reduction is a fault.
    lost = [t for t, c in m.get("cues", []) if c == "LINK_LOST" and enabled is not None and enabled < t < end]
    if lost:
        faults.append({"node": "master", "fault": "LINK_LOST", "t_s": rel(lost[0]), "count": len(lost)})
    if p.get("command_timeouts"):
        faults.append({"node": "plant", "fault": "COMMAND_TIMEOUT", "count": p["command_timeouts"]})
    fb = m.get("streams", {}).get("feedback", {})
    cmd = s.get("streams", {}).get("command", {})
    cue = m.get("event_to_cue_ms") or []
    return {
        "experiment": args.experiment,
        "rig_model": getattr(args, "rig", "realistic"),
        "operator": args.operator if args.device == "virtual" else f"{args.device} device",
        "t0_wall_s": t0,
        "duration_s": (m.get("stop_wall_s") or t0) - t0,
        "enable_time_s": rel(enabled),
        "contact_time_s": rel(p.get("contact_wall_s")),
        "detection_time_s": rel(s.get("detection_wall_s")),
        "cue_time_s": rel(m.get("cue_wall_s")),
        "clamp_time_s": rel(s.get("clamp_wall_s")),
        "event_sent_time_s": rel(s.get("event_sent_wall_s")),
        "peak_contact_force_n": p.get("peak_contact_force_n"),
        # the state when the operator stopped (afterwards the slave holds: its master is gone)
        "final_state": next((st for t, st in reversed(s.get("states", [])) if t < end), s.get("final_state")),
        "link_latency_ms": {"p50": fb.get("latency_p50_ms"), "p99": fb.get("latency_p99_ms"),
                            "max": fb.get("latency_max_ms"), "jitter": fb.get("jitter_ms")},
        "command_latency_ms": {"p50": cmd.get("latency_p50_ms"), "p99": cmd.get("latency_p99_ms")},
        "event_to_cue_ms": min(cue) if cue else None,
        "faults": faults,
        "loops": {"master": m.get("loop", {}), "slave": s.get("loop", {})},
        "streams": {"master": m.get("streams", {}), "slave": s.get("streams", {})},
        "plant": p,
        "states": [(rel(t), st) for t, st in s.get("states", [])],
        "cues": [(rel(t), c) for t, c in m.get("cues", [])],
    }


def _fmt(x: Any, unit: str = "s", scale: float = 1.0, digits: int = 3) -> str:
    return "—" if x is None else f"{x * scale:.{digits}f} {unit}"


def _print_summary(s: dict[str, Any]) -> None:
    lat = s["link_latency_ms"]
    who = f"{s['operator']} virtual operator" if not s["operator"].endswith(" device") else s["operator"]
    print(f"demo: experiment {s['experiment']}, {who}, {s['duration_s']:.1f} s")
    print(f"  enabled            {_fmt(s['enable_time_s'])}")
    print(f"  bone contact       {_fmt(s['contact_time_s'])}   (simulated rig's ground truth)")
    print(f"  detection          {_fmt(s['detection_time_s'])}")
    print(f"  clamp              {_fmt(s['clamp_time_s'])}")
    print(f"  cue at the master  {_fmt(s['cue_time_s'])}")
    print(f"  peak contact force {_fmt(s['peak_contact_force_n'], 'N')}   (bone on bone, magnitude: it pushes Fz down)")
    print(f"  link latency       p50 {_fmt(lat['p50'], 'ms')}, p99 {_fmt(lat['p99'], 'ms')} (slave -> master feedback)")
    print(f"  slave state at end {s['final_state']}")
    faults = ", ".join(f"{f['node']}:{f['fault']}" for f in s["faults"]) or "none"
    print(f"  faults             {faults}")
    # Watchdogs act at 30-50 ms: a process that stalled that long explains a fault.
    stalls = {"master": s["loops"]["master"].get("period_max_ms"), "slave": s["loops"]["slave"].get("period_max_ms"),
              "rig": s["plant"].get("max_loop_gap_ms")}
    print("  longest loop stall " + ", ".join(f"{k} {_fmt(v, 'ms', digits=1)}" for k, v in stalls.items()))
    if s.get("record"):
        print(f"  recorded in        {s['record']}")


def _plot(record: Path, summary: dict[str, Any]) -> None:
    """``demo.png``: the recorded channels (force, KR_opt with threshold, safety state), contact/detection/cue marked."""
    from teleop.telemetry.render import MARKERS, render_session

    mcap = record / "session.mcap"
    if not mcap.exists():
        return
    render_session(mcap, record / "demo.png", t0_wall_s=summary["t0_wall_s"],
                   markers={k: summary.get(k) for k in MARKERS},
                   title=f"demo: experiment {summary['experiment']}, {summary['operator']} — force, detector score, "
                         "safety state")
