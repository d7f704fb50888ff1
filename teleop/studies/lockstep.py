"""Closed-loop reduction in lockstep: scripted operator ↔ slave core ↔ simulated rig.

One process, one clock, faster than real time, deterministic for a seed. Per
control period ``T`` (1 kHz):

1. the rig runs ``(t−T, t]`` under the command the slave sent at ``t−T`` and
   returns the telemetry delivered by ``t`` (its sensor latency included);
2. the operator perceives the feedback, status and collision cue that have
   crossed the master↔slave link by ``t`` and produces its command; the
   master sends it (and a heartbeat every ``heartbeat_period_s``) with the
   link latency;
3. the slave core steps with what has arrived; its axis command goes to the
   rig at the next period.

Faults are injected between these parts (:class:`Injection`, one kind per
fault of the table: :data:`teleop.studies.injections.INJECTIONS`): the link
drops heartbeats or commands, the sensor sends NaN, a repeated (out-of-order)
sample, a saturated, invalid or over-limit one, or nothing; the encoder reads
beyond a soft limit; the plant link goes silent or slow; the drive reports a
fault or follows another commander; the detector raises; the slave's clock
repeats a period.

With a rig-link injection (``rig_link_delay``, ``drive_hijack``,
``commander_taken``) the rig speaks the protocol's acknowledgement from the
start of the run: its axis states carry the ``seq`` of the last command the
drive accepted (RIG_AXIS_STATE.command_seq), and commands and telemetry cross
a rig link whose delay the injection sets; as the slave node does on the
rig's RIG_STATUS, the session latches COMMANDER_LOST when the rig names
another commander.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Set as AbstractSet
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from haptics.operator_profiles import PROFILES, time_to_travel
from haptics.scripted_operator import ScriptedParams, make_operator
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample, Received, SensorFlag
from teleop.core.errors import ConfigError, UserError
from teleop.core.jsonable import finite_or_none
from teleop.protocol.messages import CollisionEvent, Feedback, Heartbeat, OperatorCommand, SafetyState, SafetyStatus
from teleop.studies.injections import HIJACK_VEL_MPS, INJECTIONS, RIG_LINK_DELAY_S
from teleop.slave.config import SlaveConfig
from teleop.slave.control_law import operator_damping
from teleop.slave.core import SlaveCore
from teleop.slave.faults import Fault
from teleop.slave.invariants import MonitorLimits, PeriodRecord, SlaveObserver, Violation

if TYPE_CHECKING:
    from sim_plant.params import RigParams

__all__ = ["INJECTIONS", "Injection", "RunResult", "SessionSpec", "check_config_for_rig", "check_start_for_slave",
           "with_added_noise", "run_session"]

# module constants: on Python 3.11 each enum member read (``AxisMode.POSITION``) goes through
# EnumType's __getattr__ hook, and the loop below runs every period (issue 14)
_MODE_POSITION = AxisMode.POSITION
_STATE_DISABLED = SafetyState.DISABLED
_NONE_ACTIVE: frozenset[str] = frozenset()

#: the push goes on this far past the bone the operator knows of (paper Sec. 3.3: 4 mm pulled, 5 mm
#: pushed back)
PUSH_PAST_M = 0.001


@dataclass(frozen=True, slots=True)
class Injection:
    """Inject ``kind`` from ``start_s`` for ``duration_s``; times relative to ``ref``.

    ``ref``: ``"start"`` (t = 0) or ``"push"`` (when the operator starts
    pushing toward the proximal fragment).
    """

    kind: str
    start_s: float
    duration_s: float = math.inf
    ref: str = "push"

    def __post_init__(self) -> None:
        if self.kind not in INJECTIONS:
            raise UserError(f"unknown injection {self.kind!r}: expected one of {', '.join(INJECTIONS)}")
        if self.ref not in ("start", "push"):
            raise UserError(f"injection ref {self.ref!r}: expected 'start' or 'push'")


@dataclass(frozen=True, slots=True)
class SessionSpec:
    """One closed-loop run."""

    experiment: str = "4.5"
    speed_mm_s: float | None = None  #: None: the experiment's own speed
    operator: str = "hurried"  #: a profile of haptics.operator_profiles.PROFILES
    #: start this far from contact (m; the operator knows it and does not pull); None: the paper protocol
    #: (start at contact, pull 4 mm, push back)
    gap_m: float | None = None
    detector: str = "default"  #: a registry key (detection.keys.KEYS); "none": no detector
    seed: int = 0
    config: SlaveConfig = field(default_factory=SlaveConfig)
    link_latency_s: float = 0.001  #: master ↔ slave, each way
    heartbeat_period_s: float = 0.01
    #: without contact: run this long after the push would have ended by the operator's own plan (allowing
    #: 3x its time, or 5 s more, for the slave holding it back)
    after_push_s: float = 1.0
    after_contact_s: float = 1.5  #: with contact: run this long after it
    max_duration_s: float = 120.0
    #: a profile that never reaches the bone (``tissue``) is watched this long after the push began
    no_contact_s: float = 20.0
    injections: tuple[Injection, ...] = ()
    record: bool = False  #: keep per-period traces (for plots)
    #: the invariant monitor's limits (teleop.slave.invariants); None: from ``config``
    monitor: MonitorLimits | None = None
    #: a user's control law (teleop.slave.control_law.LinearLaw) in place of the built-in admittance;
    #: the caller proves it first (require_stable(config, law=…))
    controller: Any = None
    rig: str = "realistic"  #: simulated rig: "realistic" (disturbances on) or "ideal" (docs/sim_plant.md)
    #: white noise σ the force sensor adds on top of the rig's own (N; 0: the rig's Nano-17 as it is). The
    #: slave is configured for the sum (``sensor_noise_n`` = hypot(config's, this)), as an installer sets
    #: it for the sensor actually fitted
    added_noise_n: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.added_noise_n) and 0.0 <= self.added_noise_n <= 0.5):
            raise UserError(f"added_noise_n = {self.added_noise_n} N: must be 0 … 0.5")
        if self.rig not in ("realistic", "ideal"):
            raise UserError(f"rig {self.rig!r}: expected 'realistic' or 'ideal'")
        if self.operator not in PROFILES:
            raise UserError(f"operator {self.operator!r}: expected one of {', '.join(PROFILES)}")
        if self.gap_m is not None and not (math.isfinite(self.gap_m) and 0.0 <= self.gap_m <= 0.05):
            raise UserError(f"gap_mm = {self.gap_m * 1e3:g} mm: must be 0 … 50")
        from detection.keys import KEYS

        if self.detector not in KEYS:
            raise UserError(f"detector {self.detector!r}: expected a registry key, one of {', '.join(KEYS)}")
        if not (0.0 <= self.link_latency_s < 0.04):
            raise UserError(f"link_latency_s = {self.link_latency_s} s: must be 0 … 0.04")


@dataclass
class RunResult:
    """What one run measured (JSON field names of ``fracture-teleop simulate``).

    Times are on the session clock (s). ``contact_time_s``: the approach's
    contact — the gap closing after the push began, located inside the period
    (the protocol starts *at* contact, so the start does not count).
    ``detection_time_s``: the period whose sample made the detector fire;
    ``clamp_time_s``: the first period whose setpoint obeyed the clamp;
    ``standstill_time_s``: first period after the clamp (or, without one,
    after contact) with |true velocity| ≤ ``standstill_speed_mps``.
    ``travel_after_contact_mm``: deepest true position past the contact
    position; ``peak_contact_force_n``: largest true bone-on-bone force of the
    run. ``approach_time_s``: from the push's start to the contact.
    ``faults``: every fault raised once the operator had enabled, in
    order of appearance. ``false_detections``: detections before the contact.
    """

    experiment: str
    speed_mm_s: float
    operator: str
    detector: str
    contact_time_s: float
    detection_time_s: float
    clamp_time_s: float
    standstill_time_s: float
    travel_after_contact_mm: float
    peak_contact_force_n: float
    final_state: str
    faults: list[str]
    detected: bool
    false_detections: int
    detections_s: list[float]
    clamp_delay_periods: float  #: (clamp − detection) / control period
    peak_abs_sensor_force_n: float
    duration_s: float
    push_start_s: float
    speed_at_contact_mm_s: float
    gap_mm: float | None = None  #: the run started this far from contact (None: the paper protocol)
    added_noise_n: float = 0.0  #: white noise σ added to the rig's sensor (SessionSpec.added_noise_n)
    #: the slave left DISABLED at least once (its published status); a run where it never did measured nothing
    enabled: bool = True
    trace: dict[str, list[float]] | None = None
    #: every safety-invariant violation of the run (teleop.slave.invariants; empty: all held)
    violations: list[Violation] = field(default_factory=list)
    records: list[PeriodRecord] | None = None  #: the monitor's per-period records (with ``record``)

    @property
    def approach_time_s(self) -> float:
        """From the push's start to the contact, s (NaN without contact)."""
        return self.contact_time_s - self.push_start_s

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "speed_mm_s": self.speed_mm_s,
            "operator": self.operator,
            "detector": self.detector,
            "contact_time_s": finite_or_none(self.contact_time_s, 6),
            "detection_time_s": finite_or_none(self.detection_time_s, 6),
            "clamp_time_s": finite_or_none(self.clamp_time_s, 6),
            "standstill_time_s": finite_or_none(self.standstill_time_s, 6),
            "travel_after_contact_mm": finite_or_none(self.travel_after_contact_mm, 4),
            "peak_contact_force_n": finite_or_none(self.peak_contact_force_n, 3),
            "final_state": self.final_state,
            "faults": list(self.faults),
            "detected": self.detected,
            "false_detections": self.false_detections,
            "clamp_delay_periods": finite_or_none(self.clamp_delay_periods, 3),
            "peak_abs_sensor_force_n": finite_or_none(self.peak_abs_sensor_force_n, 3),
            "duration_s": finite_or_none(self.duration_s, 3),
            "speed_at_contact_mm_s": finite_or_none(self.speed_at_contact_mm_s, 3),
            "gap_mm": self.gap_mm,
            "added_noise_n": self.added_noise_n,
            "enabled": self.enabled,
            "approach_time_s": finite_or_none(self.approach_time_s, 4),
            "invariant_violations": len(self.violations),
        }


