"""``fracture-teleop simulate``: closed-loop reductions in lockstep (operator ↔ slave ↔ simulated rig)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Any

from teleop.core.errors import UserError

HELP = "run closed-loop reductions in lockstep: scripted operator, slave (admittance, clamp, supervisor), simulated rig"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--experiment", default="4.5", metavar="ID|all",
                        help="paper experiment id (1.1 … 4.5), a comma-separated list, or 'all' (default 4.5)")
    parser.add_argument("--speed-mm-s", default="paper", metavar="V[,V…]",
                        help="reduction speed in mm/s; 'paper' = the experiment's own; a list runs each "
                             "(e.g. paper,9)")
    from haptics.operator_profiles import PROFILES

    parser.add_argument("--operator", default="hurried", choices=tuple(PROFILES), metavar="PROFILE",
                        help="scripted operator profile: " + "; ".join(f"{k}: {v.description}" for k, v in
                                                                       PROFILES.items()) + " (default hurried)")
    parser.add_argument("--gap-mm", type=float, default=None, metavar="MM",
                        help="start this far from contact and push from there (no pull; the operator knows the "
                             "gap; at most the slave's soft limit behind the contact, 30 mm by default); "
                             "default: the paper protocol (start at contact, pull 4 mm, push back)")
    from detection.keys import KEYS

    parser.add_argument("--detector", default="default", choices=KEYS, metavar="KEY",
                        help=f"collision detector, a registry key ({', '.join(KEYS)}; default: the production "
                             "detector; none: contrast run without it)")
    parser.add_argument("--config", type=Path, metavar="FILE", help="slave configuration (TOML or JSON)")
    parser.add_argument("--controller", metavar="FILE.py:NAME",
                        help="your own control law in place of the admittance: NAME(period_s) returns a discrete "
                             "SISO control.StateSpace, force error (N) -> velocity setpoint (m/s); proven first")
    parser.add_argument("--seed", type=int, default=0, help="rig seed (tissue spread, sensor noise)")
    parser.add_argument("--rig", choices=("realistic", "ideal"), default="realistic",
                        help="simulated rig: realistic (default; sensor noise spectrum, drift, lead-screw ripple and "
                             "backlash, vibration, slow tissue relaxation) or ideal (docs/sim_plant.md)")
    from teleop.core.parallel import add_parallel_arguments

    add_parallel_arguments(parser, "runs")
    parser.add_argument("--json", action="store_true", help="print one JSON object with a list 'runs'")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="write a figure")
    parser.add_argument("--out", type=Path, metavar="DIR", help="write each run's JSON and trace CSV here")


def _speeds(text: str) -> list[float | None]:
    out: list[float | None] = []
    for part in text.split(","):
        part = part.strip()
        if part == "paper":
            out.append(None)
            continue
        try:
            v = float(part)
        except ValueError:
            raise UserError(f"--speed-mm-s {part!r}: expected a number in mm/s or 'paper'") from None
        if not (math.isfinite(v) and 0.1 <= v <= 20.0):
            raise UserError(f"--speed-mm-s {part}: must be 0.1 … 20 mm/s")
        out.append(v)
    return out


def _experiments(text: str) -> list[str]:
    from sim_plant.experiments import PAPER_EXPERIMENTS, get_preset

    if text.strip() == "all":
        return list(PAPER_EXPERIMENTS)
    ids = [p.strip() for p in text.split(",") if p.strip()]
    for i in ids:
        get_preset(i)  # UserError naming the valid ids
    return ids


def _run_one(args: tuple[Any, ...]) -> dict[str, Any]:
    from teleop.studies.lockstep import SessionSpec, run_session

    exp, speed, operator, detector, config, seed, record, law, rig, gap_m = args
    r = run_session(SessionSpec(experiment=exp, speed_mm_s=speed, operator=operator, detector=detector,
                                config=config, seed=seed, record=record, controller=law, rig=rig, gap_m=gap_m))
    d = r.to_json_dict()
    if record:
        d["_trace"] = r.trace
    return d


def run(args: argparse.Namespace) -> int:
    from teleop.slave.config import SlaveConfig, load_config

    if args.gap_mm is not None and not 0.0 <= args.gap_mm <= 50.0:  # also NaN
        raise UserError(f"--gap-mm {args.gap_mm} mm: expected 0..50 mm")
    gap_m = None if args.gap_mm is None else args.gap_mm * 1e-3
    from teleop.core.parallel import check_jobs, map_cases

    n_jobs = check_jobs(args.jobs)
    config = load_config(args.config) if args.config else SlaveConfig()
    from teleop.slave.stability import require_stable

    exps = _experiments(args.experiment)
    speeds = _speeds(args.speed_mm_s)
    law = None
    if args.controller:
        from teleop.slave.control_law import load_controller

        law = load_controller(args.controller, config.control_period_s)
    # refuses (exit 3, one line) a configuration or law outside the proven region, before anything moves
    report = require_stable(config, law=law)
    record = args.plot is not None or args.out is not None
    jobs = [(e, s, args.operator, args.detector, config, args.seed, record, law, args.rig, gap_m)
            for s in speeds for e in exps]
    from sim_plant.rig_kernel import prefer_compiled

    # a batch wins the compiled rig kernel's load time back (sim_plant.rig_kernel); one run does not
    with prefer_compiled() if len(jobs) >= 3 else contextlib.nullcontext():
        results = map_cases(_run_one, jobs, jobs=n_jobs, scheduler=args.scheduler,
                            progress=lambda i, n, _index, d: _progress(i, n, d))
    traces = [d.pop("_trace", None) for d in results]
    summary = _summary(results)
    if args.out is not None:
        _write_out(args.out, results, traces)
    if args.plot is not None:
        _plot(args.plot, results, traces)
    if args.json:
        json.dump({"runs": results, "summary": summary,
                   "stability": {"worst_gain_margin_db": round(report.worst_gain_margin_db, 2),
                                 "worst_phase_margin_deg": round(report.worst_phase_margin_deg, 2)},
                   "controller": law.to_json_dict() if law is not None else None,
                   "config": config.to_json_dict()}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print_table(results, summary)
    return 0


def _progress(i: int, n: int, d: dict[str, Any]) -> None:
    if n > 1:
        print(f"[{i}/{n}] {d['experiment']} at {d['speed_mm_s']:g} mm/s: {d['final_state']}", file=sys.stderr)


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    def mx(key: str) -> float | None:
        vals = [r[key] for r in results if r[key] is not None]
        return max(vals) if vals else None

    return {
        "runs": len(results),
        "detected": sum(1 for r in results if r["detected"]),
        "false_detections": sum(r["false_detections"] for r in results),
        "max_peak_contact_force_n": mx("peak_contact_force_n"),
        "max_travel_after_contact_mm": mx("travel_after_contact_mm"),
        "max_clamp_delay_periods": mx("clamp_delay_periods"),
    }


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _print_table(results: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    print(f"{'exp':>5} {'v mm/s':>6} {'contact s':>9} {'detect s':>8} {'clamp s':>8} {'stop s':>7} "
          f"{'travel mm':>9} {'peak N':>7}  final state / faults")
    for r in results:
        print(f"{r['experiment']:>5} {r['speed_mm_s']:>6g} {_fmt(r['contact_time_s'], '9.3f')} "
              f"{_fmt(r['detection_time_s'], '8.3f')} {_fmt(r['clamp_time_s'], '8.3f')} "
              f"{_fmt(r['standstill_time_s'], '7.3f')} {_fmt(r['travel_after_contact_mm'], '9.3f')} "
              f"{_fmt(r['peak_contact_force_n'], '7.2f')}  {r['final_state']}"
              + (f" [{', '.join(r['faults'])}]" if r["faults"] else "")
              + (f" FALSE DETECTIONS: {r['false_detections']}" if r["false_detections"] else ""))
    print(f"{summary['runs']} runs: {summary['detected']} detected, {summary['false_detections']} false detections, "
          f"max peak contact force {_fmt(summary['max_peak_contact_force_n'], '.2f')} N, "
          f"max travel after contact {_fmt(summary['max_travel_after_contact_mm'], '.3f')} mm")


def _write_out(out: Path, results: list[dict[str, Any]], traces: list[Any]) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        for r, tr in zip(results, traces):
            stem = f"run_{r['experiment']}_{r['speed_mm_s']:g}mm_s_{r['detector']}"
            (out / f"{stem}.json").write_text(json.dumps(r, indent=1) + "\n", encoding="utf-8")
            if tr:
                keys = list(tr)
                with open(out / f"{stem}.csv", "w", encoding="utf-8") as f:
                    f.write(",".join(keys) + "\n")
                    for row in zip(*(tr[k] for k in keys)):
                        f.write(",".join(f"{x:.9g}" for x in row) + "\n")
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write: {exc.strerror or exc}") from None


def _plot(path: Path, results: list[dict[str, Any]], traces: list[Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(results) == 1 and traces[0]:
        from teleop.protocol.messages import SafetyState
        from teleop.slave import SlaveConfig

        tr, r = traces[0], results[0]
        fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True, gridspec_kw={"height_ratios": [2, 2, 2, 1]})
        t = tr["t_s"]
        axes[0].plot(t, [p * 1e3 for p in tr["pos_m"]], label="axis position (mm)")
        axes[0].plot(t, [v * 1e3 for v in tr["v_setpoint_mps"]], label="velocity setpoint (mm/s)")
        axes[0].set_ylabel("mm, mm/s\n(+ toward the proximal fragment)")
        axes[1].plot(t, tr["fz_true_n"], label="Fz (sensor's true force, N)")
        axes[1].plot(t, tr["contact_force_n"], label="bone contact force (N)")
        axes[1].plot(t, tr["force_cmd_n"], label="operator command (N)", alpha=0.6)
        axes[1].set_ylabel("force (N)\ntissue +, contact pushes Fz −")
        from detection.contract import SensorContext
        from detection.registry import get

        spec = get(r["detector"])
        cfg = SlaveConfig()
        ctx = SensorContext(sample_rate_hz=cfg.sensor_rate_hz, noise_sigma_n=cfg.sensor_noise_n)
        threshold = spec.default_threshold(ctx) if cfg.detector_threshold is None else cfg.detector_threshold
        axes[2].plot(t, tr["kr_opt"], label=f"{spec.label} score ({spec.score_unit})", color="tab:orange")
        axes[2].axhline(threshold, color="tab:red", ls="--", lw=1.0, label=f"threshold {threshold:g}")
        axes[2].set_ylabel(f"detector score\n{spec.score_unit}")
        # the state on its own axis with its names: never on the KR_opt scale
        axes[3].step(t, tr["state"], where="post", color="0.2")
        axes[3].set_yticks([s.value for s in SafetyState], [s.name for s in SafetyState], fontsize=7)
        axes[3].set_ylim(-0.5, max(s.value for s in SafetyState) + 0.5)
        axes[3].set_ylabel("safety state")
        marks = (("contact_time_s", "k", "--", "bone contact (rig's ground truth)"),
                 ("detection_time_s", "r", ":", "detection (slave)"))
        for ax in axes:
            for key, colour, style, label in marks:
                if r[key] is not None:
                    ax.axvline(r[key], color=colour, linestyle=style, label=label if ax is not axes[3] else None)
        for ax in axes[:3]:
            ax.legend(loc="best", fontsize=8)
        axes[3].set_xlabel("time since the run started (s)")
        fig.suptitle(f"experiment {r['experiment']} at {r['speed_mm_s']:g} mm/s, detector {r['detector']}: "
                     f"peak contact force {r['peak_contact_force_n']:.2f} N, travel after contact "
                     f"{r['travel_after_contact_mm']} mm")
    else:
        fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
        labels = [f"{r['experiment']}@{r['speed_mm_s']:g}" for r in results]
        x = range(len(results))
        axes[0].bar(x, [r["peak_contact_force_n"] or 0.0 for r in results])
        axes[0].axhline(10.0, color="r", linestyle="--", label="target 10 N")
        axes[0].set_ylabel("peak contact force (N)")
        axes[0].legend()
        axes[1].bar(x, [r["travel_after_contact_mm"] or 0.0 for r in results])
        axes[1].axhline(0.5, color="r", linestyle="--", label="target 0.5 mm")
        axes[1].set_ylabel("travel after contact (mm)")
        axes[1].set_xticks(list(x), labels, rotation=90, fontsize=7)
        axes[1].legend()
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise UserError(f"--plot {path}: cannot write: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
