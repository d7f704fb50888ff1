"""Nano-17 model, telemetry timing, determinism, sign conventions and passivity of the rig."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.interface import AxisState, ForceSample, SensorFlag
from sim_plant import sensor as sn
from sim_plant.contact import contact_force
from sim_plant.experiments import rig_params_for
from sim_plant.params import ContactParams, RigParams, SensorParams
from sim_plant.rig import SimRig, rig_initial_state, rig_step
from teleop.core.errors import ConfigError
from tests.sim_plant.conftest import ideal_params, pos_cmd, vel_cmd


def _forces(out) -> list[ForceSample]:
    return [o for o in out if isinstance(o, ForceSample)]


def test_clipping_sets_the_saturation_flag():
    sp = SensorParams()
    for true, expect in ((40.0, 35.0), (-50.0, -35.0)):
        value, flags = sn.measure(sp, 0, 1, true, 0.0, 0.0)
        assert value == expect and flags & SensorFlag.SATURATED
        assert not ForceSample(0.0, value, 0, flags).usable
    value, flags = sn.measure(sp, 0, 1, -20.0, 0.0, 0.0)
    assert flags == SensorFlag.NONE


def test_quantisation_and_noise_statistics():
    sp = SensorParams(bias_std_n=0.0)
    values = np.array([sn.measure(sp, 7, k, 1.23, 0.0, 0.0)[0] for k in range(4000)])
    steps = values / sp.resolution_n
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # multiples of 1/160 N
    assert abs(values.mean() - 1.23) < 0.001
    expected = math.sqrt(sp.noise_std_n ** 2 + sp.resolution_n ** 2 / 12)
    assert values.std() == pytest.approx(expected, rel=0.1)


def test_bias_and_drift_of_a_still_rig():
    sp = SensorParams(drift_rate_n_per_s=1e-3, drift_walk_n_per_sqrt_s=0.0, noise_std_n=0.0, resolution_n=0.0)
    params = RigParams(sensor=sp)
    rig = SimRig(params, seed=5)
    samples = _forces(rig.advance(20.0))
    t = np.array([s.t_s for s in samples])
    f = np.array([s.force_n for s in samples])
    bias = rig.state.sensor_bias_n
    assert bias != 0.0 and abs(bias) < 5 * sp.bias_std_n
    slope, intercept = np.polyfit(t, f, 1)
    assert slope == pytest.approx(1e-3, rel=0.02)
    assert intercept == pytest.approx(rig.truth.tissue_force_n + bias, abs=1e-3)


def test_rates_latency_and_sequence_numbers():
    sp = replace(SensorParams(), rate_hz=1000.0, latency_s=0.003)
    rig = SimRig(RigParams(sensor=sp), seed=1)
    out = rig.advance(0.5)
    forces = _forces(out)
    states = [o for o in out if isinstance(o, AxisState)]
    assert len(forces) == 498  # samples 0 … 497 ms are delivered by 0.5 s (3 ms latency)
    assert [s.seq for s in forces] == list(range(len(forces)))
    assert np.allclose(np.diff([s.t_s for s in forces]), 1e-3)
    assert len(states) == 501
    later = _forces(rig.advance(0.51))
    assert later[0].t_s == pytest.approx(0.498)


def test_dropped_samples_flag_the_next_one():
    sp = replace(SensorParams(), drop_probability=0.05)
    rig = SimRig(RigParams(sensor=sp), seed=2)
    forces = _forces(rig.advance(40.0))
    t = np.array([s.t_s for s in forces])
    gaps = np.flatnonzero(np.diff(t) > 0.015) + 1
    assert 0.03 < 1 - len(forces) / 4001 < 0.07
    flagged = {i for i, s in enumerate(forces) if s.flags & SensorFlag.GAP_BEFORE}
    assert flagged == set(gaps.tolist())
    assert [s.seq for s in forces] == list(range(len(forces)))  # seq counts delivered samples


def test_same_seed_same_telemetry_whatever_the_call_partition():
    params = rig_params_for("4.5")

    def run(step: float) -> list:
        rig = SimRig(params, seed=9)
        out = []
        t = 0.0
        k = 0
        while t < 0.6:
            k += 1
            t = round(k * step, 9)
            cmd = pos_cmd(0.0, -0.002, vel_limit=0.009) if k == 1 else None
            out += [(type(o).__name__, o.t_s, getattr(o, "force_n", getattr(o, "pos_m", None))) for o in
                    rig.advance(t, cmd)]
        return out

    a = run(0.05)
    assert a == run(0.05)
    assert run(0.05 / 7)[: len(a)] == a
    other = SimRig(params, seed=10)
    assert rig_initial_state(params, 10).specimen != SimRig(params, seed=9).state.specimen
    assert other.state.sensor_bias_n != SimRig(params, seed=9).state.sensor_bias_n


def test_pure_step_does_not_mutate_its_input():
    params = RigParams()
    s0 = rig_initial_state(params, 0)
    cmd = vel_cmd(0.0, -0.001)
    s1, out = rig_step(s0, cmd, 0.1, params)
    assert s0.tick == 0 and s1.tick == 200 and out
    s1b, out_b = rig_step(s0, cmd, 0.1, params)
    assert repr(s1b) == repr(s1) and out_b == out  # (repr: NaN fields compare unequal)


def test_signs_pulling_raises_the_force_and_contact_makes_it_negative():
    params = ideal_params(n_strips=2, gap_m=0.0)
    rig = SimRig(params, seed=0)
    f_start = rig.truth.sensor_force_n
    for k in range(1, 101):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, -0.002))  # pull away, −x
    assert rig.truth.sensor_force_n > f_start
    assert rig.truth.contact_gap_m > 0 and not rig.truth.in_contact
    for k in range(101, 260):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, 0.002))  # push back past contact
    assert rig.truth.in_contact and rig.truth.contact_force_n > 0
    assert rig.truth.sensor_force_n < 0


def test_contact_acts_only_while_closed_and_never_pulls():
    ke = 5e4
    assert contact_force(ke, -1e-6, 0.0, 0.0) == 0.0
    assert contact_force(ke, 1e-5, 0.0, 0.0) == pytest.approx(0.5)
    assert contact_force(ke, 1e-5, 0.0, 2e-5) == 0.0  # unloaded chain: no tension
    # fast retraction out of the contact: the force drops to zero, never below
    params = ideal_params(n_strips=1, gap_m=0.0)
    rig = SimRig(params, seed=0, start_pos_m=0.0)
    seen = []
    for k in range(1, 40):
        rig.advance(k * 0.01, vel_cmd(k * 0.01, 0.001 if k < 20 else -0.03))
        seen.append(rig.truth.contact_force_n)
    assert min(seen) >= 0.0 and seen[-1] == 0.0 and max(seen) > 1.0


def test_viscoelastic_elements_are_passive_over_a_cycle():
    """Work done by the axis on tissue + contact over a closed position cycle is >= 0."""
    params = replace(ideal_params(n_strips=2, gap_m=0.0005), contact=ContactParams(
        contact_pos_m=0.0005, k_elastic_n_per_m=5e4, k_kelvin_n_per_m=5e4, eta_n_s_per_m=2e3))
    rig = SimRig(params, seed=0, start_pos_m=0.0)
    x_prev, f_prev, work = rig.truth.pos_m, rig.truth.sensor_force_n, 0.0
    for k in range(1, 401):
        t = k * 0.005
        v = 0.002 * math.cos(2 * math.pi * t / 2.0)
        rig.advance(t, vel_cmd(t, v))
        x, f = rig.truth.pos_m, rig.truth.sensor_force_n
        work += -0.5 * (f + f_prev) * (x - x_prev)  # Fz is the force *on* the fragment
        x_prev, f_prev = x, f
    assert abs(rig.truth.pos_m) < 1e-6  # back where it started
    assert work > 0.0


def test_config_errors_name_field_and_unit():
    with pytest.raises(ConfigError, match=r"SensorParams.rate_hz = 0 Hz"):
        SensorParams(rate_hz=0.0)
    with pytest.raises(ConfigError, match=r"k_elastic_n_per_m.*N/m"):
        ContactParams(k_elastic_n_per_m=-1.0)
    with pytest.raises(ConfigError, match="contact_pos_m"):
        RigParams(contact=ContactParams(contact_pos_m=0.5))


@settings(max_examples=12, deadline=None)
@given(st.lists(st.floats(-0.02, 0.02), min_size=5, max_size=25), st.integers(0, 2**31))
def test_any_motion_keeps_the_physics_and_telemetry_valid(velocities, seed):
    params = rig_params_for("1.4")
    rig = SimRig(params, seed=seed)
    last_t = -1.0
    for k, v in enumerate(velocities, start=1):
        for o in rig.advance(k * 0.02, vel_cmd(k * 0.02, v)):
            if isinstance(o, ForceSample):
                assert o.t_s > last_t and abs(o.force_n) <= 35.0
                assert o.saturated == (abs(o.force_n) == 35.0)
                last_t = o.t_s
        truth = rig.truth
        assert truth.contact_force_n >= 0.0 and truth.tissue_force_n >= 0.0
        assert truth.in_contact == (truth.contact_force_n > 0.0)
        if truth.contact_gap_m > 0:
            assert truth.contact_force_n == 0.0
        assert params.axis.travel_min_m - 1e-3 <= truth.pos_m <= params.axis.travel_max_m + 1e-3


def test_contact_substeps_converge():
    """The servo axis pushing into the stiff contact: 4 sub-steps agree with 16."""
    def final_forces(substeps: int) -> np.ndarray:
        base = rig_params_for("1.1")
        params = replace(base, axis=replace(base.axis, contact_substeps=substeps), sensor=base.sensor.ideal())
        rig = SimRig(params, seed=0, start_pos_m=-0.0005)
        got = []
        for k in range(1, 101):
            rig.advance(k * 0.01, pos_cmd(k * 0.01, 0.0008, vel_limit=0.002))
            got.append(rig.truth.sensor_force_n)
        return np.array(got)

    coarse, fine = final_forces(4), final_forces(16)
    assert coarse.min() < -20.0  # 0.8 mm into the stiffest chain
    np.testing.assert_allclose(coarse, fine, atol=0.02 * np.abs(fine).max())


def test_sensor_lowpass_is_a_first_order_filter():
    from scipy.signal import lfilter

    def run(lowpass_hz: float) -> np.ndarray:
        base = ideal_params(n_strips=2, gap_m=0.0005, sensor_rate_hz=2000.0)
        params = replace(base, sensor=replace(base.sensor, lowpass_hz=lowpass_hz))
        rig = SimRig(params, seed=0, start_pos_m=0.0)
        out = []
        for k in range(1, 61):
            out += _forces(rig.advance(k * 0.01, vel_cmd(k * 0.01, 0.002 if k < 40 else -0.004)))
        return np.array([s.force_n for s in out])

    raw, filtered = run(0.0), run(30.0)
    g = -math.expm1(-2.0 * math.pi * 30.0 / 2000.0)
    # the sample at t = 0 is the settled value; each later one is one filter update of the tick's value
    expected = lfilter([g], [1.0, g - 1.0], raw[1:], zi=[(1.0 - g) * raw[0]])[0]
    np.testing.assert_allclose(filtered[1:], expected, rtol=0, atol=1e-12)
    assert np.max(np.abs(filtered - raw)) > 0.1  # it does smooth the contact transient
