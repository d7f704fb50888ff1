"""The open-loop rig as one continuous model (python-control convention).

State ``[x, v, s_1 … s_n, d]``: carriage position and velocity, each strip's
Kelvin elongation (:mod:`sim_plant.tissue`) and the contact chain's Kelvin
compression (:mod:`sim_plant.contact`). Input ``[motor_force_n]``. Outputs
``[fz_n, pos_m, vel_mps]`` with ``fz_n`` the sensor's Fz (tissue − contact −
payload inertia).

This is what a controller designer wraps with ``control.nlsys`` (or
linearises with ``control.linearize``) to put their own servo or admittance
law around the rig; the lockstep simulator integrates the same equations with
the drive's discrete servo, stick-slip friction and exact viscoelastic steps.
Coulomb friction is smoothed (tanh over ``v_smooth``) so ODE solvers cope.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_plant.contact import contact_force
from sim_plant.params import RigParams
from sim_plant.tissue import TissueSpecimen, make_specimen


def plant_params(params: RigParams, specimen: TissueSpecimen | None = None, seed: int = 0,
                 v_smooth_mps: float = 1e-4) -> dict[str, Any]:
    """The ``params`` dict of :func:`updfcn` / :func:`outfcn` for a rig (and its drawn strips)."""
    spec = specimen or make_specimen(params.tissue, seed, start_pos_m=params.contact.contact_pos_m)
    ap, cp = params.axis, params.contact
    return {
        "mass": ap.mass_kg, "payload": ap.payload_mass_kg, "viscous": ap.viscous_n_s_per_m,
        "coulomb": ap.coulomb_n, "v_smooth": v_smooth_mps,
        "k_series": np.array(spec.k_series), "k_kelvin": np.array(spec.k_kelvin), "eta": np.array(spec.eta),
        "e_offset": np.array(spec.e_offset), "n": spec.n,
        "ke": cp.k_elastic_n_per_m, "kk": cp.k_kelvin_n_per_m, "eta_c": cp.eta_n_s_per_m, "xc": cp.contact_pos_m,
    }


def initial_state(params: RigParams, specimen: TissueSpecimen | None = None, seed: int = 0,
                  pos_m: float | None = None) -> NDArray[np.float64]:
    """At rest at the start position (default: at contact), strips at their initial tension."""
    spec = specimen or make_specimen(params.tissue, seed, start_pos_m=params.contact.contact_pos_m)
    x0 = params.contact.contact_pos_m if pos_m is None else pos_m
    return np.concatenate(([x0, 0.0], np.array(spec.s0), [0.0]))


def forces(x: NDArray[np.float64], p: dict[str, Any]) -> tuple[float, float, NDArray[np.float64]]:
    """(tissue tension N, contact push N, strip states) of a state."""
    n = p["n"]
    pos = float(x[0])
    s = x[2:2 + n]
    e = p["e_offset"] - pos
    ft = float(np.sum(np.maximum(p["k_series"] * (e - s), 0.0)))
    fc = contact_force(p["ke"], pos, p["xc"], float(x[2 + n]))
    return ft, fc, s


def updfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    p = params
    n = p["n"]
    pos, vel = float(x[0]), float(x[1])
    ft, fc, s = forces(x, p)
    fm = float(np.asarray(u).reshape(-1)[0])
    friction = p["coulomb"] * math.tanh(vel / p["v_smooth"]) + p["viscous"] * vel
    acc = (fm + ft - fc - friction) / p["mass"]
    e = p["e_offset"] - pos
    ds = (p["k_series"] * (e - s) - p["k_kelvin"] * s) / p["eta"]
    d = float(x[2 + n])
    dd = (fc - p["kk"] * d) / p["eta_c"]
    return np.concatenate(([vel, acc], ds, [dd]))


def outfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    p = params
    ft, fc, _ = forces(x, p)
    acc = float(updfcn(t, x, u, p)[1])
    return np.array([ft - fc - p["payload"] * acc, float(x[0]), float(x[1])])


def plant_nlsys(params: RigParams, specimen: TissueSpecimen | None = None, seed: int = 0,
                v_smooth_mps: float = 1e-4) -> Any:
    """``control.nlsys`` of the open-loop rig: input ``motor_force``, outputs ``fz``, ``pos``, ``vel``."""
    import control

    p = plant_params(params, specimen, seed, v_smooth_mps)
    states = ["x", "v", *[f"s{i}" for i in range(p["n"])], "d_contact"]
    return control.nlsys(updfcn, outfcn, inputs=["motor_force"], outputs=["fz", "pos", "vel"], states=states,
                         params=p, name="rig")
