"""Shared helpers for plant tests: real UDP sockets on 127.0.0.1, ephemeral ports."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from plant.dialect import RIG_COMPONENT_ID, RIG_SYSTEM_ID
from plant.endpoint import MavEndpoint
from plant.transport import UdpListener


def wait_for(predicate: Callable[[], bool], timeout_s: float = 2.0, step_s: float = 0.002) -> bool:
    """Poll ``predicate`` until true or timeout (loopback delivery is fast but asynchronous)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


@pytest.fixture
def key() -> bytes:
    return bytes(range(32))


@pytest.fixture
def key_file(tmp_path: Path, key: bytes) -> Path:
    p = tmp_path / "rig.key"
    p.write_bytes(key)
    os.chmod(p, 0o600)
    return p


@pytest.fixture
def fake_rig():
    """A bare rig-side endpoint listening on an ephemeral loopback port (no physics)."""
    endpoints: list[MavEndpoint] = []

    def make(key: bytes | None = None) -> MavEndpoint:
        ep = MavEndpoint(
            UdpListener("127.0.0.1", 0), source_system=RIG_SYSTEM_ID, source_component=RIG_COMPONENT_ID, key=key
        )
        endpoints.append(ep)
        return ep

    yield make
    for ep in endpoints:
        ep.close()


def url_of(ep: MavEndpoint) -> str:
    host, port = ep.transport.local_address  # type: ignore[attr-defined]
    return f"udp:{host}:{port}"
