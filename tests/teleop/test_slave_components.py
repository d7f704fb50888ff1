"""Pure slave components: configuration, Kalman estimator, admittance law, velocity shaping, clamp."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from teleop.core.errors import ConfigError
from teleop.slave.admittance import Admittance, admittance_outfcn, admittance_updfcn
from teleop.slave.clamp import CollisionClamp
from teleop.slave.config import (
    AdmittanceParams,
    ClampParams,
    EstimatorParams,
    LimitParams,
    SlaveConfig,
    load_config,
)
from teleop.slave.estimator import ForceEstimator, filterpy_filter, kf_init, kf_update, steady_state_gain
from teleop.slave.limits import rate_limit, shape_velocity


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: AdmittanceParams(mass_kg=0.0), ("mass_kg", "kg")),
        (lambda: AdmittanceParams(damping_n_s_per_m=-1.0), ("damping_n_s_per_m", "N·s/m")),
        (lambda: LimitParams(max_decel_mps2=math.nan), ("max_decel_mps2", "m/s²")),
        (lambda: LimitParams(max_accel_mps2=0.4, max_decel_mps2=0.3), ("max_decel_mps2", "max_accel_mps2")),
        (lambda: LimitParams(pos_min_m=0.01, pos_max_m=0.0), ("pos_max_m", "m")),
        (lambda: LimitParams(force_limit_n=0.0), ("force_limit_n", "N")),
        (lambda: ClampParams(release_retract_m=0.0), ("release_retract_m", "m")),
        (lambda: EstimatorParams(noise_n=0.0), ("noise_n", "N")),
        (lambda: SlaveConfig(sensor_rate_hz=300.0), ("sensor_rate_hz", "Hz")),
        (lambda: SlaveConfig(sensor_latency_s=0.01, sensor_latency_max_s=0.005), ("sensor_latency_s", "s")),
        (lambda: SlaveConfig(hold_mode="brake"), ("hold_mode",)),
    ],
)
def test_bad_config_names_field_and_unit(make, words) -> None:
    with pytest.raises(ConfigError) as err:
        make()
    for w in words:
        assert w in str(err.value)


def test_config_files_toml_and_json(tmp_path) -> None:
    toml = tmp_path / "slave.toml"
    toml.write_text('control_rate_hz = 1000\ndetector = "paper"\ndetector_threshold = 12\n[admittance]\ndamping_n_s_per_m = 2500\n')
    cfg = load_config(toml)
    assert cfg.admittance.damping_n_s_per_m == 2500.0
    assert cfg.detector == "paper" and cfg.detector_threshold == 12.0
    js = tmp_path / "slave.json"
    js.write_text(json.dumps(cfg.to_json_dict()))
    assert load_config(js) == cfg
    bad = tmp_path / "bad.toml"
    bad.write_text("[limits]\nmax_speed = 1\n")
    with pytest.raises(ConfigError, match=r"unknown setting limits.max_speed"):
        load_config(bad)
    bad.write_text("[limits]\nmax_decel_mps2 = -1\n")
    with pytest.raises(ConfigError, match=r"bad.toml: limits.max_decel_mps2 = -1"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")


# ------------------------------------------------------------------------ estimator


def test_hand_written_kalman_equals_filterpy() -> None:
    p = EstimatorParams()
    dt = 0.01
    rng = np.random.default_rng(1)
    t = np.arange(300) * dt  # (filterpy uses the nominal dt; large stamps would differ by their rounding)
    z = 4.8 - 0.5 * (t - t[0]) + np.where(t - t[0] > 2.0, -40.0 * (t - t[0] - 2.0), 0.0)
    z = z + rng.normal(0.0, 0.005, t.size)
    kf = filterpy_filter(p, dt, t[0], z[0])
    st = kf_init(t[0], z[0], p)
    for ti, zi in zip(t[1:], z[1:]):
        kf.predict()
        kf.update(zi)
        st = kf_update(st, ti, zi, p)
        assert st.f_n == pytest.approx(kf.x[0, 0], rel=1e-9, abs=1e-9)
        assert st.rate_n_s == pytest.approx(kf.x[1, 0], rel=1e-9, abs=1e-7)
        assert st.p00 == pytest.approx(kf.P[0, 0], rel=1e-7)
        assert st.p11 == pytest.approx(kf.P[1, 1], rel=1e-7)
    # the running gain has converged to the steady-state gain the stability proof uses
    k = steady_state_gain(p, dt)
    s = st.p00  # a-posteriori; recover the a-priori gain from one more predict
    pp00 = s + 2 * dt * st.p01 + dt * dt * st.p11 + p.jerk_psd_n2_s3 * dt**3 / 3
    pp01 = st.p01 + dt * st.p11 + p.jerk_psd_n2_s3 * dt**2 / 2
    assert pp00 / (pp00 + p.noise_n**2) == pytest.approx(k[0], rel=1e-6)
    assert pp01 / (pp00 + p.noise_n**2) == pytest.approx(k[1], rel=1e-6)


def test_estimate_between_samples_is_a_prediction_not_a_stair() -> None:
    est = ForceEstimator(EstimatorParams())
    for i in range(200):
        est.update(i * 0.01, 5.0 - 2.0 * i * 0.01)  # a clean ramp, -2 N/s
    last = 5.0 - 2.0 * 199 * 0.01
    assert est.predict(0.0) == pytest.approx(last, abs=1e-3)
    assert est.predict(0.005) == pytest.approx(last - 0.01, abs=1e-3)  # half a period later
    hold = ForceEstimator(EstimatorParams(extrapolate=False))
    hold.update(0.0, 1.0)
    assert hold.predict(0.005) == 1.0


# ------------------------------------------------------------------------ admittance


def test_discrete_admittance_matches_continuous_law() -> None:
    """The loop's exact-ZOH recursion equals python-control's simulation of updfcn."""
    import control

    p = AdmittanceParams(mass_kg=3.0, damping_n_s_per_m=2000.0)
    T = 0.001
    adm = Admittance(p, T)
    vs = []
    for _ in range(20):
        v = adm.free_velocity(10.0)
        adm.commit(v)
        vs.append(v)
    sys = control.nlsys(admittance_updfcn, admittance_outfcn, states=2, inputs=2, outputs=1,
                        params={"mass_kg": 3.0, "damping_n_s_per_m": 2000.0})
    t = np.arange(21) * T
    resp = control.input_output_response(sys, t, np.vstack([np.full(t.size, 10.0), np.zeros(t.size)]),
                                         solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-13})
    assert np.allclose(vs, np.atleast_2d(resp.outputs)[0, 1:], rtol=1e-6, atol=1e-12)
    assert vs[-1] == pytest.approx(10.0 / 2000.0 * (1 - math.exp(-2000.0 * 0.02 / 3.0)), rel=1e-9)


def test_rate_limits_bound_every_step() -> None:
    lim = LimitParams()
    T = 0.001
    v = 0.009
    seq = [v]
    for _ in range(40):
        v = rate_limit(-0.005, v, lim, T)  # stop, then reverse
        seq.append(v)
    d = np.diff(seq)
    assert np.all(np.abs(d) <= lim.max_decel_mps2 * T + 1e-15)
    pos = np.array(seq) > 0
    # while still moving forward the speed falls at exactly the deceleration limit
    assert np.allclose(d[: int(pos.sum()) - 1], -lim.max_decel_mps2 * T)
    # speeding up in reverse obeys the acceleration limit
    neg = [x for x in seq if x < 0]
    assert np.all(np.abs(np.diff(neg)) <= lim.max_accel_mps2 * T + 1e-15)


def test_soft_limit_braking_curve_stops_before_the_limit() -> None:
    lim = LimitParams(pos_max_m=0.002)
    T = 0.001
    x, v = 0.0, 0.0
    for _ in range(3000):
        v = shape_velocity(lim.max_speed_mps, v, x, math.inf, -math.inf, lim, T)
        x += v * T
    assert x <= lim.pos_max_m + 1e-6
    assert v == pytest.approx(0.0, abs=1e-4)


# ----------------------------------------------------------------------------- clamp


def test_clamp_latches_and_releases_only_on_operator_action() -> None:
    c = CollisionClamp(ClampParams(release_retract_m=0.002))
    assert c.upper_bound_mps() == math.inf
    assert c.engage(1.0, 0.010, -3.0, 42.0)
    assert not c.engage(1.1, 0.011, -5.0, 50.0)  # latched: the first event stands
    assert c.upper_bound_mps() == 0.0
    assert c.should_release(0.0095, False, False) == ""
    assert c.should_release(0.0095, True, True) == ""  # acknowledge while still pushing: refused
    assert c.should_release(0.0095, True, False) == "acknowledge"
    assert c.should_release(0.0079, False, True) == "retract"
    c.release("retract")
    assert not c.engaged and c.released_by == "retract"


# ------------------------------------------------------------------------ supervisor


def test_state_machine_transitions() -> None:
    from teleop.protocol.messages import SafetyState as S
    from teleop.slave.faults import Fault as F
    from teleop.slave.supervisor import hold_bounds, next_state

    none: set = set()
    # enable: fresh press, nothing active, telemetry there
    assert next_state(S.DISABLED, none, none, True, False, True) == (S.FOLLOWING, "enabled")
    assert next_state(S.DISABLED, none, none, True, True, True) == (S.COLLISION_CLAMPED, "enabled")
    assert next_state(S.DISABLED, none, none, False, False, True) == (S.DISABLED, "")
    assert next_state(S.DISABLED, none, none, True, False, False) == (S.DISABLED, "")
    # a FAULT-class condition only refuses the enable while DISABLED; an event always faults
    assert next_state(S.DISABLED, {F.PLANT_LINK_LOST}, none, True, False, True) == (S.DISABLED, "")
    assert next_state(S.DISABLED, none, {F.PLANT_FAULT}, True, False, True) == (S.FAULT, "fault")
    assert next_state(S.FOLLOWING, {F.PLANT_LINK_LOST}, none, False, False, True) == (S.FAULT, "fault")
    # HOLD on any fault; resume only on a fresh press with conditions gone
    assert next_state(S.FOLLOWING, {F.HEARTBEAT_LOST}, none, False, False, True) == (S.HOLD, "hold")
    assert next_state(S.COLLISION_CLAMPED, none, {F.FORCE_INVALID}, False, True, True) == (S.HOLD, "hold")
    assert next_state(S.HOLD, {F.HEARTBEAT_LOST}, none, True, False, True) == (S.HOLD, "")
    assert next_state(S.HOLD, none, {F.FORCE_INVALID}, False, False, True) == (S.HOLD, "")
    assert next_state(S.HOLD, none, {F.FORCE_INVALID}, True, True, True) == (S.COLLISION_CLAMPED, "resumed")
    assert next_state(S.FAULT, none, none, True, False, True) == (S.FAULT, "")
    # relief directions
    lim = LimitParams(pos_min_m=-0.01, pos_max_m=0.01)
    assert hold_bounds({F.FORCE_LIMIT}, -31.0, 0.0, lim) == (-math.inf, 0.0)  # compression: away only
    assert hold_bounds({F.FORCE_LIMIT}, 31.0, 0.0, lim) == (0.0, math.inf)  # tension: along the pull
    assert hold_bounds({F.FORCE_LIMIT, F.HEARTBEAT_LOST}, -31.0, 0.0, lim) == (0.0, 0.0)
    assert hold_bounds({F.POSITION_LIMIT}, 0.0, 0.011, lim) == (-math.inf, 0.0)
    assert hold_bounds({F.POSITION_LIMIT}, 0.0, -0.011, lim) == (0.0, math.inf)
