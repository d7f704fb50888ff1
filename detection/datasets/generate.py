"""Turn a scenario and a seed into a recording, with the simulated rig.

The only module of the suite that touches :mod:`sim_plant`. The rig is set up
from the scenario's paper experiment (``sim_plant.experiments.rig_params_for``),
its sensor is replaced by the scenario's (rate, noise), and a lockstep loop
over :class:`sim_plant.rig.SimRig` drives it with the scenario's motion the
way a slave would: POSITION commands to the end of each segment with the
segment's speed as velocity limit, refreshed every 10 ms, or VELOCITY
commands when the motion carries tremor. Ground truth (the first closing of
the gap after the first pull) comes from the rig's state. Sensor faults are
injected afterwards, before the contact only.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from detection.datasets.case import Case
from detection.datasets.faults import apply_faults
from detection.datasets.motion import MotionProfile
from detection.datasets.scenarios import POST_CONTACT_S, Scenario, SuiteSpec

if TYPE_CHECKING:  # imported lazily at run time: sim_plant is heavy
    from plant.interface import AxisCommand
    from teleop.core.parallel import Scheduler

#: force limit the scripted operator's slave requests from the drive (N), as the paper's protocol
FORCE_LIMIT_N = 120.0
#: how far past the last segment's end a final push aims (m): "keep pushing"
PUSH_ON_M = 0.02
#: a scenario that should reach contact but has not after this much extra time is a bug
CONTACT_TIMEOUT_S = 5.0
#: the scripted slave's command period (s): 100 Hz, well inside the drive's 100 ms timeout
COMMAND_PERIOD_S = 0.01

Progress = Callable[[str], None]


def sensor_label(rate_hz: float, noise_std_n: float) -> str:
    """Label of a sensor configuration, e.g. ``"100 Hz, noise 0.003 N"``."""
    return f"{rate_hz:g} Hz, noise {noise_std_n:g} N"


def case_seed(scenario_name: str, seed: int) -> int:
    """A stable 32-bit seed from the scenario name and the split seed."""
    return zlib.crc32(f"{scenario_name}|{seed}".encode()) & 0x7FFFFFFF


class _Operator:
    """Commands the drive along a motion profile (the scripted operator + slave)."""

    def __init__(self, motion: MotionProfile, start_m: float, armed_after_s: float) -> None:
        self.motion = motion
        self.ends = motion.segment_ends_s()
        self.targets = start_m + motion.segment_end_positions_m()
        self.speeds = [abs(s.vel_mps) for s in motion.segments]
        self.armed_after = armed_after_s
        self.contact_s = math.nan

    def watch(self, onset: float) -> None:
        """Note the rig's latest contact onset (``RigState.contact_onset_s``)."""
        if self.contact_s != self.contact_s and onset == onset and onset >= self.armed_after:
            self.contact_s = float(onset)

    def _segment(self, k: int) -> tuple[float, float]:
        """(target, speed) of the POSITION command in segment ``k``; the last one keeps pushing."""
        m = self.motion
        last = len(self.ends) - 1
        if k == last:
            direction = math.copysign(1.0, m.segments[last].vel_mps) if m.segments[last].vel_mps else 0.0
            target = float(self.targets[last]) + direction * PUSH_ON_M
        else:
            target = float(self.targets[k])
        return target, self.speeds[k] or max(self.speeds) or 1e-3

    def commands(self, times_s: list[float]) -> list[AxisCommand]:
        """The command of each period starting at ``times_s``.

        POSITION to the end of the segment the period starts in, with the segment's speed as
        velocity limit (VELOCITY along the motion under tremor). A segment's command is one
        object for all its periods (a slave refreshes the same setpoint; only ``t_s`` and ``seq``
        would differ, which the drive does not act on: the held command has 0 for both), so
        :meth:`sim_plant.rig.SimRig.run_periods` checks it once; under tremor each period has its own.
        """
        from plant.interface import AxisCommand, AxisMode

        m = self.motion
        last = len(self.ends) - 1
        # the segment a period starts in: the first whose end is after its start
        segments = np.minimum(np.searchsorted(self.ends, times_s, side="right"), last).tolist()
        held: dict[int, AxisCommand] = {}
        for k in set(segments):
            held[k] = AxisCommand(0.0, AxisMode.POSITION, *self._segment(k), FORCE_LIMIT_N, 0)
        out = [held[k] for k in segments]
        if m.has_tremor:
            for i, t in enumerate(times_s):
                if t >= m.tremor_from_s:
                    out[i] = AxisCommand(t, AxisMode.VELOCITY, float(m.velocity(t)), 0.04, FORCE_LIMIT_N, i + 1)
        return out


