"""Linear models of the rig for controller design (python-control).

All models are linearised at an operating point where the nonlinear parts
are inactive: tissue taut, contact closed (for :func:`contact_tf`), the axis
moving (Coulomb friction then is a constant force the servo's integrator
rejects; it drops out of the incremental model) and no force saturation.

Sign convention (plant/interface.py): the input displacement is along +x
(toward the proximal fragment, the paper's L); the output is the change of
the sensor's Fz, so both transfer functions have a *negative* DC gain.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from plant.description import three_element_coefficients
from sim_plant.contact import (ANGLE_RANGE_DEG, AREA_RANGE_MM2, BoneGeometry, contact_stiffness_n_per_m)
from sim_plant.params import AxisParams, ContactParams, RigParams, TissueParams
from sim_plant.tissue import TissueSpecimen


def _control() -> Any:
    import control

    return control


def _three_element_tf(ks: float, kk: float, eta: float) -> Any:
    """ΔF/Δx = −ks·(kk + η·s) / (ks + kk + η·s)."""
    ct = _control()
    return ct.tf(*three_element_coefficients(ks, kk, eta))


def tissue_tf(params: RigParams | TissueParams | TissueSpecimen) -> Any:
    """F/L of Eq. 1 for the whole tissue (N/m), as a ``control.TransferFunction``.

    A :class:`TissueSpecimen` gives the sum over its individual strips; the
    parameters give ``n_strips`` nominal strips.
    """
    ct = _control()
    if isinstance(params, RigParams):
        params = params.tissue
    if isinstance(params, TissueSpecimen):
        total = None
        for ks, kk, eta in zip(params.k_series, params.k_kelvin, params.eta):
            g = _three_element_tf(ks, kk, eta)
            total = g if total is None else ct.parallel(total, g)
        return total
    g = _three_element_tf(params.k_series_n_per_m, params.k_kelvin_n_per_m, params.eta_n_s_per_m)
    return g * params.n_strips


def contact_tf(params: RigParams | ContactParams) -> Any:
    """ΔFz/Δx of the closed contact (Eq. 4), N/m, as a ``control.TransferFunction``."""
    c = params.contact if isinstance(params, RigParams) else params
    return _three_element_tf(c.k_elastic_n_per_m, c.k_kelvin_n_per_m, c.eta_n_s_per_m)


def axis_servo_model(params: RigParams | AxisParams, mode: str = "velocity", load_stiffness_n_per_m: float = 0.0,
                     load_damping_n_s_per_m: float = 0.0) -> Any:
    """Continuous-time closed loop of the drive (PID + velocity filter + carriage).

    Parameters
    ----------
    params : RigParams or AxisParams
    mode : {"velocity", "position"}
        ``"velocity"``: inputs ``v_ref`` (m/s) and ``f_ext`` (N); the drive's
        position reference integrates ``v_ref``. ``"position"``: inputs
        ``x_ref`` (m) and ``f_ext`` (N), no velocity feed-forward (a setpoint
        applied directly to the servo, i.e. behind the trajectory generator).
    load_stiffness_n_per_m, load_damping_n_s_per_m : float
        A spring/damper to ground on the carriage (e.g. the linearised tissue
        or contact).

    Returns
    -------
    control.StateSpace
        Outputs ``pos`` (m), ``vel`` (m/s), ``motor_force`` (N). The discrete
        drive's one-tick delay is not modelled (its phase loss at the 40 Hz
        bandwidth is ≈ 3.6° at 2 kHz).
    """
    ct = _control()
    ap = params.axis if isinstance(params, RigParams) else params
    kp, kd, ki = ap.gains()
    m = ap.mass_kg
    b = ap.viscous_n_s_per_m + load_damping_n_s_per_m
    k = load_stiffness_n_per_m
    wf = 2.0 * math.pi * ap.vel_filter_hz
    # states: x, v, integ, v_f, (x_ref)
    if mode == "velocity":
        a, bm, c, d = ap.drive_model().velocity_servo(load_stiffness_n_per_m, load_damping_n_s_per_m)
        inputs = ["v_ref", "f_ext"]
        states = ["x", "v", "integ", "v_f", "x_ref"]
    elif mode == "position":
        a = np.array([
            [0.0, 1.0, 0.0, 0.0],
            [(-kp - k) / m, -b / m, ki / m, -kd / m],
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, wf, 0.0, -wf],
        ])
        bm = np.array([[0.0, 0.0], [kp / m, 1.0 / m], [1.0, 0.0], [0.0, 0.0]])
        c = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [-kp, 0, ki, -kd]])
        d = np.array([[0.0, 0.0], [0.0, 0.0], [kp, 0.0]])
        inputs = ["x_ref", "f_ext"]
        states = ["x", "v", "integ", "v_f"]
    else:
        from teleop.core.errors import ConfigError

        raise ConfigError(f"mode = {mode!r}: must be 'velocity' or 'position'")
    return ct.ss(a, bm, c, d, inputs=inputs, outputs=["pos", "vel", "motor_force"], states=states,
                 name=f"axis_servo_{mode}")


def max_contact_stiffness_n_per_m(areas_mm2: Iterable[float] = AREA_RANGE_MM2,
                                  angles_deg: Iterable[float] = ANGLE_RANGE_DEG,
                                  geometries: Iterable[BoneGeometry] | None = None) -> float:
    """Largest instantaneous contact stiffness K_m (N/m) over the rig's ranges.

    Evaluated on a grid spanning the area and angle ranges (the stiffness is
    monotone in both, so the grid ends bound it) for every specimen fixation
    of :mod:`sim_plant.experiments` — of both rigs' calibrations, realistic
    and ideal, so a proof covers whichever rig runs — unless ``geometries``
    is given.
    """
    if geometries is None:
        from sim_plant.experiments import CALIBRATION, CALIBRATION_IDEAL

        lengths = sorted(set(CALIBRATION.kwire_free_length_m) | set(CALIBRATION_IDEAL.kwire_free_length_m))
        geometries = [BoneGeometry(kwire_free_length_m=length) for length in lengths]
    a_lo, a_hi = min(areas_mm2), max(areas_mm2)
    g_lo, g_hi = min(angles_deg), max(angles_deg)
    best = 0.0
    for geom in geometries:
        for area in np.linspace(a_lo, a_hi, 7):
            for angle in np.linspace(g_lo, g_hi, 7):
                best = max(best, contact_stiffness_n_per_m(float(area), float(angle), geom))
    return best
