"""Renderer output -> device calls, down to the structs a real backend would send."""

from __future__ import annotations

import math

import pytest
from evdev import ecodes

from haptics.cues import CueKind
from haptics.device import DeviceCapabilities, DeviceInput, PeriodicEffect
from haptics.evdev_device import EvdevConfig, EvdevDevice
from haptics.master import MasterHaptics
from haptics.output import AppliedEffects, DeviceWriter, render_to_device
from haptics.mapping import CommandMapping
from haptics.renderer import Renderer, RendererConfig
from teleop.core.errors import UserError
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState
from tests.haptics.test_evdev import FakeInputDevice


class Recorder:
    """A device that records the calls it receives."""

    def __init__(self, buttons: tuple[bool, ...] = (True, False), axes: tuple[float, ...] = (0.0, 0.0)) -> None:
        self.calls: list[tuple] = []
        self.buttons, self.axes = buttons, axes

    def read(self) -> DeviceInput:
        return DeviceInput(0.0, self.axes, self.buttons)

    def command_force(self, force_n: float) -> None:
        self.calls.append(("force", force_n))

    def play_effect(self, effect: PeriodicEffect) -> None:
        self.calls.append(("play", effect))

    def stop_effect(self) -> None:
        self.calls.append(("stop",))

    def capabilities(self) -> DeviceCapabilities:
        return DeviceCapabilities("rec", 3.0, 1000.0, True, True, False, 2, 2)

    def close(self) -> None:
        self.calls.append(("close",))


def test_effect_commands_only_on_change() -> None:
    dev = Recorder()
    r = Renderer(RendererConfig())
    applied = AppliedEffects()
    kinds = []
    for i in range(500):  # 0.5 s clamped: burst (0.3 s), then hold level
        fb = Feedback(i * 0.001, i, -4.0, 0.0, 0.0, 0.0, SafetyState.COLLISION_CLAMPED) if i % 10 == 0 else None
        out = r.step(dev.read(), i * 0.001, feedback=fb)
        applied = render_to_device(dev, out, applied)
        kinds.append(out.cue)
    plays = [c for c in dev.calls if c[0] == "play"]
    forces = [c for c in dev.calls if c[0] == "force"]
    assert len(forces) == 500  # the force goes every step
    assert [p[1].magnitude_n for p in plays] == [3.0, 1.5]  # burst, then one update to the hold level
    assert set(kinds) == {CueKind.COLLISION}
    out = r.step(dev.read(), 0.5, feedback=Feedback(0.5, 1, -4.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
    render_to_device(dev, out, applied)
    assert dev.calls[-1] == ("stop",)


def test_device_writer_release() -> None:
    dev = Recorder()
    w = DeviceWriter(dev)
    w.release()
    assert dev.calls == [("force", 0.0)]  # nothing playing: no stop
    out = Renderer().step(dev.read(), 0.0, collision=CollisionEvent(0.0, 0, 2.0, -3.0, 0.0))
    w.write(out)
    dev.calls.clear()
    w.release()
    assert dev.calls == [("force", 0.0), ("stop",)]


def test_collision_cue_reaches_evdev_structs_in_the_event_step() -> None:
    fake = FakeInputDevice()
    dev = EvdevDevice(EvdevConfig(max_force_n=3.0), device=fake)
    fake.pending = []
    master = MasterHaptics(dev)
    fake.calls.clear()
    for i in range(10):
        master.step(i * 0.001, feedback=Feedback(i * 0.001, i, -10.0, 0.0, 0.0, 1.0, SafetyState.FOLLOWING))
    # deadman not pressed on the fake stick: no force at all, no upload
    assert all(c[0] != "upload" for c in fake.calls)
    out = master.step(0.01, collision=CollisionEvent(0.01, 0, 2.4, -10.0, 0.0))
    assert out.cue == CueKind.COLLISION
    upload, play = fake.calls[-2:]
    assert upload[1]["type"] == ecodes.FF_PERIODIC and upload[1]["period"] == 10
    assert upload[1]["magnitude"] == 0x7FFF and upload[1]["waveform"] == ecodes.FF_SINE
    assert play == ("write", ecodes.EV_FF, upload[1]["id"], 1)
    master.close()
    assert fake.calls[-1] == ("close",)


def test_master_haptics_renders_force_with_deadman_and_closes() -> None:
    dev = Recorder(buttons=(True, False), axes=(0.0, -0.5))
    master = MasterHaptics(dev)
    assert master.renderer.config.device_max_force_n == 3.0
    out = None
    for i in range(1000):
        out = master.step(i * 0.001, feedback=Feedback(i * 0.001, i, -10.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
    assert out is not None and out.command.deadman and out.command.force_cmd_n > 0.0
    assert out.force_n == pytest.approx(-1.0, abs=0.01)
    master.close()
    assert dev.calls[-2:] == [("force", 0.0), ("close",)]
    assert math.isfinite(out.energy_j)


def test_master_haptics_refuses_a_mapping_the_device_cannot_satisfy() -> None:
    with pytest.raises(UserError, match=r"device 'rec' has 2 axis/axes; the mapping's axis_index=2 needs 3"):
        MasterHaptics(Recorder(), RendererConfig(mapping=CommandMapping(axis_index=2)))
    with pytest.raises(UserError, match=r"has 2 button\(s\); deadman_button=0 and acknowledge_button=5 need 6"):
        MasterHaptics(Recorder(), RendererConfig(mapping=CommandMapping(acknowledge_button=5)))
