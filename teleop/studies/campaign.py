"""Monte-Carlo campaigns of closed-loop runs for the detector's safety case.

A campaign is a list of :class:`teleop.studies.SessionSpec` drawn from one
``campaign_seed``: the paper experiment (tissue mass, collision area and
angle: the 19 rigs of Tables 1-4), the reduction speed, the operator
profile, the master-slave link latency, the start (the paper protocol, or an
approach from a gap the operator knows), the sensor's noise level (white noise
added to the rig's Nano-17, the slave configured for it) and the rig seed
(tissue spread and the noise realisation). The same seed gives the same campaign, so a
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
    #: share of runs that start as the paper protocol (at contact, pull 4 mm, push back); the others
    #: approach the bone from a gap drawn uniformly in gap_mm_min … gap_mm_max
    paper_start_share: float = 0.25
    gap_mm_min: float = 1.0
    gap_mm_max: float = 20.0
    #: white noise σ added to the sensor, uniform 0 … this (N; the evaluation's noise scenarios reach 0.1 N)
    added_noise_n_max: float = 0.02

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
        if not (0.0 <= self.paper_start_share <= 1.0):
            raise ConfigError(f"paper_start_share = {self.paper_start_share}: must be 0 … 1")
        # every preset's contact is at 0 and the runs use the default slave: from farther back than its
        # soft limit the slave never enables (the session refuses such a start)
        from teleop.slave.config import SlaveConfig

        gap_max_mm = -SlaveConfig().limits.pos_min_m * 1e3
        if not (0.0 < self.gap_mm_min <= self.gap_mm_max <= gap_max_mm):
            raise ConfigError(f"gap_mm_min/max = {self.gap_mm_min}/{self.gap_mm_max} mm: need 0 < min <= max <= "
                              f"{gap_max_mm:g} (the slave's soft limit behind the contact, limits.pos_min_m)")
        if not (0.0 <= self.added_noise_n_max <= 0.5):
            raise ConfigError(f"added_noise_n_max = {self.added_noise_n_max} N: must be 0 … 0.5")


#: one case: (index, experiment, speed_mm_s, operator, link_latency_s, rig_seed, detector, gap_mm or None
#: for the paper protocol, added_noise_n)
Case = tuple[int, str, float, str, float, int, str, "float | None", float]


def draw(spec: CampaignSpec) -> list[Case]:
    """The campaign's cases (:data:`Case` tuples: plain, so they pickle small to any worker).

    The start and the noise level are drawn after the other fields, so a
    seed's experiments, speeds, operators, latencies and rig seeds are those
    it drew before these two were added.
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
    paper = rng.uniform(0.0, 1.0, spec.runs) < spec.paper_start_share
    gap = rng.uniform(spec.gap_mm_min, spec.gap_mm_max, spec.runs)
    noise = rng.uniform(0.0, spec.added_noise_n_max, spec.runs)
    return [(i, ids[int(exp[i])], round(float(speed[i]), 3), spec.operators[int(op[i])], round(float(lat[i]), 6),
             int(seeds[i]), spec.detector, None if paper[i] else round(float(gap[i]), 3),
             round(float(noise[i]), 5)) for i in range(spec.runs)]


def run_case(case: Case) -> dict[str, Any]:
    """One closed-loop run of the campaign (a module-level function: pickled to the workers)."""
    import time

    from teleop.studies import SessionSpec, run_session

    index, experiment, speed, operator, latency, seed, detector, gap_mm, noise_n = case
    t0 = time.process_time()
    r = run_session(SessionSpec(experiment=experiment, speed_mm_s=speed, operator=operator, detector=detector,
                                seed=seed, link_latency_s=latency,
                                gap_m=None if gap_mm is None else gap_mm * 1e-3, added_noise_n=noise_n))
    d = r.to_json_dict()
    d.update(index=index, seed=seed, link_latency_s=latency, cpu_s=time.process_time() - t0)
    return d


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """What the safety case reads: detection rate, false detections, contact force and travel past contact.

    ``over_10n`` / ``over_0_5mm``: runs whose peak bone-on-bone force or
    travel after contact exceeded the safety case's 10 N / 0.5 mm targets;
    ``p95_…``: 95th percentiles over the runs with contact.
    """
    def values(key: str, rows: list[dict[str, Any]] | None = None) -> list[float]:
        return [r[key] for r in (results if rows is None else rows) if r.get(key) is not None
                and math.isfinite(r[key])]

    def worst(key: str) -> float | None:
        vals = values(key)
        return max(vals) if vals else None

    def p95(key: str) -> float | None:
        vals = sorted(values(key, contacts))
        return vals[min(len(vals) - 1, int(math.ceil(0.95 * len(vals))) - 1)] if vals else None

    contacts = [r for r in results if r.get("contact_time_s") is not None]
    return {
        "runs": len(results),
        "runs_with_contact": len(contacts),
        "detected": sum(1 for r in contacts if r["detected"]),
        "false_detections": sum(int(r["false_detections"]) for r in results),
        "max_peak_contact_force_n": worst("peak_contact_force_n"),
        "max_travel_after_contact_mm": worst("travel_after_contact_mm"),
        "p95_peak_contact_force_n": p95("peak_contact_force_n"),
        "p95_travel_after_contact_mm": p95("travel_after_contact_mm"),
        "over_10n": len([v for v in values("peak_contact_force_n", contacts) if v > 10.0]),
        "over_0_5mm": len([v for v in values("travel_after_contact_mm", contacts) if v > 0.5]),
        "invariant_violations": sum(int(r.get("invariant_violations") or 0) for r in results),
        "simulated_s": sum(float(r["duration_s"] or 0.0) for r in results),
        "cpu_s": sum(float(r["cpu_s"]) for r in results),
    }
