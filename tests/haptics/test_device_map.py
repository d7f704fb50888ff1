"""The master's device map: TOML file, flags over it, haptics-probe --write-map, one-line errors."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from haptics.backends import joystick_backends
from haptics.device_map import DeviceMap, device_map_toml, load_device_map, parse_device_map
from haptics.mapping import CommandMapping
from teleop.cli import main
from teleop.core.errors import UserError


@settings(max_examples=150, deadline=None)
@given(
    backend=st.sampled_from([None, *joystick_backends()]),
    joystick=st.none() | st.integers(0, 16) | st.text("abcXYZ -_", min_size=1, max_size=12),
    path=st.none() | st.just("/dev/input/event7"),
    max_force=st.none() | st.floats(0.1, 100.0),
    axis=st.integers(0, 8), invert=st.booleans(), deadband=st.floats(0.0, 0.49), expo=st.floats(0.0, 1.0),
    buttons=st.lists(st.integers(0, 31), min_size=3, max_size=3, unique=True), no_reset=st.booleans(),
    scale=st.none() | st.floats(0.0, 10.0),
)
def test_a_written_map_reads_back_equal(backend, joystick, path, max_force, axis, invert, deadband, expo, buttons,
                                        no_reset, scale) -> None:
    dm = DeviceMap(backend=backend, joystick=joystick, path=path, max_force_n=max_force,
                   mapping=CommandMapping(axis_index=axis, axis_invert=invert, deadband=deadband, expo=expo,
                                          deadman_button=buttons[0], acknowledge_button=buttons[1],
                                          reset_button=None if no_reset else buttons[2]),
                   force_scale=scale)
    import tomllib

    assert parse_device_map(tomllib.loads(device_map_toml(dm, "a comment\nof two lines"))) == dm


@pytest.mark.parametrize(("text", "needle"), [
    ("[mapping]\naxis_index = -1\n", "axis_index"),
    ("[mapping]\nbogus = 1\n", "unknown key mapping.bogus"),
    ("[devices]\n", "unknown section [devices]"),
    ("[device]\nbackend = \"hid\"\n", "device.backend"),
    ("[device]\njoystick = true\n", "device.joystick"),
    ("[mapping]\ndeadman_button = 2\nacknowledge_button = 2\n", "must differ"),
    ("[renderer]\nforce_scale = 99.0\n", "force_scale"),
    ("not toml = = \n", "not valid TOML"),
])
def test_a_bad_map_is_one_line_naming_the_file_and_key(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(UserError) as exc:
        load_device_map(p)
    assert str(p) in str(exc.value) and needle in str(exc.value) and "\n" not in str(exc.value)


def _args(**kw: object) -> argparse.Namespace:
    base = dict(map=None, joystick=None, evdev_path=None, axis=None, invert_axis=None, deadman_button=None,
                ack_button=None, reset_button=None, force_scale=None)
    base.update(kw)
    return argparse.Namespace(**base)


def test_flags_override_the_file(tmp_path: Path) -> None:
    from teleop.cli_master import device_map

    p = tmp_path / "m.toml"
    p.write_text("[device]\nbackend = \"evdev\"\npath = \"/dev/input/event3\"\n[mapping]\naxis_index = 2\n"
                 "deadman_button = 4\nacknowledge_button = 5\n[renderer]\nforce_scale = 0.2\n")
    dm = device_map(_args(map=p, axis=0, invert_axis=False, ack_button=6, joystick="7"))
    assert (dm.backend, dm.path, dm.joystick, dm.force_scale) == ("evdev", "/dev/input/event3", 7, 0.2)
    assert (dm.mapping.axis_index, dm.mapping.axis_invert, dm.mapping.deadman_button,
            dm.mapping.acknowledge_button) == (0, False, 4, 6)
    with pytest.raises(UserError, match="--ack-button"):
        device_map(_args(map=p, ack_button=4))  # the same as the deadman


def test_reset_button_flag_sets_clears_and_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.cli_master import NO_BUTTON, device_map

    p = tmp_path / "m.toml"
    p.write_text("[mapping]\nreset_button = 5\n")
    assert device_map(_args(map=p)).mapping.reset_button == 5
    assert device_map(_args(map=p, reset_button=7)).mapping.reset_button == 7
    assert device_map(_args(map=p, reset_button=NO_BUTTON)).mapping.reset_button is None  # --reset-button none
    with pytest.raises(UserError, match="--reset-button"):
        device_map(_args(reset_button=0))  # the deadman's button
    # through the command line: parsed, refused in one line, and a joystick's setting only
    assert main(["master", "--device", "virtual", "--reset-button", "3", "--connect", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--reset-button" in err and "virtual" in err
    with pytest.raises(SystemExit) as bad:
        main(["master", "--reset-button", "x"])
    assert bad.value.code == 2 and "none" in capsys.readouterr().err


def test_reset_button_reaches_the_mapping_that_reads_the_device() -> None:
    from haptics.device import DeviceInput
    from haptics.mapping import map_reset
    from teleop.cli_master import device_map

    mapping = device_map(_args(reset_button=4)).mapping
    pressed = DeviceInput(t_s=0.0, axes=(0.0, 0.0), buttons=(False, False, False, False, True))
    assert map_reset(pressed, mapping) and not map_reset(pressed, CommandMapping())


def test_master_refuses_joystick_settings_for_the_virtual_operator(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["master", "--device", "virtual", "--axis", "0", "--connect", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--axis" in err and "virtual" in err


def test_probe_writes_a_map_the_master_reads(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dev.toml"
    assert main(["haptics-probe", "--write-map", str(out)]) == 0  # whatever this host has (maybe nothing)
    dm = load_device_map(out)
    assert dm.mapping.deadman_button != dm.mapping.acknowledge_button
    assert "wrote" in capsys.readouterr().out
    assert main(["haptics-probe", "--write-map", str(out)]) == 2  # never over a file
    assert "already exists" in capsys.readouterr().err


def test_probe_lists_evdev_even_without_sdl(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import haptics.cli_probe as probe

    def no_sdl() -> list:
        raise UserError("the SDL device needs pysdl2 (No module named 'sdl2'); install the extra")

    monkeypatch.setattr(probe, "_sdl_list", no_sdl)
    assert main(["haptics-probe"]) == 0
    out = capsys.readouterr().out
    assert "sdl: not available" in out and "pysdl2" in out
