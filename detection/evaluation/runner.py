"""Run every detector on every case, calibrate, score, sweep.

Pure computation over a list of :class:`~detection.datasets.case.Case`:
generating the cases (the simulated rig) and writing reports are elsewhere.
Each detector runs once per case (its offline ``score_curve``, equal to its
streaming ``update``); thresholds are chosen on the calibration cases only,
separately for each sensor configuration (rate, noise) -- what an installer
tunes for the sensor actually fitted -- then applied unchanged to the test
cases of that configuration.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from detection.baselines import HindsightBound
from detection.contract import SensorContext
from detection.registry import DETECTORS, DetectorSpec, compared_keys
from detection.datasets.case import CALIBRATION, TEST, Case
from detection.evaluation.calibration import ThresholdChoice, choose_threshold, sweep_grid
from detection.metrics import (
    AlarmPolicy,
    CaseOutcome,
    DelayStats,
    Summary,
    SweepResult,
    alarm_indices,
    score_case,
    summarize,
    threshold_sweep,
)
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

Progress = Callable[[str], None]

#: group label of the all-cases row
ALL = "all"


@dataclass(frozen=True)
class EvalConfig:
    """How detectors are scored and calibrated.

    Attributes
    ----------
    policy : AlarmPolicy
        Refractory time and the longest delay that still counts.
    fa_target_per_h : float
        Calibration target: false alarms per hour of non-collision
        operation on the calibration split (>= 0).
    sweep_points : int
        Thresholds in each test-split sweep (delay vs false-alarm curves).
    """

    policy: AlarmPolicy = AlarmPolicy()
    fa_target_per_h: float = 1.0
    sweep_points: int = 40

    def __post_init__(self) -> None:
        check_number(self, "fa_target_per_h", "per hour", lo=0.0)
        check_number(self, "sweep_points", "(count)", lo=2, integer=True)


@dataclass(frozen=True)
class CaseResult:
    """One detector on one test case at its calibrated threshold."""

    case: str
    group: str
    sensor: str
    threshold: float
    has_contact: bool
    detected: bool
    delay_samples: int | None
    delay_ms: float | None
    false_alarms: int
    peak_score: float


@dataclass(frozen=True)
class DetectorResult:
    """Everything measured for one detector."""

    key: str
    label: str
    description: str
    score_unit: str
    choices: dict[str, ThresholdChoice]  #: per sensor configuration
    test: Summary
    by_group: dict[str, Summary]
    group_thresholds: dict[str, tuple[float, ...]]  #: thresholds used in each group
    cases: tuple[CaseResult, ...]
    sweep: SweepResult  #: test split of ``sweep_sensor``
    sweep_sensor: str
    published_threshold: float | None = None
    published_test: Summary | None = None
    published_by_group: dict[str, Summary] = field(default_factory=dict)
    compute_s: float = 0.0


@dataclass(frozen=True)
class HindsightResult:
    """The offline bound: localisation error of the contact on the test cases."""

    label: str
    errors: tuple[tuple[str, str, int, float], ...]  #: (case, group, error samples, error ms)
    overall: DelayStats  #: of the absolute errors
    by_group: dict[str, DelayStats]


@dataclass(frozen=True)
class EvaluationResult:
    """The whole comparison."""

    suite: str
    config: EvalConfig
    n_calibration: int
    n_test: int
    calibration_non_collision_h: float
    test_non_collision_h: float
    groups: tuple[str, ...]
    detectors: tuple[DetectorResult, ...]
    hindsight: HindsightResult | None
    closed_loop: dict[str, object] | None
    elapsed_s: float


def reference_sensor(cases: Sequence[Case]) -> str:
    """The sensor configuration with the most non-collision time (it carries the sweeps)."""
    time_by: dict[str, float] = {}
    for c in cases:
        end = c.t_s[-1] if c.contact_time_s is None else c.contact_time_s
        time_by[c.sensor] = time_by.get(c.sensor, 0.0) + float(end - c.t_s[0])
    return max(time_by, key=lambda k: time_by[k])


def context_for(case: Case) -> SensorContext:
    return SensorContext(sample_rate_hz=case.sample_rate_hz, noise_sigma_n=case.noise_sigma_n)


def score_all(spec: DetectorSpec, cases: Sequence[Case]) -> list[NDArray[np.float64]]:
    """The detector's score trace for every case (a fresh detector per case, with the case's motion)."""
    out = []
    for c in cases:
        if spec.needs_motion and not c.has_motion:
            raise ConfigError(f"{spec.key} needs the drive's motion, and case {c.name} has none")
        out.append(spec.make(context_for(c)).score_curve(c.t_s, c.force_n, c.pos_m, c.vel_mps))
    return out


def _outcomes(
    cases: Sequence[Case], scores: Sequence[NDArray[np.float64]], threshold: float, policy: AlarmPolicy
) -> list[CaseOutcome]:
    return [
        score_case(c.t_s, alarm_indices(c.t_s, s, threshold, policy.refractory_s), c.contact_time_s, policy)
        for c, s in zip(cases, scores)
    ]


def _by_group(cases: Sequence[Case], outs: Sequence[CaseOutcome]) -> dict[str, Summary]:
    groups: dict[str, list[CaseOutcome]] = {}
    for c, o in zip(cases, outs):
        groups.setdefault(c.group, []).append(o)
    return {g: summarize(v) for g, v in groups.items()}


def evaluate_detector(
    spec: DetectorSpec, cal: Sequence[Case], test: Sequence[Case], config: EvalConfig
) -> DetectorResult:
    """Calibrate one detector on ``cal`` and score it on ``test``."""
    t0 = time.perf_counter()
    cal_scores = score_all(spec, cal)
    test_scores = score_all(spec, test)
    compute_s = time.perf_counter() - t0
    policy = config.policy
    choices: dict[str, ThresholdChoice] = {}
    for sensor in dict.fromkeys(c.sensor for c in test):
        recs = [(c.t_s, s, c.contact_time_s) for c, s in zip(cal, cal_scores) if c.sensor == sensor]
        if not recs:
            raise ConfigError(f"no calibration case for sensor configuration {sensor!r}")
        choices[sensor] = choose_threshold(recs, policy, config.fa_target_per_h)
    thresholds = [choices[c.sensor].threshold for c in test]
    outs = [
        score_case(c.t_s, alarm_indices(c.t_s, s, th, policy.refractory_s), c.contact_time_s, policy)
        for c, s, th in zip(test, test_scores, thresholds)
    ]
    group_thresholds: dict[str, tuple[float, ...]] = {}
    for c, th in zip(test, thresholds):
        group_thresholds[c.group] = tuple(sorted(set(group_thresholds.get(c.group, ())) | {th}))
    cases = tuple(
        CaseResult(
            case=c.name,
            group=c.group,
            sensor=c.sensor,
            threshold=th,
            has_contact=o.has_contact,
            detected=o.detected,
            delay_samples=o.delay_samples,
            delay_ms=None if o.delay_s is None else o.delay_s * 1e3,
            false_alarms=o.false_alarms,
            peak_score=float(np.nanmax(s)) if np.any(np.isfinite(s)) else math.nan,
        )
        for c, o, s, th in zip(test, outs, test_scores, thresholds)
    )
    sweep_sensor = reference_sensor(test)
    test_recs = [(c.t_s, s, c.contact_time_s) for c, s in zip(test, test_scores) if c.sensor == sweep_sensor]
    grid = sweep_grid(test_recs, policy, spec.log_scale, config.sweep_points)
    grid = np.union1d(grid, [choices[sweep_sensor].threshold])
    sweep = threshold_sweep(test_recs, grid, policy)
    published_test = None
    published_by_group: dict[str, Summary] = {}
    if spec.published_threshold is not None:
        pub = _outcomes(test, test_scores, spec.published_threshold, policy)
        published_test = summarize(pub)
        published_by_group = _by_group(test, pub)
    return DetectorResult(
        key=spec.key,
        label=spec.label,
        description=spec.description,
        score_unit=spec.score_unit,
        choices=choices,
        test=summarize(outs),
        by_group=_by_group(test, outs),
        group_thresholds=group_thresholds,
        cases=cases,
        sweep=sweep,
        sweep_sensor=sweep_sensor,
        published_threshold=spec.published_threshold,
        published_test=published_test,
        published_by_group=published_by_group,
        compute_s=compute_s,
    )


#: what the scoring workers share: (calibration cases, test cases, config), set before the pool starts
_SHARED: tuple[Sequence[Case], Sequence[Case], EvalConfig] | None = None


def _share(shared: tuple[Sequence[Case], Sequence[Case], EvalConfig]) -> None:
    """Pool initializer: the cases once per worker (inherited under fork, not pickled per task)."""
    global _SHARED
    from teleop.core.parallel import _worker_ignores_sigint

    _worker_ignores_sigint()
    _SHARED = shared


def _evaluate_shared(key: str) -> DetectorResult:
    assert _SHARED is not None
    cal, test, config = _SHARED
    return evaluate_detector(DETECTORS[key], cal, test, config)


def _probe_s(key: str, case: Case) -> float:
    """Seconds to score one case with ``key``: the ordering hint that starts the costliest detectors first."""
    t0 = time.perf_counter()
    try:
        score_all(DETECTORS[key], [case])
    except Exception:  # noqa: BLE001 - only an ordering hint; the real run reports the error
        return 0.0
    return time.perf_counter() - t0


def _evaluate_detectors(keys: Sequence[str], cal: Sequence[Case], test: Sequence[Case], config: EvalConfig,
                        jobs: int, progress: Progress | None) -> list[DetectorResult]:
    """:func:`evaluate_detector` for every key, in ``keys`` order, on ``jobs`` processes."""
    n_keys = len(keys)
    if jobs <= 1 or n_keys <= 1:
        results = []
        for n, key in enumerate(keys, 1):
            if progress:
                progress(f"[{n}/{n_keys}] scoring {key} on {len(cal)} calibration + {len(test)} test cases")
            results.append(evaluate_detector(DETECTORS[key], cal, test, config))
        return results
    import multiprocessing

    probe = max(cal, key=lambda c: c.t_s.size)
    cost = [_probe_s(k, probe) for k in keys]
    order = sorted(range(n_keys), key=lambda i: -cost[i])
    if progress:
        progress(f"scoring {n_keys} detectors on {len(cal)} calibration + {len(test)} test cases "
                 f"in {min(jobs, n_keys)} processes")
    out: list[DetectorResult | None] = [None] * n_keys
    with multiprocessing.Pool(min(jobs, n_keys), initializer=_share, initargs=((cal, test, config),)) as pool:
        for done, (i, r) in enumerate(pool.imap_unordered(_indexed, [(i, keys[i]) for i in order]), 1):
            out[i] = r
            if progress:
                progress(f"[{done}/{n_keys}] scored {keys[i]} ({r.compute_s:.1f} s)")
    return [r for r in out if r is not None]


def _indexed(job: tuple[int, str]) -> tuple[int, DetectorResult]:
    return job[0], _evaluate_shared(job[1])


def evaluate_hindsight(test: Sequence[Case], bound: HindsightBound = HindsightBound()) -> HindsightResult:
    """Localisation error of the offline bound on every test case with a contact."""
    errors = []
    for c in test:
        if c.contact_time_s is None:
            continue
        i = bound.locate(c.t_s, c.force_n, c.contact_time_s)
        i = min(i, c.t_s.size - 1)
        i_contact = int(np.searchsorted(c.t_s, c.contact_time_s))
        errors.append((c.name, c.group, i - i_contact, float(c.t_s[i] - c.contact_time_s) * 1e3))
    def stats(rows: list[tuple[str, str, int, float]]) -> DelayStats:
        return DelayStats.of([abs(r[2]) for r in rows], [abs(r[3]) / 1e3 for r in rows])
    groups: dict[str, list[tuple[str, str, int, float]]] = {}
    for r in errors:
        groups.setdefault(r[1], []).append(r)
    from detection.baselines.hindsight import LABEL

    return HindsightResult(LABEL, tuple(errors), stats(errors), {g: stats(v) for g, v in groups.items()})


def evaluate(
    cases: Sequence[Case],
    detector_keys: Sequence[str] | None = None,
    config: EvalConfig = EvalConfig(),
    suite_name: str = "custom",
    hindsight: bool = True,
    progress: Progress | None = None,
    closed_loop: dict[str, object] | None = None,
    jobs: int = 1,
) -> EvaluationResult:
    """Compare detectors on ``cases`` (already generated).

    Parameters
    ----------
    cases : sequence of Case
        Both splits; thresholds come from the calibration cases only.
    detector_keys : sequence of str, optional
        Keys of :data:`detection.registry.DETECTORS` (default: every compared detector).
    config : EvalConfig
        Scoring and calibration rules.
    hindsight : bool
        Also compute the offline hindsight bound.
    progress : callable, optional
        Receives one line per step (the CLI prints it on stderr).
    closed_loop : dict, optional
        Closed-loop results to carry into the report.
    jobs : int
        Local processes scoring the detectors (one detector per task, the
        costliest first; 1: in this process). The results do not depend on it
        (each detector's result is a pure function of the cases); only the
        measured ``compute_s`` does.
    """
    t0 = time.perf_counter()
    keys = list(detector_keys) if detector_keys else list(compared_keys())
    unknown = [k for k in keys if k not in DETECTORS]
    if unknown:
        raise ConfigError(f"unknown detector(s) {', '.join(unknown)}; known: {', '.join(DETECTORS)}")
    cal = [c for c in cases if c.split == CALIBRATION]
    test = [c for c in cases if c.split == TEST]
    if not cal or not test:
        raise ConfigError(f"need cases in both splits, got {len(cal)} calibration and {len(test)} test")
    results = _evaluate_detectors(keys, cal, test, config, jobs, progress)
    hind = None
    if hindsight:
        if progress:
            progress("hindsight bound (ruptures Dynp) on the test contacts")
        hind = evaluate_hindsight(test)
    groups = tuple(dict.fromkeys(c.group for c in test))

    def nc_h(cs: Sequence[Case]) -> float:
        total = 0.0
        for c in cs:
            end = c.t_s[-1] if c.contact_time_s is None else min(c.contact_time_s, c.t_s[-1])
            total += max(0.0, float(end - c.t_s[0]))
        return total / 3600.0

    return EvaluationResult(
        suite=suite_name,
        config=config,
        n_calibration=len(cal),
        n_test=len(test),
        calibration_non_collision_h=nc_h(cal),
        test_non_collision_h=nc_h(test),
        groups=groups,
        detectors=tuple(results),
        hindsight=hind,
        closed_loop=closed_loop,
        elapsed_s=time.perf_counter() - t0,
    )
