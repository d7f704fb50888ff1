"""``fracture-teleop sweep``: the detector's performance over window lengths (a, b)."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from detection._cli_common import add_detector_arguments, add_input_arguments, fmt, load_input, params_from
from teleop.core.errors import UserError

if TYPE_CHECKING:
    from detection.sweep import SweepResult

HELP = "sweep the detector's windows (a, b) over a force curve: delay, DI and target peak (paper Figs. 13-15)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser)
    parser.add_argument(
        "--a", default="5,10,20", metavar="LIST", help="newest-window lengths: 5,10,20 or start:stop:step (default 5,10,20)"
    )
    parser.add_argument("--b", default="5,20,40", metavar="LIST", help="older-window lengths (default 5,20,40)")
    add_detector_arguments(parser, windows=False)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--plot", metavar="OUT.png", help="write delay, DI and target peak against a, per b")


def parse_int_list(text: str, option: str) -> list[int]:
    """``"5,10,20"`` or ``"5:40:5"`` (inclusive) or a mix, as a sorted list without repeats."""
    values: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if ":" in part:
                pieces = [int(x) for x in part.split(":")]
                if len(pieces) not in (2, 3) or (len(pieces) == 3 and pieces[2] <= 0):
                    raise ValueError
                start, stop = pieces[0], pieces[1]
                step = pieces[2] if len(pieces) == 3 else 1
                values.update(range(start, stop + 1, step))
            else:
                values.add(int(part))
        except ValueError:
            raise UserError(f"{option} {text!r}: {part!r} is not an integer or start:stop[:step] range") from None
    if not values:
        raise UserError(f"{option} {text!r}: no window lengths given")
    return sorted(values)


def run(args: argparse.Namespace) -> int:
    from detection.sweep import sweep_windows

    a_values = parse_int_list(args.a, "--a")
    b_values = parse_int_list(args.b, "--b")
    params = [params_from(a, b, args) for a in a_values for b in b_values]  # validates every pair
    need = max(p.min_samples for p in params)
    curve, collision = load_input(args, need, f"a+b+1 with a={max(a_values)}, b={max(b_values)}")
    result = sweep_windows(
        curve.t_s,
        curve.force_n,
        a_values,
        b_values,
        min_slope_n_s=args.min_slope,
        threshold=10.0 if args.threshold is None else args.threshold,
        optimized=not args.unoptimized,
        collision_time_s=collision,
        source=curve.source,
    )
    if args.plot:
        from detection.plotting import save_sweep_plot

        save_sweep_plot(result, args.plot)
    if args.json:
        print(json.dumps(result.to_json_dict(), allow_nan=False))
    else:
        print(table(result))
    return 0


def table(result: SweepResult) -> str:
    """The sweep as a fixed-width table."""
    how = "ESTIMATED from the force curve" if result.collision_time_source == "estimated" else "given"
    name = "KR_opt" if result.optimized else "KR"
    lines = [
        f"{result.source}: {result.n_samples} samples; collision time {result.collision_time_s:.3f} s ({how})",
        f"A={result.min_slope_n_s:g} N/s, threshold {result.threshold:g} on {name}",
        f"{'a':>4} {'b':>4} {'VTP':>9} {'NIP':>4} {'MIP':>9} {'DI':>6} {'delay_s':>8} {'peak_delay_s':>12}",
    ]
    for r in result.rows:
        lines.append(
            f"{r.a:>4} {r.b:>4} {fmt(r.vtp, '.2f'):>9} {r.nip:>4} {fmt(r.mip, '.2f', 'inf'):>9} "
            f"{fmt(r.di, '.2f'):>6} {fmt(r.delay_s, '+.3f'):>8} {fmt(r.peak_delay_s, '+.3f'):>12}"
        )
    return "\n".join(lines)
