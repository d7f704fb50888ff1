"""``fracture-teleop detect``: run the slope-ratio detector over a recorded force curve."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from detection._cli_common import add_detector_arguments, add_input_arguments, fmt, load_input, params_from

if TYPE_CHECKING:
    from detection.analysis import CurveAnalysis

HELP = "run the slope-ratio bone collision detector on a force curve (CSV, .tlog or .mcap) and report the paper's metrics"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser)
    add_detector_arguments(parser, windows=True)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    parser.add_argument("--curve", metavar="OUT.csv", help="write t,force,k_anew,k_ba,kr,kr_opt per sample")
    parser.add_argument("--plot", metavar="OUT.png", help="write a figure like the paper's Fig. 11")


def run(args: argparse.Namespace) -> int:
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
