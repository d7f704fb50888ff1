"""Shared test configuration."""

import atexit
import os
import shutil
import signal
import tempfile

import pytest

# A run started with SIGINT ignored (a background job of a shell without job control) would hand that on
# to every process the tests start, and the Ctrl-C tests would wait for an interrupt that never comes.
# Python's own handler here: a handler is reset to the default at exec, so the children get Ctrl-C too.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# SDL must never try to open a window or audio device in tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MAVLINK20", "1")
# One BLAS thread, as the command line asks for: here before any test module loads numpy, for this
# process and every process the tests start (teleop.core imports only the standard library and numpy)
from teleop.core.blas import limit_blas_threads  # noqa: E402

limit_blas_threads()

# One cache for the whole test session, shared by this process and every process the tests start: the
# stability proofs and the generated MAVLink dialect (plant.dialect, teleop.slave.stability key them by
# hashes of all they depend on, so sharing is safe). Isolated from the user's ~/.cache, and computed
# once per session instead of once per module: a slave on a cold cache took 10.5 s (4.9 s CPU) to
# start, on a warm one 1.5 s, and seven process-test modules each started from a cold cache of their
# own. FRACTURE_TELEOP_TEST_CACHE=DIR keeps the cache in DIR across runs.
# Under pytest-xdist the controller imports this file first and its workers inherit the variable, so
# the controller and both workers share one cache, which the controller removes at its exit.
_kept = os.environ.get("FRACTURE_TELEOP_TEST_CACHE")
SESSION_CACHE = _kept or tempfile.mkdtemp(prefix="fracture-teleop-test-cache-")
os.environ["XDG_CACHE_HOME"] = SESSION_CACHE
if not _kept:
    os.environ["FRACTURE_TELEOP_TEST_CACHE"] = SESSION_CACHE
    atexit.register(shutil.rmtree, SESSION_CACHE, ignore_errors=True)

#: the one xdist group of every test that starts the project's processes (``--dist loadgroup``)
PROCESS_GROUP = "processes"
#: niceness of a worker while it runs a test that is not on the wall clock: the lowest priority, so the
#: timed tests beside it (and the processes they start) get the CPU whenever they want it — at 10 the
#: two-worker clean-clone runs still showed races in the timed tests' own threads
PURE_TEST_NICENESS = 19


def _warm_session_cache() -> None:
    """The default configuration's stability proof and the MAVLink dialect, into the session's cache.

    Through the CLI, as the processes under test run it: ``fracture-teleop slave`` proves stability (and
    caches the proof), opens its rig link (generating the dialect), finds no rig and exits 2 in one line.
    Without this the first process test of a session paid the cold start (~10 s) — and a short demo
    (``--duration 4``, the master waits for its slave no longer than that) failed on it.
    """
    import socket
    import subprocess
    import sys

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port nothing answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    import fcntl

    # xdist workers share the cache: the first one warms it, the other waits and then finds it warm
    with open(os.path.join(SESSION_CACHE, ".warm.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator",
                        "steady", "--duration", "0.1", "--telemetry-wait", "0.1"], capture_output=True, timeout=300)


@pytest.fixture(scope="session", autouse=True)
def _session_cache_warm(request: pytest.FixtureRequest) -> None:
    """Warm the shared cache once, if this session starts processes of the project at all."""
    if any(item.get_closest_marker("multiprocess") for item in request.session.items):
        _warm_session_cache()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests for ``pytest -n 2 --dist loadgroup`` (see pyproject's addopts).

    Every test that starts processes of the project (``multiprocess``) or runs threads and sockets on
    the wall clock here (``wallclock``: the in-process rig server, the zenoh links) is in one group, run
    by one worker one after the other, at normal priority: two such tests at once on the 2-core CI
    machine are the load at which the rig and the slave miss their periods and the tests fail for
    reasons outside them. Every other test is grouped with its
    module, so a module's fixtures are built once. The other worker runs those pure tests meanwhile.
    """
    if not config.pluginmanager.hasplugin("xdist"):
        return  # without pytest-xdist (not the test extra) the marker is unknown to --strict-markers
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            name = PROCESS_GROUP if _timed(item) else item.nodeid.split("::", 1)[0]
            item.add_marker(pytest.mark.xdist_group(name))


def _timed(item: pytest.Item) -> bool:
    """A test that runs on the wall clock: it starts the project's processes, or threads and sockets here."""
    return item.get_closest_marker("multiprocess") is not None or item.get_closest_marker("wallclock") is not None


def _can_renice() -> bool:
    """Whether this process may lower its niceness again after raising it (CAP_SYS_NICE, as for SCHED_FIFO)."""
    from teleop.core.realtime import realtime_refusal

    return realtime_refusal(10) is None


_RENICE = bool(os.environ.get("PYTEST_XDIST_WORKER")) and _can_renice()  # only beside another worker


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """A pure test runs at niceness 19, a timed test at 0 (where the host lets the worker go back).

    The processes a test starts inherit its worker's niceness: the master and the observers of a process
    test (normal priority; the rig and the slave run SCHED_FIFO) then win the CPU over the pure tests the
    other worker runs meanwhile, as on a deployed host where nothing else competes with the session.
    """
    if _RENICE:
        want = 0 if _timed(item) else PURE_TEST_NICENESS
        os.setpriority(os.PRIO_PROCESS, 0, want)
