"""The device-backend registry is complete: every backend opens or says why not, and every place
that names backends (CLI choices, device maps, docs) names exactly the registered ones."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from haptics.backends import BACKENDS, DeviceOptions, backend, joystick_backends
from haptics.device_map import DeviceMap
from haptics.open import open_device
from teleop.cli import COMMANDS, build_parser
from teleop.core.errors import ConfigError, UserError

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", list(BACKENDS))
def test_every_backend_opens_or_reports_in_one_line_why_not(name: str) -> None:
    b = BACKENDS[name]
    assert b.name == name and b.description and "\n" not in b.description
    assert set(b.options) <= {f for f in DeviceOptions.__slots__}  # type: ignore[attr-defined]
    reason = b.unavailable()
    if reason is not None:
        assert reason.strip() and "\n" not in reason, reason
        return
    # no joystick is plugged in here: a physical backend must say so in one line, never hang or trace back
    try:
        device = open_device(name, config=DeviceOptions(wait_s=0.0))
    except UserError as exc:
        assert b.joystick, f"{name}: {exc}"
        assert str(exc).strip() and "\n" not in str(exc)
        return
    try:
        caps = device.capabilities()
        assert caps.n_axes >= 1 and caps.max_force_n > 0.0
        reading = device.read()
        assert len(reading.axes) == caps.n_axes
        device.command_force(0.0)
    finally:
        device.close()


@pytest.mark.parametrize("name", list(BACKENDS))
def test_each_backend_builds_its_own_typed_config_and_refuses_another(name: str) -> None:
    b = BACKENDS[name]
    config = b.configure(DeviceOptions(max_force_n=2.5, joystick=1, path="/dev/input/event9", profile="tremor"))
    assert isinstance(config, b.config_class())
    fields = set(type(config).__dataclass_fields__)
    for option, value in (("max_force_n", 2.5), ("joystick", 1), ("path", "/dev/input/event9"),
                          ("profile", "tremor")):
        if option in b.options and option in fields:
            assert getattr(config, option) == value, option
    other = next(o for o in BACKENDS.values() if o.config_class() is not b.config_class())
    with pytest.raises(TypeError, match=name):
        b.open(other.configure(DeviceOptions()))


def _choices(command: str) -> tuple[str, ...]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    action = next(a for a in sub.choices[command]._actions if "--device" in a.option_strings)
    assert action.choices is not None
    return tuple(action.choices)


@pytest.mark.parametrize("command", ["master", "demo", "train"])
def test_device_choices_of_the_cli_are_the_registry(command: str) -> None:
    assert command in COMMANDS
    assert _choices(command) == tuple(BACKENDS)


def test_probe_and_device_maps_take_exactly_the_joysticks() -> None:
    joysticks = joystick_backends()
    assert joysticks and set(joysticks) < set(BACKENDS)
    assert _choices("haptics-probe") == joysticks
    for name in joysticks:
        assert DeviceMap(backend=name).backend == name
    for name in set(BACKENDS) - set(joysticks):
        with pytest.raises(ConfigError, match="device.backend"):
            DeviceMap(backend=name)


def test_docs_have_one_row_per_backend() -> None:
    text = (ROOT / "docs" / "haptics.md").read_text(encoding="utf-8")
    table = text[text.index("| backend | module | config | notes |"):]
    rows = [line for line in table.splitlines()[2:] if line.startswith("|")]
    table_rows = []
    for line in rows:
        if not line.startswith("| `"):
            break
        table_rows.append(re.match(r"\| `([a-z0-9_-]+)`", line).group(1))  # type: ignore[union-attr]
    assert table_rows == list(BACKENDS)


def test_an_unknown_backend_is_one_line_naming_the_known_ones() -> None:
    with pytest.raises(UserError, match="unknown device 'phantom': choose one of sdl, evdev, virtual"):
        backend("phantom")
