"""A rig's own description: what the slave needs to know of the rig before it enables the drive.

The slave's stability proof (:mod:`teleop.slave.stability`) needs the drive's
dynamics and the stiffest contact the rig can meet; the MAVLink link tells the
travel and the speed and force limits (RIG_AXIS_CONFIG) but not those. A
:class:`RigDescription` carries both, from a rig file (``fracture-teleop slave
--rig-file RIG.toml``, :func:`load_rig_file`) or, without one,
:data:`REFERENCE_RIG` (the paper's rig: a 40 Hz position servo on a 1.2 kg
carriage, bone contacts up to 63 kN/m — the simulated rig is built to these
numbers, tests/plant/test_description.py checks that it still is). Once the
rig answers, :func:`axis_mismatch` compares the description's axis with what
the rig reports of itself, so a file describing another rig is refused.

Rig file (TOML; every key optional, the reference rig's value otherwise)::

    name = "bench-2"
    [axis]                      # as the rig reports in RIG_AXIS_CONFIG
    pos_min_m = -0.05
    pos_max_m = 0.05
    vel_max_mps = 0.05
    force_max_n = 150.0
    [drive]                     # the position servo behind the velocity setpoint
    mass_kg = 1.2               # carriage + payload
    viscous_n_s_per_m = 10.0
    bandwidth_hz = 40.0         # PID with a triple pole at this frequency
    vel_filter_hz = 150.0
    servo_rate_hz = 2000.0
    [environment]               # what the axis can touch
    contact_stiffness_max_n_per_m = 63150.236
    tissue_max_strips = 6
    tissue_k_series_n_per_m = 300.0
    tissue_k_kelvin_n_per_m = 300.0
    tissue_eta_n_s_per_m = 240.0

Pure: numbers and matrices (numpy), no I/O except :func:`load_rig_file`.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from teleop.core.errors import ConfigError, UserError
from teleop.core.validation import check_number

__all__ = ["REFERENCE_RIG", "AxisLimits", "DriveModel", "EnvironmentBound", "RigDescription", "axis_mismatch",
           "load_rig_file", "three_element_coefficients"]


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Travel and limits of the axis (the fields RIG_AXIS_CONFIG also carries)."""

    pos_min_m: float = -0.05
    pos_max_m: float = 0.05
    vel_max_mps: float = 0.05
    force_max_n: float = 150.0

    def __post_init__(self) -> None:
        check_number(self, "pos_min_m", "m", lo=-1.0, hi=1.0)
        check_number(self, "pos_max_m", "m", lo=-1.0, hi=1.0)
        check_number(self, "vel_max_mps", "m/s", lo=0.0, hi=1.0, lo_open=True)
        check_number(self, "force_max_n", "N", lo=0.0, hi=1e4, lo_open=True)
        if not self.pos_min_m < self.pos_max_m:
            raise ConfigError(f"AxisLimits.pos_min_m = {self.pos_min_m:g} m: must be below pos_max_m = "
                              f"{self.pos_max_m:g} m")


