"""The nonlinear components agree with the python-control LTI models in their linear region."""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest

from sim_plant import contact, lti, tissue
from sim_plant.contact import contact_stiffness_n_per_m
from sim_plant.experiments import PAPER_EXPERIMENTS, rig_params_for
from sim_plant.params import AxisParams, ContactParams, RigParams, TissueParams
from sim_plant.rig import SimRig
from sim_plant.tissue import make_specimen
from tests.sim_plant.conftest import vel_cmd


def test_tissue_dc_gain_and_high_frequency_gain():
    tp = TissueParams(n_strips=4, variability_cv=0.0)
    g = lti.tissue_tf(tp)
    k_static = tp.k_series_n_per_m * tp.k_kelvin_n_per_m / (tp.k_series_n_per_m + tp.k_kelvin_n_per_m)
    assert math.isclose(control.dcgain(g), -4 * k_static, rel_tol=1e-12)  # force falls as L grows
    hf = g(1j * 1e6)
    assert math.isclose(abs(hf), 4 * tp.k_series_n_per_m, rel_tol=1e-3)  # the series spring responds at once
    poles = control.poles(g)
    assert np.allclose(poles, -1.0 / tp.tau_s)


def test_tissue_nlsys_matches_tissue_tf():
    spec = make_specimen(TissueParams(n_strips=3, variability_cv=0.1), seed=4)
    sys_nl = control.nlsys(tissue.updfcn, tissue.outfcn, states=spec.n, inputs=1, outputs=1,
                           params=spec.as_params())
    # 5 ms steps: forced_response holds the input linearly between steps and the nlsys integrator
    # interpolates it; at 20 ms they differed by 2.2e-5 N with scipy 1.17 (2e-5 with older releases)
    t = np.linspace(0.0, 4.0, 801)
    u = 0.0015 * np.sin(2 * math.pi * 0.7 * t) + 0.0005 * t  # taut throughout
    res_nl = control.input_output_response(sys_nl, t, u, X0=np.array(spec.s0), solve_ivp_kwargs={
        "rtol": 1e-8, "atol": 1e-12})
    res_lti = control.forced_response(lti.tissue_tf(spec), t, u)
    f0 = tissue.outfcn(0.0, np.array(spec.s0), np.array([0.0]), spec.as_params())[0]
    # 3e-5 N of a ~1 N response (two fixes of one failure met here: the 5 ms grid alone passes 2e-5)
    np.testing.assert_allclose(res_nl.outputs - f0, res_lti.outputs, atol=3e-5)


def test_lockstep_tissue_matches_lti_for_an_arbitrary_motion(ideal):
    """The exact FOH stepping of the rig equals the LTI response to the same position ramp."""
    params = replace(ideal, tissue=TissueParams(n_strips=2, variability_cv=0.1))
    rig = SimRig(params, seed=3, start_pos_m=-0.003)
    times, forces, pos = [0.0], [rig.truth.sensor_force_n], [rig.truth.pos_m]
    for k in range(1, 301):
        t = k * 0.01
        v = 0.002 * math.sin(2 * math.pi * 0.5 * t)
        rig.advance(t, vel_cmd(t, v))
        times.append(rig.truth.t_s)
        forces.append(rig.truth.sensor_force_n)
        pos.append(rig.truth.pos_m)
    g = lti.tissue_tf(rig.state.specimen)
    # the kinematic axis is piecewise linear between ticks: simulate the LTI on the tick grid
    tt = np.arange(0, 3.0 + 1e-12, params.axis.servo_period_s)
    xx = np.interp(tt, times, pos)  # exact at the 10 ms points; linear in between as the axis moves
    res = control.forced_response(g, tt, xx - pos[0])
    got = np.interp(times, tt, res.outputs) + forces[0]
    np.testing.assert_allclose(forces, got, rtol=0, atol=1e-3)


def test_contact_nlsys_matches_contact_tf_while_closed():
    c = ContactParams(contact_pos_m=0.0, k_elastic_n_per_m=4e4, k_kelvin_n_per_m=4e4, eta_n_s_per_m=1.6e3)
    sys_nl = control.nlsys(contact.updfcn, contact.outfcn, states=1, inputs=1, outputs=1,
                           params=contact.as_params(c))
    t = np.linspace(0.0, 0.5, 201)
    u = 2e-4 * t / 0.5 + 5e-5 * np.sin(2 * math.pi * 5 * t) ** 2  # penetration >= 0 and loading
    res_nl = control.input_output_response(sys_nl, t, u, X0=[0.0], solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-13})
    res_lti = control.forced_response(lti.contact_tf(c), t, u)
    np.testing.assert_allclose(res_nl.outputs, res_lti.outputs, atol=1e-3)


