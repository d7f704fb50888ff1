"""``fracture-teleop detect``: run a registry detector over a recorded force curve.

``--detector paper`` (the default) is the paper's Eq. 11 with its metrics
(Table 5, Fig. 11-15). Any other registry key runs that detector through the
detector contract, stepped sample by sample as the slave steps it; the
motion-aware ones also read the drive's position and velocity (CSV columns
``pos_m``, ``vel_mps`` or ``--pos-col``/``--vel-col``; MCAP ``/rig/axis``;
``.tlog`` RIG_AXIS_STATE).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from detection._cli_common import add_detector_arguments, add_input_arguments, fmt, load_input, params_from

if TYPE_CHECKING:
    from detection.analysis import CurveAnalysis

HELP = "run a bone collision detector on a recorded force curve (CSV, .tlog or .mcap); the paper's metrics for its detector"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from detection.keys import KEYS

    add_input_arguments(parser)
    parser.add_argument("--detector", default="paper", choices=KEYS, metavar="KEY",
                        help=f"registry key ({', '.join(KEYS)}; default paper: Eq. 11 exactly, with the paper's "
                             "metrics; default = the production detector)")
    parser.add_argument("--pos-col", metavar="NAME", help="CSV column of the drive's position, m (default pos_m)")
    parser.add_argument("--vel-col", metavar="NAME", help="CSV column of the drive's velocity, m/s (default vel_mps)")
    parser.add_argument("--noise-n", type=float, default=0.005, metavar="SIGMA",
                        help="force-sensor noise sigma in N, for the model-based detectors (default 0.005)")
    add_detector_arguments(parser, windows=True)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    parser.add_argument("--curve", metavar="OUT.csv", help="write t,force,k_anew,k_ba,kr,kr_opt per sample")
    parser.add_argument("--plot", metavar="OUT.png", help="write a figure like the paper's Fig. 11")


def run(args: argparse.Namespace) -> int:
    if args.detector != "paper":
        return run_registry(args)
    if args.pos_col is not None or args.vel_col is not None:
        from teleop.core.errors import UserError

        raise UserError("--pos-col/--vel-col: the paper's detector reads force only; name a motion-aware --detector")
    from detection.analysis import analyse_curve

    params = params_from(args.a, args.b, args)
    curve, collision = load_input(args, params.min_samples, f"a+b+1 with a={params.a}, b={params.b}")
    from detection.io import csv_header, stream_warnings

    for warning in stream_warnings(curve, csv_header(curve.source)):
        print(f"detect: warning: {warning}", file=sys.stderr)
    analysis = analyse_curve(curve.t_s, curve.force_n, params, collision, source=curve.source)
    if args.curve:
        write_curve_csv(analysis, args.curve)
    if args.plot:
        from detection.plotting import save_detection_plot

        save_detection_plot(analysis, args.plot)
    if args.json:
        print(json.dumps(analysis.to_json_dict(), allow_nan=False))
    else:
        print(summary(analysis))
    return 0


def run_registry(args: argparse.Namespace) -> int:
    """``--detector KEY`` other than ``paper``: step the registry detector over the recording."""
    import math

    import numpy as np

    from detection.contract import SensorContext
    from detection.io import csv_header, load_motion, stream_warnings
    from detection.registry import get
    from plant.interface import AxisMode, AxisState, ForceSample
    from teleop.core.errors import UserError

    if args.plot:
        raise UserError("--plot: the paper's figure; only with --detector paper")
    spec = get(args.detector)
    if not (math.isfinite(args.noise_n) and args.noise_n > 0):
        raise UserError(f"--noise-n {args.noise_n}: must be a noise sigma > 0 N")
    curve, collision = load_input(args, 2, "two samples")
    for warning in stream_warnings(curve, csv_header(curve.source)):
        print(f"detect: warning: {warning}", file=sys.stderr)
    t, f = curve.t_s, curve.force_n
    pos = vel = None
    if spec.needs_motion:
        pos, vel = load_motion(curve, args.pos_col, args.vel_col,
                               why=f": detector {args.detector} needs the drive's position and velocity")
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise UserError(f"{curve.source}: cannot tell the sample rate from its times")
    try:
        det = spec.make(SensorContext(sample_rate_hz=rate, noise_sigma_n=args.noise_n), args.threshold)
    except Exception as exc:  # noqa: BLE001 - a bad threshold names itself
        raise UserError(f"--threshold {args.threshold}: {exc}") from None
    scores = np.empty(t.size)
    detections: list[dict[str, object]] = []
    was = False
    for i in range(t.size):
        axis = None if pos is None or vel is None else AxisState(float(t[i]), float(pos[i]), float(vel[i]), 0.0,
                                                                  AxisMode.VELOCITY)
        out = det.step(ForceSample(float(t[i]), float(f[i]), i + 1), axis)
        scores[i] = out.score
        if out.collision and not was:
            detections.append({"index": i, "t": float(t[i]), "score": _json_float(out.score)})
        was = out.collision
    first = detections[0] if detections else None
    first_t = first["t"] if first is not None else None
    delay = (float(first_t) - collision) if (first_t is not None and collision is not None) else None  # type: ignore[arg-type]
    if args.curve:
        try:
            with open(args.curve, "w", encoding="utf-8", newline="") as fh:
                fh.write("t,force,score\n")
                fh.writelines(f"{ti!r},{fi!r},{si!r}\n" for ti, fi, si in zip(t.tolist(), f.tolist(), scores.tolist()))
        except OSError as exc:
            raise UserError(f"{args.curve}: cannot write the curve: {exc.strerror or exc}") from None
    doc = {
        "file": curve.source,
        "n_samples": int(t.size),
        "sample_rate_hz": _json_float(rate),
        "detector": args.detector,
        "label": spec.label,
        "score_unit": spec.score_unit,
        "threshold": _json_float(det.threshold),
        "uses_motion": spec.needs_motion,
        "detections": detections,
        "first_detection": first,
        "collision_time": collision,
        "delay_s": delay,
    }
    if args.json:
        print(json.dumps(doc, allow_nan=False))
    else:
        lines = [f"{curve.source}: {t.size} samples at {rate:.1f} Hz",
                 f"detector: {args.detector} ({spec.label}), threshold {det.threshold:g} {spec.score_unit}"
                 + (", with the drive's position and velocity" if spec.needs_motion else "")]
        if first is None:
            lines.append("detection: none")
        else:
            more = f"; {len(detections)} detections in all" if len(detections) > 1 else ""
            d = f", delay {delay:+.3f} s from the given collision time" if delay is not None else ""
            lines.append(f"detection: first at {float(first_t):.3f} s (sample {first['index']}){d}{more}")  # type: ignore[arg-type]
        print("\n".join(lines))
    return 0


def _json_float(x: float) -> float | None:
    import math

    return float(x) if math.isfinite(x) else None


def write_curve_csv(analysis: CurveAnalysis, path: str) -> None:
    """Columns ``t,force,k_anew,k_ba,kr,kr_opt``; every value round-trips exactly (NaN as ``nan``)."""
    from teleop.core.errors import UserError

    c = analysis.curves
    assert c is not None  # analyse_curve always keeps them
    columns = zip(
        analysis.t_s.tolist(),
        analysis.force_n.tolist(),
        c.k_anew.tolist(),
        c.k_ba.tolist(),
        c.kr.tolist(),
        c.kr_opt.tolist(),
    )
    try:
        with open(path, "w", encoding="utf-8", newline="") as out:
            out.write("t,force,k_anew,k_ba,kr,kr_opt\n")
            out.writelines(",".join(map(repr, row)) + "\n" for row in columns)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the curve: {exc.strerror or exc}") from None


def summary(a: CurveAnalysis) -> str:
    """A few human-readable lines."""
    p = a.params
    name = "KR_opt" if p.optimized else "KR"
    if a.collision_fit is not None:
        fit = a.collision_fit
        estimated = (
            f" (ESTIMATED from the force curve: knee of a two-segment fit, slope "
            f"{fit.slope_before_n_s:.3g} -> {fit.slope_after_n_s:.3g} N/s)"
        )
    else:
        estimated = " (given)"
    lines = [
        f"{a.source}: {a.n_samples} samples at {a.sample_rate_hz:.1f} Hz",
        f"detector: a={p.a}, b={p.b}, A={p.min_slope_n_s:g} N/s, threshold {p.threshold:g} on {name}",
        f"collision time: {a.collision_time_s:.3f} s{estimated}",
    ]
    if a.first_detection is None:
        lines.append(f"detection: none ({name} never reached {p.threshold:g})")
    else:
        d = a.first_detection
        more = f"; {len(a.detections)} threshold crossings in all" if len(a.detections) > 1 else ""
        lines.append(
            f"detection: first at {d.t_s:.3f} s (sample {d.index}), delay {fmt(a.delay_s, '+.3f')} s{more}"
        )
    t = a.target_peak
    peak_t = f" at {a.t_s[t.target_index]:.3f} s" if t.target_index is not None else ""
    lines.append(f"target peak: {fmt(t.vtp, '.2f', 'none')}{peak_t}, delay {fmt(a.peak_delay_s, '+.3f')} s; DI {fmt(a.di, '.2f')}")
    o, u = a.peaks_optimized, a.peaks_unoptimized
    lines.append(
        f"peaks > 5 (Table 5): KR_opt NIP {o.nip}, MIP {o.mip:.2f}, VTP {fmt(o.vtp, '.2f')}; "
        f"KR NIP {u.nip}, MIP {fmt(u.mip, '.2f', 'inf')}, VTP {fmt(u.vtp, '.2f')}"
    )
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - use `fracture-teleop detect`
    sys.exit("run: fracture-teleop detect --help")
