"""``fracture-teleop slave``: the slave process — the slave core at the control rate against a rig over MAVLink 2.

One process, one loop (:class:`teleop.node_slave.SlaveNode`), one
:class:`~teleop.slave.SlaveCore` — the same object as the lockstep session —
paced by :class:`~teleop.core.realtime.DeadlineLoop` on the slave's monotonic clock
and talking to a real rig or to ``fracture-teleop sim-plant`` through
:class:`plant.link.PlantLink`. The operator's input comes from

- the master over zenoh (default): the exclusive claim, the 50 ms heartbeat
  watchdog, feedback/events/status published to ``fracture/<rig>/…``
  (transport options as on every node; the zenoh JSON5 file is
  ``--zenoh-config`` here, since ``--config`` is the slave's own
  configuration), or
- ``--operator PROFILE``: a scripted operator in this process instead of the
  master (bench tests of the real-time chain, no network).

Before its first period the slave checks the rig (docs/protocol.md, "One
commander"): a rig whose drive another source commands is refused (exit 2,
one line naming the rig as busy), and so is a configuration outside the
drive's own limits (its RIG_AXIS_CONFIG / RIG_SENSOR_CONFIG: speed, drive
force, travel, velocity ramp, state and sensor rates).

Status lines on stderr every ``--status-period`` seconds carry the safety
state, its cause and what clears it, the active faults and the loop timing
over that interval (period p50/p99/max, overruns); the report (``--json``:
one object on stdout) ends with the final state and cause and the loop timing
over the whole run (HDR histograms: constant memory, percentiles within
0.1 %, exact maxima).

Leaving a stop (docs/safety.md): HOLD is left only by a deadman release and
press, both after the cause has cleared. FAULT is left by an operator reset
request from the master (its reset button, pressed with the deadman released)
once the fault's condition is gone — the slave goes to DISABLED, and a
release and press enables again — or by restarting this process.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from teleop.core.errors import UserError
from teleop.telemetry import add_telemetry_arguments
from teleop.transport_options import add_transport_arguments

if TYPE_CHECKING:
    from teleop.telemetry import Telemetry

HELP = ("run the slave process: the master's commands over zenoh (or a scripted --operator) through admittance, "
        "clamp and supervisor to a rig over MAVLink, at the control rate. HOLD is left by a deadman release and "
        "press after the cause cleared; FAULT by the master's reset button (deadman released) once the fault's "
        "condition is gone, or by restarting the slave")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", required=True, metavar="URL",
                        help="rig link: udp:HOST:PORT (rig there), udpin:HOST:PORT, serial:DEV:BAUD")
    parser.add_argument("--config", type=Path, metavar="FILE", help="slave configuration (TOML or JSON)")
    parser.add_argument("--rig-file", type=Path, metavar="RIG.toml",
                        help="the rig's own description: drive dynamics and the stiffest contact the proof covers, "
                             "checked against the rig's RIG_AXIS_CONFIG (default: the reference rig of the paper)")
    parser.add_argument("--controller", metavar="FILE.py:NAME",
                        help="your own control law in place of the admittance (NAME(period_s) returns a discrete "
                             "SISO control.StateSpace, force error N -> velocity setpoint m/s); proven before enabling")
    parser.add_argument("--signing-key", metavar="FILE",
                        help="32-byte MAVLink signing key (default with --keys DIR: DIR/rig.key)")
    parser.add_argument("--tlog", metavar="FILE.tlog", help="record the rig traffic")
    parser.add_argument("--record-csv", type=Path, metavar="FILE.csv",
                        help="record every feedback sample (force, position, KR_opt, state)")
    add_telemetry_arguments(parser)
    from haptics.operator_profiles import PROFILES

    parser.add_argument("--operator", default=None, choices=tuple(PROFILES), metavar="PROFILE",
                        help="scripted operator in this process instead of the zenoh master: "
                             + ", ".join(PROFILES) + " (docs/operators.md)")
    parser.add_argument("--speed-mm-s", type=float, default=9.0, help="scripted operator's nominal speed (mm/s)")
    parser.add_argument("--gap-mm", type=float, default=None, metavar="MM",
                        help="scripted operator: the axis starts this far from contact (as sim-plant --gap-mm was "
                             "told): push from there without the pull; default: the paper protocol (start at "
                             "contact, pull 4 mm, push back)")
    parser.add_argument("--operator-seed", type=int, default=0, metavar="N",
                        help="scripted operator's seed (irregular, restart, tissue plans)")
    from detection.keys import KEYS

    parser.add_argument("--detector", default=None, choices=KEYS, metavar="KEY",
                        help=f"collision detector, a registry key ({', '.join(KEYS)}; default: the configuration's "
                             "detector, 'default' = the production detector; none: no detection, contrast only)")
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S seconds")
    parser.add_argument("--status-period", type=float, default=1.0, metavar="S", help="status line period")
    parser.add_argument("--telemetry-wait", type=float, default=5.0, metavar="S",
                        help="how long to wait for the rig's first telemetry (and its RIG_STATUS / "
                             "RIG_AXIS_CONFIG) before giving up in one line (default %(default)g s)")
    parser.add_argument("--spin-ms", type=float, default=0.2,
                        help="busy-wait before each deadline (ms; 0 = sleep only, for a host shared with "
                             "master and rig)")
    from teleop.core.realtime import add_rt_priority_argument

    add_rt_priority_argument(parser)
    parser.add_argument("--node-id", default=None, help="zenoh node id (default slave-<host>-<pid>)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object on stdout")
    parser.add_argument("--check-invariants", action="store_true",
                        help="judge every period with the independent safety-invariant monitor "
                             "(docs/safety.md, Invariants); the report counts the violations")
    parser.add_argument("-v", "--verbose", action="store_true", help="log claims, states and detections")
    add_transport_arguments(parser, config_flags=("--zenoh-config",))


def run(args: argparse.Namespace) -> int:
    import logging
    import signal

    from plant.link import PlantLink
    from teleop.node_slave import SlaveNode, SlaveNodeConfig
    from teleop.operator_source import LocalOperator, OperatorSource, ZenohMaster
    from teleop.core.realtime import apply_rt_priority
    from haptics.scripted_operator import ScriptedParams, make_operator
    from teleop.slave import SlaveConfig, load_config
    from plant.description import REFERENCE_RIG, load_rig_file
    from teleop.slave.control_law import operator_damping
    from teleop.slave.stability import require_stable
    from teleop.transport_options import TransportOptions

    if not (args.duration > 0.0):
        raise UserError(f"--duration {args.duration}: must be > 0 s")
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority {args.rt_priority}: must be 0 … 99")
    if not (args.status_period > 0.0):
        raise UserError(f"--status-period {args.status_period}: must be > 0 s")
    if not 0.0 < args.telemetry_wait <= 600.0:  # also NaN
        raise UserError(f"--telemetry-wait {args.telemetry_wait}: must be > 0 and <= 600 s")
    if args.gap_mm is not None and not 0.0 <= args.gap_mm <= 50.0:  # also NaN
        raise UserError(f"--gap-mm {args.gap_mm} mm: expected 0..50 mm")
    if args.operator_seed < 0:
        raise UserError(f"--operator-seed {args.operator_seed}: must be >= 0")
    if not 0.0 <= args.spin_ms <= 1.0:
        raise UserError(f"--spin-ms {args.spin_ms}: must be 0 … 1 ms")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s slave %(levelname)s %(message)s", stream=sys.stderr)
    config = load_config(args.config) if args.config else SlaveConfig()
    law = None
    if args.controller:
        from teleop.slave.control_law import load_controller

        law = load_controller(args.controller, config.control_period_s)
    # the rig's own description: its drive and the stiffest contact it can meet (checked against the
    # rig's RIG_AXIS_CONFIG once it answers)
    rig = load_rig_file(args.rig_file) if args.rig_file else REFERENCE_RIG
    require_stable(config, rig, law=law)  # exit 3, one line, before anything is opened or enabled
    node_cfg = SlaveNodeConfig(duration_s=args.duration, node_id=args.node_id, record_csv=args.record_csv,
                               spin_s=args.spin_ms * 1e-3, status_period_s=args.status_period,
                               check_invariants=args.check_invariants, telemetry_wait_s=args.telemetry_wait)
    if args.operator is not None:
        given = [f for f, v in (("--connect", args.connect), ("--listen", args.listen), ("--mode", args.mode),
                                ("--zenoh-config", args.zenoh_config)) if v]
        if given:
            raise UserError(f"--operator {args.operator} replaces the zenoh master: {', '.join(given)} not used")
        source: OperatorSource = LocalOperator(make_operator(args.operator, ScriptedParams(
            speed_mps=args.speed_mm_s * 1e-3, damping_n_s_per_m=operator_damping(config, law),
            gap_m=None if args.gap_mm is None else args.gap_mm * 1e-3, seed=args.operator_seed,
            enable_when_ready=True)),
            config.control_period_s)
    else:
        source = ZenohMaster(TransportOptions.from_args(args), args.node_id)
    scheduling = apply_rt_priority(args.rt_priority, "slave")
    import time

    from plant.transport import is_loopback
    from teleop.protocol.credentials import KeysDir

    key_file = args.signing_key or (str(KeysDir(Path(args.keys)).rig_key) if args.keys else None)
    if key_file is None and not is_loopback(args.plant):
        # once, at start: the rig accepts unsigned commands from anyone who reaches it
        print(f"slave: warning: the rig link {args.plant} is unsigned and not on loopback: any sender that "
              "reaches the rig can move the axis (give --keys DIR or --signing-key FILE; docs/security.md)",
              file=sys.stderr, flush=True)
    telemetry = _open_telemetry(args)
    try:
        tap = None
        if telemetry is not None:
            from teleop.telemetry.channels import RIG_MAVLINK, MavlinkFrame

            emit = telemetry.emit

            def tap(frame: bytes, unix_s: float) -> None:
                emit(RIG_MAVLINK, MavlinkFrame(unix_s, frame))

        plant = PlantLink.open(args.plant, key_file=key_file, tlog=args.tlog, clock=time.monotonic,
                               frame_tap=tap)
    except BaseException:
        from teleop.telemetry import close_telemetry

        close_telemetry(telemetry)
        raise
    node = SlaveNode(source, plant, config, node_cfg, detector=args.detector or "config",
                     status_out=sys.stderr, law=law, telemetry=telemetry, rig=rig)
    node.report.scheduling = scheduling
    # SIGINT/SIGTERM end the loop cleanly: the drive is left holding and the report printed
    previous = {sig: signal.signal(sig, lambda *_: node.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        report = node.run().as_dict()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    report["plant_url"] = args.plant
    if args.json:
        from teleop.core.jsonable import json_safe

        json.dump(json_safe(report), sys.stdout)
        sys.stdout.write("\n")
        sys.stdout.flush()
    else:
        loop = report["loop"]
        faults = ", ".join(sorted({f for _, f in report["faults"]})) or "none"
        print(f"slave {report['node_id']} ({report['operator']}): final state {report['final_state']}, "
              f"{report['detections']} detection(s), faults {faults}")
        if report.get("final_cause"):
            print(f"  {report['final_state']}: {report['final_cause']}")
        inv = report.get("invariants") or {}
        if inv:
            print(f"  invariants: {inv['violations']} violation(s) in {inv['periods']} periods"
                  + "".join(f"\n    {line}" for line in inv["first"]))
        if loop.get("periods"):
            print(f"  loop: {loop['periods']} periods, p50 {loop['period_p50_ms']:.3f} ms, "
                  f"p99 {loop['period_p99_ms']:.3f} ms, max {loop['period_max_ms']:.3f} ms, "
                  f"|error| p99 {loop['error_p99_ms']:.3f} ms, overruns {loop['overruns']}")
    return 0


def _open_telemetry(args: argparse.Namespace) -> Telemetry | None:
    """``--foxglove`` / ``--record``: the slave's channels, with what the recording was made of."""
    import os
    import time

    from teleop.telemetry import open_telemetry, server_port
    from teleop.telemetry.channels import SLAVE_CHANNELS

    meta = {"session": {"node": "slave", "rig_id": str(getattr(args, "rig_id", "")), "plant": args.plant,
                        "detector": args.detector, "operator": args.operator or "zenoh",
                        "pid": str(os.getpid()), "start_unix_s": f"{time.time():.6f}"}}
    telemetry = open_telemetry(SLAVE_CHANNELS, foxglove=args.foxglove, record=args.record,
                               server_name="fracture-teleop slave", metadata=meta)
    port = server_port(telemetry)
    if port is not None:
        print(f"slave: Foxglove live view on ws://{args.foxglove.rsplit(':', 1)[0]}:{port}", file=sys.stderr,
              flush=True)
    return telemetry
