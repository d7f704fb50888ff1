"""``fracture-teleop haptics-probe``: find, inspect and calibrate the operator's device.

Without options it lists the joysticks SDL sees and the evdev devices with
force feedback, with what each can display. ``--watch S`` prints the chosen
device's axes and buttons for S seconds (find the reduction axis, its sign,
the deadman and acknowledge buttons). ``--pulse`` displays a +F then -F
test force (the stick must first go *forward*, else set ``invert_force``) and
plays the collision and HOLD cues once each.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from haptics.device import HapticDevice

HELP = "list force-feedback devices, watch their axes/buttons, test force direction and cues"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from haptics.backends import joystick_backends

    parser.add_argument("--device", choices=joystick_backends(), default="sdl", help="backend for --watch/--pulse")
    parser.add_argument("--joystick", default="0", help="SDL joystick index or name substring (default 0)")
    parser.add_argument("--path", default=None, help="evdev device path (default: first with force feedback)")
    parser.add_argument("--max-force", type=float, default=3.0, metavar="N", help="device peak force, N (default 3)")
    parser.add_argument("--watch", type=float, default=0.0, metavar="S", help="print axes and buttons for S seconds")
    parser.add_argument("--pulse", action="store_true", help="test force direction (+F then -F) and the cues")
    parser.add_argument("--cue-seconds", type=float, default=1.5, metavar="S", help="length of each test cue (1.5)")
    parser.add_argument("--json", action="store_true", help="print the device list as one JSON object")
    parser.add_argument("--write-map", metavar="FILE.toml", default=None,
                        help="write a device map for master --map from the first force-feedback device found "
                             "(axes, buttons, backend; edit it after --watch)")


def _sdl_list() -> list[dict[str, Any]]:
    from haptics.sdl_device import load_sdl

    sdl = load_sdl()
    flags = sdl.SDL_INIT_JOYSTICK | sdl.SDL_INIT_HAPTIC
    if sdl.SDL_InitSubSystem(flags) != 0:
        return []
    names = {
        "constant": "SDL_HAPTIC_CONSTANT", "sine": "SDL_HAPTIC_SINE", "triangle": "SDL_HAPTIC_TRIANGLE",
        "spring": "SDL_HAPTIC_SPRING", "damper": "SDL_HAPTIC_DAMPER", "gain": "SDL_HAPTIC_GAIN",
        "autocenter": "SDL_HAPTIC_AUTOCENTER",
    }  # fmt: skip
    found = []
    try:
        for i in range(sdl.SDL_NumJoysticks()):
            joy = sdl.SDL_JoystickOpen(i)
            if not joy:
                continue
            raw = sdl.SDL_JoystickName(joy)
            entry: dict[str, Any] = {
                "index": i,
                "name": raw.decode(errors="replace") if raw else f"joystick {i}",
                "axes": int(sdl.SDL_JoystickNumAxes(joy)),
                "buttons": int(sdl.SDL_JoystickNumButtons(joy)),
                "rumble": bool(sdl.SDL_JoystickHasRumble(joy)),
                "force_feedback": False,
                "effects": [],
            }
            if sdl.SDL_JoystickIsHaptic(joy) == 1:
                haptic = sdl.SDL_HapticOpenFromJoystick(joy)
                if haptic:
                    bits = int(sdl.SDL_HapticQuery(haptic))
                    entry["effects"] = [k for k, v in names.items() if bits & getattr(sdl, v)]
                    entry["force_feedback"] = "constant" in entry["effects"]
                    sdl.SDL_HapticClose(haptic)
            sdl.SDL_JoystickClose(joy)
            found.append(entry)
    finally:
        sdl.SDL_QuitSubSystem(flags)
    return found


def _ff_name(name: str | Sequence[str]) -> str:
    return name if isinstance(name, str) else name[0]  # ecodes gives a sequence of aliases for some codes


def _evdev_list() -> list[dict[str, Any]]:
    try:
        from evdev import InputDevice, ecodes, list_devices
    except ImportError:
        return []
    found = []
    for path in list_devices():
        try:
            dev = InputDevice(path)
        except OSError:
            continue
        try:
            ff_codes = dev.capabilities(absinfo=False).get(ecodes.EV_FF, [])
            if ff_codes:
                effects = sorted(_ff_name(ecodes.FF.get(c, str(c))) for c in ff_codes)
                found.append({"path": path, "name": dev.name, "effects": effects,
                              "force_feedback": ecodes.FF_CONSTANT in ff_codes})  # fmt: skip
        finally:
            dev.close()
    return found


def _open(args: argparse.Namespace) -> HapticDevice:
    from haptics.backends import DeviceOptions
    from haptics.open import open_device

    joystick: int | str = int(args.joystick) if args.joystick.isdigit() else args.joystick
    return open_device(args.device, config=DeviceOptions(joystick=joystick, path=args.path, max_force_n=args.max_force))


def _watch(dev: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        r = dev.read()
        shown = (tuple(round(a, 2) for a in r.axes), tuple(int(b) for b in r.buttons), r.connected)
        if shown != last:
            axes = " ".join(f"{i}:{a:+.2f}" for i, a in enumerate(shown[0]))
            pressed = [i for i, b in enumerate(shown[1]) if b]
            print(f"axes {axes}  buttons pressed {pressed}{'' if r.connected else '  (unplugged)'}", flush=True)
            last = shown
        time.sleep(0.02)


def _pulse(dev: Any, max_force_n: float, cue_s: float) -> None:
    from haptics.cues import CueConfig, CueKind, cue_effect

    caps = dev.capabilities()
    force = 0.5 * max_force_n
    if caps.has_constant_force:
        print(f"+{force:g} N for 0.5 s: the stick must move FORWARD (push direction); else set invert_force", flush=True)
        dev.command_force(force)
        time.sleep(0.5)
        print(f"-{force:g} N for 0.5 s: the stick must move BACK toward you", flush=True)
        dev.command_force(-force)
        time.sleep(0.5)
        dev.command_force(0.0)
    else:
        print(f"'{caps.name}' cannot display a constant force: direction test skipped", flush=True)
    cues = CueConfig()
    for kind, label in ((CueKind.COLLISION, "collision cue"), (CueKind.HOLD, "HOLD cue")):
        print(f"{label} for {cue_s:g} s", flush=True)
        start = time.monotonic()
        playing = None
        while (elapsed := time.monotonic() - start) < cue_s:
            effect = cue_effect(kind, elapsed, max_force_n, cues)
            if effect != playing:
                if effect is None:
                    dev.stop_effect()
                else:
                    dev.play_effect(effect)
                playing = effect
            time.sleep(0.005)
        dev.stop_effect()


def _write_map(path: str, listing: dict[str, Any], max_force_n: float) -> None:
    """A device map from the first force-feedback device (SDL first), else the defaults; never over a file."""
    from pathlib import Path

    from haptics.device_map import DeviceMap, device_map_toml
    from haptics.mapping import CommandMapping
    from teleop.core.errors import UserError

    sdl = [j for j in listing["sdl"] if j["force_feedback"]] or listing["sdl"]
    ev = [d for d in listing["evdev"] if d["force_feedback"]]
    if sdl:
        j = sdl[0]
        axis = 1 if j["axes"] >= 2 else 0
        buttons = j["buttons"]
        dm = DeviceMap(backend="sdl", joystick=j["index"], max_force_n=max_force_n,
                       mapping=CommandMapping(axis_index=axis, axis_invert=axis == 1,
                                              deadman_button=0, acknowledge_button=1))
        note = (f"found: SDL joystick {j['index']} '{j['name']}', {j['axes']} axes, {buttons} buttons, "
                f"effects {', '.join(j['effects']) or 'none'}\ncheck the axis and buttons with: "
                f"fracture-teleop haptics-probe --watch 10 --joystick {j['index']}")
    elif ev:
        d = ev[0]
        dm = DeviceMap(backend="evdev", path=d["path"], max_force_n=max_force_n)
        note = (f"found: evdev {d['path']} '{d['name']}', effects {', '.join(d['effects'])}\n"
                f"check the axis and buttons with: fracture-teleop haptics-probe --device evdev --path {d['path']} "
                "--watch 10")
    else:
        dm = DeviceMap(max_force_n=max_force_n)
        note = "no force-feedback device was found when this was written: the defaults"
    p = Path(path)
    try:
        with p.open("x", encoding="utf-8") as f:
            f.write(device_map_toml(dm, note))
    except FileExistsError:
        raise UserError(f"--write-map {p}: already exists (remove it or choose another name)") from None
    except OSError as exc:
        raise UserError(f"--write-map {p}: {exc.strerror or exc}") from None
    print(f"wrote {p} ({note.splitlines()[0]})")


def _print_list(listing: dict[str, Any]) -> None:
    for backend, why in listing.get("unavailable", {}).items():
        print(f"{backend}: not available: {why}")
    if not listing["sdl"] and not listing["evdev"]:
        print("no joystick found (SDL) and no force-feedback device readable through evdev")
    for j in listing["sdl"]:
        ff = "force feedback: " + ", ".join(j["effects"]) if j["force_feedback"] else "no force feedback"
        print(f"sdl   {j['index']}: '{j['name']}'  {j['axes']} axes, {j['buttons']} buttons, {ff}"
              f"{', rumble' if j['rumble'] else ''}")  # fmt: skip
    for d in listing["evdev"]:
        print(f"evdev {d['path']}: '{d['name']}'  effects: {', '.join(d['effects'])}")


def run(args: argparse.Namespace) -> int:
    from teleop.core.errors import UserError

    import math

    for option, value, unit, zero_ok in (
        ("--watch", args.watch, "s", True),
        ("--max-force", args.max_force, "N", False),
        ("--cue-seconds", args.cue_seconds, "s", False),
    ):
        if not (math.isfinite(value) and (value >= 0.0 if zero_ok else value > 0.0)):
            raise UserError(f"{option} {value:g} {unit}: must be {'>= 0' if zero_ok else '> 0'} {unit}")
    if not args.watch and not args.pulse:
        listing: dict[str, Any] = {"sdl": [], "evdev": [], "unavailable": {}}
        try:
            listing["sdl"] = _sdl_list()
        except UserError as exc:  # no pysdl2 or no SDL library: the evdev devices are still worth listing
            listing["unavailable"]["sdl"] = str(exc)
        try:
            import evdev  # noqa: F401
        except ImportError as exc:
            listing["unavailable"]["evdev"] = f"{exc}; install the extra: pip install 'fracture-teleop[evdev]'"
        else:
            listing["evdev"] = _evdev_list()
        if args.write_map:
            _write_map(args.write_map, listing, args.max_force)
        if args.json:
            print(json.dumps(listing))
        else:
            _print_list(listing)
        return 0
    dev = _open(args)
    try:
        caps = dev.capabilities()
        print(f"'{caps.name}': {caps.n_axes} axes, {caps.n_buttons} buttons; constant force "
              f"{'yes' if caps.has_constant_force else 'no'}, periodic {'yes' if caps.has_periodic else 'no'}, "
              f"rumble {'yes' if caps.has_rumble else 'no'}", flush=True)  # fmt: skip
        if args.watch:
            _watch(dev, args.watch)
        if args.pulse:
            _pulse(dev, args.max_force, args.cue_seconds)
    finally:
        dev.close()
    return 0
