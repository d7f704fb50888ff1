"""``fracture-teleop evaluate``: the paper's detector against baselines, measured.

Generates the scenario suite with the simulated rig (deterministic seeds),
runs every detector, calibrates each threshold on the calibration split per
sensor configuration, scores the test split and prints one table row per
detector and condition group. ``--out DIR`` writes ``report.md`` with the
figures and ``results.json``. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from teleop.core.errors import UserError

HELP = "compare the slope-ratio detector with baselines on a simulated scenario suite (table, report, plots)"

from detection.keys import COMPARED, KEYS

if TYPE_CHECKING:
    from detection.evaluation.closed_loop import CaseRunner

#: ``--closed-loop`` choices
CLOSED_LOOP_MODES = ("with", "only", "skip")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite",
        choices=("quick", "full"),
        default="quick",
        help="quick: a few cases for CI (under a minute); full: every scenario (minutes)",
    )
    parser.add_argument(
        "--detectors",
        nargs="+",
        metavar="KEY",
        help=f"registry keys of the detectors to compare, space- or comma-separated (known: {', '.join(KEYS)}; "
        f"default: {', '.join(COMPARED)})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--out", metavar="DIR", help="write report.md, its figures and results.json into DIR")
    parser.add_argument(
        "--fa-target-per-h",
        type=float,
        default=1.0,
        metavar="N",
        help="calibration target: false alarms per hour of non-collision operation (default 1)",
    )
    parser.add_argument(
        "--max-delay-s",
        type=float,
        default=1.0,
        metavar="S",
        help="latest alarm after contact that counts as a detection, s (default 1)",
    )
    parser.add_argument(
        "--refractory-s",
        type=float,
        default=1.0,
        metavar="S",
        help="crossings within this time after an alarm are the same alarm, s (default 1)",
    )
    from teleop.core.parallel import add_parallel_arguments

    add_parallel_arguments(parser, "suite's simulations")
    parser.add_argument(
        "--closed-loop",
        choices=CLOSED_LOOP_MODES,
        default="with",
        help="with (default): the offline comparison and the closed-loop lockstep runs (slave detectors default and "
        "none); only: just the closed-loop runs, of the --detectors given (and none, for the approach-time ratio); "
        "skip: the offline comparison alone",
    )
    parser.add_argument("--no-hindsight", action="store_true", help="skip the offline hindsight bound (ruptures)")
    parser.add_argument("--no-plots", action="store_true", help="write the report without figures")


def _detector_keys(values: list[str] | None) -> list[str]:
    if values is None:
        return list(COMPARED)
    keys = [k.strip() for v in values for k in v.split(",") if k.strip()]
    if not keys:
        raise UserError(f"--detectors: no detector named; known: {', '.join(KEYS)}")
    unknown = [k for k in keys if k not in KEYS]
    if unknown:
        raise UserError(f"--detectors: unknown {', '.join(unknown)}; known: {', '.join(KEYS)}")
    return list(dict.fromkeys(keys))


def _positive(value: float, option: str, unit: str, allow_zero: bool = False) -> float:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise UserError(f"{option} {value:g} {unit}: must be {'>= 0' if allow_zero else '> 0'}")
    return value


def hindsight_available() -> bool:
    """Whether ruptures (the offline hindsight bound's only user) is importable, decided before any work.

    It is an extra (``[eval]``): on the base install ``evaluate`` runs without the
    bound instead of failing after minutes of simulation.
    """
    import importlib.util

    try:
        return importlib.util.find_spec("ruptures") is not None
    except (ImportError, ValueError):  # a broken or None entry in sys.modules
        return False


def run_closed_loop_only(args: argparse.Namespace, keys: list[str] | None, jobs: int,
                         progress: Callable[[str], None], runner: CaseRunner) -> int:
    """``--closed-loop only``: the lockstep runs of the slave detectors ``keys``, their table or JSON."""
    from detection.evaluation.closed_loop import closed_loop_results
    from detection.evaluation.report import closed_loop_text
    from sim_plant.rig_kernel import prefer_compiled

    with prefer_compiled():
        closed = closed_loop_results(args.suite, runner, progress, jobs=jobs, scheduler=args.scheduler,
                                     detectors=keys)
    if not closed.get("available"):
        raise UserError(f"--closed-loop only: {closed.get('reason')}")
    if args.out:
        from pathlib import Path

        out_dir = Path(args.out)
        (out_dir / "closed_loop.md").write_text(str(closed["markdown"]) + "\n", encoding="utf-8")
        (out_dir / "closed_loop.json").write_text(json.dumps({k: v for k, v in closed.items() if k != "markdown"},
                                                             indent=1, default=str), encoding="utf-8")
        progress(f"closed-loop report written to {out_dir / 'closed_loop.md'}")
    if args.json:
        print(json.dumps({"suite": args.suite, "closed_loop": {k: v for k, v in closed.items() if k != "markdown"}},
                         indent=1, default=str))
    else:
        print("\n".join(closed_loop_text(closed)))
    progress("done")
    return 0


def run(args: argparse.Namespace, closed_loop_runner: CaseRunner | None = None) -> int:
    """The command. ``closed_loop_runner`` runs one closed-loop case (the studies layer's
    :func:`teleop.studies.closed_loop.run_case`, injected by :mod:`teleop.cli_evaluate`); without it
    the closed-loop part is reported as not available."""
    keys = _detector_keys(args.detectors)
    mode = getattr(args, "closed_loop", "with")
    if mode == "only" and closed_loop_runner is None:
        raise UserError("--closed-loop only: no closed-loop runner in this build (run `fracture-teleop evaluate`)")
    fa_target = _positive(args.fa_target_per_h, "--fa-target-per-h", "per hour", allow_zero=True)
    max_delay = _positive(args.max_delay_s, "--max-delay-s", "s")
    refractory = _positive(args.refractory_s, "--refractory-s", "s", allow_zero=True)
    from teleop.core.parallel import check_jobs

    jobs = check_jobs(args.jobs)

    from pathlib import Path

    from detection.datasets import suite
    from detection.datasets.generate import generate_suite
    from detection.evaluation import EvalConfig, evaluate
    from detection.evaluation.closed_loop import closed_loop_results
    from detection.evaluation.report import text_table, to_json, write_markdown
    from detection.metrics import AlarmPolicy

    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        # before minutes of simulation, not after: the folder must exist and take files
        if out_dir.exists() and not out_dir.is_dir():
            raise UserError(f"--out {args.out}: exists and is not a directory")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            probe = out_dir / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise UserError(f"--out {args.out}: cannot write there: {exc.strerror or exc}") from None
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    if mode == "only":
        assert closed_loop_runner is not None
        return run_closed_loop_only(args, keys if args.detectors is not None else None, jobs, progress,
                                    closed_loop_runner)
    hindsight = not args.no_hindsight and hindsight_available()
    if not args.no_hindsight and not hindsight:
        progress("the offline hindsight bound needs ruptures (pip install 'fracture-teleop[eval]'): skipped")
    spec = suite(args.suite)
    from sim_plant.rig_kernel import prefer_compiled

    with prefer_compiled():  # hundreds of cases: the compiled rig kernel's load time is won back
        cases = generate_suite(spec, progress, jobs=jobs, scheduler=args.scheduler)
        closed: dict[str, object] | None = None
        if mode == "with":
            closed = (closed_loop_results(args.suite, closed_loop_runner, progress, jobs=jobs,
                                          scheduler=args.scheduler)
                      if closed_loop_runner is not None else
                      {"available": False, "reason": "no closed-loop runner given (the studies layer's "
                                                     "teleop.studies.closed_loop.run_case)"})
    config = EvalConfig(AlarmPolicy(refractory_s=refractory, max_delay_s=max_delay), fa_target_per_h=fa_target)
    result = evaluate(
        cases,
        keys,
        config,
        suite_name=args.suite,
        hindsight=hindsight,
        progress=progress,
        closed_loop=closed,
        jobs=jobs,
    )
    if out_dir is not None:
        path = write_markdown(result, out_dir, plots=not args.no_plots)
        progress(f"report written to {path}")
    if args.json:
        print(json.dumps(to_json(result), indent=1))
    else:
        print(text_table(result))
    progress("done")
    return 0
