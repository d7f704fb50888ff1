"""Credentials made once per test session: key generation and TLS set-up stay off the critical path."""

from __future__ import annotations

import pytest

from teleop.credentials import init_keys
from teleop.protocol.credentials import KeysDir


@pytest.fixture(scope="session")
def rig_keys(tmp_path_factory: pytest.TempPathFactory) -> KeysDir:
    """The rig's own credentials (CA, master/slave/observer/router certificates, rig.key)."""
    return init_keys(tmp_path_factory.mktemp("keys") / "rig")


@pytest.fixture(scope="session")
def foreign_keys(tmp_path_factory: pytest.TempPathFactory) -> KeysDir:
    """A complete set from *another* CA: valid-looking certificates the rig must not trust."""
    return init_keys(tmp_path_factory.mktemp("keys") / "foreign")


def until(cond, timeout_s: float = 3.0, step_s: float = 0.005) -> bool:  # noqa: ANN001
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())

