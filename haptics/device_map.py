"""The master's device map: which joystick, which axis and buttons, how much force — a TOML file, no Python.

``master --map FILE.toml`` reads it; flags on the command line override it;
``haptics-probe --write-map FILE.toml`` writes one from the device it finds.
Example (``examples/device-map.toml``)::

    [device]
    backend = "sdl"          # a joystick backend of haptics.backends: "sdl" or "evdev"
    joystick = 0             # sdl: index, or a substring of the name
    # path = "/dev/input/event7"   # evdev: the device node
    max_force_n = 3.0        # the device's peak force, N

    [mapping]                # haptics.mapping.CommandMapping
    axis_index = 1
    axis_invert = true
    deadband = 0.05
    expo = 0.3
    max_force_cmd_n = 20.0
    deadman_button = 0
    acknowledge_button = 1
    reset_button = 2         # false: no reset button

    [renderer]
    force_scale = 0.1        # device N per slave N

Every key is optional; an unknown section or key, or a bad value, is one
line naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from haptics.backends import joystick_backends
from haptics.mapping import CommandMapping
from teleop.core.errors import ConfigError, UserError

#: the backends a device map may name: the registered joysticks (haptics.backends)
BACKENDS = joystick_backends()
_DEVICE_KEYS = {"backend": str, "joystick": (int, str), "path": str, "max_force_n": (int, float)}
_RENDERER_KEYS = {"force_scale": (int, float)}


@dataclass(frozen=True, slots=True)
class DeviceMap:
    """A parsed device map (None: not given, keep the default)."""

    backend: str | None = None
    joystick: int | str | None = None
    path: str | None = None
    max_force_n: float | None = None
    mapping: CommandMapping = field(default_factory=CommandMapping)
    force_scale: float | None = None

    def __post_init__(self) -> None:
        if self.backend is not None and self.backend not in BACKENDS:
            raise ConfigError(f"device.backend {self.backend!r}: expected one of {', '.join(BACKENDS)}")
        if self.max_force_n is not None and not 0.0 < self.max_force_n <= 100.0:
            raise ConfigError(f"device.max_force_n {self.max_force_n} N: expected 0 < N <= 100")
        if self.force_scale is not None and not 0.0 <= self.force_scale <= 10.0:
            raise ConfigError(f"renderer.force_scale {self.force_scale}: expected 0..10 (device N per slave N)")


def _section(data: dict[str, Any], name: str, source: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise UserError(f"{source}: [{name}] must be a table")
    return value


def _typed(section: str, values: dict[str, Any], allowed: dict[str, Any], source: str) -> dict[str, Any]:
    for key, value in values.items():
        if key not in allowed:
            raise UserError(f"{source}: unknown key {section}.{key} (known: {', '.join(sorted(allowed))})")
        if isinstance(value, bool) or not isinstance(value, allowed[key]):
            raise UserError(f"{source}: {section}.{key} = {value!r}: wrong type")
    return values


def parse_device_map(data: dict[str, Any], source: str = "device map") -> DeviceMap:
    """A :class:`DeviceMap` from the parsed TOML tables (raises UserError naming ``source`` and the key)."""
    unknown = set(data) - {"device", "mapping", "renderer"}
    if unknown:
        raise UserError(f"{source}: unknown section [{sorted(unknown)[0]}] (known: device, mapping, renderer)")
    device = _typed("device", _section(data, "device", source), _DEVICE_KEYS, source)
    renderer = _typed("renderer", _section(data, "renderer", source), _RENDERER_KEYS, source)
    mapping_values = _section(data, "mapping", source)
    fields = {f.name: f.type for f in dataclasses.fields(CommandMapping)}
    for key in mapping_values:
        if key not in fields:
            raise UserError(f"{source}: unknown key mapping.{key} (known: {', '.join(fields)})")
    optional = {f.name for f in dataclasses.fields(CommandMapping) if "None" in str(f.type)}
    mapping_values = {k: (None if v is False and k in optional else v) for k, v in mapping_values.items()}
    try:
        mapping = CommandMapping(**mapping_values)
        return DeviceMap(
            backend=device.get("backend"), joystick=device.get("joystick"), path=device.get("path"),
            max_force_n=float(device["max_force_n"]) if "max_force_n" in device else None,
            mapping=mapping,
            force_scale=float(renderer["force_scale"]) if "force_scale" in renderer else None,
        )
    except (ConfigError, TypeError) as exc:
        raise UserError(f"{source}: {exc}") from None


def load_device_map(path: str | Path) -> DeviceMap:
    """Read a device map file.

    Raises
    ------
    UserError
        Missing or unreadable file, not TOML, an unknown key, a bad value.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(f"--map {p}: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"--map {p}: not valid TOML: {exc}") from None
    return parse_device_map(data, f"--map {p}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def device_map_toml(dm: DeviceMap, comment: str = "") -> str:
    """The map as a TOML document that :func:`load_device_map` reads back to an equal :class:`DeviceMap`."""
    lines = ["# fracture-teleop master device map: fracture-teleop master --map THIS_FILE"]
    lines += [f"# {c}" for c in comment.splitlines() if c]
    lines += ["", "[device]"]
    for key in ("backend", "joystick", "path", "max_force_n"):
        value = getattr(dm, key)
        if value is not None:
            lines.append(f"{key} = {_toml_value(value)}")
    lines += ["", "[mapping]"]
    for f in dataclasses.fields(CommandMapping):
        value = getattr(dm.mapping, f.name)
        # TOML has no null: ``false`` stands for "none" (e.g. no reset button)
        lines.append(f"{f.name} = {_toml_value(value) if value is not None else 'false'}")
    if dm.force_scale is not None:
        lines += ["", "[renderer]", f"force_scale = {_toml_value(dm.force_scale)}"]
    return "\n".join(lines) + "\n"