def generate(scenario: Scenario, split: str, seed: int) -> Case:
    """Simulate one case of ``scenario`` (deterministic for ``seed``)."""
    from sim_plant.experiments import get_preset, rig_params_for

    preset = get_preset(scenario.experiment)
    cseed = case_seed(scenario.name, seed)
    rng = np.random.default_rng(cseed)
    params = rig_params_for(preset)
    sensor = replace(params.sensor, rate_hz=float(scenario.rate_hz))
    if scenario.noise_sigma_n is not None:
        sensor = replace(sensor, noise_std_n=float(scenario.noise_sigma_n))
    params = replace(params, sensor=sensor)
    speed_mps = preset.speed_mps if scenario.speed_mm_s is None else scenario.speed_mm_s * 1e-3
    motion = scenario.motion(speed_mps, rng)
    start_m = params.contact.contact_pos_m - scenario.start_gap_m
    # armed once the first pull is under way: the start position *is* contact (unless it starts away)
    armed = float(motion.segment_ends_s()[0]) + 1e-3 if scenario.start_gap_m == 0.0 else 0.0
    op = _Operator(motion, start_m, armed)
    from sim_plant.rig import SimRig

    if scenario.contact:
        duration = motion.duration_s + CONTACT_TIMEOUT_S + POST_CONTACT_S
    else:
        duration = float(scenario.duration_s or motion.duration_s)
    rig = SimRig(params, seed=cseed, start_pos_m=None if scenario.start_gap_m == 0.0 else start_m)
    # the scripted slave's loop (a command every 10 ms, the samples kept with the drive's latest state
    # before each: what a slave steps its detector with) in one call; it ends POST_CONTACT_S after contact
    times = [k * COMMAND_PERIOD_S for k in range(int(math.ceil(duration / COMMAND_PERIOD_S)) + 1)]
    op.watch(rig.contact_onset_s)
    run = rig.run_periods([t_cmd + COMMAND_PERIOD_S for t_cmd in times], op.commands(times),
                          contact_after_s=armed, post_contact_s=POST_CONTACT_S if scenario.contact else math.inf,
                          contact_s=op.contact_s)
    op.contact_s = run.contact_s
    t, f = run.sample_t_s, run.sample_force_n
    pv = np.column_stack((run.sample_pos_m, run.sample_vel_mps))
    if pv.size and not np.isfinite(pv[0, 0]):  # a sample before the drive's first state: its first state
        first = pv[np.isfinite(pv[:, 0])][0]
        pv[~np.isfinite(pv[:, 0])] = first
    contact: float | None = op.contact_s if op.contact_s == op.contact_s else None
    if scenario.contact and contact is None:
        raise RuntimeError(f"{scenario.name} seed {seed}: the motion never reached the bone")
    if not scenario.contact and contact is not None:
        raise RuntimeError(f"{scenario.name} seed {seed}: a tissue-only session touched the bone at {contact:.3f} s")
    if contact is not None:
        keep = t <= contact + POST_CONTACT_S
        t, f, pv = t[keep], f[keep], pv[keep]
    t_all = t
    t, f = apply_faults(t, f, scenario.faults, rng, clean_until_s=contact)
    pv = pv[np.searchsorted(t_all, t)]  # dropouts remove samples, never the drive's state
    sigma = math.sqrt(sensor.noise_std_n**2 + sensor.resolution_n**2 / 12.0)
    sn = params.disturbances.sensor_noise
    if sn.enabled:  # realistic rig: white + flicker + the gauge counts (docs/sim_plant.md)
        mean_w2 = sum(w * w for w in sn.gauge_weights) / len(sn.gauge_weights)
        sigma = math.sqrt(sigma**2 + sn.white_std_n**2 + sn.flicker_std_n**2 + sn.count_n**2 * mean_w2 / 12.0)
    tags: dict[str, str | float] = {
        "experiment": preset.id,
        "speed_mm_s": speed_mps * 1e3,
        "rate_hz": float(scenario.rate_hz),
        "noise_sigma_n": sensor.noise_std_n,
    }
    if scenario.faults.any:
        tags["faults"] = repr(scenario.faults)
    return Case(
        name=f"{scenario.name}/seed-{seed}",
        group=scenario.group,
        split=split,
        seed=seed,
        t_s=t,
        force_n=f,
        contact_time_s=contact,
        sample_rate_hz=float(scenario.rate_hz),
        noise_sigma_n=sigma,
        sensor=sensor_label(scenario.rate_hz, sensor.noise_std_n),
        tags=tags,
        pos_m=np.ascontiguousarray(pv[:, 0]),
        vel_mps=np.ascontiguousarray(pv[:, 1]),
    )


def _generate_item(suite_name: str, index: int) -> Case:
    """Worker entry point: scenarios hold closures, so workers rebuild the suite by name."""
    from detection.datasets.scenarios import suite

    sc, split, seed = suite(suite_name).items()[index]
    return generate(sc, split, seed)


def _generate_job(job: tuple[str, int]) -> Case:
    return _generate_item(*job)


def process_pool(jobs: int) -> Any:
    """Kept for callers of the old name: :func:`teleop.core.parallel.process_pool`."""
    from teleop.core.parallel import process_pool as pool

    return pool(jobs)


def generate_suite(spec: SuiteSpec, progress: Progress | None = None, jobs: int = 1,
                   scheduler: Scheduler | None = None) -> list[Case]:
    """Every case of a suite, in a stable order (independent of ``jobs`` and ``scheduler``).

    Parameters
    ----------
    spec : SuiteSpec
        A suite from :func:`detection.datasets.scenarios.suite`.
    progress : callable, optional
        Receives one line per case.
    jobs : int
        Worker processes; each case is simulated from its own seed, so the
        result does not depend on how many run at once.
    scheduler : str or distributed.Client, optional
        Run the cases on this Dask cluster instead (``tcp://HOST:PORT``).
    """
    from teleop.core.parallel import map_cases

    items = spec.items()
    if (jobs <= 1 or len(items) <= 1) and scheduler is None:
        cases = []
        for n, (sc, split, seed) in enumerate(items, 1):
            if progress:
                progress(f"[{n}/{len(items)}] simulating {sc.name} ({split}, seed {seed})")
            cases.append(generate(sc, split, seed))
        return cases

    def report(n: int, total: int, i: int, _case: Case) -> None:
        if progress:
            sc, split, seed = items[i]
            progress(f"[{n}/{total}] simulated {sc.name} ({split}, seed {seed})")

    # workers rebuild the suite by name: scenarios hold closures, which do not pickle
    return map_cases(_generate_job, [(spec.name, i) for i in range(len(items))], jobs=jobs,
                     scheduler=scheduler, progress=report)

