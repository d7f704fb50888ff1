"""Section 4.1 / Table 5 evaluation of simulated experiments.

For each experiment: K2 and K1 fitted on 20 points either side of the true
contact (0.2 s at 100 Hz; the same span at other sensor rates), KR = K1/K2, and the slope-ratio detector's Table 5 numbers (VTP, NIP,
MIP before and after optimisation), detection and delay, computed by
:func:`detection.analysis.analyse_curve` — the same code the slave runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sim_plant.experiments import (FIT_POINTS, PAPER_EXPERIMENTS, PAPER_TABLE5, ExperimentPreset, ProtocolRecord,
                                   fit_contact_slopes, rig_params_for, run_protocol)
from teleop.core.jsonable import finite_or_none
from teleop.core.parallel import Scheduler


@dataclass(frozen=True, slots=True)
class DetectorSettings:
    """The detector settings of the evaluation (paper Sec. 4.2: a = b = 20, A = 0.1, threshold 10)."""

    a: int = 20
    b: int = 20
    min_slope_n_s: float = 0.1
    threshold: float = 10.0

    def params(self, optimized: bool = True) -> Any:
        from detection.params import SlopeRatioParams

        return SlopeRatioParams(a=self.a, b=self.b, min_slope_n_s=self.min_slope_n_s, threshold=self.threshold,
                                optimized=optimized)


@dataclass(frozen=True)
class SeedResult:
    """One simulated curve and its evaluation."""

    seed: int
    k1: float
    k2: float
    kr: float
    vtp: float | None
    nip: int
    mip: float
    vtp_raw: float | None
    nip_raw: int
    mip_raw: float
    detected: bool  #: a detection at or after the true contact
    false_alarms: int  #: detections before the contact
    detection_time_s: float | None
    delay_s: float | None
    contact_time_s: float
    min_force_n: float
    saturated: bool
    duration_s: float = math.nan  #: simulated time of the run
    record: ProtocolRecord | None = field(default=None, repr=False, compare=False)
    analysis: Any = field(default=None, repr=False, compare=False)

    def to_json_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "k1": finite_or_none(self.k1), "k2": finite_or_none(self.k2), "kr": finite_or_none(self.kr), "vtp": finite_or_none(self.vtp),
                "nip": self.nip, "mip": finite_or_none(self.mip),
                "before_optimisation": {"vtp": finite_or_none(self.vtp_raw), "nip": self.nip_raw, "mip": finite_or_none(self.mip_raw)},
                "detected": self.detected, "false_alarms": self.false_alarms, "detection_time_s": finite_or_none(self.detection_time_s),
                "delay_s": finite_or_none(self.delay_s), "contact_time_s": finite_or_none(self.contact_time_s),
                "min_force_n": finite_or_none(self.min_force_n), "saturated": self.saturated, "duration_s": finite_or_none(self.duration_s)}


def _mean(values: Iterable[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


@dataclass(frozen=True)
class ExperimentResult:
    """One experiment over one or more seeds (means over the seeds)."""

    preset: ExperimentPreset
    seeds: tuple[SeedResult, ...]

    @property
    def id(self) -> str:
        return self.preset.id

    def mean(self, name: str) -> float | None:
        return _mean(getattr(s, name) for s in self.seeds)

    @property
    def detected(self) -> bool:
        return all(s.detected for s in self.seeds)

    def to_json_dict(self) -> dict[str, Any]:
        paper = PAPER_TABLE5.get(self.id)
        out: dict[str, Any] = {"id": self.id, **self.preset.factors()}
        for name in ("k1", "k2", "kr", "vtp", "mip", "delay_s"):
            out[name] = finite_or_none(self.mean(name))
        out["nip"] = max(s.nip for s in self.seeds)
        out["before_optimisation"] = {"vtp": finite_or_none(self.mean("vtp_raw")), "nip": max(s.nip_raw for s in self.seeds),
                                      "mip": finite_or_none(max(s.mip_raw for s in self.seeds)),
                                      "nip_median": float(np.median([s.nip_raw for s in self.seeds])),
                                      "mip_median": finite_or_none(float(np.median([s.mip_raw for s in self.seeds])))}
        out["mip_max"] = finite_or_none(max(s.mip for s in self.seeds))
        out["detected"] = self.detected
        out["false_alarms"] = sum(s.false_alarms for s in self.seeds)
        out["detection_time_s"] = finite_or_none(self.mean("detection_time_s"))
        out["min_force_n"] = finite_or_none(min(s.min_force_n for s in self.seeds))
        out["saturated"] = any(s.saturated for s in self.seeds)
        out["duration_s"] = finite_or_none(self.mean("duration_s"))  # simulated time of one run (mean over the seeds)
        out["duration_total_s"] = finite_or_none(sum(s.duration_s for s in self.seeds))
        out["paper"] = None if paper is None else {
            "before_optimisation": dict(zip(("nip", "mip", "vtp"), paper[0])),
            "after_optimisation": dict(zip(("nip", "mip", "vtp"), paper[1]))}
        out["per_seed"] = [s.to_json_dict() for s in self.seeds]
        return out


def evaluate_record(record: ProtocolRecord, settings: DetectorSettings = DetectorSettings(),
                    keep: bool = False) -> SeedResult:
    """K1/K2/KR and the detector's Table 5 numbers for one record."""
    from detection.analysis import analyse_curve

    # Sec. 4.1 fits 20 points at 100 Hz, i.e. 0.2 s: keep the span at other sensor rates
    rate = record.params.sensor.rate_hz if record.params is not None else 100.0
    n_fit = max(3, int(round(FIT_POINTS * rate / 100.0)))
    fit = fit_contact_slopes(record.t_s, record.force_n, record.contact_time_s, n_points=n_fit,
                             motion_end_s=record.push_end_s)
    name = f"{record.preset.id} seed {record.seed}"
    an = analyse_curve(record.t_s, record.force_n, settings.params(True), record.contact_time_s, source=name)
    po, pr = an.peaks_optimized, an.peaks_unoptimized
    tc = record.contact_time_s
    hits = [d for d in an.detections if d.t_s >= tc - 1e-9]
    false_alarms = sum(1 for d in an.detections if d.t_s < tc - 1e-9)
    first = hits[0] if hits else None
    return SeedResult(
        seed=record.seed, k1=fit.k1_n_s, k2=fit.k2_n_s, kr=fit.kr, vtp=po.vtp, nip=po.nip, mip=po.mip,
        vtp_raw=pr.vtp, nip_raw=pr.nip, mip_raw=pr.mip, detected=first is not None, false_alarms=false_alarms,
        detection_time_s=first.t_s if first else None, delay_s=first.t_s - tc if first else None,
        contact_time_s=record.contact_time_s, min_force_n=float(np.min(record.force_n)),
        saturated=bool(np.any(record.saturated)), duration_s=record.duration_s, record=record if keep else None,
        analysis=an if keep else None)