def test_axis_servo_velocity_step_matches_lti():
    ap = AxisParams(encoder_resolution_m=1e-10, accel_limit_mps2=float("inf"))
    params = RigParams(tissue=TissueParams(variability_cv=0.0),
                       contact=ContactParams(contact_pos_m=0.04), axis=ap)
    rig = SimRig(params, seed=0, start_pos_m=0.0)
    v0, dv = 0.002, 0.001
    t = 0.0
    for k in range(1, 101):  # settle at constant speed (Coulomb friction constant)
        t = k * 0.01
        rig.advance(t, vel_cmd(t, v0))
    t_step = t
    tt, vv = [], []
    n = int(0.08 / ap.servo_period_s)
    for k in range(1, n + 1):
        tk = t_step + k * ap.servo_period_s
        rig.advance(tk, vel_cmd(tk, v0 + dv) if k == 1 else None)
        tt.append(tk - t_step)
        vv.append(rig.truth.vel_mps)
    # the drive holds its inputs over a tick (ZOH), and its acceleration feed-forward turns the
    # velocity step into a one-tick force pulse
    m = control.sample_system(lti.axis_servo_model(ap, "velocity"), ap.servo_period_s, method="zoh")
    ff = np.zeros(n + 1)
    ff[0] = ap.mass_kg * dv / ap.servo_period_s
    res = control.forced_response(m, np.arange(n + 1) * ap.servo_period_s, np.vstack([np.full(n + 1, dv), ff]))
    v_lti = np.asarray(res.outputs[1])[1:] + v0
    err = np.abs(np.array(vv) - v_lti)
    assert err.max() < 0.1 * dv  # discrete 2 kHz drive vs its continuous model
    assert abs(vv[-1] - (v0 + dv)) < 0.02 * dv


def test_axis_servo_model_is_stable_with_the_stiffest_contact():
    ap = AxisParams()
    k_max = lti.max_contact_stiffness_n_per_m()
    for mode in ("velocity", "position"):
        m = lti.axis_servo_model(ap, mode, load_stiffness_n_per_m=k_max)
        poles = control.poles(m)
        assert np.all(poles.real[np.abs(poles) > 1e-9] < 0)


def test_max_contact_stiffness_bounds_every_preset():
    k_max = lti.max_contact_stiffness_n_per_m()
    for pid in PAPER_EXPERIMENTS:
        for rig in ("realistic", "ideal"):
            assert rig_params_for(pid, rig=rig).contact.k_elastic_n_per_m <= k_max
    # the stiffest preset of either rig's calibration (1.1: frontal, shortest K-wires)
    assert k_max == pytest.approx(max(rig_params_for("1.1", rig=r).contact.k_elastic_n_per_m
                                      for r in ("realistic", "ideal")), rel=0.01)


def test_contact_stiffness_trends_with_geometry():
    ks = [contact_stiffness_n_per_m(12, a) for a in (30, 50, 70, 90)]
    assert ks == sorted(ks)  # lateral loading of the slender boss is softer
    ka = [contact_stiffness_n_per_m(a, 30) for a in (12, 24, 36, 48)]
    assert ka == sorted(ka)
    # frontal: the boss is far stiffer than the K-wires, the area hardly matters (paper's conclusion)
    assert contact_stiffness_n_per_m(48, 90) / contact_stiffness_n_per_m(12, 90) < 1.01


def test_open_loop_plant_model_is_consistent_with_the_component_tfs():
    from sim_plant import plant_model

    params = rig_params_for("1.4")
    sys_nl = plant_model.plant_nlsys(params, seed=0)
    p = sys_nl.params
    x_rest = plant_model.initial_state(params, seed=0)
    ft0 = plant_model.forces(x_rest, p)[0]
    # at rest at contact, the motor holding the tissue tension is an equilibrium
    np.testing.assert_allclose(plant_model.updfcn(0.0, x_rest, np.array([-ft0]), p), 0.0, atol=1e-12)
    # linearised while moving away from the bone: mass + viscous friction + the tissue's F/L
    x0 = x_rest.copy()
    x0[0], x0[1] = -0.002, -0.002
    lin = control.linearize(sys_nl, x0, [0.0])
    g_t = lti.tissue_tf(make_specimen(params.tissue, 0, start_pos_m=params.contact.contact_pos_m))
    m, b = params.axis.mass_kg, params.axis.viscous_n_s_per_m
    expected = 1 / (control.tf([m, b, 0.0], [1.0]) - g_t)
    for w in (0.3, 3.0, 30.0, 300.0):
        got = control.evalfr(lin[1, 0], 1j * w)  # motor_force -> pos
        assert got == pytest.approx(control.evalfr(expected, 1j * w), rel=1e-4)