def with_added_noise(config: SlaveConfig, rig_params: RigParams, sigma_n: float) -> tuple[SlaveConfig, RigParams]:
    """The rig's sensor with white noise σ = ``sigma_n`` (N) more, and the slave configured for the sum.

    Independent noises add in quadrature: the sensor's own white σ and the
    slave's ``sensor_noise_n`` each become hypot(theirs, ``sigma_n``).
    """
    sensor = rig_params.sensor
    noisier = replace(rig_params, sensor=replace(sensor, noise_std_n=math.hypot(sensor.noise_std_n, sigma_n)))
    return replace(config, sensor_noise_n=math.hypot(config.sensor_noise_n, sigma_n)), noisier


def check_config_for_rig(config: SlaveConfig, rig_params: RigParams) -> None:
    """Refuse a slave configuration that the rig's drive cannot follow (ConfigError naming the field)."""
    ax = rig_params.axis
    lim = config.limits
    if lim.max_decel_mps2 > ax.accel_limit_mps2:
        raise ConfigError(
            f"limits.max_decel_mps2 = {lim.max_decel_mps2} m/s²: the drive ramps its velocity at "
            f"{ax.accel_limit_mps2} m/s²; a faster stop would not be followed"
        )
    if lim.max_speed_mps > ax.max_vel_mps:
        raise ConfigError(f"limits.max_speed_mps = {lim.max_speed_mps} m/s: above the drive's {ax.max_vel_mps} m/s")
    if lim.drive_force_limit_n > ax.motor_force_limit_n:
        raise ConfigError(
            f"limits.drive_force_limit_n = {lim.drive_force_limit_n} N: above the drive's {ax.motor_force_limit_n} N"
        )
    if lim.pos_min_m < ax.travel_min_m or lim.pos_max_m > ax.travel_max_m:
        raise ConfigError(
            f"limits.pos_min_m/pos_max_m = [{lim.pos_min_m}, {lim.pos_max_m}] m: outside the drive's travel "
            f"[{ax.travel_min_m}, {ax.travel_max_m}] m"
        )
    if abs(config.sensor_rate_hz - rig_params.sensor.rate_hz) > 1e-9:
        raise ConfigError(
            f"sensor_rate_hz = {config.sensor_rate_hz} Hz: the rig's sensor runs at {rig_params.sensor.rate_hz} Hz"
        )
    if rig_params.sensor.latency_s > config.sensor_latency_max_s:
        raise ConfigError(
            f"sensor_latency_max_s = {config.sensor_latency_max_s} s: the rig's sensor latency is "
            f"{rig_params.sensor.latency_s} s"
        )