def select(table: str = "all") -> list[ExperimentPreset]:
    """The presets of one table ("1" … "4") or of all."""
    if table == "all":
        return list(PAPER_EXPERIMENTS.values())
    return [p for p in PAPER_EXPERIMENTS.values() if p.id.split(".")[0] == table]


def _simulate_and_evaluate(job: tuple[ExperimentPreset, int, float, Any, DetectorSettings, bool]
                           ) -> SeedResult:
    """One (preset, seed): simulate and evaluate (module level: pickled to worker processes)."""
    preset, seed, sensor_rate_hz, params, settings, keep = job
    record = run_protocol(preset, seed=seed, sensor_rate_hz=sensor_rate_hz, params=params)
    result = evaluate_record(record, settings, keep=keep)
    # the record always travels back: on_record writes it in the parent (dropped there unless keep)
    return result if keep else replace(result, record=record)


def run_experiments(presets: Iterable[ExperimentPreset], seeds: int = 1,
                    settings: DetectorSettings = DetectorSettings(), sensor_rate_hz: float = 100.0,
                    progress: Callable[[str], None] | None = None, keep: bool = False,
                    on_record: Callable[[ExperimentPreset, int, Any], None] | None = None,
                    rig: str = "realistic", params_for: Callable[[ExperimentPreset], Any] | None = None,
                    jobs: int = 1, scheduler: Scheduler | None = None) -> list[ExperimentResult]:
    """Simulate and evaluate every preset for seeds 0 … seeds−1.

    ``on_record(preset, seed, record)`` is called as each run finishes (the CLI
    writes its CSV there, so an interrupted run keeps every finished curve).
    ``jobs`` processes (or a Dask ``scheduler``, :func:`teleop.core.parallel.map_cases`)
    run the (preset, seed) pairs; each is simulated from its own seed, so the
    results do not depend on either.
    """
    from teleop.core.parallel import map_cases

    presets = list(presets)
    # the rig parameters are made here (params_for may be a closure, which cannot travel to a worker)
    params = [params_for(p) if params_for is not None else rig_params_for(p, rig=rig) for p in presets]
    items = [(p, seed, sensor_rate_hz, params[k], settings, keep) for k, p in enumerate(presets)
             for seed in range(seeds)]

    def finished(done: int, total: int, i: int, result: SeedResult) -> None:
        p, seed = items[i][0], items[i][1]
        if on_record is not None:
            on_record(p, seed, result.record)
        if progress is not None:
            progress(f"[{done}/{total}] experiment {p.id} seed {seed}")

    per_run = map_cases(_simulate_and_evaluate, items, jobs=jobs, scheduler=scheduler, progress=finished)
    if not keep:
        per_run = [_without_record(r) for r in per_run]
    return [ExperimentResult(p, tuple(per_run[k * seeds:(k + 1) * seeds])) for k, p in enumerate(presets)]


def _without_record(result: SeedResult) -> SeedResult:
    return replace(result, record=None)


def ratio(results: dict[str, ExperimentResult], num: str, den: str, name: str = "kr") -> float:
    """Ratio of a mean metric between two experiments (for the Fig. 10 trends)."""
    a, b = results[num].mean(name), results[den].mean(name)
    return math.nan if a is None or b is None or b == 0 else a / b


def trends(results: dict[str, ExperimentResult]) -> dict[str, float]:
    """The Fig. 10 trends the calibration checks (paper values in docs/sim_plant.md)."""
    out: dict[str, float] = {}
    if "1.1" in results and "1.6" in results:
        out["mass_k2_ratio_36g_over_6g"] = ratio(results, "1.6", "1.1", "k2")
        out["mass_kr_ratio_36g_over_6g"] = ratio(results, "1.6", "1.1")
    if "3.1" in results and "3.4" in results:
        out["angle_kr_ratio_90_over_30"] = ratio(results, "3.4", "3.1")
    if "4.1" in results and "4.5" in results:
        out["speed_kr_ratio_9_over_1"] = ratio(results, "4.5", "4.1")
    if "1.1" in results:
        k2 = results["1.1"].mean("k2")
        out["k2_weakest_n_s"] = math.nan if k2 is None else abs(k2)
    return out

#: the paper's values of the same trends (Sec. 4.1, Fig. 10)
PAPER_TRENDS: dict[str, float] = {
    "mass_k2_ratio_36g_over_6g": 5.6,
    "mass_kr_ratio_36g_over_6g": 0.157,
    "angle_kr_ratio_90_over_30": 2.7,
    "speed_kr_ratio_9_over_1": 0.70,
    "k2_weakest_n_s": 0.15,
}
