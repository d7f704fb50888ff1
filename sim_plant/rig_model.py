"""The simulated rig's state and the per-run constants of its servo-tick loop.

Shared by the reference stepper (:func:`sim_plant.rig.rig_step`) and the
compiled kernel (:mod:`sim_plant.rig_kernel`), which both read and produce
:class:`RigState` and both integrate with the constants of :func:`step_plan`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from plant.interface import AxisMode, DriveFault, ForceSample
from sim_plant import disturbances as dm
from sim_plant.params import RigParams
from sim_plant.tissue import TissueSpecimen, step_coefficients
from teleop.core.frozen import fast_init


@dataclass(frozen=True, slots=True)
class RigState:
    """Everything the rig remembers between steps (immutable)."""

    tick: int
    seed: int
    specimen: TissueSpecimen
    # mechanics
    pos_m: float
    vel_mps: float
    accel_mps2: float
    strip_s: tuple[float, ...]
    contact_d: float
    tissue_force_n: float
    contact_force_n: float
    contact_time_s: float  #: first contact ever (NaN before)
    contact_onset_s: float  #: most recent closing of the gap (NaN before)
    # drive
    mode: AxisMode
    setpoint: float
    vel_limit_mps: float
    force_limit_n: float
    last_command_s: float
    last_command_seq: int
    faults: DriveFault
    holding: bool  #: stop-and-hold after a timeout / following error
    x_ref: float
    v_ref: float
    integ: float
    x_meas: float
    v_est: float
    motor_force_n: float
    # sensor
    sensor_bias_n: float
    sensor_drift_n: float
    next_sample: int
    sample_seq: int
    gap_pending: bool
    pending: tuple[tuple[float, ForceSample], ...]  #: (delivery time, sample), in order
    next_state_report: int
    t_s: float = 0.0  #: = tick / servo_rate_hz
    sensor_filter_n: float = math.nan  #: output of the sensor's low-pass (NaN: filter off or not started)
    # disturbances (sim_plant.disturbances); inert when the component is off
    carriage_pos_m: float = math.nan  #: fragment/carriage position (NaN: = pos_m, no transmission error)
    backlash_offset_m: float = 0.0  #: carriage − nut inside the play
    wrap_m: float = math.nan  #: strip position at the fixture edge (NaN: no stick-slip)
    tissue_sensor_force_n: float = math.nan  #: tension on the fragment side of the edge (NaN: = tissue_force_n)
    stick_event: int = 0  #: stick events so far (index of the next static friction draw)
    stick_mu: float = math.nan  #: static friction coefficient of the current stick
    flicker: tuple[float, ...] = ()  #: sensor 1/f noise poles (N)
    frame_y_m: float = 0.0
    frame_v_mps: float = 0.0
    cable_origin_m: float = 0.0  #: where the sensor cable lies relaxed
    transmission_zero_m: float = 0.0  #: transmission error + play offset at homing (carriage = pos there)
    slow_force_n: tuple[float, ...] = ()  #: tension of each strip's long-term relaxation arm (empty: none)


class RigReadout:
    """What a commander reads of the rig each period, without building the whole :class:`RigState`.

    ``t_s``, ``x_meas``, ``x_ref``, ``v_ref`` and ``contact_onset_s`` are the state's own
    values; any other field is read from the full state (built then), which is only possible
    while the rig has not moved on (else RuntimeError: a commander keeps no old readout).
    """

    __slots__ = ("t_s", "x_meas", "x_ref", "v_ref", "contact_onset_s", "_rig", "_tick")

    def __init__(self, rig: Any, tick: int, t_s: float, x_meas: float, x_ref: float, v_ref: float,
                 contact_onset_s: float) -> None:
        self._rig, self._tick = rig, tick
        self.t_s, self.x_meas, self.x_ref, self.v_ref, self.contact_onset_s = t_s, x_meas, x_ref, v_ref, contact_onset_s

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        state = self._rig.state
        if state.tick != self._tick:
            raise RuntimeError(f"RigReadout.{name}: the rig has moved on since this readout (tick {self._tick})")
        return getattr(state, name)


@dataclass(frozen=True, slots=True)
class PeriodRun:
    """What :meth:`sim_plant.rig.SimRig.run_periods` ran: one row a period, one a delivered sample.

    The per-period arrays are what a commander reads after each period (the
    state's ``t_s``, ``x_meas``, ``x_ref``, ``v_ref``, ``contact_onset_s``); the
    per-sample ones are :meth:`~sim_plant.rig.SimRig.advance_samples`' items
    (each sample with the drive's latest report before it), in delivery order.
    """

    t_s: Any  #: (periods,) the state's time after each period (s)
    x_meas_m: Any
    x_ref_m: Any
    v_ref_mps: Any
    contact_onset_s: Any  #: NaN before the first closing of the gap
    sample_t_s: Any  #: (samples,) sensor time stamps (s)
    sample_force_n: Any
    sample_seq: Any  #: int64
    sample_flags: Any  #: int64 bits of plant.interface.SensorFlag
    sample_pos_m: Any  #: the drive's latest reported position before each sample (NaN before the first)
    sample_vel_mps: Any
    contact_s: float  #: the first onset at or after the run's ``contact_after_s`` seen after a period (NaN: none)

    @property
    def periods(self) -> int:
        """How many periods ran (fewer than asked when a stop rule ended the run)."""
        return len(self.t_s)


@fast_init  # built every control period (teleop.core.frozen)
@dataclass(frozen=True, slots=True)
class RigTruth:
    """Ground truth for tests and metrics (not available on a real rig)."""

    t_s: float
    pos_m: float
    vel_mps: float
    contact_gap_m: float  #: > 0 open, <= 0 closed
    contact_force_n: float  #: push of the contact on the fragment, >= 0
    tissue_force_n: float  #: tissue tension, >= 0
    sensor_force_n: float  #: noise-free Fz at the sensor
    in_contact: bool
    contact_time_s: float  #: first contact (NaN before)


@dataclass(frozen=True, slots=True)
class StepPlan:
    """Per-(params, specimen) constants of the inner loop, computed once."""

    period: float
    h_sub: float
    gains: tuple[float, float, float]
    alpha: float
    members: tuple[tuple[int, ...], ...]
    group_index: tuple[int, ...]
    g_ks: tuple[float, ...]
    g_off: tuple[float, ...]
    g_full: tuple[tuple[float, float, float], ...]
    g_sub: tuple[tuple[float, float, float], ...]
    cc_full: tuple[float, float, float]
    cc_sub: tuple[float, float, float]
    decay_full: float
    decay_sub: float
    g_kslow: tuple[float, ...] = ()  #: summed slow-arm stiffness per group (empty: no arm)
    slow_decay_full: float = 1.0
    slow_decay_sub: float = 1.0
    frame_ad: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)
    frame_bd: tuple[float, float] = (0.0, 0.0)


#: identity-keyed memo of plans (params and specimens are immutable)
_PLANS: dict[tuple[int, int], tuple[RigParams, TissueSpecimen, StepPlan]] = {}


def step_plan(params: RigParams, spec: TissueSpecimen) -> StepPlan:
    key = (id(params), id(spec))
    hit = _PLANS.get(key)
    if hit is not None and hit[0] is params and hit[1] is spec:
        return hit[2]
    ap, cp = params.axis, params.contact
    period = 1.0 / ap.servo_rate_hz
    h_sub = period / ap.contact_substeps
    # Strips with the same time constants, rest length and initial state move alike: integrate
    # each such group once with the summed series stiffness. make_specimen scales a strip's
    # springs and dashpot together, so all strips of a drawn specimen form one group (exact).
    groups: dict[tuple[float, float, float, float], list[int]] = {}
    for i, (ks, kk, eta) in enumerate(zip(spec.k_series, spec.k_kelvin, spec.eta)):
        groups.setdefault(((ks + kk) / eta, ks / eta, spec.e_offset[i], spec.s0[i]), []).append(i)
    members = tuple(tuple(m) for m in groups.values())
    index = [0] * spec.n
    for g, m in enumerate(members):
        for i in m:
            index[i] = g

    def coef(h: float) -> tuple[tuple[float, float, float], ...]:
        return tuple(step_coefficients(spec.k_series[m[0]], spec.k_kelvin[m[0]], spec.eta[m[0]], h) for m in members)

    ke, kk_c, eta_c = cp.k_elastic_n_per_m, cp.k_kelvin_n_per_m, cp.eta_n_s_per_m
    plan = StepPlan(
        period=period, h_sub=h_sub, gains=ap.gains(), alpha=math.exp(-2.0 * math.pi * ap.vel_filter_hz * period),
        members=members, group_index=tuple(index), g_ks=tuple(sum(spec.k_series[i] for i in m) for m in members),
        g_off=tuple(spec.e_offset[m[0]] for m in members), g_full=coef(period), g_sub=coef(h_sub),
        cc_full=step_coefficients(ke, kk_c, eta_c, period), cc_sub=step_coefficients(ke, kk_c, eta_c, h_sub),
        decay_full=math.exp(-kk_c / eta_c * period), decay_sub=math.exp(-kk_c / eta_c * h_sub),
        **_frame_plan(params, period), **_slow_plan(spec, members, period, h_sub))
    if len(_PLANS) > 256:
        _PLANS.clear()
    _PLANS[key] = (params, spec, plan)
    return plan


def _slow_plan(spec: TissueSpecimen, members: tuple[tuple[int, ...], ...], period: float, h_sub: float
               ) -> dict[str, Any]:
    if not spec.k_slow:
        return {}
    return {"g_kslow": tuple(sum(spec.k_slow[i] for i in m) for m in members),
            "slow_decay_full": math.exp(-period / spec.tau_slow_s), "slow_decay_sub": math.exp(-h_sub / spec.tau_slow_s)}


def _frame_plan(params: RigParams, period: float) -> dict[str, Any]:
    fv = params.disturbances.vibration
    if not fv.enabled:
        return {}
    ad, bd = dm.frame_discrete(fv, period)
    return {"frame_ad": ad, "frame_bd": bd}
