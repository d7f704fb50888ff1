"""The five packages type-check cleanly with the ``[tool.mypy]`` settings of pyproject.toml."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy", reason="mypy is in the 'test' extra: pip install -e '.[test]'")

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mypy_is_clean() -> None:
    # No arguments: files and options come from pyproject.toml, exactly as a
    # developer runs it. The incremental cache (.mypy_cache/, git-ignored)
    # makes a warm run a couple of seconds; a cold one is about 12 s.
    proc = subprocess.run(
        [sys.executable, "-m", "mypy"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"mypy failed (exit {proc.returncode}):\n{proc.stdout}{proc.stderr}"