@dataclass(frozen=True, slots=True)
class DriveModel:
    """The drive's position servo: PID (triple pole at ``bandwidth_hz``) + velocity filter + carriage."""

    mass_kg: float = 1.2  #: carriage + payload, moving with the axis
    viscous_n_s_per_m: float = 10.0
    bandwidth_hz: float = 40.0
    vel_filter_hz: float = 150.0
    servo_rate_hz: float = 2000.0

    def __post_init__(self) -> None:
        check_number(self, "mass_kg", "kg", lo=0.0, hi=1e3, lo_open=True)
        check_number(self, "viscous_n_s_per_m", "N·s/m", lo=0.0, hi=1e5)
        check_number(self, "bandwidth_hz", "Hz", lo=0.0, hi=1e3, lo_open=True)
        check_number(self, "vel_filter_hz", "Hz", lo=0.0, hi=1e5, lo_open=True)
        check_number(self, "servo_rate_hz", "Hz", lo=0.0, hi=1e6, lo_open=True)

    def gains(self) -> tuple[float, float, float]:
        """(kp N/m, kd N·s/m, ki N/(m·s)): PID placing a triple pole at the bandwidth."""
        w = 2.0 * math.pi * self.bandwidth_hz
        m = self.mass_kg
        return 3.0 * m * w * w, 3.0 * m * w, m * w ** 3

    def velocity_servo(self, load_stiffness_n_per_m: float = 0.0, load_damping_n_s_per_m: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the servo driven by a velocity setpoint (``x_ref = ∫v_ref``, velocity feed-forward).

        States ``x, v, integ, v_f, x_ref``; inputs ``v_ref`` (m/s), ``f_ext`` (N);
        outputs ``pos`` (m), ``vel`` (m/s), ``motor_force`` (N). A spring/damper
        to ground on the carriage may be added (a linearised load).
        """
        kp, kd, ki = self.gains()
        m = self.mass_kg
        b = self.viscous_n_s_per_m + load_damping_n_s_per_m
        k = load_stiffness_n_per_m
        wf = 2.0 * math.pi * self.vel_filter_hz
        a = np.array([
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [(-kp - k) / m, -b / m, ki / m, -kd / m, kp / m],
            [-1.0, 0.0, 0.0, 0.0, 1.0],
            [0.0, wf, 0.0, -wf, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0],
        ])
        bm = np.array([[0.0, 0.0], [kd / m, 1.0 / m], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
        c = np.array([[1.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0], [-kp, 0, ki, -kd, kp]])
        d = np.array([[0.0, 0.0], [0.0, 0.0], [kd, 0.0]])
        return a, bm, c, d


@dataclass(frozen=True, slots=True)
class EnvironmentBound:
    """What the axis can touch: bone contact up to a stiffness, tissue strips (Eq. 1 of the paper)."""

    #: the stiffest bone contact the rig can meet (K_m, N/m): the stability proof covers twice this
    contact_stiffness_max_n_per_m: float = 63150.236
    contact_relaxation_s: float = 0.02  #: η = 2·k·τ of the contact's Kelvin element
    tissue_max_strips: int = 6
    tissue_k_series_n_per_m: float = 300.0  #: per strip
    tissue_k_kelvin_n_per_m: float = 300.0
    tissue_eta_n_s_per_m: float = 240.0

    def __post_init__(self) -> None:
        check_number(self, "contact_stiffness_max_n_per_m", "N/m", lo=0.0, hi=1e9, lo_open=True)
        check_number(self, "contact_relaxation_s", "s", lo=0.0, hi=10.0, lo_open=True)
        check_number(self, "tissue_max_strips", "strips", lo=1, hi=64, integer=True)
        check_number(self, "tissue_k_series_n_per_m", "N/m", lo=0.0, hi=1e7, lo_open=True)
        check_number(self, "tissue_k_kelvin_n_per_m", "N/m", lo=0.0, hi=1e7, lo_open=True)
        check_number(self, "tissue_eta_n_s_per_m", "N·s/m", lo=0.0, hi=1e7, lo_open=True)


@dataclass(frozen=True, slots=True)
class RigDescription:
    """One rig: its axis, its drive, what it can touch (see the module docstring for the file)."""

    name: str = "reference"
    axis: AxisLimits = field(default_factory=AxisLimits)
    drive: DriveModel = field(default_factory=DriveModel)
    environment: EnvironmentBound = field(default_factory=EnvironmentBound)

    def __post_init__(self) -> None:
        for f, kind in (("axis", AxisLimits), ("drive", DriveModel), ("environment", EnvironmentBound)):
            if not isinstance(getattr(self, f), kind):
                raise ConfigError(f"RigDescription.{f}: must be a {kind.__name__}")

    def to_json_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for part in ("axis", "drive", "environment"):
            obj = getattr(self, part)
            out[part] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        return out


#: the paper's rig (and the simulated rig's defaults): the slave's description without --rig-file
REFERENCE_RIG = RigDescription()


def three_element_coefficients(ks: float, kk: float, eta: float) -> tuple[list[float], list[float]]:
    """(num, den) of ΔF/Δx = −ks·(kk + η·s) / (ks + kk + η·s): a spring in series with a Kelvin element."""
    return [-ks * eta, -ks * kk], [eta, ks + kk]


def load_rig_file(path: str | os.PathLike[str]) -> RigDescription:
    """A :class:`RigDescription` from a TOML rig file; one-line :class:`UserError` if it is bad."""
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise UserError(f"--rig-file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"--rig-file {path}: not TOML ({exc})") from None
    try:
        return _from_dict(doc)
    except ConfigError as exc:
        raise UserError(f"--rig-file {path}: {exc}") from None


def _from_dict(doc: dict[str, Any]) -> RigDescription:
    parts: dict[str, Any] = {}
    known = {"name"} | {"axis", "drive", "environment"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} (expected name, [axis], [drive], [environment])")
    for section, kind in (("axis", AxisLimits), ("drive", DriveModel), ("environment", EnvironmentBound)):
        table = doc.get(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{section}]: must be a table")
        names = {f.name for f in fields(kind)}
        bad = sorted(set(table) - names)
        if bad:
            raise ConfigError(f"[{section}] unknown key(s) {', '.join(bad)} (expected {', '.join(sorted(names))})")
        parts[section] = replace(getattr(REFERENCE_RIG, section), **table)
    name = doc.get("name", "rig file")
    if not isinstance(name, str):
        raise ConfigError(f"name = {name!r}: must be a string")
    return RigDescription(name=name, **parts)


def axis_mismatch(desc: RigDescription, pos_min_m: float, pos_max_m: float, vel_max_mps: float,
                  force_max_n: float, rel_tol: float = 1e-3) -> list[str]:
    """Where the description's axis differs from what the rig reports (RIG_AXIS_CONFIG); empty if it agrees."""
    out = []
    for name, reported in (("pos_min_m", pos_min_m), ("pos_max_m", pos_max_m), ("vel_max_mps", vel_max_mps),
                           ("force_max_n", force_max_n)):
        described = float(getattr(desc.axis, name))
        if not math.isclose(described, reported, rel_tol=rel_tol, abs_tol=1e-9):
            out.append(f"[axis] {name} = {described:g} but the rig reports {reported:g} (RIG_AXIS_CONFIG.{name})")
    return out
