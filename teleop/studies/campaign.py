"""Monte-Carlo campaigns of closed-loop runs for the detector's safety case.

A campaign is a list of :class:`teleop.studies.SessionSpec` drawn from one
``campaign_seed``: the paper experiment (tissue mass, collision area and
angle: the 19 rigs of Tables 1-4), the reduction speed, the operator
profile, the master-slave link latency and the rig seed (tissue spread and
the sensor's noise realisation). The same seed gives the same campaign, so a
campaign is a reproducible experiment; every run is independent, so it fans
out over :func:`teleop.core.parallel.map_cases` (local processes or a Dask
cluster) with results independent of where it ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["CampaignSpec", "draw", "run_case", "summarise"]


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """The distributions a campaign draws from (SI inside; mm/s at this edge as the CLI's)."""

    runs: int = 10_000
    campaign_seed: int = 0
    speed_mm_s_min: float = 1.0
    speed_mm_s_max: float = 12.0
    operators: tuple[str, ...] = ("hurried", "steady", "cautious")
    link_latency_s_max: float = 0.005  #: each way, uniform 0 … this
    detector: str = "default"  #: a registry key (detection.keys.KEYS)

    def __post_init__(self) -> None:
        from teleop.core.errors import ConfigError
        from haptics.operator_profiles import PROFILES as OPERATORS

        if self.runs < 1:
            raise ConfigError(f"runs = {self.runs}: must be >= 1")
        if not (0.1 <= self.speed_mm_s_min <= self.speed_mm_s_max <= 20.0):
            raise ConfigError(f"speed_mm_s_min/max = {self.speed_mm_s_min}/{self.speed_mm_s_max} mm/s: "
                              "need 0.1 <= min <= max <= 20")
        unknown = [o for o in self.operators if o not in OPERATORS]
        if not self.operators or unknown:
            raise ConfigError(f"operators = {self.operators}: expected some of {', '.join(OPERATORS)}")
        if not (0.0 <= self.link_latency_s_max < 0.04):
            raise ConfigError(f"link_latency_s_max = {self.link_latency_s_max} s: must be 0 … 0.04")


def draw(spec: CampaignSpec) -> list[tuple[int, str, float, str, float, int, str]]:
    """The campaign's cases: ``(index, experiment, speed_mm_s, operator, link_latency_s, rig_seed, detector)``.

    Plain tuples, so they pickle small to any worker.
    """
    import numpy as np

    from sim_plant.experiments import PAPER_EXPERIMENTS

    rng = np.random.default_rng(spec.campaign_seed)
    ids = list(PAPER_EXPERIMENTS)
    exp = rng.integers(0, len(ids), spec.runs)
    speed = rng.uniform(spec.speed_mm_s_min, spec.speed_mm_s_max, spec.runs)
    op = rng.integers(0, len(spec.operators), spec.runs)
    lat = rng.uniform(0.0, spec.link_latency_s_max, spec.runs)
    seeds = rng.integers(0, 2**31 - 1, spec.runs)
    return [(i, ids[int(exp[i])], round(float(speed[i]), 3), spec.operators[int(op[i])], round(float(lat[i]), 6),
             int(seeds[i]), spec.detector) for i in range(spec.runs)]


def run_case(case: tuple[int, str, float, str, float, int, str]) -> dict[str, Any]:
    """One closed-loop run of the campaign (a module-level function: pickled to the workers)."""
    import time

    from teleop.studies import SessionSpec, run_session

    index, experiment, speed, operator, latency, seed, detector = case
    t0 = time.process_time()
    r = run_session(SessionSpec(experiment=experiment, speed_mm_s=speed, operator=operator, detector=detector,
                                seed=seed, link_latency_s=latency))
    d = r.to_json_dict()
    d.update(index=index, seed=seed, link_latency_s=latency, cpu_s=time.process_time() - t0)
    return d


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """What the safety case reads: detection rate, false detections, worst contact force and travel."""
    def worst(key: str) -> float | None:
        vals = [r[key] for r in results if r.get(key) is not None and math.isfinite(r[key])]
        return max(vals) if vals else None

    contacts = [r for r in results if r.get("contact_time_s") is not None]
    return {
        "runs": len(results),
        "runs_with_contact": len(contacts),
        "detected": sum(1 for r in contacts if r["detected"]),
        "false_detections": sum(int(r["false_detections"]) for r in results),
        "max_peak_contact_force_n": worst("peak_contact_force_n"),
        "max_travel_after_contact_mm": worst("travel_after_contact_mm"),
        "simulated_s": sum(float(r["duration_s"] or 0.0) for r in results),
        "cpu_s": sum(float(r["cpu_s"]) for r in results),
    }
