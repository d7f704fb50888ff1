"""The one family of operator profiles: registry completeness and each profile's defining property.

Each profile is judged on its generated command trace (the pure
:func:`haptics.operator_profiles.command`, time passed in), over whole traces
and over generated speeds, gaps and seeds.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from haptics.operator_profiles import (
    PROFILES,
    Perceived,
    ProfileParams,
    ProfileState,
    command,
    command_trace,
    make_profile,
    time_to_travel,
)
from teleop.cli import build_parser
from teleop.core.errors import ConfigError

V = 0.004  # m/s
GAP = 0.004  # m


def _choices(command_name: str) -> tuple[str, ...]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    cmd = sub.choices[command_name]
    action = next(a for a in cmd._actions if "--operator" in a.option_strings)
    return tuple(action.choices or ())


@pytest.mark.parametrize("command_name", ["simulate", "slave", "master", "demo", "train"])
def test_every_commands_operator_choices_are_the_registry(command_name: str) -> None:
    assert _choices(command_name) == tuple(PROFILES)


def test_the_registry_has_the_issues_family() -> None:
    assert set(PROFILES) == {"steady", "hurried", "cautious", "irregular", "tremor", "restart", "tissue"}
    with pytest.raises(ConfigError, match="expected one of steady, hurried"):
        make_profile("sleepy")


def _trace(name: str, duration_s: float = 10.0, dt: float = 0.001, **kw: float) -> dict[str, np.ndarray]:
    return command_trace(make_profile(name, ProfileParams(speed_mps=V, gap_m=GAP, **kw)), duration_s, dt)


def test_steady_ramps_and_holds_its_nominal_speed_and_stops_on_the_cue() -> None:
    tr = command_trace(make_profile("steady", ProfileParams(speed_mps=V)), 3.0, cue_reacted_s=2.0)
    t, v = tr["t_s"], tr["vel_mps"]
    assert np.allclose(v[(t > 0.3) & (t < 2.0)], V)
    assert np.all(v[t >= 2.0] == 0.0)
    assert np.all(np.diff(v[t < 0.3]) >= 0.0)


def test_hurried_ramps_three_times_faster_and_pushes_on_after_the_cue() -> None:
    tr = command_trace(make_profile("hurried", ProfileParams(speed_mps=V)), 3.0, cue_reacted_s=1.0)
    t, v = tr["t_s"], tr["vel_mps"]
    assert np.allclose(v[(t > 0.101) & (t < 1.4)], V)  # at speed after ramp_s / 3
    assert np.all(v[t >= 1.4 + 1e-9] == 0.0)  # 0.4 s overrun after reacting
    assert time_to_travel(make_profile("hurried", ProfileParams(speed_mps=V)), GAP) < \
        time_to_travel(make_profile("steady", ProfileParams(speed_mps=V)), GAP)


def test_cautious_retracts_on_the_cue_and_approaches_again() -> None:
    tr = command_trace(make_profile("cautious", ProfileParams(speed_mps=V)), 6.0, cue_reacted_s=1.0)
    t, pos, phase = tr["t_s"], tr["pos_m"], tr["phase"]
    at_cue = pos[np.searchsorted(t, 1.0)]
    assert pos.min() <= at_cue - 0.003 + 1e-6  # retracted 3 mm
    assert "rearm" in set(phase) and phase[-1] == "push2"
    assert pos[-1] > pos[phase == "rearm"][0]  # and came back toward the bone


def test_irregular_pushes_in_bursts_separated_by_pauses() -> None:
    tr = _trace("irregular", 30.0, dt=0.01)
    v = tr["vel_mps"]
    moving = v > 0.0
    starts = np.flatnonzero(np.diff(moving.astype(int)) == 1)
    assert starts.size >= 8
    levels = v[moving] / V
    assert levels.min() >= 0.4 - 1e-9 and levels.max() <= 1.6 + 1e-9 and levels.max() > 1.1
    stops = np.flatnonzero(np.diff(moving.astype(int)) == -1)
    pauses = np.array([(starts[starts > i][0] - i) * 0.01 for i in stops if np.any(starts > i)])
    assert pauses.min() >= 0.2 - 0.011 and pauses.max() <= 1.5 + 0.011


def test_tremor_spectrum_peaks_at_9_hz() -> None:
    tr = _trace("tremor", 8.0)
    v = tr["vel_mps"][1000:]
    x = v - v.mean()
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    freq = np.fft.rfftfreq(x.size, 0.001)
    assert freq[np.argmax(spec)] == pytest.approx(9.0, abs=0.15)
    wiggle = tr["pos_m"][1000:] - V * tr["t_s"][1000:]
    assert (wiggle.max() - wiggle.min()) / 2 == pytest.approx(0.05e-3, rel=0.05)  # position amplitude


def _pause_start(tr: dict[str, np.ndarray]) -> tuple[float, float, float]:
    ph = tr["phase"]
    i = int(np.argmax(ph == "pause"))
    j = int(np.argmax(ph == "push_on"))
    return float(tr["pos_m"][i]), float(tr["t_s"][i]), float(tr["t_s"][j])


@given(speed_mm_s=st.floats(0.5, 12.0), gap_mm=st.floats(1.0, 40.0), seed=st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_restart_pauses_within_0_05_to_0_5_mm_before_the_bone_then_pushes_on(
        speed_mm_s: float, gap_mm: float, seed: int) -> None:
    gap = gap_mm * 1e-3
    prof = make_profile("restart", ProfileParams(speed_mps=speed_mm_s * 1e-3, gap_m=gap, seed=seed))
    tr = command_trace(prof, gap / (speed_mm_s * 1e-3) + 3.0, dt_s=0.002)
    pos, t0, t1 = _pause_start(tr)
    step = speed_mm_s * 1e-3 * 0.002  # one sample of motion
    assert gap - 0.5e-3 - step <= pos <= gap - 0.05e-3 + step
    assert t1 - t0 == pytest.approx(1.0, abs=0.005)
    assert tr["pos_m"][-1] > gap  # pushes on: reaches the bone


@given(speed_mm_s=st.floats(0.5, 12.0), gap_mm=st.floats(1.5, 40.0), seed=st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_tissue_stops_restarts_and_retracts_and_never_reaches_the_bone(
        speed_mm_s: float, gap_mm: float, seed: int) -> None:
    gap = gap_mm * 1e-3
    prof = make_profile("tissue", ProfileParams(speed_mps=speed_mm_s * 1e-3, gap_m=gap, seed=seed))
    tr = command_trace(prof, 40.0, dt_s=0.01)
    assert tr["pos_m"].max() < gap - 0.5e-3  # never reaches the bone (margin 1 mm, less a step)
    phases = set(tr["phase"])
    assert {"push", "pause", "retract"} <= phases
    v = tr["vel_mps"]
    assert np.sum(np.diff((v > 0).astype(int)) == 1) >= 5  # restarts


@given(name=st.sampled_from(sorted(PROFILES)), speed_mm_s=st.floats(0.5, 12.0), gap_mm=st.floats(0.5, 40.0),
       seed=st.integers(0, 10_000), cue_s=st.one_of(st.just(math.nan), st.floats(0.0, 10.0)))
@settings(max_examples=40, deadline=None)
def test_every_profile_is_pure_bounded_and_honours_the_cue(name: str, speed_mm_s: float, gap_mm: float,
                                                         seed: int, cue_s: float) -> None:
    v = speed_mm_s * 1e-3
    prof = make_profile(name, ProfileParams(speed_mps=v, gap_m=gap_mm * 1e-3, seed=seed))
    a = command_trace(prof, 12.0, dt_s=0.01, cue_reacted_s=cue_s)
    b = command_trace(prof, 12.0, dt_s=0.01, cue_reacted_s=cue_s)
    assert np.array_equal(a["vel_mps"], b["vel_mps"])  # pure: same inputs, same trace
    tremor = 2 * math.pi * 9.0 * 0.05e-3
    assert np.all(np.abs(a["vel_mps"]) <= 1.6 * v + tremor + 1e-12)
    if math.isfinite(cue_s) and name not in ("cautious", "tremor"):
        after = a["t_s"] >= cue_s + PROFILES[name].overrun_s + 1e-9
        assert np.all(a["vel_mps"][after] == 0.0)  # every profile but cautious stops after reacting


def test_seen_travel_takes_precedence_over_dead_reckoning() -> None:
    prof = make_profile("restart", ProfileParams(speed_mps=V, gap_m=GAP, pause_before_m=0.2e-3))
    s = ProfileState()
    s, i = command(prof, s, 0.0, Perceived(travelled_m=0.0))
    assert i.phase == "push"
    s, i = command(prof, s, 0.01, Perceived(travelled_m=GAP - 0.1e-3))  # the display says: nearly there
    assert i.phase == "pause" and i.vel_mps == 0.0
