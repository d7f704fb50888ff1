"""Issue 13's acceptance check on the realistic rig, the ablation of its components and the mechanism.

    python benchmarks/realism_acceptance.py            # full: 10 Table 5 rows × seeds 0-2, ablations
    python benchmarks/realism_acceptance.py --quick    # acceptance only

Prints, at a = b = 20 (the paper's Table 5 setting):

1. the acceptance criteria (sim_plant.calibration.acceptance) with their values;
2. per rig variant (realistic, each component off, stick-slip on, ideal): rows with raw interference,
   rows with MIP within ×5, whether Eq. 11 leaves ≤ 1 peak < 10 everywhere, rows with VTP in [0.8, 1.25];
3. the mechanism: where the raw (Eq. 10) interference peaks sit relative to the push start, the older
   window's slope there, and how Eq. 11 removes each one (|K_ba| < A, blanking span, or opposite signs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np

from sim_plant import disturbances as dm
from sim_plant.calibration import acceptance
from sim_plant.experiments import PAPER_EXPERIMENTS, PAPER_TABLE5, rig_params_for
from sim_plant.report import DetectorSettings, run_experiments

ROWS = tuple(PAPER_TABLE5)
SETTINGS = DetectorSettings(a=20, b=20, min_slope_n_s=0.1, threshold=10.0)


def run(variant: str, seeds: int, keep: bool = False) -> dict:
    if variant == "realistic":
        d = dm.Disturbances.realistic()
    elif variant == "ideal":
        d = dm.Disturbances.none()
    elif variant == "+stick_slip":
        d = dm.Disturbances.realistic().with_on("stick_slip")
    else:
        d = dm.Disturbances.realistic().without(variant.lstrip("-"))
    res = run_experiments([PAPER_EXPERIMENTS[i] for i in ROWS], seeds=seeds, settings=SETTINGS, keep=keep,
                          params_for=lambda p: rig_params_for(p, disturbances=d, rig="realistic"))
    return {r.id: r for r in res}


def mechanism(results: dict) -> dict:
    where: Counter[str] = Counter()
    removed: Counter[str] = Counter()
    k_ba = []
    for r in results.values():
        for s in r.seeds:
            an, rec = s.analysis, s.record
            c = an.curves
            for i in an.peaks_unoptimized.interference_indices:
                dt = rec.t_s[i] - rec.push_start_s
                where["push start (first 0.4 s)" if 0.0 <= dt < 0.4 else ("in the pause" if dt < 0 else "during the push")] += 1
                k_ba.append(abs(float(c.k_ba[i])))
                if c.kr_opt[i] != 0.0:
                    removed["kept"] += 1
                elif c.k_ba[i] * c.k_anew[i] < 0:
                    removed["opposite signs"] += 1
                elif abs(c.k_ba[i]) < SETTINGS.min_slope_n_s:
                    removed["|K_ba| < A"] += 1
                else:
                    removed["blanking span"] += 1
    return {"peaks": sum(where.values()), "where": dict(where), "removed_by": dict(removed),
            "k_ba_abs_median": float(np.median(k_ba)) if k_ba else None,
            "k_ba_abs_p95": float(np.percentile(k_ba, 95)) if k_ba else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="acceptance on the realistic rig only")
    args = ap.parse_args()
    t0 = time.perf_counter()
    real = run("realistic", args.seeds, keep=True)
    acc = acceptance(real)
    print(f"acceptance (realistic rig, a=b=20, seeds 0-{args.seeds - 1}):")
    print(json.dumps(acc, indent=1))
    print("\nmechanism of the raw interference peaks:")
    print(json.dumps(mechanism(real), indent=1))
    if not args.quick:
        print("\nablation: variant | rows with raw interference | rows MIP ×5 | Eq.11 ≤1 peak <10 | rows VTP ok "
              "| median raw NIP")
        for variant in ("realistic", "-sensor_noise", "-thermal", "-lead_screw", "-vibration", "+stick_slip",
                        "ideal"):  # "ideal": no disturbance (the realistic tissue calibration kept)
            res = real if variant == "realistic" else run(variant, args.seeds)
            a = acceptance(res)
            nip = float(np.median([s.nip_raw for r in res.values() for s in r.seeds]))
            print(f"  {variant:<14} {a['before_rows_with_interference']:>3}/10 {a['before_rows_mip_within_x5']:>3}/10 "
                  f"{str(a['after_at_most_one_peak_below_10']):>6} {a['vtp_rows_within_0.8_1.25']:>3}/10 {nip:5.1f}",
                  flush=True)
    print(f"\n({time.perf_counter() - t0:.1f} s wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
