"""The virtual operator: intent profiles, hand impedance, cue reaction, device interface."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from haptics.device import HapticDevice, PeriodicEffect
from haptics.virtual_operator import (
    VirtualOperatorConfig,
    VirtualOperatorDevice,
    hand_outfcn,
    hand_params,
    hand_updfcn,
    make_plan,
)
from teleop.core.errors import ConfigError

DT = 0.001


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def drive(dev: VirtualOperatorDevice, clock: Clock, t_end: float, on_step=None) -> tuple[np.ndarray, np.ndarray]:
    ts, ds = [], []
    while clock.t < t_end - 1e-9:
        clock.t = round(clock.t + DT, 9)
        if on_step is not None:
            on_step(clock.t, dev)
        reading = dev.read()
        ts.append(clock.t)
        ds.append(-reading.axes[1])  # push-positive
    return np.array(ts), np.array(ds)


def make(**kw) -> tuple[VirtualOperatorDevice, Clock]:
    clock = Clock()
    kw.setdefault("tremor_amplitude_n", 0.0)
    return VirtualOperatorDevice(VirtualOperatorConfig(**kw), clock=clock), clock


def test_presents_the_device_interface() -> None:
    dev, _ = make()
    assert isinstance(dev, HapticDevice)
    caps = dev.capabilities()
    assert caps.has_constant_force and caps.has_periodic and caps.n_axes == 2 and caps.n_buttons == 3  # deadman, acknowledge, reset


def test_steady_push_settles_where_hand_and_stick_springs_balance() -> None:
    dev, clock = make(profile="steady", push_deflection=0.6)
    _, d = drive(dev, clock, 3.0)
    # k_hand x_d / (k_hand + k_stick) = 300 * 0.6 / 400
    assert d[-1] == pytest.approx(0.45, abs=0.002)
    assert d.max() < 0.45 * 1.05  # a ramp the hand follows without overshoot to speak of
    assert d[int(round(1.8 / DT))] > 0.9 * 0.45  # intent starts at 0.5 s, ramps for 1 s


def test_rendered_force_deflects_the_stick() -> None:
    dev, clock = make(profile="steady")
    drive(dev, clock, 3.0)
    dev.command_force(-2.0)  # contact force pushing back
    _, d = drive(dev, clock, 5.0)
    assert d[-1] == pytest.approx(0.45 - 2.0 / 400.0 / 0.03, abs=0.002)
    dev.command_force(-50.0)  # beyond the stick's max force: clipped at 3 N
    _, d = drive(dev, clock, 7.0)
    assert d[-1] == pytest.approx(0.45 - 3.0 / 400.0 / 0.03, abs=0.002)


def test_hurried_push_is_faster_harder_and_stiffer() -> None:
    steady, c1 = make(profile="steady")
    hurried, c2 = make(profile="hurried")
    t, d_s = drive(steady, c1, 3.0)
    _, d_h = drive(hurried, c2, 3.0)
    at = int(round(1.0 / DT))  # 0.5 s after the intent starts
    assert d_h[at] > 0.9 * d_h[-1] and d_s[at] < 0.6 * d_s[-1]
    assert d_h[-1] > d_s[-1] * 1.5
    hurried.command_force(-2.0)
    _, d = drive(hurried, c2, 5.0)
    assert d_h[-1] - d[-1] == pytest.approx(2.0 / 700.0 / 0.03, abs=0.003)  # grips twice as stiff


def test_irregular_push_pauses() -> None:
    dev, clock = make(profile="irregular", seed=3)
    _, d = drive(dev, clock, 12.0)
    pushing = d > 0.1
    starts = int(np.sum(np.diff(pushing.astype(int)) == 1))
    assert starts >= 3  # several pushes...
    assert np.mean(d[2000:] < 0.03) > 0.1  # ...separated by pauses near neutral


def test_tremor_profile_peaks_at_9_hz_and_the_hand_tremor_is_seeded() -> None:
    cfg = VirtualOperatorConfig(profile="tremor", seed=7)
    assert make_plan(cfg) == make_plan(cfg)
    assert make_plan(cfg).tremor_hz != make_plan(VirtualOperatorConfig(profile="tremor", seed=8)).tremor_hz
    clock = Clock()
    dev = VirtualOperatorDevice(cfg, clock=clock)
    _, d = drive(dev, clock, 6.0)
    x = d[2000:] - d[2000:].mean()
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    freq = np.fft.rfftfreq(x.size, DT)
    band = (freq > 3.0) & (freq < 40.0)
    peak = freq[band][np.argmax(spec[band])]
    assert peak == pytest.approx(9.0, abs=0.2)  # the tremor profile's intent (haptics.operator_profiles)
    assert 8.0 <= make_plan(cfg).tremor_hz <= 12.0  # the physiological force tremor of every hand


def test_collision_cue_is_reacted_to_after_the_reaction_time() -> None:
    dev, clock = make(profile="steady", reaction_sd_s=0.0)
    _, d0 = drive(dev, clock, 3.0)
    plateau = d0[-1]
    dev.play_effect(PeriodicEffect(100.0, 1.5))
    t, d = drive(dev, clock, 4.0)
    assert dev.perceived == [(pytest.approx(3.001), "collision")]
    hold = d[t < 3.0 + 0.2]
    assert hold.min() > plateau - 0.01  # still pushing during the reaction time
    falls = t[np.argmax(d < 0.8 * plateau)]
    assert 3.2 < falls < 3.35
    assert d[-1] < 0.05  # relaxed


def test_hurried_keeps_pushing_after_the_cue() -> None:
    dev, clock = make(profile="hurried", reaction_sd_s=0.0)
    _, d0 = drive(dev, clock, 3.0)
    dev.play_effect(PeriodicEffect(100.0, 1.5))
    t, d = drive(dev, clock, 4.5)
    falls = t[np.argmax(d < 0.8 * d0[-1])]
    assert 3.6 < falls < 3.75  # 0.2 s reaction + 0.4 s overrun


def test_alert_is_classified_apart_from_collision() -> None:
    dev, clock = make()
    drive(dev, clock, 1.0)
    dev.play_effect(PeriodicEffect(50.0, 1.2))
    drive(dev, clock, 1.1)
    dev.stop_effect()
    drive(dev, clock, 3.0)  # quiet for longer than cue_memory_s: a new episode next
    dev.play_effect(PeriodicEffect(100.0, 1.5))
    drive(dev, clock, 3.1)
    assert [kind for _, kind in dev.perceived] == ["alert", "collision"]


def test_reaction_time_varies_with_seed_and_is_reproducible() -> None:
    a = make_plan(VirtualOperatorConfig(seed=1)).reaction_times_s
    b = make_plan(VirtualOperatorConfig(seed=1)).reaction_times_s
    c = make_plan(VirtualOperatorConfig(seed=2)).reaction_times_s
    assert a == b and a != c
    assert np.mean(a) == pytest.approx(0.2, abs=0.01) and np.std(a) == pytest.approx(0.03, abs=0.01)
    assert min(a) >= 0.1
    slow = make_plan(VirtualOperatorConfig(reaction_time_s=0.35)).reaction_times_s
    assert np.mean(slow) == pytest.approx(0.35, abs=0.01)


def test_deadman_and_acknowledge_buttons() -> None:
    dev, clock = make(enable_at_s=0.2, release_at_s=5.0, acknowledge_after_s=0.5, reaction_sd_s=0.0)
    presses = []

    def record(t: float, d: VirtualOperatorDevice) -> None:
        if abs(t - 2.0) < 1e-9:
            d.play_effect(PeriodicEffect(100.0, 1.5))

    clock.t = 0.0
    while clock.t < 6.0:
        clock.t = round(clock.t + DT, 9)
        record(clock.t, dev)
        presses.append((clock.t, *dev.read().buttons))
    arr = np.array(presses)
    deadman_on = arr[arr[:, 1] == 1.0, 0]
    assert deadman_on[0] == pytest.approx(0.201, abs=0.002) and deadman_on[-1] == pytest.approx(5.0, abs=0.002)
    ack_on = arr[arr[:, 2] == 1.0, 0]
    assert ack_on[0] == pytest.approx(2.0 + 0.2 + 0.5, abs=0.003)  # cue, reaction, wait
    assert ack_on[-1] - ack_on[0] == pytest.approx(0.3, abs=0.003)


def test_closed_device_displays_nothing() -> None:
    dev, clock = make()
    dev.command_force(2.0)
    dev.close()
    dev.command_force(2.0)
    dev.play_effect(PeriodicEffect(100.0, 1.0))
    assert dev.last_force_n == 0.0 and dev.effect is None


def test_hand_model_matches_python_control_simulation() -> None:
    import control

    cfg = VirtualOperatorConfig(profile="steady", tremor_amplitude_n=0.0, start_s=0.0, ramp_s=1e-6, relax_tau_s=1e-6)
    params = hand_params(cfg)
    sys = control.nlsys(hand_updfcn, hand_outfcn, states=2, inputs=2, outputs=1, params=params)
    t = np.arange(0.0, 0.5, 0.001)
    target = 0.6 * cfg.half_travel_m
    u = np.vstack([np.full_like(t, target), np.full_like(t, -1.0)])
    resp = control.input_output_response(sys, t, u, X0=[0.0, 0.0], solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-12})
    dev, clock = make(profile="steady", start_s=0.0, ramp_s=1e-6, relax_tau_s=1e-6)
    dev.command_force(-1.0)
    clock.t = 0.0
    dev.read()
    ours = []
    for ti in t[1:]:
        clock.t = float(ti)
        ours.append(-dev.read().axes[1] * cfg.half_travel_m)
    np.testing.assert_allclose(np.array(ours), np.asarray(resp.outputs).ravel()[1:], atol=1e-6)  # 1 um


@pytest.mark.parametrize(
    ("field", "value"),
    [("profile", "lazy"), ("push_deflection", 1.5), ("hand_mass_kg", 0.0), ("reaction_time_s", 0.0),
     ("tremor_band_hz", (12.0, 8.0))],
)  # fmt: skip
def test_bad_config_names_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        VirtualOperatorConfig(**{field: value})


def test_end_stop_holds_the_stick_in_range() -> None:
    dev, clock = make(push_deflection=1.0)
    dev.command_force(3.0)
    _, d = drive(dev, clock, 3.0)
    assert d.max() <= 1.0 + 1e-12 and d[-1] == pytest.approx(1.0)
    assert math.isfinite(d.sum())


def test_the_deadman_stays_pressed_through_a_stall() -> None:
    # issue 10 item 2: a process stall (SIGSTOP) is no reason for the hand to let go
    dev, clock = make(enable_at_s=0.2)
    drive(dev, clock, 1.0)
    assert dev.read().buttons[0]
    clock.t += 2.0  # the process was frozen for 2 s
    after = dev.read()
    assert after.buttons[0] and after.buttons == (True, False, False)
    # only the profile releases it
    dev, clock = make(enable_at_s=0.2, release_at_s=1.5)
    drive(dev, clock, 1.0)
    clock.t += 2.0
    assert not dev.read().buttons[0]


def test_a_profile_can_request_a_fault_reset_with_the_deadman_released() -> None:
    dev, clock = make(enable_at_s=0.1, reset_at_s=1.0, reset_hold_s=0.2)
    seen = []
    drive(dev, clock, 1.6, on_step=lambda t, d: seen.append((t, d.read().buttons)))
    at = {round(t, 3): b for t, b in seen}
    assert at[0.9] == (True, False, False)
    assert at[1.1] == (False, False, True)  # reset pressed, deadman released
    assert at[1.3] == (False, False, False)  # reset let go, deadman still released (a clean press follows)
    assert at[1.5] == (True, False, False)


# -- enabling by what the console shows (the demo's start-up race, issue 10) ---------------------

def _status(state, awaiting):
    from teleop.protocol.messages import SafetyStatus

    return SafetyStatus(t_s=0.0, seq=0, state=state, awaiting=awaiting)


def _run_console(dev: VirtualOperatorDevice, clock: Clock, shows, t_end: float) -> dict[float, bool]:
    """Step the device at 1 kHz; ``shows(t)`` gives the status the slave shows at t (or None)."""
    held: dict[float, bool] = {}
    while clock.t < t_end - 1e-9:
        clock.t = round(clock.t + DT, 9)
        st = shows(clock.t)
        if st is not None:
            dev.see_status(st)
        held[round(clock.t, 3)] = dev.read().buttons[0]
    return held


def test_the_virtual_operator_presses_only_once_the_slave_shows_it_is_ready() -> None:
    from teleop.protocol.messages import Awaiting, SafetyState

    D = SafetyState.DISABLED
    dev, clock = make(enable_when_ready=True, enable_at_s=0.2, reaction_sd_s=0.0, reaction_time_s=0.2)
    # the rig's telemetry is late: the slave shows "clearing" until 1.0 s, then "press"
    held = _run_console(dev, clock, lambda t: _status(D, Awaiting.CLEARING if t < 1.0 else Awaiting.PRESS), 1.5)
    assert not any(v for t, v in held.items() if t < 1.2)
    assert all(v for t, v in held.items() if t >= 1.201)


def test_a_press_made_too_early_is_let_go_and_made_again() -> None:
    from teleop.protocol.messages import Awaiting, SafetyState

    D = SafetyState.DISABLED
    dev, clock = make(enable_when_ready=True, enable_at_s=0.0, reaction_sd_s=0.0, reaction_time_s=0.2)
    released_seen = []

    def shows(t: float):
        # ready at 0.1 s, but (stale status) the slave saw the press while still blocked: REPRESS
        # until it sees the deadman released, then PRESS
        if t < 0.1:
            return None
        if t < 0.5:
            return _status(D, Awaiting.PRESS)
        if not released_seen:
            return _status(D, Awaiting.REPRESS)
        return _status(D, Awaiting.PRESS)

    held = _run_console(dev, clock, shows, 0.5)
    assert held[0.31] and not held[0.29]  # pressed a reaction time after "press"
    dev.see_status(shows(0.5))
    clock.t = 0.501
    assert not dev.read().buttons[0]  # let go on REPRESS ...
    released_seen.append(True)
    held = _run_console(dev, clock, shows, 1.0)
    assert not held[0.69] and held[0.71]  # ... and pressed again a reaction time later


def test_after_the_slave_has_followed_the_operator_never_re_presses_by_itself() -> None:
    # a stall or a fault must show what the slave does, not a helpful operator (issue 10 item 2)
    from teleop.protocol.messages import Awaiting, SafetyState

    dev, clock = make(enable_when_ready=True, enable_at_s=0.0, reaction_sd_s=0.0, reaction_time_s=0.2)

    def shows(t: float):
        if t < 0.5:
            return _status(SafetyState.DISABLED, Awaiting.PRESS)
        if t < 1.0:
            return _status(SafetyState.FOLLOWING, Awaiting.NOTHING)
        if t < 1.5:
            return _status(SafetyState.HOLD, Awaiting.REPRESS)
        return _status(SafetyState.DISABLED, Awaiting.REPRESS)

    held = _run_console(dev, clock, shows, 2.5)
    assert all(v for t, v in held.items() if t >= 0.201)  # held from the first press on, never let go


@given(st.lists(st.tuples(st.sampled_from(["DISABLED", "FOLLOWING", "HOLD", "FAULT", "COLLISION_CLAMPED"]),
                          st.sampled_from(["NOTHING", "CLEARING", "REPRESS", "PRESS", "RESET", "CLAMP_RELEASE"]),
                          st.integers(1, 400)), max_size=12))
@settings(max_examples=60, deadline=None)
def test_console_enabling_invariants(shows_list) -> None:
    """Over any status sequence: no press before the slave showed DISABLED and ready; once it has
    shown FOLLOWING the operator makes no new decision (the press time is fixed) and never lets go."""
    from teleop.protocol.messages import Awaiting, SafetyState

    dev, clock = make(enable_when_ready=True, enable_at_s=0.0, reaction_sd_s=0.0, reaction_time_s=0.2)
    ready_seen = followed = False
    last = None
    press_at = math.nan
    for state, awaiting, n in shows_list:
        st_ = _status(SafetyState[state], Awaiting[awaiting])
        for _ in range(n):
            clock.t = round(clock.t + DT, 9)
            dev.see_status(st_)
            held = dev.read().buttons[0]
            ready_seen |= st_.state == SafetyState.DISABLED and st_.awaiting in (Awaiting.PRESS, Awaiting.REPRESS)
            if held:
                assert ready_seen
            if followed:
                assert not (last and not held)
                assert dev.state.press_at_s == press_at or (math.isnan(press_at) and math.isnan(dev.state.press_at_s))
            followed |= st_.state == SafetyState.FOLLOWING
            press_at = dev.state.press_at_s
            last = held
