"""The stability proof (docs/stability.md): lifted multirate loop, margins, passivity, refusal."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from plant.description import REFERENCE_RIG
from teleop.core.errors import ConfigError
from teleop.slave import stability as st
from teleop.slave.admittance import Admittance
from teleop.slave.config import AdmittanceParams, SlaveConfig
from teleop.slave.estimator import ForceEstimator


@pytest.fixture(scope="module")
def report() -> st.StabilityReport:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return st.check_stability(SlaveConfig())


def test_default_configuration_is_proven_over_the_whole_stiffness_range(report) -> None:
    from sim_plant.lti import max_contact_stiffness_n_per_m

    assert report.ok, report.reason
    assert report.k_max_n_per_m == pytest.approx(max_contact_stiffness_n_per_m())
    stiffest = max(c.stiffness_n_per_m for c in report.cases)
    assert stiffest >= 2.0 * report.k_max_n_per_m  # the rig's highest contact stiffness, with margin 2
    names = {c.environment for c in report.cases}
    assert "free" in names and any(n.startswith("tissue") for n in names)
    latencies = {c.latency_s for c in report.cases}
    assert {0.0, SlaveConfig().sensor_latency_max_s} <= latencies
    for c in report.cases:
        assert c.spectral_radius < 1.0, c
        assert c.gain_margin_db >= st.MIN_GAIN_MARGIN_DB, c
        assert c.phase_margin_deg >= st.MIN_PHASE_MARGIN_DEG, c
    # the contact cases really have a crossover (the margins are not vacuous)
    assert any(math.isfinite(c.phase_margin_deg) and c.stiffness_n_per_m > 1e4 for c in report.cases)


def test_admittance_is_passive(report) -> None:
    assert report.passivity_min_re > 0.0
    assert report.passivity_min_re_continuous > 0.0
    d, c = st.passivity(SlaveConfig(admittance=AdmittanceParams(stiffness_n_per_m=500.0)))
    assert d >= 0.0 and c >= 0.0


def _stiffest(config: SlaveConfig) -> tuple[st.Environment, object]:
    env = st.environments(REFERENCE_RIG.environment.contact_stiffness_max_n_per_m)[-1]
    return env, REFERENCE_RIG.drive


def test_gain_margin_agrees_with_closed_loop_eigenvalues() -> None:
    """Scaling the loop by the reported gain margin puts a closed-loop pole on the unit circle."""
    cfg = SlaveConfig()
    env, axis = _stiffest(cfg)
    L = st.lifted_loop(cfg, axis, env, cfg.sensor_latency_max_s)
    gm_db, pm_deg = st.margins(L)
    g = 10 ** (gm_db / 20.0)
    A, B, C = (np.asarray(m) for m in (L.A, L.B, L.C))

    def rho(k: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(A - k * B @ C))))

    assert rho(0.98 * g) < 1.0 < rho(1.02 * g)
    assert 45.0 <= pm_deg < 180.0


def test_lifted_model_is_the_code_the_slave_runs() -> None:
    """Time-domain simulation of the real estimator + admittance on the linear rig = lifted prediction."""
    cfg = SlaveConfig()
    env, axis = _stiffest(cfg)
    T, N = cfg.control_period_s, cfg.substeps
    d = round(cfg.sensor_latency_s / T)
    plant = st.sampled_plant(axis, env, T)
    Ap, Bp, Cp = (np.asarray(m) for m in (plant.A, plant.B, plant.C))
    est = ForceEstimator(cfg.estimator)
    adm = Admittance(cfg.admittance, T)
    x = np.zeros((Ap.shape[0], 1))
    adm.v = 0.005  # an initial push at 5 mm/s into the contact
    samples = []
    sample_rx = None
    pending = None
    states = []
    n0 = 300
    for k in range(400 * N):
        if k == n0 * N:
            adm.v += 0.005  # kick again once the Kalman gain has converged to its steady state
        if k % N == 0:
            pending = (k * T, float((Cp @ x)[0, 0]))  # the sensor samples the load
            samples.append(pending[1])
            states.append((x.copy(), adm.v, est.state))
        if pending is not None and k % N == d:
            est.update(*pending)
            sample_rx = k * T
            pending = None
        f_hat = est.predict((k * T - sample_rx) + cfg.sensor_latency_s) if sample_rx is not None else 0.0
        v = adm.free_velocity(-f_hat)  # F_cmd = 0; the load is the measured variable
        adm.commit(v)
        x = Ap @ x + Bp * v
    # after the Kalman gain has converged, the lifted closed loop predicts every further sample
    L = st.lifted_loop(cfg, axis, env, cfg.sensor_latency_s)
    Phi, Gam, C = (np.asarray(m) for m in (L.A, L.B, L.C))
    xs, v0, kf = states[n0]
    X = np.concatenate([xs.ravel(), [v0, kf.f_n, kf.rate_n_s]])
    pred = []
    for _ in range(60):
        y = float((C @ X)[0])
        pred.append(y)
        X = (Phi - Gam @ C) @ X
    got = np.array(samples[n0:n0 + 60])
    scale = np.max(np.abs(got))
    assert scale > 1e-3  # something happens
    assert np.max(np.abs(np.array(pred) - got)) < 1e-6 * scale + 1e-9


def test_configuration_outside_the_proven_region_is_refused(monkeypatch, tmp_path) -> None:
    weak = SlaveConfig(admittance=AdmittanceParams(mass_kg=3.0, damping_n_s_per_m=200.0))
    env, axis = _stiffest(weak)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bad = st.check_stability(weak, envs=[env])
    assert not bad.ok
    assert "contact" in bad.reason and "margin" in bad.reason
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(st, "check_stability", lambda *a, **k: bad)
    with pytest.raises(ConfigError, match="outside the proven stable region: contact"):
        st.require_stable(weak)


def test_the_runtime_proof_equals_python_controls() -> None:
    """The slave proves on numpy/scipy alone (it loads no python-control, no matplotlib); the same loop
    built with control.interconnect / pade / sample_system and margins by control.stability_margins
    (teleop.studies.stability) gives the same answer in every case of the proof."""
    import control

    from teleop.studies import stability as studies

    cfg = SlaveConfig()
    env, axis = _stiffest(cfg)
    plant, plant_c = st.plant_model(axis, env), studies.plant_model_control(axis, env)
    w = np.geomspace(1.0, 2e4, 60)
    mine = np.array([(plant.C @ np.linalg.solve(1j * x * np.eye(plant.nstates) - plant.A, plant.B))[0, 0]
                     for x in w]) + plant.D[0, 0]
    np.testing.assert_allclose(mine, np.asarray(plant_c(1j * w)).ravel(), rtol=1e-9)
    sampled, sampled_c = st.sampled_plant(axis, env, cfg.control_period_s), control.sample_system(
        plant_c, cfg.control_period_s, method="zoh")
    z = np.exp(1j * w * cfg.control_period_s)
    got = np.array([(sampled.C @ np.linalg.solve(zz * np.eye(sampled.nstates) - sampled.A, sampled.B))[0, 0]
                    for zz in z])
    np.testing.assert_allclose(got, np.asarray(sampled_c(z)).ravel(), rtol=1e-8)
    cases = studies.cross_check(cfg)
    assert len(cases) == 45
    for c in cases:
        assert c.max_margin_difference < 1e-3, c  # dB and degrees
        assert c.spectral_radius_difference < 1e-9, c
