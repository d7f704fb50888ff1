"""``fracture-teleop experiments``: simulate the paper's Tables 1–4 and report Sec. 4.1 / Table 5."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

from teleop.core.jsonable import finite_or_none

HELP = "simulate the paper's 19 collision experiments and report K1, K2, KR and the detector's VTP/NIP/MIP"


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", choices=("1", "2", "3", "4", "all"), default="all",
                        help="which table of experiments (default all)")
    parser.add_argument("--experiment", metavar="ID", action="append",
                        help="only these experiments (e.g. 1.1; repeatable), instead of --table")
    custom = parser.add_argument_group("custom factors (override the selected experiments; reported as custom-<id>)")
    custom.add_argument("--mass-g", type=float, metavar="G", help="soft tissue mass, multiple of 6 g (6 … 72)")
    custom.add_argument("--area-mm2", type=float, metavar="MM2", help="collision area in mm² (6 … 96)")
    custom.add_argument("--angle-deg", type=float, metavar="DEG", help="collision angle in degrees (10 … 90)")
    custom.add_argument("--speed-mm-s", type=float, metavar="MM_S", help="reduction speed in mm/s (0.2 … 20)")
    parser.add_argument("--seeds", type=_positive_int, default=1, metavar="N",
                        help="simulate seeds 0 … N-1 per experiment and report means (default 1)")
    from teleop.core.parallel import add_parallel_arguments

    add_parallel_arguments(parser, "runs (experiment × seed)")
    parser.add_argument("--a", type=int, default=20, help="detector's newest window, samples (default 20)")
    parser.add_argument("--b", type=int, default=20, help="detector's older window, samples (default 20)")
    parser.add_argument("--threshold", type=float, default=10.0, help="collision threshold on KR_opt (default 10)")
    parser.add_argument("--min-slope", type=float, default=0.1, metavar="N_PER_S",
                        help="the paper's A in N/s (default 0.1)")
    parser.add_argument("--sensor-rate", type=float, default=100.0, metavar="HZ",
                        help="force sensor sample rate in Hz (default 100, the paper's)")
    parser.add_argument("--rig", choices=("realistic", "ideal"), default="realistic",
                        help="realistic (default): sensor noise spectrum, thermal drift, lead-screw ripple and "
                             "backlash, tissue stick-slip, frame vibration (docs/sim_plant.md); ideal: none")
    parser.add_argument("--out", metavar="DIR", default="experiments-out",
                        help="folder for the force curves (CSV t,force) and figures (default experiments-out)")
    parser.add_argument("--no-csv", action="store_true", help="do not write the force curves")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--plot", action="store_true", help="write Fig. 10, 11 and 12 as PNG into --out")


def run(args: argparse.Namespace) -> int:
    from sim_plant.experiments import get_preset, irregular_motion_record
    from sim_plant.report import PAPER_TRENDS, DetectorSettings, run_experiments, select, trends
    from teleop.core.errors import UserError

    settings = DetectorSettings(a=args.a, b=args.b, min_slope_n_s=args.min_slope, threshold=args.threshold)
    settings.params()  # validates a, b, A, threshold (ConfigError -> one line, exit 2)
    if not (math.isfinite(args.sensor_rate) and 10.0 <= args.sensor_rate <= 20_000.0):
        raise UserError(f"--sensor-rate {args.sensor_rate:g} Hz: must be 10 … 20000")
    presets = [get_preset(e) for e in args.experiment] if args.experiment else select(args.table)
    presets = [_customised(p, args) for p in presets]
    write_files = not args.no_csv or args.plot
    if write_files:
        try:
            os.makedirs(args.out, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--out {args.out}: cannot create the folder: {exc.strerror or exc}") from None

    from teleop.core.parallel import check_jobs

    jobs = check_jobs(args.jobs)
    total = len(presets) * args.seeds
    started = time.perf_counter()

    def progress(line: str) -> None:
        if total > 1:
            print(f"experiments: {line} ({time.perf_counter() - started:.1f} s)", file=sys.stderr, flush=True)

    csv_files: list[str] = []

    def write_csv(preset: Any, seed: int, record: Any) -> None:
        # as each run finishes: Ctrl-C during a long run keeps every finished curve
        path = os.path.join(args.out, f"experiment-{preset.id}-seed{seed}.csv")
        _write(record, path)
        csv_files.append(path)

    results = run_experiments(presets, seeds=args.seeds, settings=settings, sensor_rate_hz=args.sensor_rate,
                              progress=progress, keep=True, on_record=None if args.no_csv else write_csv,
                              rig=args.rig, jobs=jobs, scheduler=args.scheduler)
    csv_files.sort()  # written as each run finished (any order with several jobs); listed in a stable order
    irregular = None
    figures: list[str] = []
    if args.plot or (args.table == "all" and not args.experiment):
        rec = irregular_motion_record(seed=0, sensor_rate_hz=args.sensor_rate, rig=args.rig)
        if not args.no_csv:
            path = os.path.join(args.out, "irregular-seed0.csv")
            _write(rec, path)
            csv_files.append(path)
        irregular = _irregular_summary(rec, settings)
        if args.plot:
            from sim_plant.plots import save_fig10, save_fig11, save_fig12

            for name, draw in (("fig10.png", lambda p: save_fig10(results, p)),
                               ("fig11.png", lambda p: save_fig11(results, p, settings.threshold)),
                               ("fig12.png", lambda p: save_fig12(rec, settings, p))):
                path = os.path.join(args.out, name)
                draw(path)
                figures.append(path)
    elapsed = time.perf_counter() - started
    by_id = {r.id: r for r in results}
    found = trends(by_id)
    from sim_plant.calibration import acceptance, calibration_report
    from sim_plant.experiments import CALIBRATION, CALIBRATION_IDEAL

    calibration = calibration_report(by_id, CALIBRATION if args.rig == "realistic" else CALIBRATION_IDEAL)
    if args.json:
        doc: dict[str, Any] = {
            "detector": {"a": settings.a, "b": settings.b, "min_slope_n_s": settings.min_slope_n_s,
                         "threshold": settings.threshold},
            "rig": args.rig,
            "seeds": args.seeds,
            "sensor_rate_hz": args.sensor_rate,
            "experiments": [r.to_json_dict() for r in results],
            "simulated_s": finite_or_none(sum(s.duration_s for r in results for s in r.seeds)),
            "calibration": calibration,
            "acceptance": acceptance(by_id),
            "trends": {k: {"sim": finite_or_none(v), "paper": PAPER_TRENDS.get(k)} for k, v in found.items()},
            "irregular": irregular,
            "files": {"csv": csv_files, "figures": figures},
            "elapsed_s": elapsed,
        }
        print(json.dumps(doc, allow_nan=False))
    else:
        print(f"rig: {args.rig}")
        print(_table(results, settings, args.seeds))
        if found:
            print()
            print("Fig. 10 trends (sim vs paper):")
            for k, v in found.items():
                print(f"  {k:<28} {v:8.3f}   paper {PAPER_TRENDS[k]:g}")
        for kind in ("fitted", "predicted"):
            if calibration[kind]:
                print()
                print(f"{kind} cells (sim / paper):")
                for c in calibration[kind]:
                    print(f"  {c['cell']:<16} sim {_f(c['sim'], '.3f'):>8}   paper {c['paper']:.3f}   "
                          f"ratio {_f(c['ratio'], '.2f')}")
        if irregular:
            print()
            print(f"irregular approach (Fig. 12): before optimisation NIP {irregular['before_optimisation']['nip']}, "
                  f"MIP {_f(irregular['before_optimisation']['mip'])}; after NIP {irregular['nip']}, "
                  f"MIP {_f(irregular['mip'])}, VTP {_f(irregular['vtp'])}")
        if csv_files:
            print(f"\n{len(csv_files)} force curves (t,force) in {args.out}/; e.g. "
                  f"fracture-teleop detect {csv_files[0]} --a {settings.a} --b {settings.b}")
        for f in figures:
            print(f"figure: {f}")
        print(f"({elapsed:.1f} s)")
    return 0


def _customised(preset: Any, args: argparse.Namespace) -> Any:
    """The preset with the factors given on the command line (validated: ConfigError, exit 2)."""
    from dataclasses import replace

    changes = {name: value for name, value in (
        ("tissue_mass_g", args.mass_g), ("collision_area_mm2", args.area_mm2),
        ("collision_angle_deg", args.angle_deg), ("speed_mm_s", args.speed_mm_s)) if value is not None}
    if not changes:
        return preset
    if "tissue_mass_g" in changes:
        changes["prior_cycles"] = ()  # fresh strips: the table's stretch history no longer applies
    return replace(preset, id=f"custom-{preset.id}", **changes)


def _write(record: Any, path: str) -> None:
    from teleop.core.errors import UserError

    try:
        record.to_csv(path)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the force curve: {exc.strerror or exc}") from None


def _irregular_summary(rec: Any, settings: Any) -> dict[str, Any]:
    from sim_plant.report import evaluate_record

    s = evaluate_record(rec, settings)
    d = s.to_json_dict()
    d.pop("k1"), d.pop("k2"), d.pop("kr")
    return d


def _f(v: float | None, spec: str = ".1f") -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, spec)


def _table(results: list[Any], settings: Any, seeds: int) -> str:
    from sim_plant.experiments import PAPER_TABLE5

    head = (f"Simulated experiments (paper Sec. 4.1, Table 5), detector a={settings.a} b={settings.b} "
            f"A={settings.min_slope_n_s:g} N/s threshold {settings.threshold:g}"
            + (f", mean of {seeds} seeds" if seeds > 1 else ""))
    cols = (f"{'exp':>4} {'mass g':>6} {'area':>5} {'angle':>5} {'v mm/s':>6} {'K2 N/s':>8} {'K1 N/s':>8} "
            f"{'KR':>7} | {'NIP':>3} {'MIP':>8} {'VTP':>7} | {'NIP':>3} {'MIP':>6} {'VTP':>7} {'paper':>7} | "
            f"{'det':>3} {'delay s':>7}")
    sub = f"{'':>57}| before optimisation     | after optimisation            |"
    lines = [head, sub, cols]
    for r in results:
        if len(r.id) > 4:
            lines.append(f"{r.id}:")
        p = r.preset
        paper = PAPER_TABLE5.get(r.id)
        lines.append(
            f"{r.id[-4:]:>4} {p.tissue_mass_g:6g} {p.collision_area_mm2:5g} {p.collision_angle_deg:5g} "
            f"{p.speed_mm_s:6g} {_f(r.mean('k2'), '.3f'):>8} {_f(r.mean('k1'), '.2f'):>8} {_f(r.mean('kr')):>7} | "
            f"{max(s.nip_raw for s in r.seeds):3d} {_f(max(s.mip_raw for s in r.seeds)):>8} "
            f"{_f(r.mean('vtp_raw')):>7} | {max(s.nip for s in r.seeds):3d} {_f(r.mean('mip')):>6} "
            f"{_f(r.mean('vtp')):>7} {_f(paper[1][2] if paper else None):>7} | "
            f"{'yes' if r.detected else 'NO':>3} {_f(r.mean('delay_s'), '.3f'):>7}")
    return "\n".join(lines)
