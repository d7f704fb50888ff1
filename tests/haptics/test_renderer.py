"""The renderer: force scaling, saturation, smoothing, fades, cues, wall, stale link."""

from __future__ import annotations

import math

import numpy as np
import pytest

from haptics.cues import CueConfig, CueKind
from haptics.device import DeviceCapabilities, DeviceInput
from haptics.mapping import CommandMapping
from haptics.renderer import Renderer, RendererConfig, RenderOutput
from teleop.core.errors import ConfigError
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus

CFG = RendererConfig(device_max_force_n=3.0, force_scale=0.1)
DT = 0.001


def stick(push: float = 0.0, deadman: bool = True, ack: bool = False) -> DeviceInput:
    # default mapping: axis 1, inverted (forward on a joystick reads negative)
    return DeviceInput(0.0, (0.0, -push), (deadman, ack))


def fb(t: float, force_n: float, state: SafetyState = SafetyState.FOLLOWING) -> Feedback:
    return Feedback(t, int(t * 1000), force_n, 0.0, 0.0, 0.0, state)


def run(
    r: Renderer,
    t0: float,
    t1: float,
    force_n: float | None = 0.0,
    state: SafetyState = SafetyState.FOLLOWING,
    push: float = 0.0,
    deadman: bool = True,
    fb_period_s: float = 0.01,
) -> list[RenderOutput]:
    outs = []
    n0, n1 = round(t0 / DT), round(t1 / DT)
    every = round(fb_period_s / DT)
    for i in range(n0, n1):
        t = i * DT
        f = fb(t, force_n, state) if force_n is not None and i % every == 0 else None
        outs.append(r.step(stick(push, deadman), t, feedback=f))
    return outs


def test_force_is_scaled_signed_and_saturated() -> None:
    r = Renderer(CFG)
    out = run(r, 0.0, 1.2, force_n=-10.0)
    assert out[-1].force_n == pytest.approx(-1.0, abs=1e-3)  # bone contact pushes the stick back
    out = run(r, 1.2, 1.5, force_n=+8.0)
    assert out[-1].force_n == pytest.approx(0.8, abs=1e-3)  # tissue tension pulls it forward
    out = run(r, 1.5, 1.8, force_n=-100.0)
    assert out[-1].force_n == pytest.approx(-3.0)  # saturated at the device's max force
    assert all(abs(o.force_n) <= 3.0 for o in out)


def test_bias_is_removed_before_scaling() -> None:
    r = Renderer(RendererConfig(force_scale=0.1, feedback_bias_n=1.6))
    assert run(r, 0.0, 1.2, force_n=1.6)[-1].force_n == pytest.approx(0.0, abs=1e-9)


def test_smoothing_between_100hz_updates_has_no_steps() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=0.0)
    out = run(r, 1.0, 1.2, force_n=-20.0)  # a 2 N step on the device, feedback every 10 ms
    f = np.array([o.force_n for o in out])
    assert np.all(np.diff(f) <= 1e-12)  # monotonic: no overshoot, no ripple
    assert np.max(np.abs(np.diff(f))) < 0.1 * 2.0  # no step larger than 10 % per ms
    t95 = np.argmax(f <= -0.95 * 2.0) * DT
    assert 0.02 < t95 < 0.05  # two 8 ms stages: ~38 ms to 95 %


def test_fade_in_on_enable_and_fast_fade_out_on_release() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-20.0, deadman=False)
    assert r.state.enable_gain == 0.0
    out = run(r, 1.0, 1.6, force_n=-20.0)
    f = np.array([o.force_n for o in out])
    assert abs(f[0]) < 0.01 and np.all(np.diff(f) <= 1e-12)
    assert f[250] == pytest.approx(-1.0, abs=0.05)  # half-way through the 0.5 s fade-in
    assert f[-1] == pytest.approx(-2.0, abs=1e-3)
    out = run(r, 1.6, 1.7, force_n=-20.0, deadman=False)
    assert out[50].force_n == pytest.approx(0.0, abs=1e-9)  # gone within fade_out_s = 50 ms
    assert all(not o.command.deadman and o.command.force_cmd_n == 0.0 for o in out)


