"""Options and input handling shared by ``detect`` and ``sweep`` (no heavy imports)."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from teleop.core.errors import ConfigError, UserError

if TYPE_CHECKING:
    from detection.io import ForceCurve
    from detection.params import SlopeRatioParams

#: SlopeRatioParams field -> the option that sets it
_OPTION_OF_FIELD = {"a": "--a", "b": "--b", "min_slope_n_s": "--min-slope", "threshold": "--threshold"}


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        nargs="?",
        metavar="FILE",
        help="force curve: CSV with a header (time column t|time|time_s in s, force column "
        "force|force_n|fz in N) or a .tlog recorded from the rig",
    )
    parser.add_argument(
        "--example",
        action="store_true",
        help="use the bundled example curve (simulated, contact at 4.5 s, used as the collision time)",
    )
    parser.add_argument("--time-col", metavar="NAME", help="name of the time column (s)")
    parser.add_argument("--force-col", metavar="NAME", help="name of the force column (N)")


def add_detector_arguments(parser: argparse.ArgumentParser, *, windows: bool) -> None:
    if windows:
        parser.add_argument("--a", type=int, default=5, metavar="N", help="newest window, samples (default 5)")
        parser.add_argument("--b", type=int, default=40, metavar="N", help="older window, samples (default 40)")
    parser.add_argument(
        "--min-slope",
        type=float,
        default=0.1,
        metavar="N_S",
        help="the paper's A in N/s: |K_ba| below it blanks KR_opt for b samples (default 0.1)",
    )
    parser.add_argument("--threshold", type=float, default=None,
                        help="collision threshold (default 10 for the paper's detector; for another --detector "
                             "the registry's default for it, in its score units)")
    parser.add_argument(
        "--unoptimized", action="store_true", help="detect on the raw ratio KR (Eq. 10) instead of KR_opt (Eq. 11)"
    )
    parser.add_argument(
        "--collision-time",
        type=float,
        metavar="T",
        help="true collision time in s (default: estimated from the force curve, and reported as such)",
    )


def params_from(a: int, b: int, args: argparse.Namespace) -> SlopeRatioParams:
    """The detector parameters from the options; a bad value names its option."""
    from detection.params import SlopeRatioParams

    try:
        return SlopeRatioParams(
            a=a, b=b, min_slope_n_s=args.min_slope, threshold=10.0 if args.threshold is None else args.threshold,
            optimized=not args.unoptimized,
        )
    except ConfigError as exc:
        field = str(exc).split(" ", 1)[0].removeprefix("SlopeRatioParams.")
        option = _OPTION_OF_FIELD.get(field)
        raise ConfigError(f"{option}: {exc}" if option else str(exc)) from None


def load_input(args: argparse.Namespace, min_samples: int, why: str) -> tuple[ForceCurve, float | None]:
    """The curve named by FILE or --example, and the collision time to use (None: estimate)."""
    from detection.io import load_force_curve

    if args.example and args.file:
        raise UserError("give either FILE or --example, not both")
    if args.example:
        from detection.example import EXAMPLE_CONTACT_TIME_S, example_path

        path: str = str(example_path())
        collision = EXAMPLE_CONTACT_TIME_S if args.collision_time is None else args.collision_time
    elif args.file:
        path = args.file
        collision = args.collision_time
    else:
        raise UserError("no FILE given (or use --example for the bundled example curve)")
    curve = load_force_curve(path, args.time_col, args.force_col, min_samples=min_samples, why=why)
    if collision is not None:
        if not math.isfinite(collision):
            raise UserError(f"--collision-time {collision}: must be a finite time in s")
        t0, t1 = float(curve.t_s[0]), float(curve.t_s[-1])
        if not t0 <= collision <= t1:
            raise UserError(f"--collision-time {collision} s is outside the record ({t0:g} … {t1:g} s)")
    return curve, collision


def fmt(value: float | None, spec: str = ".3f", none: str = "-") -> str:
    return none if value is None or not math.isfinite(value) else format(value, spec)