class _FaultyDetector:
    """Wraps the real detector; raises while the session says so (detector_error injection)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.fail = False

    needs_motion = False

    @property
    def threshold(self) -> float:
        return float(self.inner.threshold)

    def step(self, sample: Any, axis: Any) -> Any:
        if self.fail:
            from detection import InvalidSampleError

            raise InvalidSampleError("injected detector failure")
        return self.inner.step(sample, axis)

    def reset(self) -> None:
        self.inner.reset()

    def score_curve(self, *args: Any, **kwargs: Any) -> Any:
        return self.inner.score_curve(*args, **kwargs)


def check_start_for_slave(config: SlaveConfig, start_pos_m: float) -> None:
    """Refuse a start the slave would never enable from: outside its soft limits (UserError).

    The slave raises POSITION_LIMIT there and stays DISABLED, so a run from such a start
    measures nothing; it would only look like an approach that never reached the bone.
    """
    lim = config.limits
    if not lim.pos_min_m <= start_pos_m <= lim.pos_max_m:
        raise UserError(
            f"start at {start_pos_m * 1e3:g} mm (the gap from the contact): outside the slave's soft limits "
            f"limits.pos_min_m/pos_max_m = [{lim.pos_min_m * 1e3:g}, {lim.pos_max_m * 1e3:g}] mm; "
            "the slave would never enable"
        )


def _rig_for(spec: SessionSpec) -> tuple[RigParams, float]:
    from sim_plant.experiments import get_preset, rig_params_for

    preset = get_preset(spec.experiment)
    speed = preset.speed_mm_s if spec.speed_mm_s is None else float(spec.speed_mm_s)
    if not (math.isfinite(speed) and 0.1 <= speed <= 20.0):
        raise UserError(f"speed_mm_s = {speed:g} mm/s: must be 0.1 … 20")
    return rig_params_for(preset, rig=spec.rig), speed


def run_session(spec: SessionSpec, rig_params: RigParams | None = None) -> RunResult:
    """Run one closed-loop reduction; see the module docstring."""
    from sim_plant.rig import SimRig

    cfg = spec.config
    if rig_params is None:
        rig_params, speed_mm_s = _rig_for(spec)
    else:
        speed_mm_s = float(spec.speed_mm_s if spec.speed_mm_s is not None else 1.0)
    if spec.added_noise_n > 0.0:
        cfg, rig_params = with_added_noise(cfg, rig_params, spec.added_noise_n)
    check_config_for_rig(cfg, rig_params)
    speed = speed_mm_s * 1e-3
    contact_pos = rig_params.contact.contact_pos_m
    start_pos = None if spec.gap_m is None else contact_pos - spec.gap_m
    if start_pos is not None:
        check_start_for_slave(cfg, start_pos)
    rig = SimRig(rig_params, seed=spec.seed, start_pos_m=start_pos)
    from teleop.slave.core import detector_for

    detector: Any = detector_for(cfg, spec.detector)
    faulty: _FaultyDetector | None = None
    if detector is not None and any(i.kind == "detector_error" for i in spec.injections):
        faulty = _FaultyDetector(detector)
        detector = faulty
    core = SlaveCore(cfg, detector=detector, law=spec.controller)
    # the invariants are judged from outside: what the slave received, commanded and reported,
    # and what the rig's physics did (never the core's own decisions)
    observer = SlaveObserver(cfg, spec.monitor, keep_records=spec.record)
    params = ScriptedParams(speed_mps=speed, damping_n_s_per_m=operator_damping(cfg, spec.controller),
                            gap_m=spec.gap_m, seed=spec.seed)
    op = make_operator(spec.operator, params)
    # how long the push lasts: the operator's own plan until it has pushed 1 mm past the bone it
    # knows of (inf for a profile that never gets there)
    push_s = time_to_travel(op.profile, params.known_gap_m + PUSH_PAST_M)

    T = cfg.control_period_s
    lat = spec.link_latency_s
    hb_every = max(1, round(spec.heartbeat_period_s / T))
    to_slave_cmd: deque[tuple[float, OperatorCommand]] = deque()
    to_slave_hb: deque[tuple[float, Heartbeat]] = deque()
    to_master: deque[tuple[float, Feedback | None, SafetyStatus | None, tuple[CollisionEvent, ...]]] = deque()
    axis_cmd: AxisCommand | None = None
    last_force: ForceSample | None = None

    contact_t = math.nan
    peak_contact = 0.0
    peak_sensor = 0.0
    max_pos = -math.inf
    standstill_t = math.nan
    faults_seen: list[str] = []
    push_t = math.nan
    end_t = spec.max_duration_s
    trace: dict[str, list[float]] | None = (
        {k: [] for k in ("t_s", "pos_m", "fz_true_n", "contact_force_n", "force_cmd_n", "v_setpoint_mps",
                         "state", "kr_opt")} if spec.record else None
    )
    standstill_v = cfg.watchdog.standstill_speed_mps
    injections = spec.injections
    rig_link = _RigLink(cfg) if any(i.kind in _RIG_LINK_KINDS for i in injections) else None
    commander_lost = False
    t_core = 0.0  #: the time the core was last stepped with
    encoder_shift_m = math.nan  #: position_limit: the encoder's zero shift
    k = 0
    t = 0.0
    f_cmd = 0.0
    prev_gap = math.inf
    contact_speed = math.nan
    enabled = False
    while t < end_t:
        k += 1
        t = k * T
        active = _active(injections, t, push_t) if injections else _NONE_ACTIVE
        link_lost = "plant_link_loss" in active
        if "position_limit" in active:
            if math.isnan(encoder_shift_m):
                lim = cfg.limits
                encoder_shift_m = lim.pos_max_m + lim.pos_limit_tolerance_m + 0.001 - rig.truth.pos_m
        else:
            encoder_shift_m = math.nan
        if axis_cmd is not None and axis_cmd.mode == _MODE_POSITION and math.isfinite(encoder_shift_m):
            # the drive's position loop works in its encoder's (shifted) frame too
            axis_cmd = replace(axis_cmd, setpoint=axis_cmd.setpoint - encoder_shift_m)
        if rig_link is None:
            telemetry = rig.advance(t, None if link_lost else axis_cmd)
        else:
            telemetry = rig_link.exchange(t, None if link_lost else axis_cmd, active, rig.truth.pos_m,
                                          lambda cmd: rig.advance(t, cmd))
            if "commander_taken" in active and not commander_lost:
                # the rig's RIG_STATUS names another commander: the slave node latches this fault
                core.latch_fault(Fault.COMMANDER_LOST, "the rig reports another commander (injected)")
            commander_lost = "commander_taken" in active
        if active or encoder_shift_m == encoder_shift_m:  # something injected (NaN: no encoder shift)
            received = [] if link_lost else _inject_telemetry(telemetry, active, last_force, t, cfg, encoder_shift_m)
        else:  # most periods of most runs: the telemetry as the rig sent it
            received = [Received(t, v) for v in telemetry]
        for r in received:
            if isinstance(r.value, ForceSample) and r.value.usable:
                last_force = r.value
        truth = rig.truth
        gap = truth.contact_gap_m
        if math.isnan(contact_t) and not math.isnan(push_t) and gap <= 0.0 < prev_gap:
            # the approach's contact (the protocol starts *at* contact, so only a closing
            # after the push began counts), located inside the period by the gap's crossing
            contact_t = t - T + T * prev_gap / (prev_gap - gap)
            contact_speed = truth.vel_mps
            # keep watching the hurried operator push on after contact
            end_t = min(spec.max_duration_s, contact_t + spec.after_contact_s)
        prev_gap = gap
        peak_contact = max(peak_contact, truth.contact_force_n)
        peak_sensor = max(peak_sensor, abs(truth.sensor_force_n))
        if not math.isnan(contact_t):
            max_pos = max(max_pos, truth.pos_m)

        # master side: perceive, act, send
        fb = st = None
        evs: tuple[CollisionEvent, ...] = ()
        while to_master and to_master[0][0] <= t + 1e-12:
            _, f, s, e = to_master.popleft()
            fb = f or fb
            st = s or st
            evs = evs + e
        op.observe(t, fb, st, evs)
        action = op.act(t, T)
        if op.phase == "push" and math.isnan(push_t):
            push_t = t
            # the slave may hold the operator back (the approach envelope, a clamp): allow for it
            end_t = min(spec.max_duration_s, t + (max(3.0 * push_s, push_s + 5.0) + spec.after_push_s
                                                  if math.isfinite(push_s) else spec.no_contact_s))
        f_cmd = math.nan if "command_invalid" in active else action.force_cmd_n
        deadman = action.deadman and "deadman_release" not in active
        if "command_loss" not in active:
            to_slave_cmd.append((t + lat, OperatorCommand(t, k, f_cmd, deadman, action.acknowledge)))
        if k % hb_every == 0 and "heartbeat_loss" not in active:
            to_slave_hb.append((t + lat, Heartbeat(t, k // hb_every, "master")))

        # slave side
        cmd = hb = None
        while to_slave_cmd and to_slave_cmd[0][0] <= t + 1e-12:
            cmd = to_slave_cmd.popleft()[1]
        while to_slave_hb and to_slave_hb[0][0] <= t + 1e-12:
            hb = to_slave_hb.popleft()[1]
        if faulty is not None:
            faulty.fail = "detector_error" in active
        # a clock glitch: the slave's step time repeats the previous period's
        t_core = t_core if "clock_error" in active else t
        out = core.step(t_core, cmd, hb, received)
        axis_cmd = out.command
        observer.observe(t, cmd, hb, received, core.state, core.cause, out.command,
                         force_n=truth.sensor_force_n, pos_m=truth.pos_m,
                         commander_other=commander_lost if rig_link is not None else None)
        if out.feedback is not None or out.status is not None or out.events:
            to_master.append((t + lat, out.feedback, out.status, out.events))
        if out.status is not None and (enabled or out.status.state != _STATE_DISABLED):
            # faults raised once the operator has enabled (before that, silence is normal)
            enabled = True
            for name in out.status.faults:
                if name not in faults_seen:
                    faults_seen.append(name)

        # reaction: standstill after the clamp (or after contact without one)
        ref_t = core.clamp_times[0] if core.clamp_times else contact_t
        if math.isfinite(ref_t) and math.isnan(standstill_t) and t > ref_t and abs(truth.vel_mps) <= standstill_v:
            standstill_t = t
        if trace is not None:
            trace["t_s"].append(t)
            trace["pos_m"].append(truth.pos_m)
            trace["fz_true_n"].append(truth.sensor_force_n)
            trace["contact_force_n"].append(truth.contact_force_n)
            trace["force_cmd_n"].append(f_cmd)
            trace["v_setpoint_mps"].append(core.v_setpoint)
            trace["state"].append(float(core.state))
            trace["kr_opt"].append(core.score)  # the detector's score (the trace key predates the registry)

    det_times = [e.t_s for e in core.detections]
    false_det = sum(1 for d in det_times if math.isnan(contact_t) or d < contact_t)
    first_true = next((d for d in det_times if math.isfinite(contact_t) and d >= contact_t), math.nan)
    clamp_t = core.clamp_times[0] if core.clamp_times else math.nan
    travel = (max_pos - contact_pos) * 1e3 if math.isfinite(contact_t) else math.nan
    return RunResult(
        experiment=spec.experiment,
        speed_mm_s=speed_mm_s,
        operator=spec.operator,
        detector=spec.detector,
        contact_time_s=contact_t,
        detection_time_s=det_times[0] if det_times else math.nan,
        clamp_time_s=clamp_t,
        standstill_time_s=standstill_t,
        travel_after_contact_mm=travel,
        peak_contact_force_n=peak_contact,
        final_state=core.state.name,
        faults=faults_seen,
        detected=math.isfinite(first_true),
        false_detections=false_det,
        detections_s=det_times,
        clamp_delay_periods=((clamp_t - det_times[0]) / T) if det_times and math.isfinite(clamp_t) else math.nan,
        peak_abs_sensor_force_n=peak_sensor,
        duration_s=t,
        push_start_s=push_t,
        speed_at_contact_mm_s=contact_speed * 1e3,
        gap_mm=None if spec.gap_m is None else round(spec.gap_m * 1e3, 6),
        added_noise_n=spec.added_noise_n,
        enabled=enabled,
        trace=trace,
        violations=observer.violations,
        records=observer.records,
    )


def _active(injections: tuple[Injection, ...], t: float, push_t: float) -> AbstractSet[str]:
    if not injections:
        return _NONE_ACTIVE
    active = set()
    for inj in injections:
        ref = 0.0 if inj.ref == "start" else push_t
        if math.isnan(ref):
            continue
        t0 = ref + inj.start_s
        if t0 <= t < t0 + inj.duration_s:
            active.add(inj.kind)
    return active


_RIG_LINK_KINDS = frozenset({"rig_link_delay", "drive_hijack", "commander_taken"})


class _RigLink:
    """The rig protocol's link in lockstep: acknowledgements, a delay each way, another commander.

    Commands reach the drive ``delay`` after they are sent and telemetry the slave
    ``delay`` after it is emitted: none, or while ``rig_link_delay`` is injected a
    delay that grows to ``RIG_LINK_DELAY_S``. Each axis state carries the ``seq`` of the last command the
    drive accepted. While ``drive_hijack`` or ``commander_taken`` is injected the drive
    executes another source's commands (their own seq numbers) and the slave's are refused.
    """

    def __init__(self, config: SlaveConfig) -> None:
        self.config = config
        self.to_rig: deque[tuple[float, AxisCommand]] = deque()
        self.to_slave: deque[tuple[float, ForceSample | AxisState]] = deque()
        self.acked_seq: int | None = None
        self.foreign_seq = 0x80000000
        self.hold_pos_m = math.nan
        self.delayed_since = math.nan

    def exchange(self, t: float, command: AxisCommand | None, active: AbstractSet[str], pos_m: float,
                 advance: Callable[[AxisCommand | None], list[ForceSample | AxisState]]
                 ) -> list[ForceSample | AxisState]:
        if "rig_link_delay" in active:
            if math.isnan(self.delayed_since):
                self.delayed_since = t
            # the delay grows at half the rate of time (a link filling up): nothing overtakes, and the
            # telemetry slows down instead of stopping (a jump would be a gap: PLANT_LINK_LOST)
            delay = min(RIG_LINK_DELAY_S, 0.5 * (t - self.delayed_since))
        else:
            self.delayed_since = math.nan
            delay = 0.0
        if command is not None:
            self.to_rig.append((t + delay, command))
        arrived: AxisCommand | None = None
        while self.to_rig and self.to_rig[0][0] <= t + 1e-12:
            arrived = self.to_rig.popleft()[1]
        foreign = self._foreign(t, active, pos_m)
        executed = foreign if foreign is not None else arrived
        if executed is not None:
            self.acked_seq = executed.seq
        for v in advance(executed):
            if isinstance(v, AxisState):
                v = replace(v, command_seq=self.acked_seq)
            self.to_slave.append((t + delay, v))
        out: list[ForceSample | AxisState] = []
        while self.to_slave and self.to_slave[0][0] <= t + 1e-12:
            out.append(self.to_slave.popleft()[1])
        return out

    def _foreign(self, t: float, active: AbstractSet[str], pos_m: float) -> AxisCommand | None:
        lim = self.config.limits
        if "drive_hijack" in active:
            self.foreign_seq += 1
            return AxisCommand(t, AxisMode.VELOCITY, HIJACK_VEL_MPS, abs(HIJACK_VEL_MPS), lim.drive_force_limit_n,
                               self.foreign_seq)
        if "commander_taken" in active:
            if math.isnan(self.hold_pos_m):
                self.hold_pos_m = pos_m
            self.foreign_seq += 1
            return AxisCommand(t, AxisMode.POSITION, self.hold_pos_m, lim.max_speed_mps, lim.drive_force_limit_n,
                               self.foreign_seq)
        self.hold_pos_m = math.nan
        return None


def _inject_telemetry(values: list[ForceSample | AxisState], active: AbstractSet[str],
                      last_force: ForceSample | None, t: float, config: SlaveConfig,
                      encoder_shift_m: float = math.nan) -> list[Received]:
    if not active and math.isnan(encoder_shift_m):
        return [Received(t, v) for v in values]  # nothing injected (most periods of most runs)
    lim = config.limits
    out: list[Received] = []
    for v in values:
        if isinstance(v, ForceSample):
            if "force_stale" in active:
                continue
            if "force_limit" in active:
                v = ForceSample(v.t_s, -(lim.force_limit_n + 2.0), v.seq, v.flags)
            if "force_nan" in active:
                v = ForceSample(v.t_s, math.nan, v.seq, v.flags)
            elif "force_invalid" in active:
                v = ForceSample(v.t_s, v.force_n, v.seq, v.flags | SensorFlag.INVALID)
            elif "force_saturate" in active:
                v = ForceSample(v.t_s, -35.0, v.seq, v.flags | SensorFlag.SATURATED)
            elif "force_out_of_order" in active and last_force is not None:
                v = ForceSample(last_force.t_s, last_force.force_n, last_force.seq, last_force.flags)
        elif isinstance(v, AxisState):
            if "drive_fault" in active:
                v = replace(v, faults=v.faults | DriveFault.INTERNAL)
            if "drive_limit" in active:
                v = replace(v, faults=v.faults | DriveFault.FORCE_LIMIT)
            if "axis_invalid" in active:
                v = replace(v, pos_m=math.nan)
            if math.isfinite(encoder_shift_m):
                v = replace(v, pos_m=v.pos_m + encoder_shift_m)
        out.append(Received(t, v))
    return out
