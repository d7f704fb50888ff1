"""The paper's 19 single-factor experiments (Tables 1–4) and their protocol.

Protocol (paper Sec. 3.3): the rig starts at contact (gap 0, contact force 0,
tissue at its initial tension 0.8 N per strip); the drive pulls the distal
fragment 4 mm away (−x) at the experiment's speed, dwells, and pushes it 5 mm
back (+x) at the same speed, i.e. 1 mm of over-travel into the bone; the
sensor records Fz at 100 Hz. The drive is commanded as a real slave would
do it: POSITION commands with the speed as velocity limit, refreshed at
100 Hz (well inside the 100 ms command timeout).

Specimens: the paper used one porcine femur (and its tissue strips) per
table. Each table therefore has its own K-wire fixation (free wire length,
calibrated to Table 5, see docs/sim_plant.md) and its own history of
stretching: strips soften with every earlier stretch cycle, which is the
paper's explanation of the collision-area result (the larger areas were run
first, on the fresher tissue).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.interface import AxisCommand, AxisMode, ForceSample, SensorFlag
from sim_plant.contact import BoneGeometry, contact_from_geometry
from sim_plant.disturbances import Disturbances
from sim_plant.params import STRIP_MASS_KG, AxisParams, Calibration, RigParams, SensorParams, TissueParams
from sim_plant.rig import SimRig
from sim_plant.rig_model import PeriodRun, RigReadout, RigState
from teleop.core.errors import ConfigError, UserError

FloatArray = NDArray[np.float64]

#: protocol distances (paper Sec. 3.3)
PULL_M = 0.004
PUSH_M = 0.005
#: holds before the pull and after the push (not given by the paper)
START_HOLD_S = 0.2
END_HOLD_S = 0.3
#: pause between the end of the pull and the start of the push. The paper recorded the force
#: from the end of the pull (Sec. 3.3), so the record starts with this pause; its length is not
#: given: 3 s assumed (docs/sim_plant.md: at least ~2.5 s, or Table 5 would show KR_opt peaks at 9 mm/s)
DWELL_S = 3.0
#: how long before the push the recording starts (the pause's end is in the record): assumed
RECORD_LEAD_S = 0.5
#: how often the protocol re-sends its command (the slave's command rate)
COMMAND_PERIOD_S = 0.01
#: drive force limit requested by the protocol (N)
PROTOCOL_FORCE_LIMIT_N = 120.0
#: fitting window of Sec. 4.1 (points each side of the contact)
FIT_POINTS = 20

#: factor ranges accepted for custom experiments (the paper's ranges, widened ×2 where physical)
MASS_RANGE_G = (6.0, 72.0)
SPEED_RANGE_MM_S = (0.2, 20.0)

#: The fitted constants of the realistic rig (``python -m sim_plant.calibration``; each fitted to
#: one named number of the paper, sim_plant.calibration.fitted_cells, docs/sim_plant.md).
CALIBRATION = Calibration(k_tissue_n_per_m=274.5, tau_tissue_s=0.651, softening_per_cycle=0.0261,
                          kwire_free_length_m=(0.03143, 0.03605, 0.03478, 0.04158), slow_stiffness_ratio=0.05,
                          slow_tau_s=15.0)
#: The ideal rig keeps the constants of its own calibration (2026-12-13, no pause before the push).
CALIBRATION_IDEAL = Calibration(k_tissue_n_per_m=300.0, tau_tissue_s=0.4, softening_per_cycle=0.025,
                                kwire_free_length_m=(0.0310, 0.0356, 0.0340, 0.0385))

#: Stiffness loss per earlier stretch cycle of a strip (fitted: the paper's K2 ×5.6 for ×6 tissue mass)
SOFTENING_PER_CYCLE = CALIBRATION.softening_per_cycle

#: free K-wire length per specimen (femur = table), fitted to one Table 5 VTP per table
SPECIMEN_KWIRE_FREE_LENGTH_M: dict[int, float] = {i + 1: v for i, v in enumerate(CALIBRATION.kwire_free_length_m)}


@dataclass(frozen=True, slots=True)
class ExperimentPreset:
    """One experiment of Tables 1–4 (user-facing units in the names)."""

    id: str
    tissue_mass_g: float
    collision_area_mm2: float
    collision_angle_deg: float
    speed_mm_s: float
    specimen: int = 1  #: femur (= table) whose fixation and tissue are used
    prior_cycles: tuple[int, ...] = ()  #: earlier stretch cycles per strip

    def __post_init__(self) -> None:
        check_factors(self.tissue_mass_g, self.collision_area_mm2, self.collision_angle_deg, self.speed_mm_s)
        if self.specimen not in SPECIMEN_KWIRE_FREE_LENGTH_M:
            raise ConfigError(f"specimen = {self.specimen!r}: must be one of {sorted(SPECIMEN_KWIRE_FREE_LENGTH_M)}")

    @property
    def table(self) -> int:
        return int(self.id.split(".")[0]) if "." in self.id else 0

    @property
    def n_strips(self) -> int:
        return int(round(self.tissue_mass_g / (STRIP_MASS_KG * 1e3)))

    @property
    def speed_mps(self) -> float:
        return self.speed_mm_s * 1e-3

    def factors(self) -> dict[str, float]:
        return {"tissue_mass_g": self.tissue_mass_g, "collision_area_mm2": self.collision_area_mm2,
                "collision_angle_deg": self.collision_angle_deg, "speed_mm_s": self.speed_mm_s}


def check_factors(mass_g: float, area_mm2: float, angle_deg: float, speed_mm_s: float) -> None:
    """Raise ConfigError naming the factor and its unit when out of range."""
    def num(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    lo, hi = MASS_RANGE_G
    if not num(mass_g) or not lo <= mass_g <= hi:
        raise ConfigError(f"tissue_mass_g = {mass_g!r} g: must be {lo:g} … {hi:g}")
    strips = mass_g / (STRIP_MASS_KG * 1e3)
    if abs(strips - round(strips)) > 1e-6:
        raise ConfigError(f"tissue_mass_g = {mass_g!r} g: must be a multiple of 6 g (one strip)")
    if not num(area_mm2) or not 6.0 <= area_mm2 <= 96.0:
        raise ConfigError(f"collision_area_mm2 = {area_mm2!r} mm²: must be 6 … 96")
    if not num(angle_deg) or not 10.0 <= angle_deg <= 90.0:
        raise ConfigError(f"collision_angle_deg = {angle_deg!r} degrees: must be 10 … 90")
    lo, hi = SPEED_RANGE_MM_S
    if not num(speed_mm_s) or not lo <= speed_mm_s <= hi:
        raise ConfigError(f"speed_mm_s = {speed_mm_s!r} mm/s: must be {lo:g} … {hi:g}")


def _table_presets() -> dict[str, ExperimentPreset]:
    presets: dict[str, ExperimentPreset] = {}
    # Table 1: tissue mass 6 … 36 g. Strips are added one per experiment, so
    # strip i (0-based) has been stretched (k − 1 − i) times before experiment k.
    for k, mass in enumerate((6, 12, 18, 24, 30, 36), start=1):
        cycles = tuple(k - 1 - i for i in range(mass // 6))
        presets[f"1.{k}"] = ExperimentPreset(f"1.{k}", mass, 12, 90, 1, specimen=1, prior_cycles=cycles)
    # Table 2: area 12 … 48 mm², run from the largest area down (Sec. 4.1).
    for k, area in enumerate((12, 24, 36, 48), start=1):
        presets[f"2.{k}"] = ExperimentPreset(f"2.{k}", 24, area, 90, 1, specimen=2, prior_cycles=(4 - k,) * 4)
    # Table 3: angle 30 … 90°, Table 4: speed 1 … 9 mm/s, run in order.
    for k, angle in enumerate((30, 50, 70, 90), start=1):
        presets[f"3.{k}"] = ExperimentPreset(f"3.{k}", 24, 12, angle, 1, specimen=3, prior_cycles=(k - 1,) * 4)
    for k, speed in enumerate((1, 3, 5, 7, 9), start=1):
        presets[f"4.{k}"] = ExperimentPreset(f"4.{k}", 24, 12, 90, speed, specimen=4, prior_cycles=(k - 1,) * 4)
    return presets


#: the 19 experiments of Tables 1–4, by id ("1.1" … "4.5")
PAPER_EXPERIMENTS: dict[str, ExperimentPreset] = _table_presets()

#: Table 5 of the paper: id -> (NIP, MIP, VTP) before and after optimisation (a = b = 20)
PAPER_TABLE5: dict[str, tuple[tuple[int, float, float], tuple[int, float, float]]] = {
    "1.1": ((7, 1883.0, 220.7), (0, 0.0, 220.7)),
    "1.3": ((4, 53.0, 69.3), (0, 0.0, 69.3)),
    "1.5": ((1, 20.96, 46.2), (1, 6.1, 46.2)),
    "2.1": ((1, 54.29, 37.78), (0, 0.0, 37.8)),
    "2.3": ((2, 66.52, 41.77), (0, 0.0, 41.8)),
    "3.1": ((2, 196.3, 15.42), (0, 0.0, 15.4)),
    "3.3": ((1, 53.91, 37.19), (0, 0.0, 37.2)),
    "4.1": ((1, 60.21, 23.16), (0, 0.0, 23.16)),
    "4.3": ((1, 1867.0, 21.97), (0, 0.0, 22.0)),
    "4.5": ((1, 235.6, 14.16), (0, 0.0, 14.16)),
}


def get_preset(preset: ExperimentPreset | str) -> ExperimentPreset:
    """A preset by id; a bad id raises UserError listing the valid ones."""
    if isinstance(preset, ExperimentPreset):
        return preset
    key = str(preset).strip()
    try:
        return PAPER_EXPERIMENTS[key]
    except KeyError:
        raise UserError(f"unknown experiment {key!r}: expected one of 1.1 … 1.6, 2.1 … 2.4, 3.1 … 3.4, "
                        "4.1 … 4.5") from None


#: the rigs :func:`rig_params_for` builds
RIGS = ("realistic", "ideal")


def realistic_sensor() -> SensorParams:
    """The Nano-17 of the realistic rig: its noise and drift come from the disturbance components."""
    return SensorParams(noise_std_n=0.0, drift_rate_n_per_s=0.0, drift_walk_n_per_sqrt_s=0.0, resolution_n=0.0)


def as_rig(params: RigParams, rig: str) -> RigParams:
    """``params`` turned into the ideal or realistic rig (tissue, contact and axis kept).

    Realistic: every disturbance on, the sensor's noise, drift and 1/160 N
    counts from :class:`sim_plant.disturbances.SensorNoise` / ``ThermalDrift``.
    Ideal: none; the sensor gets :class:`SensorParams`' default white noise,
    bias, drift and quantisation. Rate, latency, loss and filter are kept.
    """
    check_rig(rig)
    if rig == params.realism:
        return params
    keep = {"rate_hz": params.sensor.rate_hz, "latency_s": params.sensor.latency_s,
            "drop_probability": params.sensor.drop_probability, "lowpass_hz": params.sensor.lowpass_hz,
            "range_n": params.sensor.range_n}
    if rig == "realistic":
        return replace(params, disturbances=Disturbances.realistic(), sensor=replace(realistic_sensor(), **keep))
    return replace(params, disturbances=Disturbances.none(), sensor=replace(SensorParams(), **keep))


def check_rig(rig: str) -> str:
    if rig not in RIGS:
        raise UserError(f"rig {rig!r}: expected one of {', '.join(RIGS)}")
    return rig


def rig_params_for(preset: ExperimentPreset | str, *, tissue: TissueParams | None = None,
                   contact: Any = None, axis: AxisParams | None = None, sensor: SensorParams | None = None,
                   geometry: BoneGeometry | None = None, disturbances: Disturbances | None = None,
                   rig: str = "realistic", calibration: Calibration | None = None) -> RigParams:
    """Rig parameters of an experiment (contact at x = 0, the start position).

    ``rig="realistic"`` (default) switches every disturbance of
    :mod:`sim_plant.disturbances` on, ``"ideal"`` none (the paper's
    equations; the sensor keeps its white noise, bias and drift of
    :class:`SensorParams`). ``disturbances=`` overrides either.
    """
    p = get_preset(preset)
    check_rig(rig)
    if disturbances is None:
        disturbances = Disturbances.realistic() if rig == "realistic" else Disturbances.none()
    if sensor is None:
        sensor = realistic_sensor() if disturbances.sensor_noise.enabled else SensorParams()
    cal = calibration or (CALIBRATION if rig == "realistic" else CALIBRATION_IDEAL)
    if tissue is None:
        tissue = TissueParams(n_strips=p.n_strips, k_series_n_per_m=cal.k_tissue_n_per_m,
                              k_kelvin_n_per_m=cal.k_tissue_n_per_m, eta_n_s_per_m=cal.eta_n_s_per_m,
                              softening_per_cycle=cal.softening_per_cycle, prior_cycles=p.prior_cycles,
                              slow_stiffness_n_per_m=cal.slow_stiffness_ratio * cal.k_tissue_n_per_m,
                              slow_tau_s=cal.slow_tau_s)
    if contact is None:
        geom = geometry or BoneGeometry(kwire_free_length_m=cal.kwire(p.specimen))
        contact = contact_from_geometry(p.collision_area_mm2, p.collision_angle_deg, geom)
    return RigParams(tissue=tissue, contact=contact, axis=axis or AxisParams(), sensor=sensor,
                     disturbances=disturbances)


@dataclass(frozen=True, slots=True)
class ProtocolRecord:
    """One simulated force curve."""

    preset: ExperimentPreset
    seed: int
    t_s: FloatArray  #: sensor timestamps of the delivered samples (s)
    force_n: FloatArray  #: Fz (N)
    saturated: NDArray[np.bool_]
    contact_time_s: float  #: true first contact (s, sim clock)
    push_start_s: float  #: when the push toward the proximal fragment was commanded
    push_end_s: float  #: when the axis reached the end of the push (reference)
    pos_m: FloatArray = field(default_factory=lambda: np.zeros(0))  #: encoder position at each sample
    params: RigParams | None = None
    duration_s: float = math.nan  #: simulated time of the whole run (pull, pause, push, holds)

    def to_csv(self, path: str) -> None:
        """Write ``t,force`` (s, N): the format ``fracture-teleop detect`` reads."""
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("t,force\n")
            for t, f in zip(self.t_s, self.force_n):
                fh.write(f"{t:.6f},{f:.6f}\n")


#: what a commander and a stop condition are shown each period: the state, or (compiled path) its
#: readout (sim_plant.rig_model.RigReadout: the same fields, the whole state built only when asked)
RigView = RigState | RigReadout
Commander = Callable[[float, RigView], AxisCommand | None]


def simulate(params: RigParams, commander: Commander, duration_s: float, seed: int = 0,
             command_period_s: float = COMMAND_PERIOD_S, start_pos_m: float | None = None,
             stop: Callable[[float, RigView], bool] | None = None, fast: bool | None = None
             ) -> tuple[RigState, list[ForceSample], list[tuple[float, float]], list[float]]:
    """Lockstep loop: every ``command_period_s`` ask ``commander`` and advance the rig.

    Returns the final state, the delivered force samples, (t, encoder
    position) pairs at the command rate and the times at which the contact
    gap closed (every onset, in order). ``fast=False`` steps the reference
    :func:`sim_plant.rig.rig_step` even when the compiled kernel is available.
    ``commander`` and ``stop`` see the rig's current state (:meth:`SimRig.readout`).
    """
    rig = SimRig(params, seed, start_pos_m, fast=fast)  # the compiled kernel when numba is there, else rig_step
    state: RigView = rig.state
    samples: list[ForceSample] = []
    positions: list[tuple[float, float]] = []
    onsets: list[float] = []
    n = int(math.ceil(duration_s / command_period_s))
    for k in range(n + 1):
        t = k * command_period_s
        cmd = commander(t, state)
        out = rig.advance(t + command_period_s, cmd, axis_states=False)  # only the force samples are kept
        state = rig.readout()  # not rig.state: building the whole state every period cost a third of the loop
        for o in out:
            if isinstance(o, ForceSample):
                samples.append(o)
        positions.append((state.t_s, state.x_meas))
        onset = state.contact_onset_s
        if onset == onset and (not onsets or onset != onsets[-1]):
            onsets.append(onset)
        if stop is not None and stop(state.t_s, state):
            break
    return rig.state, samples, positions, onsets


def _first_after(times: list[float], t0: float) -> float:
    return next((t for t in times if t >= t0), math.nan)


class _PaperProtocol:
    """Pull 4 mm, dwell, push 5 mm, at constant speed (POSITION commands)."""

    def __init__(self, speed_mps: float, force_limit_n: float = PROTOCOL_FORCE_LIMIT_N,
                 start_m: float = 0.0) -> None:
        self.v = speed_mps
        self.flim = force_limit_n
        self.start = start_m
        self.phase = 0
        self.seq = 0
        self.t_phase = 0.0
        self.push_start = math.nan
        self.push_end = math.nan
        self.pull_end = math.nan

    def _next_phase(self, t: float, x_ref: float, v_ref: float) -> None:
        # at most one step a period, on the state the last period left
        if self.phase == 0 and t >= START_HOLD_S:
            self.phase, self.t_phase = 1, t
        elif self.phase == 1 and x_ref == self.start - PULL_M and v_ref == 0.0:
            self.phase, self.t_phase, self.pull_end = 2, t, t
        elif self.phase == 2 and t >= self.t_phase + DWELL_S:
            self.phase, self.t_phase, self.push_start = 3, t, t
        elif self.phase == 3 and x_ref == self.start - PULL_M + PUSH_M and v_ref == 0.0:
            self.phase, self.t_phase, self.push_end = 4, t, t

    def _target(self) -> float:
        return {0: self.start, 1: self.start - PULL_M, 2: self.start - PULL_M}.get(
            self.phase, self.start - PULL_M + PUSH_M)

    def __call__(self, t: float, state: RigView) -> AxisCommand:
        self._next_phase(t, state.x_ref, state.v_ref)
        self.seq += 1
        return AxisCommand(t, AxisMode.POSITION, self._target(), self.v, self.flim, self.seq)

    def run(self, rig: SimRig, last_period: int, command_period_s: float = COMMAND_PERIOD_S) -> list[PeriodRun]:
        """Drive ``rig`` through the protocol, a phase per :meth:`SimRig.run_periods` call.

        The same periods, commands and stop as ``simulate(params, self, ..., stop=self.done)``
        with ``last_period + 1`` periods at most (tests/sim_plant/test_rig_periods.py):
        a phase's command is held (one object: the drive does not act on ``t_s`` and ``seq``)
        until the period after which its end condition holds (the move arrived, the time is up).
        """
        runs: list[PeriodRun] = []
        state = rig.readout()
        x_ref, v_ref = state.x_ref, state.v_ref
        k = 0
        while k <= last_period:
            t = k * command_period_s
            self._next_phase(t, x_ref, v_ref)
            reach, stop_at, end = math.nan, math.inf, last_period + 1
            if self.phase in (0, 2):  # held until the period whose start time ends the phase
                t_next = START_HOLD_S if self.phase == 0 else self.t_phase + DWELL_S
                end = k + 1
                while end <= last_period and end * command_period_s < t_next:
                    end += 1
            elif self.phase in (1, 3):
                reach = self._target()
            else:
                stop_at = self.t_phase + END_HOLD_S  # done()
            self.seq += 1
            cmd = AxisCommand(t, AxisMode.POSITION, self._target(), self.v, self.flim, self.seq)
            periods = range(k, end)
            run = rig.run_periods([j * command_period_s + command_period_s for j in periods], [cmd] * len(periods),
                                  reach_setpoint_m=reach, stop_at_s=stop_at)
            runs.append(run)
            k += run.periods
            if run.periods == 0 or self.phase == 4:  # done (or out of periods)
                break
            x_ref, v_ref = float(run.x_ref_m[-1]), float(run.v_ref_mps[-1])
        return runs

    def done(self, t: float, state: RigView) -> bool:
        return self.phase == 4 and t >= self.t_phase + END_HOLD_S


def run_protocol(preset: ExperimentPreset | str, seed: int = 0, sensor_rate_hz: float = 100.0,
                 params: RigParams | None = None, include_pull: bool = False) -> ProtocolRecord:
    """Simulate one experiment of the paper and return its force curve.

    Parameters
    ----------
    preset : ExperimentPreset or str
        The experiment ("1.1" … "4.5") or a custom preset.
    seed : int
        Tissue variability and sensor noise.
    sensor_rate_hz : float
        Sensor sample rate (the paper: 100 Hz).
    params : RigParams, optional
        Full override of the rig (default: :func:`rig_params_for`).
    include_pull : bool
        Keep the samples of the pull (and the start hold) in the record. The
        paper recorded the force from the end of the pull on (Sec. 3.3), which
        is the default: the record starts with the pause ``DWELL_S`` before
        the push.
    """
    p = get_preset(preset)
    if params is None:
        params = rig_params_for(p)
    if params.sensor.rate_hz != sensor_rate_hz:
        params = replace(params, sensor=replace(params.sensor, rate_hz=float(sensor_rate_hz)))
    proto = _PaperProtocol(p.speed_mps, start_m=params.contact.contact_pos_m)
    travel = (PULL_M + PUSH_M) / p.speed_mps
    duration = START_HOLD_S + travel + DWELL_S + END_HOLD_S + 2.0
    rig = SimRig(params, seed)
    # simulate(params, proto, duration, seed, stop=proto.done), a phase per call (_PaperProtocol.run)
    runs = proto.run(rig, int(math.ceil(duration / COMMAND_PERIOD_S)))
    t = np.concatenate([r.sample_t_s for r in runs])
    f = np.concatenate([r.sample_force_n for r in runs])
    sat = (np.concatenate([r.sample_flags for r in runs]) & int(SensorFlag.SATURATED)) != 0
    if not include_pull:
        record_from = max(proto.pull_end, proto.push_start - RECORD_LEAD_S)
        keep = t >= record_from - 1e-9
        t, f, sat = t[keep], f[keep], sat[keep]
    pt = np.concatenate([r.t_s for r in runs])
    px = np.concatenate([r.x_meas_m for r in runs])
    onsets: list[float] = []  # every closing of the gap, in order
    for onset in np.concatenate([r.contact_onset_s for r in runs]).tolist():
        if onset == onset and (not onsets or onset != onsets[-1]):
            onsets.append(onset)
    pos = np.interp(t, pt, px) if len(pt) else np.zeros_like(t)
    return ProtocolRecord(p, int(seed), t, f, sat, _first_after(onsets, proto.push_start), proto.push_start,
                          proto.push_end, pos, params, rig.state.t_s)


# analysis ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SlopeFit:
    """Sec. 4.1: slopes fitted on ``FIT_POINTS`` samples either side of the contact."""

    k1_n_s: float  #: after contact (N/s; negative: the force falls)
    k2_n_s: float  #: before contact (N/s; negative)
    kr: float  #: K1 / K2

    def to_json_dict(self) -> dict[str, float]:
        return {"k1": self.k1_n_s, "k2": self.k2_n_s, "kr": self.kr}


def fit_contact_slopes(t_s: Sequence[float] | FloatArray, force_n: Sequence[float] | FloatArray,
                       contact_time_s: float, n_points: int = FIT_POINTS, motion_end_s: float = math.inf
                       ) -> SlopeFit:
    """K2 on the ``n_points`` samples before ``contact_time_s``, K1 on the ``n_points`` from it on.

    ``motion_end_s``: end of the push. K1 is fitted only on samples while the
    fragment still moves (at least 5): at 7–9 mm/s the 1 mm over-travel lasts
    fewer than 20 samples at 100 Hz, and a window reaching into the hold
    would measure the stop, not the contact stiffness (docs/sim_plant.md).
    """
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(force_n, dtype=float)
    i = int(np.searchsorted(t, contact_time_s - 1e-12))
    if i < n_points or i + n_points > len(t):
        raise UserError(f"contact at {contact_time_s:.3f} s leaves fewer than {n_points} samples on one side")
    n_after = n_points
    if math.isfinite(motion_end_s):
        moving = int(np.searchsorted(t, motion_end_s + 1e-12)) - i
        n_after = max(min(5, n_points), min(n_points, moving))
    before = slice(i - n_points, i)
    after = slice(i, i + n_after)
    k2 = float(np.polyfit(t[before] - t[i], f[before], 1)[0])
    k1 = float(np.polyfit(t[after] - t[i], f[after], 1)[0])
    return SlopeFit(k1, k2, k1 / k2 if k2 != 0.0 else math.inf)


def irregular_motion_record(seed: int = 0, sensor_rate_hz: float = 100.0,
                            base: ExperimentPreset | str = "1.4", rig: str = "realistic") -> ProtocolRecord:
    """Fig. 12: experiment 1.4 with an irregular approach before the collision.

    The push of the protocol is replaced by a hand-like approach: bursts of
    motion at 0.5–2 mm/s separated by pauses (where the force curve is flat
    and the raw ratio KR of Eq. 10 spikes), then a steady push into the bone.
    """
    p = get_preset(base)
    params = rig_params_for(p, rig=rig)
    if params.sensor.rate_hz != sensor_rate_hz:
        params = replace(params, sensor=replace(params.sensor, rate_hz=float(sensor_rate_hz)))
    # (duration s, velocity mm/s) of the approach from −4 mm; ends 1 mm past contact
    script = [(0.8, 1.0), (0.6, 0.0), (0.5, 2.0), (0.4, 0.0), (1.0, 0.5), (0.7, 0.0), (0.6, 1.5), (0.5, 0.0),
              (0.3, -0.5), (0.4, 0.0)]
    done = sum(d * v for d, v in script)  # mm covered by the bursts
    final_mm = PUSH_M * 1e3 - done
    t_pull = START_HOLD_S + PULL_M / p.speed_mps + 0.2
    seq = [0]

    def commander(t: float, state: RigView) -> AxisCommand:
        seq[0] += 1
        if t < START_HOLD_S:
            return AxisCommand(t, AxisMode.POSITION, 0.0, p.speed_mps, PROTOCOL_FORCE_LIMIT_N, seq[0])
        if t < t_pull + DWELL_S:
            return AxisCommand(t, AxisMode.POSITION, -PULL_M, p.speed_mps, PROTOCOL_FORCE_LIMIT_N, seq[0])
        tau = t - t_pull - DWELL_S
        for d, v in script:
            if tau < d:
                return AxisCommand(t, AxisMode.VELOCITY, v * 1e-3, 0.01, PROTOCOL_FORCE_LIMIT_N, seq[0])
            tau -= d
        return AxisCommand(t, AxisMode.POSITION, -PULL_M + PUSH_M, 1e-3, PROTOCOL_FORCE_LIMIT_N, seq[0])

    push_start = t_pull + DWELL_S
    duration = push_start + sum(d for d, _ in script) + final_mm / 1.0 + END_HOLD_S + 0.5
    state, samples, positions, onsets = simulate(params, commander, duration, seed)
    samples = [s for s in samples if s.t_s >= push_start - 1e-9]
    t = np.array([s.t_s for s in samples])
    f = np.array([s.force_n for s in samples])
    sat = np.array([s.saturated for s in samples], dtype=bool)
    pt = np.array([q[0] for q in positions])
    px = np.array([q[1] for q in positions])
    preset = replace(p, id="irregular")
    return ProtocolRecord(preset, int(seed), t, f, sat, _first_after(onsets, push_start), push_start, math.nan,
                          np.interp(t, pt, px), params, state.t_s)
