#!/usr/bin/env python3
"""Fairness of the training score: steady vs hurried virtual operators on each case (prints; asserts nothing).

Runs ``fracture-teleop train --json`` (the real three processes per attempt)
for every case of :mod:`sim_plant.cases` (or ``--cases``) with the ``steady``
and ``hurried`` virtual operators on the same seed, into a throw-away
database, and prints per attempt: score, peak contact force, clamps, jerk,
the weakest component, wall time and whether the host disturbed it.

Usage::

    python benchmarks/training.py [--cases first-reduction,slack-tissue] [--seed 0] [--db FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    from sim_plant.cases import case_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(case_names()))
    ap.add_argument("--profiles", default="steady,hurried")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--db", default=None, help="database (default: a temporary one)")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="train-bench-")
    db = args.db or str(Path(tmp.name) / "training.sqlite")
    print(f"{'case':<20} {'profile':<8} {'score':>6} {'peak N':>7} {'clamps':>6} {'jerk':>6} {'wall s':>6}  "
          "weakest / system faults")
    for case in args.cases.split(","):
        scores = {}
        for profile in args.profiles.split(","):
            t = time.monotonic()
            proc = subprocess.run(
                [sys.executable, "-m", "teleop", "train", "--trainee", "bench", "--scenario", case, "--operator",
                 profile, "--seed", str(args.seed), "--db", db, "--json"], capture_output=True, text=True)
            wall = time.monotonic() - t
            if proc.returncode != 0:
                print(f"{case:<20} {profile:<8} failed: {proc.stderr.strip().splitlines()[-1:]}")
                continue
            r = json.loads(proc.stdout)
            scores[profile] = r["score"]
            note = ", ".join(sorted(set(r["system_faults"]))) if r["disturbed"] else ""
            print(f"{case:<20} {profile:<8} {r['score']:>6.1f} {r['peak_contact_force_n']:>7.2f} {r['clamps']:>6.0f} "
                  f"{r['jerk_rms_n_per_s2']:>6.0f} {wall:>6.1f}  {r['weakest']}" + (f" / {note}" if note else ""),
                  flush=True)
        if "steady" in scores and "hurried" in scores:
            print(f"{'':<20} {'margin':<8} {scores['steady'] - scores['hurried']:>6.1f}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
