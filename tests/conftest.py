"""Shared test configuration."""

import atexit
import os
import shutil
import tempfile

import pytest

# SDL must never try to open a window or audio device in tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MAVLINK20", "1")

# One cache for the whole test session, shared by this process and every process the tests start: the
# stability proofs and the generated MAVLink dialect (plant.dialect, teleop.slave.stability key them by
# hashes of all they depend on, so sharing is safe). Isolated from the user's ~/.cache, and computed
# once per session instead of once per module: a slave on a cold cache took 10.5 s (4.9 s CPU) to
# start, on a warm one 1.5 s, and seven process-test modules each started from a cold cache of their
# own. FRACTURE_TELEOP_TEST_CACHE=DIR keeps the cache in DIR across runs.
_kept = os.environ.get("FRACTURE_TELEOP_TEST_CACHE")
SESSION_CACHE = _kept or tempfile.mkdtemp(prefix="fracture-teleop-test-cache-")
os.environ["XDG_CACHE_HOME"] = SESSION_CACHE
if not _kept:
    atexit.register(shutil.rmtree, SESSION_CACHE, ignore_errors=True)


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
    subprocess.run([sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator",
                    "steady", "--duration", "0.1", "--telemetry-wait", "0.1"], capture_output=True, timeout=300)


@pytest.fixture(scope="session", autouse=True)
def _session_cache_warm(request: pytest.FixtureRequest) -> None:
    """Warm the shared cache once, if this session starts processes of the project at all."""
    if any(item.get_closest_marker("multiprocess") for item in request.session.items):
        _warm_session_cache()
