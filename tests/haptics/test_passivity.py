"""Stability under link delay: the passivity observer/controller (Hannaford & Ryu 2002)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from haptics import passivity as pc
from haptics.renderer import RendererConfig
from haptics.virtual_operator import VirtualOperatorConfig
from teleop.core.errors import ConfigError
from tests.haptics.loop import band_amplitude, run_loop


def test_observer_counts_exact_work_of_a_held_force() -> None:
    cfg = pc.PassivityConfig(energy_cap_j=10.0)
    s = pc.observe(pc.PassivityState(), 0.0, 0.001, cfg)
    s = pc.commit(s, 2.0, 2.0, 1.0, 0.001)  # 2 N held while the stick moves +1 mm: the port gives 2 mJ
    s = pc.observe(s, 0.001, 0.001, cfg)
    assert s.energy_j == pytest.approx(-0.002)
    s = pc.commit(s, -1.0, -1.0, 1.0, 0.001)  # -1 N held while moving +3 mm: the hand puts in 3 mJ
    s = pc.observe(s, 0.004, 0.001, cfg)
    assert s.energy_j == pytest.approx(0.001)


def test_controller_scales_the_force_to_the_stored_energy_and_never_reverses_it() -> None:
    cfg = pc.PassivityConfig()
    s = pc.PassivityState(energy_j=0.0005, last_pos_m=0.0, last_force_n=0.0, vel_mps=0.1)
    damping, gain = pc.control(s, 10.0, 0.001, cfg)
    # 10 N x 0.1 m/s x 1 ms = 1 mJ about to leave, 0.5 mJ stored: half the force
    assert gain == pytest.approx(0.5) and damping == pytest.approx(-5.0)
    assert 0.0005 - (10.0 + damping) * 0.1 * 0.001 == pytest.approx(0.0, abs=1e-15)
    empty = pc.PassivityState(energy_j=0.0, last_pos_m=0.0, vel_mps=0.1)
    assert pc.control(empty, 10.0, 0.001, cfg) == (pytest.approx(-10.0), 0.0)  # cancelled, not reversed
    assert pc.control(s, -10.0, 0.001, cfg) == (0.0, 1.0)  # resisting the motion: passive already
    still = pc.PassivityState(energy_j=0.0, last_pos_m=0.0, vel_mps=1e-5)
    assert pc.control(still, 3.0, 0.001, cfg) == (0.0, 1.0)  # a steady force is displayed unchanged


def test_gain_recovers_gradually() -> None:
    cfg = pc.PassivityConfig(recovery_s=0.05)
    s = pc.PassivityState(energy_j=0.01, last_pos_m=0.0, vel_mps=-0.1, gain=0.0)
    gains = []
    for _ in range(60):
        _, g = pc.control(s, 2.0, 0.001, cfg)  # absorbing (force against the motion): free to recover
        s = pc.commit(s, 2.0, 2.0 * g, g, 0.001)
        gains.append(g)
    assert gains[0] == pytest.approx(0.02) and gains[24] == pytest.approx(0.5) and gains[-1] == 1.0
    # a force of the other sign is a new force (contact after free motion): full gain at once
    s = pc.PassivityState(energy_j=0.01, last_pos_m=0.0, vel_mps=-0.1, gain=0.0, last_request_n=0.5)
    assert pc.control(s, -2.0, 0.001, cfg)[1] == 1.0


@given(
    forces=st.lists(st.floats(-3.0, 3.0), min_size=50, max_size=400),
    speeds=st.lists(st.floats(-0.3, 0.3), min_size=50, max_size=400),
)
@settings(max_examples=60, deadline=None)
def test_energy_deficit_is_bounded_by_the_velocity_prediction_error(forces: list[float], speeds: list[float]) -> None:
    """Any force request, any stick motion: the port can only give what the one-period
    velocity prediction missed, ``|F| |dx - v_pred dT|``, never more."""
    cfg = pc.PassivityConfig(velocity_tau_s=1e-9, min_speed_mps=1e-12, recovery_s=0.01)
    dt = 0.001
    s = pc.observe(pc.PassivityState(), 0.0, dt, cfg)
    x = slack = 0.0
    for i, f in enumerate(forces):
        v = speeds[i % len(speeds)]
        damping, gain = pc.control(s, f, dt, cfg)
        shown = f + damping
        assert abs(shown) <= abs(f) + 1e-12 and shown * f >= 0.0  # scaled, never reversed
        slack += abs(shown) * abs(v - s.vel_mps) * dt
        s = pc.commit(s, f, shown, gain, dt)
        x += v * dt
        s = pc.observe(s, x, dt, cfg)
        assert s.energy_j >= -slack - 1e-12


@pytest.mark.parametrize("bad", [{"recovery_s": 0.0}, {"energy_cap_j": -1.0}, {"velocity_tau_s": 0.0}])
def test_config_names_field_and_unit(bad: dict) -> None:
    with pytest.raises(ConfigError, match=next(iter(bad))):
        pc.PassivityConfig(**bad)


@pytest.mark.parametrize(
    ("delay_s", "scale", "hand_damping", "b_adm"),
    [(0.1, 0.5, 2.0, 200.0), (0.05, 1.0, 2.0, 50.0)],
    ids=["100ms-loose-grip", "50ms-high-scale"],
)
def test_delayed_loop_generates_energy_without_pc_and_none_with_it(
    delay_s: float, scale: float, hand_damping: float, b_adm: float
) -> None:
    """A loose grip, a stiff bone contact and a delayed link: a classic limit cycle.

    Without the controller the device port puts hundreds of millijoules into the
    hand and the stick oscillates end to end; with it the observed energy never
    goes meaningfully below zero and the stick stays put.
    """
    op = VirtualOperatorConfig(profile="steady", hand_damping_n_s_m=hand_damping, react_to_cues=False,
                               tremor_amplitude_n=0.0)  # fmt: skip
    results = {}
    for enabled in (False, True):
        cfg = RendererConfig(force_scale=scale, passivity=pc.PassivityConfig(enabled=enabled))
        res = run_loop(renderer_config=cfg, operator_config=op, duration_s=4.0, delay_s=delay_s,
                       b_admittance_n_s_m=b_adm)  # fmt: skip
        late = res.t_s > 2.5
        results[enabled] = (res.energy_j.min(), res.stick[late].std())
        if enabled:
            # what is left of the limit cycle must not sound like a cue: < 10 % of the weakest one (1.2 N)
            cue_bands = [band_amplitude(res.force_n[late], f - 5.0, f + 5.0) for f in (50.0, 100.0)]
            assert max(cue_bands) < 0.12
    (e_off, osc_off), (e_on, osc_on) = results[False], results[True]
    assert e_off < -0.05  # J generated by the delayed loop (measured: -0.26 J and -0.11 J)
    assert osc_off > 0.1  # full-scale oscillation of the stick
    assert e_on > -1e-3  # at most a millijoule of numerical slack (speed threshold, velocity filter)
    assert osc_on < osc_off / 5.0
    assert np.isfinite(e_on) and not math.isnan(osc_on)
