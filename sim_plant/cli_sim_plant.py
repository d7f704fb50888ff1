"""``fracture-teleop sim-plant``: run the simulated rig as a MAVLink 2 server.

The slave connects to it exactly as to the real rig
(``PlantLink.open("udp:127.0.0.1:14560")``); see docs/protocol.md.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

HELP = "run the simulated rig as a MAVLink 2 server that stands in for the real rig (like SITL)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default="udp:127.0.0.1:14560", metavar="URL",
                        help="where the rig listens: udp:HOST:PORT (default %(default)s) or serial:DEVICE:BAUD")
    parser.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT",
                        help="also send all telemetry here (monitors, recorders); repeatable")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--experiment", metavar="ID", help="rig of one of the paper's experiments, 1.1 … 4.5")
    which.add_argument("--scenario", metavar="NAME",
                        help="a named rig of sim_plant.scenarios (paper-1.1 … paper-4.5, lossy-sensor, …)")
    parser.add_argument("--speedup", type=float, default=1.0, metavar="X",
                        help="run the rig X times faster than real time (default 1)")
    parser.add_argument("--sensor-rate", type=float, default=None, metavar="HZ",
                        help="force sample rate (default: the rig's, 100 Hz)")
    parser.add_argument("--state-rate", type=float, default=None, metavar="HZ",
                        help="RIG_AXIS_STATE rate (default: the drive's, 1000 Hz)")
    parser.add_argument("--seed", type=int, default=0, help="tissue variability and sensor noise seed")
    parser.add_argument("--rig", choices=("realistic", "ideal"), default="realistic",
                        help="realistic (default; sensor noise spectrum, drift, lead-screw ripple and backlash, "
                             "stick-slip, vibration) or ideal rig (docs/sim_plant.md)")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--start-pos-mm", type=float, default=None, metavar="MM",
                       help="initial axis position (default: at contact)")
    start.add_argument("--gap-mm", type=float, default=None, metavar="MM",
                       help="start this far from bone contact (e.g. 4, the paper's pull)")
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument("--signing-key", metavar="FILE",
                      help="32-byte key file (mode 0600): require signed commands, sign telemetry")
    keys.add_argument("--keys", metavar="DIR",
                      help="credentials folder of 'fracture-teleop keys init': sign with DIR/rig.key")
    parser.add_argument("--allow-unsigned", action="store_true",
                        help="listen beyond loopback without a signing key (anyone who can reach the port "
                             "then moves the axis; see docs/security.md)")
    parser.add_argument("--commander-lease-s", type=float, default=None, metavar="S",
                        help="a commander whose commands stop keeps the drive this long (the drive holds on its "
                             "100 ms command timeout meanwhile), then the drive is free for another slave "
                             "(default 1.5; docs/safety.md, 'Commander lease')")
    parser.add_argument("--record", metavar="FILE.tlog", help="record all traffic to a .tlog")
    parser.add_argument("--truth", metavar="FILE.csv",
                        help="on exit write the rig's ground truth, one row per loop step (wall time, position, "
                             "contact and tissue force): what only a simulated rig knows, for scoring")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of wall time (default: run until SIGINT/SIGTERM)")
    from teleop.core.realtime import add_rt_priority_argument

    add_rt_priority_argument(parser)  # under load a normal-priority rig stalls and trips the slave's watchdog
    parser.add_argument("--quiet", action="store_true", help="no event lines on stderr")
    parser.add_argument("--json", action="store_true",
                        help="on exit print one JSON object: the rig's ground truth (first bone contact on the "
                             "wall clock, peak contact force) and the drive's command counters")


def _rig_params(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from sim_plant.params import RigParams

    if args.experiment is not None:
        from sim_plant.experiments import rig_params_for

        params = rig_params_for(args.experiment)
    elif args.scenario is not None:
        from sim_plant import scenarios

        params = scenarios.rig_params(args.scenario)  # UserError listing the names if unknown
    else:
        params = RigParams()
    from sim_plant.experiments import as_rig

    params = as_rig(params, getattr(args, "rig", "realistic"))
    if args.sensor_rate is not None:
        params = replace(params, sensor=replace(params.sensor, rate_hz=float(args.sensor_rate)))
    if args.state_rate is not None:
        params = replace(params, axis=replace(params.axis, state_rate_hz=float(args.state_rate)))
    return params


def run(args: argparse.Namespace) -> int:
    from plant.dialect import RIG_COMPONENT_ID, RIG_SYSTEM_ID
    from plant.endpoint import MavEndpoint
    from pathlib import Path

    from plant.signing import TimestampReservation, load_key, timestamps_path
    from plant.tlog import TlogWriter
    from plant.transport import is_loopback, open_transport
    from sim_plant.server import ServerConfig, SimPlantServer

    from teleop.protocol.credentials import KeysDir
    from teleop.core.errors import UserError

    if args.duration is not None and not args.duration > 0.0:  # also NaN
        raise UserError(f"--duration {args.duration} s: must be > 0 (omit it to run until Ctrl-C)")
    if not 0 <= args.rt_priority <= 99:
        raise UserError(f"--rt-priority {args.rt_priority}: must be 0 … 99")
    params = _rig_params(args)
    lease = getattr(args, "commander_lease_s", None)
    if lease is not None and not params.axis.command_timeout_s <= lease <= 60.0:  # also NaN
        raise UserError(f"--commander-lease-s {lease} s: expected {params.axis.command_timeout_s:g} … 60 s (at least "
                        "the drive's command timeout)")
    config = ServerConfig(speedup=args.speedup) if lease is None else ServerConfig(speedup=args.speedup,
                                                                                   commander_lease_s=lease)
    if args.gap_mm is not None and not 0.0 <= args.gap_mm <= 50.0:  # also NaN
        raise UserError(f"--gap-mm {args.gap_mm} mm: expected 0..50 mm")
    start = None if args.start_pos_mm is None else args.start_pos_mm * 1e-3
    if args.gap_mm is not None:
        start = params.contact.contact_pos_m - args.gap_mm * 1e-3
    truth = _GroundTruth(trace=args.truth is not None)
    if args.truth is not None and Path(args.truth).exists():  # a recording is evidence: never overwrite it
        raise UserError(f"--truth {args.truth}: already exists; choose a new file")
    # the reference rig_step, not the compiled kernel: the real-time rig must answer from its first period,
    # and loading numba (or compiling on a fresh install) would delay its first telemetry by 0.5 s … 10 s
    rig = truth.rig_class()(params, seed=args.seed, start_pos_m=start, fast=False)
    key_file = args.signing_key or (str(KeysDir(Path(args.keys)).rig_key) if args.keys else None)
    key = load_key(key_file) if key_file else None
    transport = open_transport(args.listen, udp_means="udpin", outputs=tuple(args.out))
    try:
        if key is None and not args.allow_unsigned and not is_loopback(args.listen, udp_means="udpin"):
            raise UserError(
                f"--listen {args.listen}: unsigned beyond loopback lets anyone who reaches it move the axis; "
                "give --keys DIR or --signing-key FILE (or --allow-unsigned)"
            )
        stamps = TimestampReservation(timestamps_path(key_file, "rig")) if key_file else None
        tlog = TlogWriter(args.record) if args.record else None
    except BaseException:
        transport.close()
        raise
    endpoint = MavEndpoint(
        transport, source_system=RIG_SYSTEM_ID, source_component=RIG_COMPONENT_ID, key=key, tlog=tlog,
        timestamps=stamps,
    )

    def log(line: str) -> None:
        if not args.quiet:
            print(f"sim-plant: {line}", file=sys.stderr, flush=True)

    server = SimPlantServer(rig, endpoint, config, log=log)
    from teleop.core.realtime import apply_rt_priority

    scheduling = apply_rt_priority(args.rt_priority, "sim-plant", announce=not args.quiet)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    what = (f"experiment {args.experiment}" if args.experiment else (args.scenario or "default rig")) + \
        f" ({params.realism} rig)"
    log(
        f"{what} on {transport.description}; sensor {params.sensor.rate_hz:g} Hz, axis state "
        f"{params.axis.state_rate_hz:g} Hz, speedup {config.speedup:g}x, signing {'on' if key else 'off'}"
        + (f", recording {args.record}" if args.record else "")
    )
    from teleop.core.realtime import quiet_gc

    # the start-up heap (pymavlink's dialect, numpy, the rig) frozen out of the collector's full
    # collections, which otherwise stall this loop by tens of ms (teleop.core.realtime.quiet_gc)
    gc_guard = quiet_gc(off=False)
    try:
        server.run(stop, duration_s=args.duration)
    finally:
        gc_guard.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
        server.close()
        if args.truth is not None:
            try:
                truth.write(Path(args.truth))
            except OSError as exc:  # the rest of the report still goes out
                truth.report["truth_error"] = f"{args.truth}: {exc.strerror or exc}"
                log(f"could not write the ground truth to {args.truth}: {exc.strerror or exc}")
    c = endpoint.counters
    log(
        f"stopped at rig t = {rig.t_s:.3f} s: {server.commands_accepted} commands accepted, "
        f"{server.commands_refused} refused, {server.commander.refused_busy} refused as busy, "
        f"{server.command_timeouts} timeouts, {c.errors} bad frames, "
        f"{server.overruns} overruns"
    )
    if args.json:
        print(json.dumps({
            **truth.report,
            "commands_accepted": server.commands_accepted, "commands_refused": server.commands_refused,
            "commands_refused_busy": server.commander.refused_busy, "commander_changes": server.commander.changes,
            "commander_lease_s": server.commander.lease_s, "commander_stalls_kept": server.commander.stalls_kept,
            "command_timeouts": server.command_timeouts, "overruns": server.overruns,
            "final_pos_m": rig.truth.pos_m, "max_loop_gap_ms": server.max_loop_gap_s * 1e3,
            "scheduling": scheduling,
        }), flush=True)
    return 0


#: columns of ``--truth FILE.csv`` (SI units; wall_s on the host's wall clock)
TRUTH_COLUMNS = ("wall_s", "t_s", "pos_m", "vel_mps", "contact_gap_m", "contact_force_n", "tissue_force_n",
                 "in_contact")


class _GroundTruth:
    """What only a simulated rig knows (the demo reports it): first contact and peak contact force.

    With ``trace``, every rig step's truth is kept in memory (about 60 bytes a
    step, 1 kHz: ~4 MB for a minute) and written by :meth:`write` at exit, so
    the rig's loop never waits on a file.
    """

    def __init__(self, trace: bool = False) -> None:
        #: command_timeout_wall_s: when the drive's command timeout began, each time (its counter has no time)
        self.report: dict[str, Any] = {"contact_wall_s": None, "peak_contact_force_n": 0.0,
                                       "command_timeout_wall_s": []}
        self.rows: list[tuple[float, ...]] | None = [] if trace else None

    def write(self, path: Path) -> None:
        """Write the trace atomically (a partial file never appears under ``path``)."""
        import csv
        import os

        tmp = path.with_name(path.name + ".part")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(TRUTH_COLUMNS)
            out.writerows(
                (f"{r[0]:.6f}", f"{r[1]:.6f}", repr(r[2]), repr(r[3]), repr(r[4]), repr(r[5]), repr(r[6]), int(r[7]))
                for r in self.rows or ())
        os.replace(tmp, path)
        self.report["truth_csv"] = str(path)
        self.report["truth_rows"] = len(self.rows or ())

    def rig_class(self) -> Any:
        from plant.interface import DriveFault
        from sim_plant.rig import SimRig

        report = self.report
        rows = self.rows
        timed_out = [False]

        class TruthRig(SimRig):
            def advance(self, t_s: float, command: Any = None, axis_states: bool = True) -> list[Any]:
                out = super().advance(t_s, command, axis_states)
                tr = self.truth
                wall = time.time()
                if tr.in_contact and report["contact_wall_s"] is None:
                    report["contact_wall_s"] = wall
                report["peak_contact_force_n"] = max(report["peak_contact_force_n"], tr.contact_force_n)
                now_out = bool(self.state.faults & DriveFault.COMMAND_TIMEOUT)
                if now_out and not timed_out[0]:
                    report["command_timeout_wall_s"].append(wall)
                timed_out[0] = now_out
                if rows is not None:
                    rows.append((wall, tr.t_s, tr.pos_m, tr.vel_mps, tr.contact_gap_m, tr.contact_force_n,
                                 tr.tissue_force_n, tr.in_contact))
                return out

        return TruthRig
