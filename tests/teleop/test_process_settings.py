"""What the command line sets up for its process: one BLAS thread, a quick shutdown."""

from __future__ import annotations

import os
import subprocess
import sys

from teleop.core.blas import BLAS_THREADS_VARIABLE, limit_blas_threads


def test_one_blas_thread_unless_the_user_chose() -> None:
    env: dict[str, str] = {}
    limit_blas_threads(env)
    assert env == {BLAS_THREADS_VARIABLE: "1"}
    env = {BLAS_THREADS_VARIABLE: "4"}
    limit_blas_threads(env)
    assert env == {BLAS_THREADS_VARIABLE: "4"}


def _child(code: str, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if k != BLAS_THREADS_VARIABLE}
    environ.update(env)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]  # the last line: the help text comes first


_PROBE = """
import os, sys
from teleop.cli import main
try:
    main(["keys", "--help"])
except SystemExit:
    pass
import ctypes
import numpy  # loaded after the command line set the variable: OpenBLAS reads it now
threads = "?"  # the thread count numpy's OpenBLAS runs with, when its build exports the query
for path in sorted({line.split()[-1] for line in open("/proc/self/maps") if "openblas" in line}):
    lib = ctypes.CDLL(path)
    for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads"):
        if hasattr(lib, name):
            threads = str(getattr(lib, name)())
print(os.environ.get("OPENBLAS_NUM_THREADS"), threads)
"""


def test_the_command_line_asks_before_numpy_loads() -> None:
    """The variable is set before any subcommand imports numpy, so the process's BLAS has one thread."""
    variable, threads = _child(_PROBE).split()
    assert variable == "1" and threads in ("1", "?")
    variable, threads = _child(_PROBE, OPENBLAS_NUM_THREADS="3").split()
    assert variable == "3" and threads in ("3", "2", "?")  # OpenBLAS caps it at the cores it sees


def test_the_heap_is_frozen_only_at_exit() -> None:
    """main() registers gc.freeze at exit; while it runs the collector works as usual."""
    code = """
import atexit, gc
# registered before main's handler, so it runs after it: what the shutdown's collections then see
atexit.register(lambda: print("frozen at exit:", gc.get_freeze_count() > 0))
from teleop.cli import main
try:
    main(["keys", "--help"])
except SystemExit:
    pass
print(gc.isenabled(), gc.get_freeze_count() == 0)
"""
    environ = dict(os.environ)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, timeout=120)
    assert proc.returncode == 0, proc.stderr
    *_, running, at_exit = proc.stdout.strip().splitlines()
    assert running == "True True"
    assert at_exit == "frozen at exit: True"
