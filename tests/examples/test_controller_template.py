"""examples/test_my_controller.py (the template users copy) passes on the built-in-equivalent law (two experiments)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TEMPLATE = Path(__file__).resolve().parents[2] / "examples" / "test_my_controller.py"


def test_template_passes_on_the_built_in_equivalent_law(tmp_path) -> None:
    env = dict(os.environ, FRACTURE_TELEOP_CONTROLLER="controllers.py:builtin_equivalent",
               FRACTURE_TELEOP_EXPERIMENTS="1.1,4.5")
    r = subprocess.run([sys.executable, "-m", "pytest", str(TEMPLATE), "-q", "-p", "no:cacheprovider",
                        "--rootdir", str(tmp_path)], capture_output=True, text=True, timeout=300, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "5 passed" in r.stdout, r.stdout[-2000:]


def test_template_fails_on_an_underdamped_law(tmp_path) -> None:
    env = dict(os.environ, FRACTURE_TELEOP_CONTROLLER="controllers.py:underdamped", FRACTURE_TELEOP_EXPERIMENTS="4.5")
    r = subprocess.run([sys.executable, "-m", "pytest", str(TEMPLATE), "-q", "-p", "no:cacheprovider", "-k",
                        "margins", "--rootdir", str(tmp_path)], capture_output=True, text=True, timeout=300,
                       env=env, cwd=tmp_path)
    assert r.returncode == 1 and "1 failed" in r.stdout and "spectral radius" in r.stdout, r.stdout[-2000:]
