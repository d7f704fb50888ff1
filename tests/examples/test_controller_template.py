"""examples/test_my_controller.py (the template users copy) passes on the built-in-equivalent law (one experiment).

The same law on all 19 experiments is tests/teleop/test_workbench_cli.py's; here the template itself is judged
as a user runs it (its own pytest process), on experiment 4.5 (the paper's fastest approach)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TEMPLATE = Path(__file__).resolve().parents[2] / "examples" / "test_my_controller.py"


def test_template_passes_on_the_built_in_equivalent_law(tmp_path) -> None:
    env = dict(os.environ, FRACTURE_TELEOP_CONTROLLER="controllers.py:builtin_equivalent",
               FRACTURE_TELEOP_EXPERIMENTS="4.5")
    r = subprocess.run([sys.executable, "-m", "pytest", str(TEMPLATE), "-q", "-p", "no:cacheprovider",
                        "--rootdir", str(tmp_path)], capture_output=True, text=True, timeout=300, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "4 passed" in r.stdout, r.stdout[-2000:]


def test_template_catches_an_underdamped_law() -> None:
    """In-process (cheap): the template's margin check fails on a law with a tenth of the damping."""
    import importlib.util
    import warnings

    import pytest

    from teleop.slave.config import SlaveConfig
    from teleop.slave.control_law import load_controller
    from teleop.slave.stability import check_stability

    spec = importlib.util.spec_from_file_location("_template_under_test", TEMPLATE)
    assert spec is not None and spec.loader is not None
    template = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(template)
    law = load_controller(f"{TEMPLATE.parent / 'controllers.py'}:underdamped", SlaveConfig().control_period_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        proof = check_stability(SlaveConfig(), law=law)
    with pytest.raises(AssertionError, match="contact 126300 N/m"):
        template.test_margins_are_proven_in_every_environment(proof)
