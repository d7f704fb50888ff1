"""Unilateral bone-on-bone contact (paper Eq. 4–5) and its stiffness from geometry.

Element
-------
The contact chain (proximal boss, polished contact faces, both K-wire
fixations) is the paper's three-element model: a spring ``ke`` (K_m, the
instantaneous stiffness) in series with a Kelvin element (``kk`` ∥ ``eta``).
With the penetration ``p = pos − contact_pos`` (> 0: gap closed) and the Kelvin
compression ``d`` as state::

    F_c = ke · max(0, max(p, 0) − d)          dd/dt = (F_c − kk·d) / eta

so the contact pushes only while the gap is closed and the chain is loaded;
it never pulls. ``F_c`` is the magnitude of the push on the distal fragment;
it enters the sensor's Fz with a minus sign (plant/interface.py).

Stiffness from geometry (derivation in docs/sim_plant.md)
--------------------------------------------------------
The boss is a segment of the cortical ring, ``t`` = 3 mm thick, arc length
``L = A / t``, height ``h`` = 25 mm (paper Sec. 3.3, Fig. 8). Axially it is a
bar, ``k_ax = E·A / h``; laterally a cantilever bent in the plane of the arc,
``k_lat = 3·E·(t·L³/12) / l³``, loaded at the centroid of the inclined face
(``l = h − L·cot θ / 2``). With the collision faces inclined at the
collision angle θ (90° = frontal) and frictionless (polished) faces, a push
along x loads the boss along the face normal, at φ = 90° − θ from its axis;
the lateral axis guides carry the transverse part. The boss's stiffness along
x is then ``1 / (1/k_ax + tan²φ / k_lat)``. Each fragment is held by
``n`` K-wires bent as guided beams (``12·E·I / l³`` each); the two fixations
and the boss are springs in series.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_plant.params import ContactParams
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number


@dataclass(frozen=True, slots=True)
class BoneGeometry:
    """Material and geometry of the boss and of the K-wire fixation.

    Parameters
    ----------
    bone_modulus_pa : float
        Young's modulus of porcine femoral cortical bone (Pa).
    wall_thickness_m : float
        Cortical ring thickness (paper: 3 mm average).
    boss_height_m : float
        Height of the boss trimmed on the proximal fragment (paper: 25 mm).
    kwire_diameter_m, kwire_modulus_pa : float
        K-wire diameter and Young's modulus (stainless steel).
    kwires_per_fragment : int
        K-wires fixing each fragment to its fixture.
    kwire_free_length_m : float
        Free (unsupported) length of each K-wire between bone and fixture; the
        specimen-to-specimen knob of the fixation (calibrated per femur).
    relaxation_time_s : float
        Time constant η_m / (K_m1 + K_m2) of the contact chain (Eq. 5).
    """

    bone_modulus_pa: float = 17.0e9
    wall_thickness_m: float = 3.0e-3
    boss_height_m: float = 25.0e-3
    kwire_diameter_m: float = 2.0e-3
    kwire_modulus_pa: float = 200.0e9
    kwires_per_fragment: int = 2
    kwire_free_length_m: float = 0.030
    relaxation_time_s: float = 0.02

    def __post_init__(self) -> None:
        check_number(self, "bone_modulus_pa", "Pa", lo=1e6, hi=1e12)
        check_number(self, "wall_thickness_m", "m", lo=1e-4, hi=0.05)
        check_number(self, "boss_height_m", "m", lo=1e-3, hi=0.5)
        check_number(self, "kwire_diameter_m", "m", lo=1e-4, hi=0.02)
        check_number(self, "kwire_modulus_pa", "Pa", lo=1e6, hi=1e12)
        check_number(self, "kwires_per_fragment", "K-wires", lo=1, hi=16, integer=True)
        check_number(self, "kwire_free_length_m", "m", lo=1e-3, hi=0.5)
        check_number(self, "relaxation_time_s", "s", lo=1e-5, hi=10.0)


#: the paper's ranges of the two contact factors (Tables 2 and 3)
AREA_RANGE_MM2 = (12.0, 48.0)
ANGLE_RANGE_DEG = (30.0, 90.0)


def boss_axial_stiffness_n_per_m(area_m2: float, geom: BoneGeometry) -> float:
    return geom.bone_modulus_pa * area_m2 / geom.boss_height_m


def boss_lever_m(area_m2: float, angle_rad: float, geom: BoneGeometry) -> float:
    """Height of the load point: the centroid of the face cut at the collision angle.

    A face inclined across the arc spans ``L·cot θ`` along the boss axis; the
    contact force acts at its middle. Never below a quarter of the height.
    """
    arc = area_m2 / geom.wall_thickness_m
    drop = 0.5 * arc / math.tan(angle_rad) if angle_rad < 0.5 * math.pi else 0.0
    return max(geom.boss_height_m - drop, 0.25 * geom.boss_height_m)


def boss_lateral_stiffness_n_per_m(area_m2: float, geom: BoneGeometry, lever_m: float | None = None) -> float:
    """Cantilever bending in the plane of the arc, loaded at ``lever_m`` (default: the tip)."""
    arc = area_m2 / geom.wall_thickness_m
    inertia = geom.wall_thickness_m * arc ** 3 / 12.0
    lever = geom.boss_height_m if lever_m is None else lever_m
    return 3.0 * geom.bone_modulus_pa * inertia / lever ** 3


def kwire_fixation_stiffness_n_per_m(geom: BoneGeometry) -> float:
    """Both fixations in series, each ``n`` guided-beam K-wires in parallel (N/m)."""
    inertia = math.pi * geom.kwire_diameter_m ** 4 / 64.0
    per_wire = 12.0 * geom.kwire_modulus_pa * inertia / geom.kwire_free_length_m ** 3
    per_fixture = geom.kwires_per_fragment * per_wire
    return per_fixture / 2.0


def boss_stiffness_along_x_n_per_m(area_m2: float, angle_rad: float, geom: BoneGeometry) -> float:
    phi = 0.5 * math.pi - angle_rad
    compliance = 1.0 / boss_axial_stiffness_n_per_m(area_m2, geom)
    if phi > 0.0:
        lever = boss_lever_m(area_m2, angle_rad, geom)
        compliance += math.tan(phi) ** 2 / boss_lateral_stiffness_n_per_m(area_m2, geom, lever)
    return 1.0 / compliance


def contact_stiffness_n_per_m(area_mm2: float, angle_deg: float, geom: BoneGeometry | None = None) -> float:
    """Instantaneous stiffness K_m of the whole contact chain along x (N/m)."""
    _check_factors(area_mm2, angle_deg)
    geom = geom or BoneGeometry()
    k_boss = boss_stiffness_along_x_n_per_m(area_mm2 * 1e-6, math.radians(angle_deg), geom)
    k_fix = kwire_fixation_stiffness_n_per_m(geom)
    return 1.0 / (1.0 / k_boss + 1.0 / k_fix)


def contact_from_geometry(area_mm2: float, angle_deg: float, geom: BoneGeometry | None = None,
                          contact_pos_m: float = 0.0) -> ContactParams:
    """Contact parameters for a collision area (mm²) and angle (degrees, 90 = frontal).

    The paper's simplification K_m1 = K_m2 = K_m is kept; η_m follows from the
    chain's relaxation time.
    """
    geom = geom or BoneGeometry()
    k = contact_stiffness_n_per_m(area_mm2, angle_deg, geom)
    return ContactParams(contact_pos_m=contact_pos_m, k_elastic_n_per_m=k, k_kelvin_n_per_m=k,
                         eta_n_s_per_m=2.0 * k * geom.relaxation_time_s)


def _check_factors(area_mm2: float, angle_deg: float) -> None:
    lo, hi = AREA_RANGE_MM2
    if not (isinstance(area_mm2, (int, float)) and math.isfinite(area_mm2) and 0.5 * lo <= area_mm2 <= 2.0 * hi):
        raise ConfigError(f"collision_area_mm2 = {area_mm2!r} mm²: must be {0.5 * lo:g} … {2.0 * hi:g}")
    if not (isinstance(angle_deg, (int, float)) and math.isfinite(angle_deg) and 10.0 <= angle_deg <= 90.0):
        raise ConfigError(f"collision_angle_deg = {angle_deg!r} degrees: must be 10 … 90")


# element ---------------------------------------------------------------------


def contact_force(ke: float, pos: float, contact_pos: float, d: float) -> float:
    """Push of the contact on the distal fragment (N, >= 0)."""
    p = pos - contact_pos
    if p <= 0.0:
        return 0.0
    q = p - d
    return ke * q if q > 0.0 else 0.0


def updfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    """dx/dt of the contact chain; ``x = [d]`` (m), ``u = [pos_m]``."""
    d = float(np.asarray(x).reshape(-1)[0])
    f = contact_force(params["k_elastic"], float(np.asarray(u).reshape(-1)[0]), params["contact_pos"], d)
    return np.array([(f - params["k_kelvin"] * d) / params["eta"]])


def outfcn(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict[str, Any]) -> NDArray[np.float64]:
    """The contact's contribution to the sensor's Fz (N, <= 0)."""
    d = float(np.asarray(x).reshape(-1)[0])
    return np.array([-contact_force(params["k_elastic"], float(np.asarray(u).reshape(-1)[0]),
                                    params["contact_pos"], d)])


def as_params(c: ContactParams) -> dict[str, Any]:
    """python-control ``params`` dict for :func:`updfcn` / :func:`outfcn`."""
    return {"k_elastic": c.k_elastic_n_per_m, "k_kelvin": c.k_kelvin_n_per_m, "eta": c.eta_n_s_per_m,
            "contact_pos": c.contact_pos_m}


def eq5_force(dt_s: NDArray[np.float64] | float, k_m: float, eta_m: float, v_mps: float
              ) -> NDArray[np.float64] | float:
    """Paper Eq. 5: the sensor's Fz from the contact, ``dt_s = t − t0`` after first contact."""
    dt = np.maximum(dt_s, 0.0)
    return -k_m * v_mps * dt / 2.0 - eta_m * v_mps / 4.0 * (-np.expm1(-2.0 * k_m / eta_m * dt))
