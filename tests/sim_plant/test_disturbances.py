"""The realistic rig's disturbance components (sim_plant.disturbances): physics, switches, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.interface import ForceSample
from sim_plant import disturbances as dm
from sim_plant.experiments import DWELL_S, RECORD_LEAD_S, as_rig, rig_params_for, run_protocol
from sim_plant.params import RigParams
from sim_plant.report import DetectorSettings, evaluate_record
from sim_plant.rig import SimRig, rig_initial_state, rig_step
from teleop.core.errors import ConfigError

from .conftest import pos_cmd


@pytest.mark.parametrize("make, field", [
    (lambda: dm.SensorNoise(white_std_n=-1.0), "SensorNoise.white_std_n"),
    (lambda: dm.SensorNoise(flicker_tau_s=()), "SensorNoise.flicker_tau_s"),
    (lambda: dm.SensorNoise(gauge_weights=(1.0, 50.0)), "SensorNoise.gauge_weights"),
    (lambda: dm.ThermalDrift(warmup_tau_s=0.0), "ThermalDrift.warmup_tau_s"),
    (lambda: dm.LeadScrew(backlash_m=-1e-6), "LeadScrew.backlash_m"),
    (lambda: dm.LeadScrew(steps_per_rev=2.5), "LeadScrew.steps_per_rev"),
    (lambda: dm.StickSlip(mu_static=0.05, mu_kinetic=0.07), "StickSlip.mu_kinetic"),
    (lambda: dm.FrameVibration(frame_hz=float("nan")), "FrameVibration.frame_hz"),
    (lambda: dm.LeadScrew(enabled=1), "LeadScrew.enabled"),
    (lambda: dm.Disturbances(lead_screw=dm.SensorNoise()), "Disturbances.lead_screw"),
])
def test_bad_parameters_name_the_field(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make()


def test_switches_and_rig_names():
    real = dm.Disturbances.realistic()
    assert real.enabled_names == ("sensor_noise", "thermal", "lead_screw", "vibration")
    assert dm.Disturbances.none().enabled_names == ()
    assert real.without("lead_screw").enabled_names == ("sensor_noise", "thermal", "vibration")
    assert real.only("thermal").enabled_names == ("thermal",)
    assert real.with_on("stick_slip").enabled_names == dm.Disturbances.all_on().enabled_names
    with pytest.raises(ConfigError, match="disturbance 'wind'"):
        real.without("wind")
    assert rig_params_for("4.5").realism == "realistic"
    assert rig_params_for("4.5", rig="ideal").realism == "ideal"
    assert RigParams().realism == "ideal"  # the LTI / plant_model users keep the ideal default
    ideal = as_rig(rig_params_for("4.5"), "ideal")
    assert ideal.realism == "ideal" and ideal.sensor.noise_std_n > 0 and ideal.sensor.resolution_n == 1 / 160
    assert as_rig(ideal, "realistic").disturbances == real


def _telemetry(params: RigParams, seed: int, steps: list[float]) -> list:
    rig = SimRig(params, seed=seed, start_pos_m=-0.002)
    out = []
    t_cmd = 0.0
    for t in steps:
        cmd = pos_cmd(t_cmd, 0.0005, vel_limit=0.003) if t_cmd == 0.0 or t - t_cmd >= 0.05 else None
        if cmd is not None:
            t_cmd = t
        out += rig.advance(t, cmd)
    return out


def test_realistic_rig_is_deterministic_for_a_seed_and_differs_between_seeds():
    params = replace(rig_params_for("1.1", disturbances=dm.Disturbances.all_on()))
    steps = [k * 0.01 for k in range(1, 151)]
    a = _telemetry(params, 3, steps)
    b = _telemetry(params, 3, steps)
    c = _telemetry(params, 4, steps)
    fa = [o.force_n for o in a if isinstance(o, ForceSample)]
    assert fa == [o.force_n for o in b if isinstance(o, ForceSample)]
    assert fa != [o.force_n for o in c if isinstance(o, ForceSample)]


def test_partition_of_the_steps_does_not_change_the_telemetry():
    params = rig_params_for("2.1", disturbances=dm.Disturbances.all_on())
    state0 = rig_initial_state(params, 7, start_pos_m=-0.001)
    cmd = pos_cmd(0.0, 0.0006, vel_limit=0.002)
    s1, out1 = rig_step(state0, cmd, 0.9, params)
    s2, first = rig_step(state0, cmd, 0.3137, params)
    s2, second = rig_step(s2, None, 0.9, params)
    f1 = [o.force_n for o in out1 if isinstance(o, ForceSample)]
    f2 = [o.force_n for o in first + second if isinstance(o, ForceSample)]
    assert f1 == f2 and s1.carriage_pos_m == s2.carriage_pos_m and s1.flicker == s2.flicker


def test_gauge_counts_do_not_put_fz_on_one_lattice_and_noise_has_the_stated_size():
    sn = dm.SensorNoise()
    readings = np.array([dm.gauge_reading_n(sn, 1, k, 1.2345) for k in range(4000)])
    steps = np.unique(np.round(np.diff(np.sort(np.unique(readings))), 9))
    assert steps.min() < sn.count_n / 3  # many more distinct values than a 1/160 N lattice
    quant = sn.count_n ** 2 * np.mean(np.square(sn.gauge_weights)) / 12.0
    assert readings.std() == pytest.approx(math.sqrt(sn.white_std_n ** 2 + quant), rel=0.1)
    assert readings.mean() == pytest.approx(1.2345, abs=3e-4)
    # quantisation alone (no white noise): error bounded by half a count per channel
    q = replace(sn, white_std_n=0.0)
    err = np.array([dm.gauge_reading_n(q, 1, k, 0.01 * k) - 0.01 * k for k in range(500)])
    assert np.max(np.abs(err)) <= 0.5 * sum(q.count_n * w / math.sqrt(6) for w in q.gauge_weights) + 1e-12


def test_flicker_noise_is_stationary_with_the_stated_variance():
    sn = dm.SensorNoise(white_std_n=0.0)
    coef = dm.flicker_coefficients(sn, 100.0)
    state = dm.flicker_initial(sn, 5)
    values = []
    for k in range(60_000):
        state, v = dm.flicker_step(coef, state, 5, k)
        values.append(v)
    assert np.std(values) == pytest.approx(sn.flicker_std_n, rel=0.25)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-2e-5, 2e-5), st.floats(-5.0, 5.0)), min_size=1, max_size=200))
def test_backlash_offset_stays_inside_the_play(moves):
    ls = dm.LeadScrew()
    o = 0.0
    for step, load in moves:
        o = dm.backlash_offset(ls, o, step, load, 2.5, 0.0, 300.0)
        assert -ls.backlash_m / 2 - 1e-15 <= o <= ls.backlash_m / 2 + 1e-15


def test_backlash_shows_only_where_friction_outweighs_the_tension():
    """One 6 g strip (≈1 N) is below the guide friction: the carriage crosses the play at the push."""
    only = dm.Disturbances.realistic().only("lead_screw")
    for pid, crosses in (("1.1", True), ("1.4", False)):
        params = rig_params_for(pid, disturbances=only)
        rig = SimRig(params, seed=0)
        offsets = []
        for k in range(1, 700):
            t = k * 0.01
            target = -0.001 if t < 2.5 else 0.0
            rig.advance(t, pos_cmd(t, target, vel_limit=0.001))
            offsets.append(rig.state.backlash_offset_m)
        span = max(offsets) - min(offsets)
        half = params.disturbances.lead_screw.backlash_m / 2
        if crosses:
            assert span == pytest.approx(2 * half, rel=1e-6)
        else:
            assert span == 0.0 and offsets[0] == pytest.approx(half)


def test_frame_mode_discrete_step_matches_its_updfcn():
    fv = dm.FrameVibration()
    sys = control.nlsys(dm.frame_updfcn, dm.frame_outfcn, inputs=1, outputs=1, states=2,
                        params={"vibration": fv, "payload_mass_kg": 0.2})
    period = 5e-4
    t = np.arange(0, 400) * period
    u = np.full_like(t, 10.0)  # a held force: ZOH and the ODE see the same input
    res = control.input_output_response(sys, t, u, X0=[0.0, 0.0], solve_ivp_kwargs={"max_step": period / 4,
                                                                                     "rtol": 1e-9, "atol": 1e-13})
    (a00, a01, a10, a11), (b0, b1) = dm.frame_discrete(fv, period)
    y, v = 0.0, 0.0
    ys = [0.0]
    for k in range(len(t) - 1):
        y, v = a00 * y + a01 * v + b0 * u[k], a10 * y + a11 * v + b1 * u[k]
        ys.append(y)
    assert np.max(np.abs(np.array(ys) - res.states[0])) < 1e-3 * np.max(np.abs(res.states[0]))


def test_slow_relaxation_arm_is_exact_for_a_ramp():
    from sim_plant.tissue import slow_arm_step

    k, tau, v = 20.0, 15.0, 1e-3
    f = 0.0
    for _ in range(400):
        f = slow_arm_step(f, k, tau, v * 0.01, 0.01)
    assert f == pytest.approx(k * v * tau * (1 - math.exp(-4.0 / tau)), rel=1e-9)


def test_thermal_drift_is_slow():
    td = dm.ThermalDrift()
    slope = (dm.thermal_drift_n(td, 10.0) - dm.thermal_drift_n(td, 0.0)) / 10.0
    assert dm.thermal_drift_n(td, 0.0) == 0.0
    assert 0.0 < slope < 1e-4  # N/s: far below the tissue slopes (>= 0.15 N/s)


def test_interference_peaks_come_from_a_flat_older_window_and_eq11_removes_them():
    """Mechanism: every raw interference peak has |K_ba| far below |K_anew| (the pause before the push,
    the paper's record starts in it), and KR_opt is zero there (Eq. 11: |K_ba| < A blanks b samples)."""
    rec = run_protocol("2.1", seed=1)
    assert rec.t_s[0] == pytest.approx(rec.push_start_s - RECORD_LEAD_S, abs=0.011) and DWELL_S > RECORD_LEAD_S
    s = evaluate_record(rec, DetectorSettings(a=20, b=20), keep=True)
    c = s.analysis.curves
    raw = s.analysis.peaks_unoptimized.interference_indices
    assert len(raw) >= 1
    for i in raw:
        assert abs(c.k_ba[i]) < abs(c.k_anew[i]) / 5.0
        assert c.kr_opt[i] == 0.0 and (abs(c.k_ba[i]) < 0.1 or c.blanked[i] or c.k_ba[i] * c.k_anew[i] < 0)
    assert s.nip <= 1 and s.mip < 10.0 and s.detected
