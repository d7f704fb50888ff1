"""``fracture-teleop master``: the operator's station."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from haptics.backends import BACKENDS
from haptics.operator_profiles import PROFILES
from teleop.core.errors import UserError
from teleop.core.jsonable import json_safe
from teleop.telemetry import add_telemetry_arguments
from teleop.transport_options import add_transport_arguments

if TYPE_CHECKING:
    from haptics.backends import DeviceOptions
    from haptics.device import HapticDevice
    from haptics.device_map import DeviceMap

HELP = "run the master: force-feedback device (or virtual operator) joined to the slave over zenoh"

DEVICES = tuple(BACKENDS)  #: haptics.backends: every registered device backend
#: --device-wait default when nobody is at a terminal to plug a joystick in (a service, a script), s
DEVICE_WAIT_UNATTENDED_S = 30.0
DEFAULT_SLAVE_WAIT_S = 10.0


def _slave_wait_s(requested: float | None, duration_s: float) -> float:
    """How long to wait for a slave: as asked; by default 10 s, but no longer than a timed session.

    A ``--duration 3`` session must not sit 10 s waiting for its slave; a wait the caller asked for is
    kept (the demo starts its master beside a slave that may still be proving its stability).
    """
    if requested is not None:
        return requested
    return min(DEFAULT_SLAVE_WAIT_S, duration_s) if duration_s > 0 else DEFAULT_SLAVE_WAIT_S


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
    parser.add_argument("--device", choices=DEVICES, default=None,
                        help="operator device: " + "; ".join(f"{b.name}: {b.description}" for b in BACKENDS.values())
                        + " (default: the --map file's backend, else virtual)")
    parser.add_argument(
        "--operator", choices=tuple(PROFILES), default="steady", metavar="PROFILE",
        help=f"virtual operator's intent profile: {', '.join(PROFILES)} (default: steady; docs/operators.md)",
    )
    parser.add_argument("--speed-mm-s", type=float, default=None, metavar="V",
                        help="virtual operator's nominal speed, mm/s, on the default slave admittance (default: its "
                             "standard push, ≈ 3 mm/s)")
    parser.add_argument("--gap-mm", type=float, default=4.0, metavar="MM",
                        help="virtual operator: the distance to the bone it knows of (restart, tissue; default 4)")
    parser.add_argument("--seed", type=int, default=0, help="virtual operator's random seed")
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S seconds")
    parser.add_argument("--render-rate-hz", type=float, default=1000.0, metavar="HZ", help="render loop rate")
    parser.add_argument("--command-rate-hz", type=float, default=500.0, metavar="HZ", help="command publish rate")
    parser.add_argument(
        "--device-wait", type=_wait_seconds, default=None, metavar="S",
        help="wait this long for the joystick to be plugged in (sdl; 0: fail at once, inf: until it appears; "
        f"default: until it appears when run from a terminal, else {DEVICE_WAIT_UNATTENDED_S:g} s)",
    )
    parser.add_argument("--slave-wait", type=float, default=None, metavar="S",
                        help=f"wait this long for a slave (default {DEFAULT_SLAVE_WAIT_S:g} s, at most --duration)")
    parser.add_argument("--node-id", default=None, help="this master's id (default: master-<host>-<pid>)")
    parser.add_argument("--json", action="store_true", help="print the session report as one JSON object")
    parser.add_argument("--status-period", type=float, default=None, metavar="S",
                        help="a status line (slave state, force, distance travelled, why it holds) this often on "
                             "stderr (default: 1 s at a terminal, none otherwise; 0: none)")
    add_telemetry_arguments(parser)
    dev = parser.add_argument_group("the device, without Python (flags override --map)")
    dev.add_argument("--map", type=Path, metavar="FILE.toml", default=None,
                     help="device map: backend, joystick, axis, buttons, force scale (haptics-probe --write-map "
                          "writes one; example in examples/device-map.toml)")
    dev.add_argument("--joystick", default=None, metavar="ID", help="SDL joystick index or name substring")
    dev.add_argument("--evdev-path", default=None, metavar="DEV", help="evdev device node, e.g. /dev/input/event7")
    dev.add_argument("--axis", type=int, default=None, metavar="N", help="index of the reduction axis")
    dev.add_argument("--invert-axis", action=argparse.BooleanOptionalAction, default=None,
                     help="flip the axis so that pushing reads positive")
    dev.add_argument("--deadman-button", type=int, default=None, metavar="N", help="enable (deadman) button index")
    dev.add_argument("--ack-button", type=int, default=None, metavar="N", help="acknowledge button index")
    dev.add_argument("--reset-button", type=_button_or_none, default=None, metavar="N|none",
                     help="FAULT reset button index (pressed with the deadman released), or 'none' for no reset "
                          "button (default: the map's, else 2)")
    dev.add_argument("--force-scale", type=float, default=None, metavar="X",
                     help="device N per slave N of the rendered reduction force")
    parser.add_argument("--record-commands", metavar="FILE.csv", default=None,
                        help="record every command sent to the slave (wall time, force, deadman, acknowledge)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log claims, cues and link changes")
    add_transport_arguments(parser)


#: ``--reset-button none``: no reset button (stands apart from "not given", which is None)
NO_BUTTON = -1


def _button_or_none(text: str) -> int:
    """``--reset-button``: a button index, or ``none`` (:data:`NO_BUTTON`)."""
    if text.strip().lower() == "none":
        return NO_BUTTON
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a button index or 'none', got {text!r}") from None


def device_map(args: argparse.Namespace) -> DeviceMap:
    """The device map of ``--map`` with the command-line flags applied."""
    import dataclasses

    from haptics.device_map import DeviceMap, load_device_map
    from teleop.core.errors import ConfigError

    dm = load_device_map(args.map) if args.map is not None else DeviceMap()
    changes: dict[str, Any] = {}
    for flag, key in (("axis", "axis_index"), ("invert_axis", "axis_invert"),
                      ("deadman_button", "deadman_button"), ("ack_button", "acknowledge_button")):
        if getattr(args, flag) is not None:
            changes[key] = getattr(args, flag)
    reset = getattr(args, "reset_button", None)
    if reset is not None:
        changes["reset_button"] = None if reset == NO_BUTTON else reset
    try:
        mapping = dataclasses.replace(dm.mapping, **changes)
        top: dict[str, Any] = {"mapping": mapping}
        if args.joystick is not None:
            top["joystick"] = int(args.joystick) if args.joystick.isdigit() else args.joystick
        if args.evdev_path is not None:
            top["path"] = args.evdev_path
        if args.force_scale is not None:
            top["force_scale"] = args.force_scale
        return dataclasses.replace(dm, **top)
    except ConfigError as exc:
        flags = {"axis_index": "--axis", "deadman_button": "--deadman-button", "acknowledge_button": "--ack-button",
                 "reset_button": "--reset-button", "force_scale": "--force-scale"}
        flags.update(axis_invert="--invert-axis")
        name = ", ".join(flags[k] for k in [*changes, *(["force_scale"] if args.force_scale is not None else [])]
                         if k in str(exc))
        raise UserError(f"{name + ': ' if name else ''}{exc}") from None


def device_options(args: argparse.Namespace, dm: DeviceMap) -> DeviceOptions:
    """The backend-neutral device options of the command line and the device map."""
    from haptics.backends import DeviceOptions

    wait = device_wait_s(args.device_wait, sys.stdin is not None and sys.stdin.isatty())
    # Waiting happens before any zenoh session exists: without a device the master
    # neither claims the rig nor sends a command, so the slave holds.
    return DeviceOptions(joystick=dm.joystick, path=dm.path, max_force_n=dm.max_force_n, wait_s=wait,
                         profile=args.operator, seed=args.seed, speed_mm_s=args.speed_mm_s, gap_mm=args.gap_mm)


def _device(args: argparse.Namespace, dm: DeviceMap) -> HapticDevice:
    from haptics.open import open_device

    def say(msg: str) -> None:
        print(f"fracture-teleop master: {msg}", file=sys.stderr, flush=True)

    return open_device(args.device, config=device_options(args, dm), on_wait=say)


def run(args: argparse.Namespace) -> int:
    import logging

    from teleop.node_master import MasterNode, MasterNodeConfig
    from teleop.transport_options import TransportOptions

    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s master %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    dm = device_map(args)
    if args.device is None:
        args.device = dm.backend or "virtual"
    given = [f for f, v in (("--map", args.map), ("--joystick", args.joystick), ("--evdev-path", args.evdev_path),
                            ("--axis", args.axis), ("--invert-axis", args.invert_axis),
                            ("--deadman-button", args.deadman_button), ("--ack-button", args.ack_button),
                            ("--reset-button", args.reset_button),
                            ("--force-scale", args.force_scale)) if v is not None]
    chosen = BACKENDS[args.device]
    if not chosen.joystick and given:
        raise UserError(f"{', '.join(given)}: a joystick's settings; --device {args.device} has none "
                        f"(use --device {'|'.join(n for n, b in BACKENDS.items() if b.joystick)})")
    options = TransportOptions.from_args(args)
    config = MasterNodeConfig(
        render_rate_hz=args.render_rate_hz,
        command_rate_hz=args.command_rate_hz,
        slave_wait_s=_slave_wait_s(args.slave_wait, args.duration),
        duration_s=args.duration,
        node_id=args.node_id,
        record_csv=Path(args.record_commands) if args.record_commands else None,
    )
    if args.status_period is not None and not (args.status_period >= 0.0 and math.isfinite(args.status_period)):
        raise UserError(f"--status-period {args.status_period}: must be >= 0 s (0: no status lines)")
    period = args.status_period if args.status_period is not None else (1.0 if sys.stderr.isatty() else 0.0)
    from teleop.telemetry import close_telemetry, open_telemetry, server_port
    from teleop.telemetry.channels import MASTER_CHANNELS

    telemetry = open_telemetry(MASTER_CHANNELS, foxglove=args.foxglove, record=args.record,
                               server_name="fracture-teleop master",
                               metadata={"session": {"node": "master", "rig_id": options.rig_id,
                                                     "device": args.device}})
    port = server_port(telemetry)
    if port is not None:
        print(f"master: Foxglove live view on ws://{args.foxglove.rsplit(':', 1)[0]}:{port}", file=sys.stderr,
              flush=True)
    try:
        device = _device(args, dm)
    except BaseException:
        close_telemetry(telemetry)
        raise
    renderer = None
    if chosen.joystick:
        from haptics.renderer import RendererConfig

        overrides: dict[str, Any] = {"mapping": dm.mapping}
        if dm.force_scale is not None:
            overrides["force_scale"] = dm.force_scale
        renderer = RendererConfig.for_device(device.capabilities(), **overrides)
    node = MasterNode(options, device, config, renderer, telemetry=telemetry, status_out=sys.stderr,
                      status_period_s=period if period > 0.0 else math.inf)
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
