"""The ``fracture-teleop`` command line.

Each subcommand lives in its own module that exposes

- ``HELP``: one line for the command list,
- ``add_arguments(parser)``: declares its options (import nothing heavy at
  module level: ``fracture-teleop --help`` must start in well under a second),
- ``run(args) -> int``: does the work, importing what it needs.

Register a subcommand by adding one line to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from teleop import __version__
from teleop.core.blas import limit_blas_threads
from teleop.core.errors import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE, UserError

PROG = "fracture-teleop"

#: subcommand name -> module implementing HELP / add_arguments / run
COMMANDS: dict[str, str] = {
    "detect": "detection.cli_detect",
    "sweep": "detection.cli_sweep",
    "evaluate": "teleop.cli_evaluate",
    "sim-plant": "sim_plant.cli_sim_plant",
    "experiments": "sim_plant.cli_experiments",
    "master": "teleop.cli_master",
    "demo": "teleop.cli_demo",
    "simulate": "teleop.cli_simulate",
    "haptics-probe": "haptics.cli_probe",
    "slave": "teleop.cli_slave",
    "observe": "teleop.cli_observe",
    "stability": "teleop.cli_stability",
    "train": "teleop.cli_train",
    "keys": "teleop.cli_keys",
    "campaign": "teleop.cli_campaign",
}


class _OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is a single line on stderr (exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or with ``only`` of that one subcommand alone.

    A running node parses its own arguments only (``only``): importing every
    subcommand's module would load the simulator's, the evaluation's and the
    studies' command modules into the real-time slave and master
    (tests/test_layers.py measures what they load).
    """
    parser = _OneLineParser(
        prog=PROG,
        description="Teleoperated fracture reduction with slope-ratio bone collision detection.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    sub.required = True
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            continue
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word, when that is a known command), else None."""
    return argv[0] if argv and argv[0] in COMMANDS else None


def _freeze_heap_at_exit() -> None:
    """At exit, after every other exit handler, take the heap out of the cyclic collector.

    Python's shutdown runs full collections over every object still alive; with numba's
    compiled kernel loaded (and scipy, which numba imports) that is ≈ 0.3–0.4 s of a batch
    command's wall time, for memory the process is about to give back anyway. Objects are
    still freed by reference count as the modules are cleared (files are flushed and closed);
    only garbage in reference cycles is left to the OS. Measured 2026-12-24 (docs/campaigns.md):
    shutdown 0.34–0.43 s → 0.04–0.05 s.
    """
    import atexit
    import gc

    global _FREEZE_REGISTERED
    if not _FREEZE_REGISTERED:
        _FREEZE_REGISTERED = True
        atexit.register(gc.freeze)  # registered first, so it runs last


_FREEZE_REGISTERED = False


def main(argv: Sequence[str] | None = None) -> int:
    limit_blas_threads()  # before any subcommand loads numpy (teleop.core.blas)
    _freeze_heap_at_exit()
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(only=_command_of(words))
    args = parser.parse_args(words)
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # e.g. `fracture-teleop detect … | head`: not an error of ours.
        return 0
    except Exception as exc:  # a bug: still one line, unless the engineer asks for more
        if os.environ.get("FRACTURE_TELEOP_DEBUG"):
            raise
        print(
            f"{PROG} {args.command}: internal error: {type(exc).__name__}: {exc} "
            "(set FRACTURE_TELEOP_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return EXIT_FAILURE


if __name__ == "__main__":
    raise SystemExit(main())
