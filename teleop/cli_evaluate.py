"""``fracture-teleop evaluate``: :mod:`detection.cli_evaluate` with the studies layer's closed-loop runner.

The command's options and work are the detection package's; the closed-loop part needs the
lockstep session, which only the studies layer may drive (issue 11), so it is injected here
(:func:`teleop.studies.closed_loop.run_case`).
"""

from __future__ import annotations

import argparse

from detection.cli_evaluate import HELP, add_arguments

__all__ = ["HELP", "add_arguments", "run"]


def run(args: argparse.Namespace) -> int:
    from detection.cli_evaluate import run as run_evaluation
    from teleop.studies.closed_loop import run_case

    return run_evaluation(args, closed_loop_runner=run_case)