def test_command_sequence_and_time() -> None:
    r = Renderer(CFG)
    out = run(r, 0.0, 0.005, push=1.0)
    assert [o.command.seq for o in out] == [0, 1, 2, 3, 4]
    assert out[-1].command.t_s == pytest.approx(0.004)
    assert out[-1].command.force_cmd_n == pytest.approx(CFG.mapping.max_force_cmd_n)


def test_stale_feedback_fades_force_and_plays_link_lost_cue() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-20.0)
    out = run(r, 1.0, 2.2, force_n=None)  # the slave goes silent after t = 0.99 s
    lost = next(i for i, o in enumerate(out) if not o.link_ok)
    assert 1.0 + lost * DT - 0.99 == pytest.approx(CFG.feedback_timeout_s, abs=0.002)
    assert all(o.cue == CueKind.LINK_LOST for o in out[lost:])
    assert out[lost + 200].force_n == pytest.approx(0.0, abs=1e-9)  # faded within stale_fade_s
    on = [o.effect is not None for o in out[lost:lost + 1000]]
    freqs = {o.effect.frequency_hz for o in out[lost:] if o.effect is not None}
    assert freqs == {CFG.cues.alert_frequency_hz}
    assert sum(on) == pytest.approx(0.2 * len(on), abs=5)  # double pulse: 2 x 0.1 s per second
    # the link comes back: force fades in again, the cue stops
    back = run(r, 1.6, 2.5, force_n=-20.0)
    assert back[-1].link_ok and back[-1].cue == CueKind.NONE and back[-1].effect is None
    assert back[-1].force_n == pytest.approx(-2.0, abs=1e-3)


def test_no_link_cue_before_first_feedback_unless_enabled() -> None:
    r = Renderer(CFG)
    assert run(r, 0.0, 0.3, force_n=None, deadman=False)[-1].cue == CueKind.NONE
    assert run(r, 0.3, 0.31, force_n=None, deadman=True)[-1].cue == CueKind.LINK_LOST


def test_no_link_cue_while_the_first_feedback_may_still_be_on_its_way() -> None:
    r = Renderer(CFG)
    early = run(r, 0.0, 0.099, force_n=None, deadman=True)
    assert {o.cue for o in early} == {CueKind.NONE}
    assert run(r, 0.099, 0.101, force_n=None, deadman=True)[-1].cue == CueKind.LINK_LOST


def test_collision_event_starts_cue_in_the_same_step() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0, push=0.5)
    ev = CollisionEvent(1.0, 0, 2.3, -5.0, 0.01)
    out = r.step(stick(0.5), 1.0, collision=ev)
    assert out.cue == CueKind.COLLISION
    assert out.effect is not None and out.effect.frequency_hz == 100.0
    assert out.effect.magnitude_n == pytest.approx(3.0)  # burst at the device's full force
    assert out.wall_force_n == 0.0  # the wall appears where the stick is: no kick...
    pushed = r.step(stick(0.6), 1.001)
    assert pushed.wall_force_n == pytest.approx(-1500.0 * 0.1 * 0.03)  # ...and resists any further push


