"""Simulation speed of the commands users wait for: simulated seconds per wall second.

Run: ``python benchmarks/sim_speed.py [--full] [--jobs N] [--reference]
[--only simulate,experiments,evaluate,closedloop,period,casegen,jit]``

Each command runs as the user runs it (``python -m teleop ...`` in a
subprocess, so start-up and imports count) and prints:

- ``simulate --experiment all``: the 19 closed-loop sessions; simulated time is
  the sum of each run's ``duration_s``;
- ``experiments --table all``: the 19 open-loop protocols; simulated time is
  each experiment's ``duration_s`` when the JSON has it, else the last sample
  time of each force curve it writes;
- ``evaluate --suite quick`` (and ``--suite full`` with ``--full``): wall time;
- ``closedloop`` (only when asked: ``--only closedloop``, about a minute): the evaluation's
  closed-loop sessions alone (``evaluate --suite full --closed-loop only``); simulated time is
  the sum of each distinct session's ``duration_s``;
- ``jit``: the cost of the compiled rig kernel (sim_plant.rig_kernel): importing
  numba, compiling the kernel into an empty cache, loading it from the cache;
- ``period``: one closed-loop lockstep session in a process (experiment 4.5,
  best of 5 after a warm-up run): CPU µs per 1 ms control period, which bounds
  ``simulate`` and ``campaign`` per core;
- ``casegen``: the evaluation's case generation (every 26th case of
  ``--suite full``, 20 cases) in a process: CPU s per case and simulated
  seconds per CPU second.

``--reference`` runs the commands with ``FRACTURE_TELEOP_JIT=0`` (the pure-Python
``rig_step``), for the before/after comparison.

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

from teleop.core.blas import limit_blas_threads


_ENV = dict(os.environ)
limit_blas_threads(_ENV)  # the in-process probes below run as the command line does


def _cli(args: list[str]) -> tuple[str, float, float]:
    """Run ``python -m teleop ARGS``; stdout, wall s, CPU s of the child (and its workers)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, env=_ENV)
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


def closed_loop(jobs: int | None) -> None:
    """The evaluation's closed-loop sessions alone: ``evaluate --suite full --closed-loop only``."""
    load = _load()
    out, wall, cpu = _cli(["evaluate", "--suite", "full", "--closed-loop", "only", "--json", *_jobs_args(jobs)])
    from detection.evaluation.closed_loop import ClosedLoopCase, session_key

    runs = json.loads(out)["closed_loop"]["runs"]
    # a session shared by several groups runs once: count its simulated time once
    distinct = {session_key(ClosedLoopCase(r["group"], r["experiment"], r["speed_mm_s"], r["operator"], r["gap_mm"],
                                           r["detector"])): r["duration_s"] for r in runs}
    sim_s = sum(distinct.values())
    print(f"evaluate --suite full --closed-loop only: {len(runs)} runs, {len(distinct)} sessions, simulated "
          f"{sim_s:.1f} s, wall {wall:.2f} s, CPU {cpu:.2f} s -> {sim_s / wall:.1f}x real time (wall), "
          f"{sim_s / cpu:.1f}x per CPU second [{load}]")


def _python(code: str, env: dict[str, str]) -> float:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"probe failed: {proc.stderr.strip()[-400:]}")
    return float(proc.stdout.strip().splitlines()[-1])


def jit_cost() -> None:
    load = _load()
    try:
        import numba
    except ImportError:
        print("jit: numba not installed (pip install 'fracture-teleop[fast]'): the reference rig_step runs")
        return
    imp = _python("import time; t = time.perf_counter(); import numba; print(time.perf_counter() - t)", _ENV)
    first_step = ("import os, time; t = time.perf_counter()\n"
                  "from sim_plant.rig import SimRig, RigParams\n"
                  "fast = os.environ.get('FRACTURE_TELEOP_JIT') != '0'\n"
                  "rig = SimRig(RigParams(), seed=0, fast=fast); rig.advance(0.01)\n"
                  "assert rig.compiled == fast\n"
                  "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(_ENV, NUMBA_CACHE_DIR=cache)
        cold = _python(first_step, env)
        warm = min(_python(first_step, env) for _ in range(3))
    ref = min(_python(first_step, dict(_ENV, FRACTURE_TELEOP_JIT="0")) for _ in range(3))
    print(f"jit: numba {numba.__version__}: import {imp:.2f} s; first rig step incl. imports: compile into an "
          f"empty cache {cold:.2f} s, from the cache {warm:.2f} s, reference path {ref:.2f} s [{load}]")


_PERIOD = """
import time
from sim_plant import rig_kernel
rig_kernel.warm()
from teleop.studies.lockstep import SessionSpec, run_session
run_session(SessionSpec(experiment="4.5"))
best = 1e9
for _ in range(5):
    c0 = time.process_time()
    r = run_session(SessionSpec(experiment="4.5"))
    best = min(best, (time.process_time() - c0) / r.duration_s * 1e3)
print(best)
"""

_CASEGEN = """
import time
from sim_plant import rig_kernel
rig_kernel.warm()
from detection.datasets.generate import generate
from detection.datasets.scenarios import suite
items = suite("full").items()[::26][:20]
generate(*items[0])
c0 = time.process_time()
sim_s = 0.0
for item in items:
    case = generate(*item)
    sim_s += float(case.t_s[-1]) if len(case.t_s) else 0.0
cpu = time.process_time() - c0
print(len(items), cpu, sim_s)
"""


def period_cost() -> None:
    load = _load()
    us = _python(_PERIOD, _ENV)
    print(f"period: one lockstep session (4.5) in-process: {us:.1f} CPU µs per 1 ms control period "
          f"-> {1e3 / us:.1f}x per CPU second [{load}]")


def casegen_cost() -> None:
    load = _load()
    proc = subprocess.run([sys.executable, "-c", _CASEGEN], capture_output=True, text=True, env=_ENV)
    if proc.returncode != 0:
        raise SystemExit(f"casegen probe failed: {proc.stderr.strip()[-400:]}")
    n, cpu, sim_s = (float(v) for v in proc.stdout.split())
    print(f"casegen: {int(n)} cases of --suite full in-process: {cpu / n:.3f} CPU s per case, "
          f"{sim_s / cpu:.0f}x per CPU second [{load}]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="also evaluate --suite full (minutes)")
    ap.add_argument("--jobs", type=int, help="pass --jobs N to each command (default: the command's default)")
    ap.add_argument("--only", default="simulate,experiments,evaluate,period,casegen,jit",
                    help="comma-separated subset")
    ap.add_argument("--reference", action="store_true",
                    help="run with FRACTURE_TELEOP_JIT=0: the pure-Python rig_step (before/after comparison)")
    args = ap.parse_args()
    only = {s.strip() for s in args.only.split(",")}
    if args.reference:
        _ENV["FRACTURE_TELEOP_JIT"] = "0"
    rig = "reference rig_step (FRACTURE_TELEOP_JIT=0)" if args.reference else "compiled rig kernel if numba is there"
    print(f"{len(os.sched_getaffinity(0))} cores available, python {sys.version.split()[0]}, {rig}")
    if "simulate" in only:
        simulate(args.jobs)
    if "experiments" in only:
        experiments(args.jobs)
    if "evaluate" in only:
        evaluate("quick", args.jobs)
        if args.full:
            evaluate("full", args.jobs)
    if "closedloop" in only:
        closed_loop(args.jobs)
    if "period" in only:
        period_cost()
    if "casegen" in only:
        casegen_cost()
    if "jit" in only and not args.reference:
        jit_cost()


if __name__ == "__main__":
    main()
