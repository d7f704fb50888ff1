"""``fracture-teleop master``: the operator's station."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path
from typing import Any

from teleop.transport_options import add_transport_arguments

HELP = "run the master: force-feedback device (or virtual operator) joined to the slave over zenoh"

DEVICES = ("sdl", "evdev", "virtual")
PROFILES = ("steady", "hurried", "irregular", "tremor")  # haptics.virtual_operator.PROFILES
#: --device-wait default when nobody is at a terminal to plug a joystick in (a service, a script), s
DEVICE_WAIT_UNATTENDED_S = 30.0


def _wait_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds (a number >= 0, or inf), got {text!r}") from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0 s (or inf), got {text!r}")
    return value


def device_wait_s(requested: float | None, interactive: bool) -> float:
    """The joystick wait, s: as requested, else unbounded at a terminal and bounded unattended."""
    if requested is not None:
        return requested
    return math.inf if interactive else DEVICE_WAIT_UNATTENDED_S


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", choices=DEVICES, default="virtual", help="operator device (default: virtual)")
    parser.add_argument(
        "--operator", choices=PROFILES, default="steady", metavar="PROFILE",
        help=f"virtual operator's intent profile: {', '.join(PROFILES)} (default: steady)",
    )
    parser.add_argument("--seed", type=int, default=0, help="virtual operator's random seed")
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S seconds")
    parser.add_argument("--render-rate-hz", type=float, default=1000.0, metavar="HZ", help="render loop rate")
    parser.add_argument("--command-rate-hz", type=float, default=500.0, metavar="HZ", help="command publish rate")
    parser.add_argument(
        "--device-wait", type=_wait_seconds, default=None, metavar="S",
        help="wait this long for the joystick to be plugged in (sdl; 0: fail at once, inf: until it appears; "
        f"default: until it appears when run from a terminal, else {DEVICE_WAIT_UNATTENDED_S:g} s)",
    )
    parser.add_argument("--slave-wait", type=float, default=10.0, metavar="S", help="wait this long for a slave")
    parser.add_argument("--node-id", default=None, help="this master's id (default: master-<host>-<pid>)")
    parser.add_argument("--json", action="store_true", help="print the session report as one JSON object")
    parser.add_argument("--record-commands", metavar="FILE.csv", default=None,
                        help="record every command sent to the slave (wall time, force, deadman, acknowledge)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log claims, cues and link changes")
    add_transport_arguments(parser)


def _device(args: argparse.Namespace) -> Any:
    from haptics.open import open_device

    config: Any = None  # each device kind has its own config class
    if args.device == "virtual":
        from haptics.virtual_operator import VirtualOperatorConfig

        config = VirtualOperatorConfig(profile=args.operator, seed=args.seed)
    elif args.device == "sdl":
        from haptics.sdl_device import SdlConfig

        # Waiting happens here, before any zenoh session exists: without a device
        # the master neither claims the rig nor sends a command, so the slave holds.
        config = SdlConfig(wait_s=device_wait_s(args.device_wait, sys.stdin is not None and sys.stdin.isatty()))
    return open_device(
        args.device, config=config, on_wait=lambda msg: print(f"fracture-teleop master: {msg}", file=sys.stderr)
    )


def run(args: argparse.Namespace) -> int:
    import logging

    from teleop.node_master import MasterNode, MasterNodeConfig
    from teleop.transport_options import TransportOptions

    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s master %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    options = TransportOptions.from_args(args)
    config = MasterNodeConfig(
        render_rate_hz=args.render_rate_hz,
        command_rate_hz=args.command_rate_hz,
        slave_wait_s=args.slave_wait,
        duration_s=args.duration,
        node_id=args.node_id,
        record_csv=Path(args.record_commands) if args.record_commands else None,
    )
    node = MasterNode(options, _device(args), config)
    previous = {sig: signal.signal(sig, lambda *_: node.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        report = node.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.json:
        print(json.dumps(json_safe(report.as_dict())))
    else:
        _print_human(report.as_dict())
    return 0


def json_safe(x: Any) -> Any:
    """JSON has no NaN/inf: report them as null."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def _print_human(rep: dict[str, Any]) -> None:
    if not math.isfinite(rep["start_wall_s"]):
        print(f"master {rep['node_id']}: stopped before a slave appeared")
        return
    dur = rep["stop_wall_s"] - rep["start_wall_s"]
    print(f"master {rep['node_id']}: {dur:.1f} s")
    loop = rep["loop"]
    if loop:
        print(
            f"  render loop: p50 {loop['period_p50_ms']:.3f} ms, p99 {loop['period_p99_ms']:.3f} ms, "
            f"|error| p99 {loop['error_p99_ms']:.3f} ms, overruns {loop['overruns']}"
        )
    fb = rep["streams"].get("feedback", {})
    if fb.get("received"):
        print(
            f"  feedback: {fb['received']} received, {fb['lost']} lost, latency p50 {fb['latency_p50_ms']:.3f} ms "
            f"p99 {fb['latency_p99_ms']:.3f} ms, jitter {fb['jitter_ms']:.3f} ms"
        )
    if rep["event_to_cue_ms"]:
        print(f"  collision event -> cue: {min(rep['event_to_cue_ms']):.3f} ms")
    print(f"  cues: {', '.join(c for _, c in rep['cues']) or 'none'}; faults: {', '.join(rep['faults']) or 'none'}")
