"""``fracture-teleop campaign``: a Monte-Carlo campaign of closed-loop runs, locally or on a Dask cluster."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from teleop.core.errors import UserError

HELP = ("Monte-Carlo campaign of closed-loop reductions (experiment/tissue, speed, operator, link latency, start "
        "gap, sensor noise, seed) "
        "on local processes or a Dask cluster; --sample K measures the per-case cost and estimates the whole")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from teleop.core.parallel import add_parallel_arguments

    parser.add_argument("--runs", type=int, default=10_000, help="cases in the campaign (default 10000)")
    parser.add_argument("--campaign-seed", type=int, default=0, help="seed of the draw (same seed, same campaign)")
    parser.add_argument("--speed-mm-s", default="1,12", metavar="MIN,MAX",
                        help="reduction speed range, mm/s (default 1,12)")
    parser.add_argument("--gap-mm", default="1,20", metavar="MIN,MAX",
                        help="start gap range of the approaches, mm (default 1,20; at most 30, the slave's soft "
                             "limit behind the contact)")
    parser.add_argument("--paper-start-share", type=float, default=0.25, metavar="P",
                        help="share of runs starting as the paper protocol (at contact, pull, push back) instead "
                             "of an approach from a gap (default 0.25)")
    parser.add_argument("--added-noise-n", type=float, default=0.02, metavar="MAX",
                        help="white noise added to the sensor, uniform 0 … MAX N, the slave configured for it "
                             "(default 0.02)")
    from detection.keys import KEYS

    parser.add_argument("--detector", default="default", choices=KEYS, metavar="KEY",
                        help="collision detector, a registry key (default: the production detector)")
    parser.add_argument("--sample", type=int, default=None, metavar="K",
                        help="run only the first K cases, report their measured cost and the whole campaign's "
                             "estimated wall time")
    parser.add_argument("--out", type=Path, metavar="FILE.jsonl", help="one JSON line per run, as each finishes")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_parallel_arguments(parser, "runs")


def _range(text: str, flag: str, unit: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"{flag} {text}: expected MIN,MAX in {unit}") from None
    return lo, hi


def run(args: argparse.Namespace) -> int:
    from teleop.core.parallel import available_cores, check_jobs, map_cases
    from teleop.studies.campaign import CampaignSpec, draw, run_case, summarise

    jobs = check_jobs(args.jobs)
    lo, hi = _range(args.speed_mm_s, "--speed-mm-s", "mm/s")
    gap_lo, gap_hi = _range(args.gap_mm, "--gap-mm", "mm")
    spec = CampaignSpec(runs=args.runs, campaign_seed=args.campaign_seed, speed_mm_s_min=lo, speed_mm_s_max=hi,
                        detector=args.detector, paper_start_share=args.paper_start_share, gap_mm_min=gap_lo,
                        gap_mm_max=gap_hi, added_noise_n_max=args.added_noise_n)
    cases = draw(spec)
    if args.sample is not None:
        if not 1 <= args.sample <= len(cases):
            raise UserError(f"--sample {args.sample}: must be 1 … --runs ({len(cases)})")
        cases = cases[:args.sample]
    out = None
    if args.out is not None:
        try:
            out = open(args.out, "x", encoding="utf-8")  # a campaign's results are evidence: never overwrite
        except OSError as exc:
            raise UserError(f"--out {args.out}: {exc.strerror or exc}") from None

    def progress(n: int, total: int, _i: int, r: dict[str, Any]) -> None:
        if out is not None:
            out.write(json.dumps(r) + "\n")
            out.flush()
        if n % max(1, total // 20) == 0 or n == total:
            print(f"campaign: [{n}/{total}] {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

    from sim_plant.rig_kernel import prefer_compiled

    t0 = time.perf_counter()
    try:
        # a batch wins the compiled rig kernel's load time back (sim_plant.rig_kernel); one run does not
        with prefer_compiled() if len(cases) >= 3 else contextlib.nullcontext():
            results = map_cases(run_case, cases, jobs=jobs, scheduler=args.scheduler, progress=progress)
    finally:
        if out is not None:
            out.close()
    wall = time.perf_counter() - t0
    summary = summarise(results)
    where = f"Dask cluster {args.scheduler}" if args.scheduler else f"{jobs} local process(es)"
    cpu_per_case = summary["cpu_s"] / len(results)
    report: dict[str, Any] = {
        "campaign": {"runs": spec.runs, "campaign_seed": spec.campaign_seed, "speed_mm_s": [lo, hi],
                     "operators": list(spec.operators), "link_latency_s_max": spec.link_latency_s_max,
                     "detector": spec.detector, "paper_start_share": spec.paper_start_share,
                     "gap_mm": [spec.gap_mm_min, spec.gap_mm_max], "added_noise_n_max": spec.added_noise_n_max},
        "ran": len(results), "where": where, "wall_s": wall, "summary": summary,
        "cpu_s_per_case": cpu_per_case, "simulated_s_per_case": summary["simulated_s"] / len(results),
        "wall_s_per_case": wall / len(results),
    }
    if len(results) < spec.runs:
        cores = available_cores()
        report["estimate"] = {
            "runs": spec.runs,
            "this_machine_wall_s": spec.runs * wall / len(results),
            "cpu_s_total": spec.runs * cpu_per_case,
            "per_100_worker_cores_wall_s": spec.runs * cpu_per_case / 100.0,
            "cores_here": cores,
        }
    if args.json:
        print(json.dumps({**report, "runs": results}, indent=1))
    else:
        s = summary
        print(f"{len(results)} runs on {where} in {wall:.1f} s: {s['detected']}/{s['runs_with_contact']} contacts "
              f"detected, {s['false_detections']} false detections, max peak contact force "
              f"{s['max_peak_contact_force_n']} N (p95 {s['p95_peak_contact_force_n']} N, {s['over_10n']} runs over "
              f"10 N), max travel after contact {s['max_travel_after_contact_mm']} mm (p95 "
              f"{s['p95_travel_after_contact_mm']} mm, {s['over_0_5mm']} runs over 0.5 mm), "
              f"{s['invariant_violations']} invariant violations")
        print(f"per case: {cpu_per_case:.3f} CPU s, {report['simulated_s_per_case']:.2f} simulated s, "
              f"{report['wall_s_per_case']:.3f} wall s at this parallelism")
        if "estimate" in report:
            e = report["estimate"]
            print(f"estimate for {spec.runs} runs: {e['this_machine_wall_s'] / 60:.1f} min wall here "
                  f"({where}), {e['cpu_s_total'] / 3600:.2f} CPU h, about "
                  f"{e['per_100_worker_cores_wall_s'] / 60:.1f} min on 100 worker cores")
    return 0
