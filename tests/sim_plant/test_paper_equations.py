"""The ideal bench reproduces the paper's closed forms (Eq. 2 before contact, Eq. 5 after)."""

from __future__ import annotations

import math

import numpy as np

from plant.interface import ForceSample
from sim_plant.contact import eq5_force
from sim_plant.rig import SimRig
from sim_plant.tissue import eq2_force
from tests.sim_plant.conftest import ideal_params, vel_cmd

V = 0.001  # m/s, the paper's 1 mm/s


def _run(params, duration_s: float, v: float = V):
    rig = SimRig(params, seed=0, start_pos_m=0.0)
    out = rig.advance(0.0, vel_cmd(0.0, v))
    t, f = [], []
    # keep the command fresh (100 Hz) so the drive's timeout never fires
    for k in range(1, int(round(duration_s / 0.01)) + 1):
        out += rig.advance(k * 0.01, vel_cmd(k * 0.01, v))
    for o in out:
        if isinstance(o, ForceSample):
            t.append(o.t_s)
            f.append(o.force_n)
    return rig, np.array(t), np.array(f)


def test_constant_speed_before_contact_matches_eq2():
    params = ideal_params(n_strips=3, gap_m=0.01)
    rig, t, f = _run(params, 3.0)
    tp = params.tissue
    k_t, eta = 3 * tp.k_series_n_per_m, 3 * tp.eta_n_s_per_m  # identical strips in parallel
    expected = eq2_force(t, 3 * tp.initial_tension_n, k_t, eta, V)
    rel = np.abs(f - expected) / np.abs(expected)
    assert rel.max() < 1e-6
    assert f[0] == 3 * tp.initial_tension_n
    assert np.all(np.diff(f) < 0)  # pushing toward contact: the force falls
    assert not rig.truth.in_contact


def test_constant_speed_after_contact_matches_eq5():
    gap = 0.0020
    params = ideal_params(n_strips=1, gap_m=gap)
    rig, t, f = _run(params, 2.5)
    t0 = gap / V
    assert math.isclose(rig.truth.contact_time_s, t0, rel_tol=1e-9)
    c, tp = params.contact, params.tissue
    tissue = eq2_force(t, tp.initial_tension_n, tp.k_series_n_per_m, tp.eta_n_s_per_m, V)
    contact = eq5_force(t - t0, c.k_elastic_n_per_m, c.eta_n_s_per_m, V)
    after = t > t0 + 0.005
    expected = tissue + contact
    rel = np.abs(f[after] - expected[after]) / np.abs(expected[after])
    assert rel.max() < 1e-6
    # the contact part alone is Eq. 5 (the paper neglects the tissue after contact)
    truth = rig.truth
    expected_contact = -eq5_force(truth.t_s - t0, c.k_elastic_n_per_m, c.eta_n_s_per_m, V)
    assert math.isclose(truth.contact_force_n, expected_contact, rel_tol=1e-6)
    # Eq. 6 at t0+: the slope jumps to −K_m·v; Eq. 7's ratio follows
    before = (t > t0 - 0.2) & (t < t0)
    assert np.all(np.abs(f[before] - tissue[before]) <= 1e-6 * np.abs(tissue[before]))


def test_contact_onset_inside_a_substep_is_located_exactly():
    # a gap that is not a multiple of the sub-step travel
    gap = 0.0013337
    params = ideal_params(n_strips=1, gap_m=gap)
    rig, t, f = _run(params, 1.6)
    assert math.isclose(rig.truth.contact_time_s, gap / V, rel_tol=1e-9)
    c = params.contact
    assert math.isclose(rig.truth.contact_force_n,
                        -eq5_force(rig.truth.t_s - gap / V, c.k_elastic_n_per_m, c.eta_n_s_per_m, V), rel_tol=1e-6)