def test_collision_cue_held_while_clamped_with_wall_then_released() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0, push=0.5)
    r.step(stick(0.5), 1.0, collision=CollisionEvent(1.0, 0, 2.3, -5.0, 0.01))
    out = run(r, 1.001, 4.0, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.5)
    assert all(o.cue == CueKind.COLLISION and o.effect is not None for o in out)
    assert out[100].effect.magnitude_n == pytest.approx(3.0)  # still the burst
    assert out[-1].effect.magnitude_n == pytest.approx(1.5)  # the steady hold level
    # pushing on into the wall (at 0.5): 1500 N/m x 0.2 x 30 mm = 9 N, saturated at 3 N
    deeper = run(r, 4.0, 4.1, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.7)
    assert deeper[-1].wall_force_n == pytest.approx(-1500.0 * 0.2 * 0.03)
    assert deeper[-1].force_n == pytest.approx(-3.0)
    # backing off ratchets the wall back: pushing again to 0.5 meets it at 0.3
    run(r, 4.1, 4.2, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.3)
    again = run(r, 4.2, 4.21, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.5)
    assert again[-1].wall_force_n == pytest.approx(-1500.0 * 0.2 * 0.03)
    # in the deadband: no wall force, the wall stops at the deadband edge, the cue continues
    neutral = run(r, 4.21, 4.3, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.0)
    assert neutral[-1].wall_force_n == 0.0 and neutral[-1].cue == CueKind.COLLISION
    assert r.state.wall_edge_m == pytest.approx(CFG.mapping.deadband * CFG.mapping.stick_half_travel_m)
    nudge = r.step(stick(0.1), 4.3)
    assert nudge.wall_force_n == pytest.approx(-1500.0 * 0.05 * 0.03)
    released = run(r, 4.301, 4.4, force_n=-5.0, state=SafetyState.FOLLOWING)
    assert released[-1].cue == CueKind.NONE and released[-1].effect is None


def test_collision_event_without_clamp_expires_after_grace() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0)
    r.step(stick(), 1.0, collision=CollisionEvent(1.0, 0, 2.3, -5.0, 0.01))
    out = run(r, 1.001, 2.0, force_n=-5.0)
    cue = [o.cue == CueKind.COLLISION for o in out]
    assert sum(cue) == pytest.approx(500, abs=2)  # collision_event_grace_s


def test_clamp_state_alone_triggers_the_cue() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0)
    out = run(r, 1.0, 1.02, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED)
    assert out[0].cue == CueKind.COLLISION and out[0].effect.magnitude_n == pytest.approx(3.0)


def signature(outs: list[RenderOutput]) -> tuple[set[float], float, int]:
    """(frequencies, on-fraction, pulses) of the vibration over a run."""
    on = np.array([o.effect is not None for o in outs])
    freqs = {o.effect.frequency_hz for o in outs if o.effect is not None}
    pulses = int(np.sum(np.diff(on.astype(int)) == 1) + on[0])
    return freqs, float(on.mean()), pulses


def test_hold_fault_collision_cues_are_distinct() -> None:
    sigs = {}
    for state in (SafetyState.HOLD, SafetyState.FAULT, SafetyState.COLLISION_CLAMPED):
        r = Renderer(CFG)
        run(r, 0.0, 1.0, force_n=-1.0)
        sigs[state] = signature(run(r, 1.0, 3.0, force_n=-1.0, state=state))
    hold, fault, coll = sigs[SafetyState.HOLD], sigs[SafetyState.FAULT], sigs[SafetyState.COLLISION_CLAMPED]
    assert hold[0] == fault[0] == {50.0} and coll[0] == {100.0}
    assert coll[1] == 1.0 and coll[2] == 1  # one continuous vibration
    assert hold[2] == 2 and hold[1] == pytest.approx(0.15, abs=0.01)  # one short pulse per second
    assert fault[2] == 8 and fault[1] == pytest.approx(0.4, abs=0.01)  # four per second


def test_priorities_link_lost_over_fault_over_collision_over_hold() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-1.0, state=SafetyState.HOLD)
    out = r.step(stick(), 1.0, collision=CollisionEvent(1.0, 0, 2.0, -1.0, 0.0))
    assert out.cue == CueKind.COLLISION
    out = r.step(stick(), 1.001, status=SafetyStatus(1.001, 1, SafetyState.FAULT, ("drive",)))
    assert out.cue == CueKind.FAULT
    out = run(r, 1.002, 1.3, force_n=None)
    assert out[-1].cue == CueKind.LINK_LOST


