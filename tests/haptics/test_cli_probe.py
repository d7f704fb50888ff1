"""``fracture-teleop haptics-probe`` against an SDL virtual joystick."""

from __future__ import annotations

import json

import pytest

from teleop.cli import main
from tests.haptics.test_sdl import VirtualStick, stick  # noqa: F401  (fixture)


def test_lists_the_virtual_joystick(stick: VirtualStick, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: F811
    assert main(["haptics-probe", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    entry = next(j for j in listing["sdl"] if j["name"] == "fracture-teleop virtual stick")
    assert entry == {"index": stick.index, "name": "fracture-teleop virtual stick", "axes": 2, "buttons": 4,
                     "rumble": True, "force_feedback": False, "effects": []}  # fmt: skip
    assert main(["haptics-probe"]) == 0
    assert "'fracture-teleop virtual stick'  2 axes, 4 buttons, no force feedback, rumble" in capsys.readouterr().out


def test_watch_prints_axes_and_buttons(stick: VirtualStick, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: F811
    stick.set(axis=1, value=-32767, button=2, pressed=True)
    assert main(["haptics-probe", "--joystick", "virtual stick", "--watch", "0.05"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("'fracture-teleop virtual stick': 2 axes, 4 buttons; constant force no")
    assert out[1] == "axes 0:+0.00 1:-1.00  buttons pressed [2]"


def test_pulse_on_a_rumble_only_stick_plays_both_cues(stick: VirtualStick, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: F811
    assert main(["haptics-probe", "--joystick", str(stick.index), "--pulse", "--cue-seconds", "0.35"]) == 0
    out = capsys.readouterr().out
    assert "cannot display a constant force: direction test skipped" in out
    assert (0, 0xFFFF) in stick.rumble  # collision burst on the high-frequency motor
    assert (round(0.4 * 0xFFFF), 0) in stick.rumble  # HOLD pulse on the low-frequency motor
    assert stick.rumble[-1] == (0, 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--watch", "-1"], "--watch -1 s: must be >= 0 s"),
        (["--max-force", "nan", "--pulse"], "--max-force nan N: must be > 0 N"),
        (["--cue-seconds", "0", "--pulse"], "--cue-seconds 0 s: must be > 0 s"),
    ],
)
def test_bad_arguments_are_one_line_errors_naming_the_option(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["haptics-probe", *argv]) == 2
    assert capsys.readouterr().err.strip() == f"fracture-teleop haptics-probe: error: {message}"
