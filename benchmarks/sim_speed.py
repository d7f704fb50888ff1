"""Simulation speed of the commands users wait for: simulated seconds per wall second.

Run: ``python benchmarks/sim_speed.py [--full] [--jobs N] [--only simulate,experiments,evaluate]``

Each command runs as the user runs it (``python -m teleop ...`` in a
subprocess, so start-up and imports count) and prints:

- ``simulate --experiment all``: the 19 closed-loop sessions; simulated time is
  the sum of each run's ``duration_s``;
- ``experiments --table all``: the 19 open-loop protocols; simulated time is
  each experiment's ``duration_s`` when the JSON has it, else the last sample
  time of each force curve it writes;
- ``evaluate --suite quick`` (and ``--suite full`` with ``--full``): wall time.

Wall time and the children's CPU time are printed; on a shared machine CPU
time is the steadier number, and the load average is printed with each run so
a reader can judge. Targets (issue 14): simulate >= 100x, experiments >= 300x,
evaluate --suite full <= 40 s on 2 cores. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from typing import Any


def _cli(args: list[str]) -> tuple[str, float, float]:
    """Run ``python -m teleop ARGS``; stdout, wall s, CPU s of the child (and its workers)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc.stdout, wall, cpu


def _load() -> str:
    return "load %.2f" % os.getloadavg()[0]


def _jobs_args(jobs: int | None) -> list[str]:
    return [] if jobs is None else ["--jobs", str(jobs)]


def simulate(jobs: int | None) -> None:
    load = _load()
    out, wall, cpu = _cli(["simulate", "--experiment", "all", "--json", *_jobs_args(jobs)])
    runs = json.loads(out)["runs"]
    sim_s = sum(r["duration_s"] for r in runs)
    print(f"simulate --experiment all{' --jobs %d' % jobs if jobs else ''}: {len(runs)} runs, simulated "
          f"{sim_s:.1f} s, wall {wall:.2f} s, CPU {cpu:.2f} s -> {sim_s / wall:.1f}x real time (wall), "
          f"{sim_s / cpu:.1f}x per CPU second [{load}]")


def _last_t(path: str) -> float:
    last = 0.0
    with open(path, encoding="utf-8") as f:
        for row in csv.reader(f):
            try:
                last = float(row[0])
            except (ValueError, IndexError):
                continue
    return last


def experiments(jobs: int | None) -> None:
    load = _load()
    with tempfile.TemporaryDirectory() as tmp:
        extra = ["--jobs", str(jobs)] if jobs else []
        args = ["experiments", "--table", "all", "--json", "--out", tmp]
        try:
            out, wall, cpu = _cli(args + extra)
        except SystemExit:
            if not extra:
                raise
            out, wall, cpu = _cli(args)  # an experiments without --jobs
        doc: dict[str, Any] = json.loads(out)
        durations = [e.get("duration_s") for e in doc["experiments"]]
        if all(isinstance(d, (int, float)) for d in durations):
            sim_s, source = float(sum(durations)), "duration_s"  # type: ignore[arg-type]
        else:
            files = sorted(glob.glob(os.path.join(tmp, "experiment-*.csv")))
            sim_s, source = sum(_last_t(p) for p in files), "last sample of each CSV"
    print(f"experiments --table all: {len(durations)} experiments, simulated {sim_s:.1f} s ({source}), "
          f"wall {wall:.2f} s, CPU {cpu:.2f} s -> {sim_s / wall:.1f}x real time (wall), "
          f"{sim_s / cpu:.1f}x per CPU second [{load}]")


def evaluate(suite: str, jobs: int | None) -> None:
    load = _load()
    _, wall, cpu = _cli(["evaluate", "--suite", suite, "--json", *_jobs_args(jobs)])
    print(f"evaluate --suite {suite}{' --jobs %d' % jobs if jobs else ''}: wall {wall:.2f} s, "
          f"CPU {cpu:.2f} s [{load}]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="also evaluate --suite full (minutes)")
    ap.add_argument("--jobs", type=int, help="pass --jobs N to each command (default: the command's default)")
    ap.add_argument("--only", default="simulate,experiments,evaluate", help="comma-separated subset")
    args = ap.parse_args()
    only = {s.strip() for s in args.only.split(",")}
    print(f"{len(os.sched_getaffinity(0))} cores available, python {sys.version.split()[0]}")
    if "simulate" in only:
        simulate(args.jobs)
    if "experiments" in only:
        experiments(args.jobs)
    if "evaluate" in only:
        evaluate("quick", args.jobs)
        if args.full:
            evaluate("full", args.jobs)


if __name__ == "__main__":
    main()