def test_status_and_feedback_ordered_by_slave_time() -> None:
    r = Renderer(CFG)
    r.step(stick(), 0.0, feedback=fb(0.0, 0.0))
    out = r.step(stick(), 0.001, feedback=fb(0.5, 0.0, SafetyState.FOLLOWING),
                 status=SafetyStatus(0.4, 0, SafetyState.HOLD))  # fmt: skip
    assert out.slave_state == SafetyState.FOLLOWING  # the older status does not win


def rendered_amplitude(freq_hz: float, amplitude_n: float) -> float:
    """Peak device force for a slave-force sinusoid fed at 1 kHz (steady state)."""
    r = Renderer(RendererConfig(force_scale=0.1, device_max_force_n=30.0))
    out = []
    for i in range(3000):
        t = i * DT
        out.append(r.step(stick(), t, feedback=fb(t, amplitude_n * math.sin(2 * math.pi * freq_hz * t))).force_n)
    return float(np.max(np.abs(out[2000:])))


def test_a_full_range_slave_force_at_cue_frequencies_stays_far_below_the_cues() -> None:
    """Even a +-35 N (the Nano-17's range) slave force at a cue frequency cannot imitate a cue."""
    cues, max_f = CFG.cues, CFG.device_max_force_n
    weakest_alert = min(cues.hold_level, cues.fault_level, cues.link_lost_level) * max_f
    at_alert = rendered_amplitude(cues.alert_frequency_hz, 35.0)
    at_collision = rendered_amplitude(cues.collision_frequency_hz, 35.0)
    assert at_alert < 0.5 * weakest_alert
    assert at_collision < 0.1 * cues.collision_hold_level * max_f
    assert rendered_amplitude(2.0, 35.0) == pytest.approx(3.5, rel=0.02)  # the force band passes


