"""``fracture-teleop observe``: watch a running rig from anywhere on its zenoh network, passively.

Subscribes to the rig's feedback, safety status, collision events and the
master's commands (:class:`teleop.observer.Observer`); publishes nothing,
declares no liveliness token, claims nothing — the master and the slave run
exactly as without it. Prints one status line a second (state, force,
distance travelled, collisions, why it holds); ``--foxglove`` serves the same
channels to the Foxglove app, ``--record`` writes them to an MCAP file (what
the rig publishes: the slave's feedback at its feedback rate, not the
sensor's raw samples — record those on the slave with ``slave --record``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from teleop.telemetry import add_telemetry_arguments
from teleop.transport_options import add_transport_arguments

HELP = "watch a running rig over zenoh without taking part: status lines, a Foxglove live view, an MCAP recording"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S seconds")
    parser.add_argument("--status-period", type=float, default=1.0, metavar="S",
                        help="a status line this often on stderr (default 1 s; 0: none)")
    parser.add_argument("--json", action="store_true", help="print a report (streams, last status) as JSON at the end")
    add_telemetry_arguments(parser)
    add_transport_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import signal
    import threading
    import time

    from teleop.core.errors import EXIT_INTERRUPTED, UserError
    from teleop.observer import Observer
    from teleop.telemetry import close_telemetry, open_telemetry, server_port
    from teleop.telemetry.channels import OBSERVER_CHANNELS
    from teleop.transport_options import TransportOptions

    if not args.duration > 0.0:
        raise UserError(f"--duration {args.duration}: must be > 0 s")
    if not (args.status_period >= 0.0 and math.isfinite(args.status_period)):
        raise UserError(f"--status-period {args.status_period}: must be >= 0 s (0: no status lines)")
    options = TransportOptions.from_args(args)
    if not options.connect and not options.listen and options.config_file is None:
        raise UserError("observe needs --connect ENDPOINT (the slave's or a router's, e.g. tcp/10.0.0.2:7447) "
                        "or a --config file")
    if options.keys_dir is None and any(ep.startswith("tls/") for ep in (*options.connect, *options.listen)):
        raise UserError("a tls/ endpoint needs the rig's credentials: --keys DIR (the observer certificate "
                        "of 'fracture-teleop keys init'); without them nothing would ever arrive")
    telemetry = open_telemetry(OBSERVER_CHANNELS, foxglove=args.foxglove, record=args.record,
                               server_name=f"fracture-teleop observer of {options.rig_id}",
                               metadata={"session": {"node": "observer", "rig_id": options.rig_id}})
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupted = False
    try:
        observer = Observer(options, telemetry)
        observer.open()
        if telemetry is not None:
            telemetry.start()
        port = server_port(telemetry)
        if port is not None:
            print(f"observe: Foxglove live view on ws://{args.foxglove.rsplit(':', 1)[0]}:{port}", file=sys.stderr,
                  flush=True)
        print(f"observe: watching rig {options.rig_id} (Ctrl-C stops)", file=sys.stderr, flush=True)
        start = time.monotonic()
        next_line = start + (args.status_period or math.inf)
        try:
            while not stop.is_set():
                now = time.monotonic()
                if now - start >= args.duration:
                    break
                if now >= next_line:
                    next_line += args.status_period
                    print(observer.line(now - start), file=sys.stderr, flush=True)
                stop.wait(min(0.1, max(0.0, next_line - now)))
            interrupted = stop.is_set()
            report: dict[str, Any] = {"rig_id": options.rig_id, "streams": observer.stats(),
                      "state": observer.status.state.name if observer.status.state is not None else None,
                      "travelled_m": observer.status.travelled_m, "collisions": observer.status.collisions,
                      "decode_errors": observer.decode_errors}
        finally:
            observer.close()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        close_telemetry(telemetry)
    if telemetry is not None:
        report["telemetry"] = telemetry.stats.as_dict()
    if args.json:
        from teleop.core.jsonable import json_safe

        print(json.dumps(json_safe(report)))
    return EXIT_INTERRUPTED if interrupted else 0
