"""The slave's stability proof built with python-control, and the design chart.

The running slave proves its configuration with :mod:`teleop.slave.stability`,
which computes on numpy and scipy alone (python-control imports matplotlib, and
the real-time runtime loads neither). This studies module builds the same loop
the textbook way — the drive and the environment joined with
``control.interconnect``, the half-tick input delay as ``control.pade``,
sampling with ``control.sample_system``, margins with
``control.stability_margins`` on frequency data — so that

- :func:`cross_check` can hold the runtime proof to python-control's answer
  (the test suite does, case by case), and
- a user working in python-control gets the loop as a ``control.StateSpace``
  (:func:`lifted_loop_control`) to analyse further (docs/tutorial_control.md).

:func:`design_chart` maps the proof's score over a grid of admittance masses
and dampings (``fracture-teleop stability --plot``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from plant.description import REFERENCE_RIG, DriveModel, RigDescription, three_element_coefficients
from teleop.slave import stability as runtime
from teleop.slave.config import SlaveConfig

if TYPE_CHECKING:
    import control

    from teleop.slave.control_law import LinearLaw

__all__ = [
    "CaseDifference",
    "cross_check",
    "design_chart",
    "lifted_loop_control",
    "margins_control",
    "plant_model_control",
]


def _matrices(sys: control.StateSpace, dt: float) -> runtime.StateSpaceModel:
    """A ``control.StateSpace``'s plain matrices, for the runtime's computations."""
    return runtime.StateSpaceModel(np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), np.asarray(sys.D), dt)


def _fz_tf(env: runtime.Environment) -> control.TransferFunction | None:
    """ΔFz/Δx (N/m) as a python-control transfer function, or None in free motion."""
    import control

    parts = []
    if env.tissue is not None:
        t = env.tissue
        parts.append(control.tf(*three_element_coefficients(t.k_series_n_per_m, t.k_kelvin_n_per_m,
                                                            t.eta_n_s_per_m)) * (t.n * env.tissue_scale))
    if env.contact is not None:
        c = env.contact
        parts.append(control.tf(*three_element_coefficients(c.k_elastic_n_per_m, c.k_kelvin_n_per_m,
                                                            c.eta_n_s_per_m)))
    if not parts:
        return None
    total = parts[0]
    for g in parts[1:]:
        total = total + g
    return total


def plant_model_control(drive: DriveModel, env: runtime.Environment) -> control.StateSpace:
    """:func:`teleop.slave.stability.plant_model` as a ``control.StateSpace``, built by ``control.interconnect``."""
    import control

    servo = control.ss(*drive.velocity_servo(), inputs=["v_ref", "f_ext"], outputs=["pos", "vel", "motor_force"],
                       states=["x", "v", "integ", "v_f", "x_ref"], name="axis_servo_velocity")
    fz = _fz_tf(env)
    if fz is None:
        pos = control.ss(servo[0, 0])  # v_ref → pos; nothing to measure but zero
        plant = control.ss(pos.A, pos.B, np.zeros_like(pos.C), np.zeros((1, 1)))
    else:
        e = control.ss(fz)
        env_sys = control.ss(e.A, e.B, e.C, e.D, inputs=["pos"], outputs=["f_ext"], name="environment")
        closed = control.interconnect(
            [servo, env_sys], inplist=["v_ref"], outlist=["f_ext"], name="axis_with_environment",
            check_unused=False,  # the servo model also outputs velocity and motor force
        )
        plant = control.ss(closed.A, closed.B, -closed.C, -closed.D)  # measured load = −ΔFz
    num, den = control.pade(0.5 / drive.servo_rate_hz, 2)
    return control.series(control.ss(control.tf(num, den)), plant)


def lifted_loop_control(config: SlaveConfig, drive: DriveModel, env: runtime.Environment, latency_s: float,
                        law: LinearLaw | None = None) -> control.StateSpace:
    """The lifted open loop ``L(z)`` (as :func:`teleop.slave.stability.lifted_loop`), its plant sampled by
    ``control.sample_system``, as a discrete ``control.StateSpace`` at the sensor period."""
    import control

    T = config.control_period_s
    d = runtime.delay_steps(config, latency_s)
    plant_d = control.sample_system(plant_model_control(drive, env), T, method="zoh")
    Phi, Gam, Cl = runtime._lift(config, _matrices(plant_d, T), d, law)
    return control.ss(Phi, -Gam, Cl, np.zeros((1, 1)), config.sensor_period_s)


def margins_control(L: control.StateSpace, n_freq: int = 300) -> tuple[float, float]:
    """(gain margin dB, phase margin °) by ``control.stability_margins(control.frd(...), returnall=True)``.

    The frequency data are the exact response on the grid the runtime uses;
    python-control interpolates them with a spline between grid points.
    """
    import control

    w_nyq = math.pi / L.dt
    omega = np.geomspace(w_nyq * 1e-6, w_nyq * (1.0 - 1e-6), n_freq)
    resp = runtime.frequency_response(_matrices(L, float(L.dt)), omega)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control warns when there is no crossover
        gms, pms, _sms, _wpcs, _wgcs, _wms = control.stability_margins(control.frd(resp, omega, dt=L.dt),
                                                                       returnall=True)
    gm_db = math.inf
    for gm in np.atleast_1d(gms):
        if np.isfinite(gm) and gm > 0.0:
            gm_db = min(gm_db, abs(20.0 * math.log10(gm)))
    pm_deg = math.inf
    for pm in np.atleast_1d(pms):
        if np.isfinite(pm):
            pm_deg = min(pm_deg, float(pm))
    return gm_db, pm_deg


@dataclass(frozen=True, slots=True)
class CaseDifference:
    """One environment and latency, proven both ways."""

    environment: str
    latency_s: float
    runtime: tuple[float, float, float]  #: (gain margin dB, phase margin °, spectral radius) of the runtime proof
    control: tuple[float, float, float]  #: the same from python-control

    @property
    def max_margin_difference(self) -> float:
        """Largest |difference| of the finite margins (dB or °); inf if one side is finite and the other not."""
        worst = 0.0
        for a, b in zip(self.runtime[:2], self.control[:2]):
            if math.isinf(a) or math.isinf(b):
                if a != b:
                    return math.inf
                continue
            worst = max(worst, abs(a - b))
        return worst

    @property
    def spectral_radius_difference(self) -> float:
        return abs(self.runtime[2] - self.control[2])


def cross_check(config: SlaveConfig, rig: RigDescription = REFERENCE_RIG, k_max_n_per_m: float | None = None,
                law: LinearLaw | None = None) -> list[CaseDifference]:
    """Every case of :func:`teleop.slave.stability.check_stability`, also computed with python-control."""
    if k_max_n_per_m is None:
        k_max_n_per_m = rig.environment.contact_stiffness_max_n_per_m
    latencies = sorted({0.0, config.sensor_latency_s, config.sensor_latency_max_s})
    out = []
    for env in runtime.environments(k_max_n_per_m, bound=rig.environment):
        for lat in latencies:
            L = runtime.lifted_loop(config, rig.drive, env, lat, law)
            Lc = lifted_loop_control(config, rig.drive, env, lat, law)
            mine = (*runtime.margins(L), runtime.closed_loop_spectral_radius(L, free=env.is_free))
            theirs = (*margins_control(Lc), runtime.closed_loop_spectral_radius(_matrices(Lc, float(Lc.dt)),
                                                                                 free=env.is_free))
            out.append(CaseDifference(env.name, lat, mine, theirs))
    return out


def design_chart(
    config: SlaveConfig,
    masses_kg: Sequence[float] | np.ndarray,
    dampings_n_s_per_m: Sequence[float] | np.ndarray,
    rig: RigDescription = REFERENCE_RIG,
    k_max_n_per_m: float | None = None,
    n_contact: int = 4,
) -> np.ndarray:
    """Proof score (:func:`teleop.slave.stability.case_score`, worst case) of the built-in admittance over a
    (M_d, D_d) grid.

    Returns an array ``[len(dampings), len(masses)]``; ≥ 1 where the
    configuration is proven. To stay cheap (a few seconds for 9 × 9) it
    evaluates the cases that bind for this loop: the softest and the stiffest
    tissue and the ``n_contact`` stiffest contacts of the full sweep, at
    latency 0 and the maximum latency — the full proof
    (:func:`teleop.slave.stability.check_stability`) decides for any one point.
    """
    if k_max_n_per_m is None:
        k_max_n_per_m = rig.environment.contact_stiffness_max_n_per_m
    full = runtime.environments(k_max_n_per_m, bound=rig.environment)
    tissue = [e for e in full if e.contact is None and e.tissue is not None]
    contact = [e for e in full if e.contact is not None]
    envs = [tissue[0], tissue[-1], *contact[-n_contact:]]
    latencies = sorted({0.0, config.sensor_latency_max_s})
    out = np.zeros((len(dampings_n_s_per_m), len(masses_kg)))
    for i, damping in enumerate(dampings_n_s_per_m):
        for j, mass in enumerate(masses_kg):
            cfg = replace(config, admittance=replace(config.admittance, mass_kg=float(mass),
                                                     damping_n_s_per_m=float(damping)))
            score = math.inf
            for env in envs:
                for lat in latencies:
                    L = runtime.lifted_loop(cfg, rig.drive, env, lat)
                    rho = runtime.closed_loop_spectral_radius(L)
                    gm_db, pm_deg = runtime.margins(L)
                    score = min(score, runtime.case_score(runtime.StabilityCase(
                        env.name, env.stiffness_n_per_m, lat, gm_db, pm_deg, rho, True)))
            out[i, j] = score
    return out