def test_force_channel_has_almost_no_energy_in_the_collision_band() -> None:
    """Worst case feedback: random 100 Hz steps over the full range."""
    rng = np.random.default_rng(1)
    r = Renderer(RendererConfig(force_scale=0.1, device_max_force_n=30.0))
    forces = []
    values = rng.uniform(-35.0, 35.0, 500)
    for i in range(5000):
        f = fb(i * DT, float(values[i // 10])) if i % 10 == 0 else None
        forces.append(r.step(stick(), i * DT, feedback=f).force_n)
    x = np.array(forces[1000:]) - np.mean(forces[1000:])
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    freq = np.fft.rfftfreq(x.size, DT)
    total = float(spec.sum())
    assert float(spec[freq < 20.0].sum()) > 0.8 * total
    assert float(spec[(freq >= 90.0) & (freq < 110.0)].sum()) < 0.002 * total


def test_cue_below_force_band_is_refused() -> None:
    with pytest.raises(ConfigError, match="cue frequencies"):
        RendererConfig(smoothing_tau_s=0.002)  # force band 80 Hz: cues would sit inside it
    with pytest.raises(ConfigError, match="factor 1.5"):
        CueConfig(collision_frequency_hz=45.0)


def test_config_for_device_takes_max_force() -> None:
    caps = DeviceCapabilities("x", 8.5, 500.0, True, True, False, 2, 4)
    cfg = RendererConfig.for_device(caps, force_scale=0.2)
    assert (cfg.device_max_force_n, cfg.force_scale) == (8.5, 0.2)


@pytest.mark.parametrize(
    ("field", "value"),
    [("device_max_force_n", 0.0), ("force_scale", -1.0), ("smoothing_tau_s", 0.0), ("fade_in_s", 0.0),
     ("feedback_timeout_s", 0.0)],
)  # fmt: skip
def test_bad_config_names_field(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        RendererConfig(**{field: value})


def test_nan_feedback_is_ignored() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-10.0)
    out = r.step(stick(), 1.0, feedback=fb(1.0, math.nan))
    assert out.force_n == pytest.approx(-1.0, abs=1e-3)


def test_repeated_feedback_object_does_not_keep_the_link_alive() -> None:
    r = Renderer(CFG)
    same = fb(0.0, -10.0)
    outs = [r.step(stick(), i * DT, feedback=same) for i in range(300)]  # a node re-passing the latest message
    lost = next(i for i, o in enumerate(outs) if not o.link_ok)
    assert lost == pytest.approx(100, abs=2)
    assert outs[-1].cue == CueKind.LINK_LOST


def test_repeated_collision_event_does_not_restart_the_cue() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0)
    ev = CollisionEvent(1.0, 7, 2.3, -5.0, 0.01)
    for i in range(700):  # the same event handed in every step: one grace period, then silence
        out = r.step(stick(), 1.0 + i * DT, feedback=fb(1.0 + i * DT, -5.0) if i % 10 == 0 else None, collision=ev)
    assert out.cue == CueKind.NONE
    fresh = r.step(stick(), 1.7, collision=CollisionEvent(1.7, 8, 2.3, -5.0, 0.01))
    assert fresh.cue == CueKind.COLLISION


def test_wall_stays_put_through_a_deadman_release() -> None:
    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-5.0, push=0.3)
    r.step(stick(0.3), 1.0, collision=CollisionEvent(1.0, 0, 2.3, -5.0, 0.01))
    run(r, 1.001, 1.1, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.3)
    released = run(r, 1.1, 1.2, force_n=-5.0, state=SafetyState.COLLISION_CLAMPED, push=0.6, deadman=False)
    assert released[-1].wall_force_n == 0.0 and released[-1].force_n == 0.0  # nobody holds it: no force
    again = r.step(stick(0.6), 1.2, feedback=fb(1.2, -5.0, SafetyState.COLLISION_CLAMPED))
    assert again.wall_force_n == pytest.approx(-1500.0 * 0.3 * 0.03)  # still at 0.3, not at 0.6


def test_hold_waiting_for_a_fresh_press_has_its_own_cue() -> None:
    # issue 10 item 2: the master shows that a release-and-press is needed (the cause has cleared)
    from teleop.protocol.messages import Awaiting

    r = Renderer(CFG)
    run(r, 0.0, 1.0, force_n=-1.0)
    waiting = SafetyStatus(1.0, 1, SafetyState.HOLD, (), "", "HEARTBEAT_LOST",
                           "release and press the deadman to resume", Awaiting.REPRESS)
    out = r.step(stick(), 1.0, status=waiting)
    assert out.cue == CueKind.REPRESS and out.slave_awaiting == Awaiting.REPRESS
    outs = [out] + run(r, 1.001, 3.0, force_n=-1.0, state=SafetyState.HOLD)
    assert all(o.cue == CueKind.REPRESS for o in outs)
    freqs, on, pulses = signature(outs)
    assert freqs == {50.0} and pulses == 6 and on == pytest.approx(0.18, abs=0.01)  # three 60 ms pulses / s
    hold = signature(run(Renderer(CFG), 0.0, 2.0, force_n=-1.0, state=SafetyState.HOLD))
    assert hold[2] != pulses  # told apart from plain HOLD (cause still present)
    # back to FOLLOWING (newer feedback): nothing awaited, no cue
    out = run(r, 3.0, 3.05, force_n=-1.0, state=SafetyState.FOLLOWING)[-1]
    assert out.cue == CueKind.NONE and out.slave_awaiting == Awaiting.NOTHING


def test_reset_request_only_with_the_deadman_released() -> None:
    r = Renderer(CFG)
    held = r.step(DeviceInput(0.0, (0.0, 0.0), (True, False, True)), 0.0)
    assert held.command.deadman and not held.command.reset
    released = r.step(DeviceInput(0.001, (0.0, 0.0), (False, False, True)), 0.001)
    assert released.command.reset and not released.command.deadman
    none = Renderer(RendererConfig(mapping=CommandMapping(reset_button=None)))
    assert not none.step(DeviceInput(0.0, (0.0, 0.0), (False, False, True)), 0.0).command.reset
    with pytest.raises(ConfigError, match="reset_button = 0"):
        CommandMapping(reset_button=0)
